//! A seed makes a CPU training run reproducible. In a test binary of its own: libtorch's
//! generator is process-wide, so tests training in parallel threads would share it.

mod common;

use hausr::spec::Method;
use hausr::train::{self, NoProgress};

#[test]
fn training_is_reproducible_on_cpu_with_a_seed() {
    let scene = common::tiny_scene();
    let dir = tempfile::tempdir().unwrap();
    let config = common::tiny_training(1_280);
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
