//! A seed makes a CPU training run reproducible. In a test binary of its own: libtorch's
//! generator is process-wide, so tests training in parallel threads would share it.

use std::sync::Arc;

use hausr::nets::NetConfig;
use hausr::scene::render::{generate, RenderOptions};
use hausr::train::{self, JobConfig, Method, NoProgress};

#[test]
fn training_is_reproducible_on_cpu_with_a_seed() {
    let scene = Arc::new(
        generate(
            "tiny",
            &RenderOptions {
                width: 64,
                height: 48,
                ..RenderOptions::default()
            },
        )
        .unwrap(),
    );
    let dir = tempfile::tempdir().unwrap();
    let config = JobConfig {
        steps: 1_280,
        resolution: 36,
        agents: 16,
        device: hausr::device::DeviceChoice::Cpu,
        net: NetConfig {
            channels: [8, 16, 16],
            feature_dim: 32,
            fusion_dim: 64,
            hidden_dim: 32,
            ..NetConfig::default()
        },
        ..JobConfig::default()
    };
    let a = train::train(
        &scene,
        &[3, 10],
        Method::Hausr,
        &config,
        None,
        &dir.path().join("a"),
        &mut NoProgress,
    )
    .unwrap();
    let b = train::train(
        &scene,
        &[3, 10],
        Method::Hausr,
        &config,
        None,
        &dir.path().join("b"),
        &mut NoProgress,
    )
    .unwrap();
    assert_eq!(a.metrics.get("value_loss"), b.metrics.get("value_loss"));
    let wa = tch::Tensor::read_safetensors(dir.path().join("a/weights.safetensors")).unwrap();
    let wb = tch::Tensor::read_safetensors(dir.path().join("b/weights.safetensors")).unwrap();
    let find = |w: &[(String, tch::Tensor)], n: &str| {
        w.iter().find(|(k, _)| k == n).unwrap().1.shallow_clone()
    };
    assert!(find(&wa, "ac.policy.weight").equal(&find(&wb, "ac.policy.weight")));
}
