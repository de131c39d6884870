//! What the tests share: the generated tiny scene at a low view size, a network small enough to
//! train in a second, the in-process test server, the process harness and the real servers of
//! `tests/cluster.sh`. Each test binary uses part of it.
#![allow(dead_code)]

pub mod http;
pub mod process;
pub mod provision;
pub mod server;
pub mod servers;

use std::sync::{Arc, OnceLock};

use hausr::domain::NetConfig;
use hausr::domain::{DeviceChoice, JobConfig, RunConfig};
use hausr::scene::render::{generate, RenderOptions};
use hausr::scene::Scene;

/// The `tiny` layout (40 states) at 64×48 in the palette of `seed`.
fn render_tiny(seed: u64) -> Arc<Scene> {
    let options = RenderOptions {
        width: 64,
        height: 48,
        seed,
        ..RenderOptions::default()
    };
    Arc::new(generate("tiny", &options).expect("the tiny layout renders"))
}

/// The `tiny` layout (40 states) at 64×48, palette seed 0, rendered once per test binary.
pub fn tiny_scene() -> Arc<Scene> {
    static SCENE: OnceLock<Arc<Scene>> = OnceLock::new();
    SCENE.get_or_init(|| render_tiny(0)).clone()
}

/// A room of a house: the `tiny` layout at 64×48 in the palette of `seed` (seed 0 is
/// [`tiny_scene`]), with `goals`.
pub fn tiny_room(key: &str, seed: u64, goals: Vec<usize>) -> hausr::train::Room {
    let scene = if seed == 0 {
        tiny_scene()
    } else {
        render_tiny(seed)
    };
    hausr::train::Room::new(key, scene, goals)
}

/// A scene as the bytes of its native zip, as an upload sends it.
pub fn scene_zip(scene: &Scene) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.zip");
    scene.save(&path).expect("the scene saves");
    std::fs::read(path).unwrap()
}

/// The tiny scene, saved once as a native zip.
pub fn tiny_zip() -> &'static [u8] {
    static ZIP: OnceLock<Vec<u8>> = OnceLock::new();
    ZIP.get_or_init(|| scene_zip(&tiny_scene()))
}

/// A network small enough to train in seconds, as the API's `net` config key.
pub fn tiny_net_json() -> serde_json::Value {
    serde_json::json!({"channels": [8, 16, 16], "feature_dim": 32, "fusion_dim": 64, "hidden_dim": 32})
}

/// [`tiny_net_json`] as a [`NetConfig`].
pub fn tiny_net() -> NetConfig {
    serde_json::from_value(tiny_net_json()).expect("the tiny network is a NetConfig")
}

/// A CPU training run of `steps` frames at 36×36 with 16 agents and a tiny network.
pub fn tiny_training(steps: u64) -> JobConfig {
    JobConfig {
        run: RunConfig {
            steps,
            resolution: 36,
            agents: 16,
            device: DeviceChoice::Cpu,
            ..RunConfig::default()
        },
        net: tiny_net(),
        ..JobConfig::default()
    }
}

/// The steps of a job's metric series (the body of `GET /jobs/{id}/metrics`), checked to rise
/// without a repeat: a run resumed from a checkpoint continues the series where the checkpoint
/// left it, while one restarted from scratch would report its steps again.
pub fn series_steps(series: &serde_json::Value) -> Vec<u64> {
    let steps: Vec<u64> = series["points"]
        .as_array()
        .expect("a metric series")
        .iter()
        .map(|p| p["step"].as_u64().unwrap())
        .collect();
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "{steps:?}");
    steps
}
