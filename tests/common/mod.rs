//! What the tests share: the generated tiny scene at a low view size, a network small enough to
//! train in a second, and a job runner that writes servable checkpoints at once. Each test
//! binary uses part of it.
#![allow(dead_code)]

pub mod server;

use std::sync::{Arc, OnceLock};

use hausr::bench::act::sharpen_policy;
use hausr::jobs::{JobOutput, JobRunner, JobSpec};
use hausr::train::{checkpoint, Progress};

use hausr::nets::NetConfig;
use hausr::scene::render::{generate, RenderOptions};
use hausr::scene::Scene;
use hausr::spec::{DeviceChoice, JobConfig, RunConfig};

/// The `tiny` layout (40 states) at 64×48, rendered once per test binary.
pub fn tiny_scene() -> Arc<Scene> {
    static SCENE: OnceLock<Arc<Scene>> = OnceLock::new();
    SCENE
        .get_or_init(|| {
            let options = RenderOptions {
                width: 64,
                height: 48,
                ..RenderOptions::default()
            };
            Arc::new(generate("tiny", &options).expect("the tiny layout renders"))
        })
        .clone()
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

/// A job runner that writes freshly initialised networks (seeded by the job's `seed`) as the
/// job's checkpoint, with the policy sharpened by `policy_scale`: the paper's near-uniform
/// initial policy makes greedy actions hinge on float noise, and a test comparing two greedy
/// walks wants decisive ones that still depend on what the agent sees.
#[derive(Debug, Clone, Copy)]
pub struct SharpenedModelRunner {
    pub policy_scale: f64,
}

impl JobRunner for SharpenedModelRunner {
    fn run(&self, spec: &JobSpec, _progress: &mut dyn Progress) -> anyhow::Result<JobOutput> {
        let out = spec
            .out
            .as_deref()
            .expect("a checkpoint job has an output directory");
        let goal = spec.goals.first().copied().unwrap_or(0);
        let meta = checkpoint::write_fresh(
            out,
            spec.kind,
            &spec.config,
            &spec.scene,
            &spec.goals,
            |model| sharpen_policy(model, &spec.scene, goal, self.policy_scale),
        )?;
        Ok(JobOutput::Checkpoint(Box::new(meta)))
    }
}
