//! What the small training tests share: the generated tiny scene at a low view size and a
//! network small enough to train in a second.

use std::sync::Arc;

use hausr::nets::NetConfig;
use hausr::scene::render::{generate, RenderOptions};
use hausr::scene::Scene;
use hausr::train::JobConfig;

pub fn tiny_scene() -> Arc<Scene> {
    Arc::new(
        generate(
            "tiny",
            &RenderOptions {
                width: 64,
                height: 48,
                ..RenderOptions::default()
            },
        )
        .unwrap(),
    )
}

/// A CPU training run of `steps` frames at 36×36 with 16 agents and a tiny network.
pub fn tiny_training(steps: u64) -> JobConfig {
    JobConfig {
        steps,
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
    }
}
