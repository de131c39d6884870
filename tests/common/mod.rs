//! What the tests share: the generated tiny scene at a low view size, a network small enough to
//! train in a second, and a job runner that writes servable checkpoints at once. Each test
//! binary uses part of it.
#![allow(dead_code)]

pub mod process;

use std::sync::{Arc, OnceLock};

use anyhow::Context;
use hausr::env::SceneFrames;
use hausr::jobs::{JobOutput, JobRunner, JobSpec};
use hausr::nets::model::FrameBank;
use hausr::nets::{HausrModel, STACK};
use hausr::train::{checkpoint, Progress};
use tch::{Kind, Tensor};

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

/// Makes a fresh model's greedy policy decisive and input-dependent. A random network's logits
/// are dominated by a part shared by every input, so one action wins everywhere; centring them
/// over the scene's states (for `goal`) leaves the per-state part, which `scale` then blows up.
fn sharpen_policy(
    model: &HausrModel,
    scene: &Scene,
    goal: usize,
    scale: f64,
) -> anyhow::Result<()> {
    let resolution = model.resolution as u32;
    let frames = SceneFrames::new(scene, resolution);
    let bank = FrameBank::new(&frames, model.device());
    let states = Tensor::arange(scene.len() as i64, (Kind::Int64, model.device()));
    let stacks = states.unsqueeze(1).repeat([1, STACK]);
    tch::no_grad(|| {
        let goal = Tensor::from_slice(&[goal as i64]);
        let goal_features = model
            .ac
            .embed(&bank.goal_stacks(&goal))
            .expand([scene.len() as i64, -1], false);
        let logits = model
            .ac
            .heads(&model.ac.embed(&bank.states(&stacks)), &goal_features)
            .logits;
        let mean = logits.mean_dim(0, false, Kind::Float);
        let variables = model.vs.variables();
        let mut weight = variables
            .get("ac.policy.weight")
            .context("no policy weight")?
            .shallow_clone();
        let mut bias = variables
            .get("ac.policy.bias")
            .context("no policy bias")?
            .shallow_clone();
        let _ = bias.f_sub_(&mean)?;
        let _ = bias.f_mul_scalar_(scale)?;
        let _ = weight.f_mul_scalar_(scale)?;
        Ok(())
    })
}
