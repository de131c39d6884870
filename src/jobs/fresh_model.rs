//! A job runner that trains nothing: it writes a freshly initialised model as the job's
//! checkpoint, so that `/act` has something to serve in milliseconds (`hausr bench act`
//! measures serving, which does not depend on the weights).

use anyhow::Context;

use super::{JobOutput, JobRunner, JobSpec};
use crate::nets::HausrModel;
use crate::scene::Scene;
use crate::train::checkpoint;
use crate::train::Progress;

/// A job runner that writes a freshly initialised model (seeded by the job's `seed`) as the
/// job's checkpoint, for `hausr bench act` and for tests that need a servable checkpoint at
/// once. With `policy_scale` ≠ 1 the policy is sharpened ([`sharpen_policy`]): the paper's near-uniform
/// initial policy makes greedy actions hinge on float noise, and a test comparing two greedy
/// walks wants decisive ones that still depend on what the agent sees.
#[derive(Debug, Clone, Copy)]
pub struct FreshModelRunner {
    pub policy_scale: f64,
}

impl Default for FreshModelRunner {
    fn default() -> Self {
        FreshModelRunner { policy_scale: 1.0 }
    }
}

impl JobRunner for FreshModelRunner {
    fn run(&self, spec: &JobSpec, progress: &mut dyn Progress) -> anyhow::Result<JobOutput> {
        // A planner has no network to initialise, and an evaluation writes no checkpoint: their
        // real jobs take seconds.
        if matches!(
            spec.kind,
            crate::domain::JobKind::Planner | crate::domain::JobKind::Evaluate
        ) {
            return super::LibraryRunner.run(spec, progress);
        }
        let out = spec
            .out
            .as_deref()
            .context("a checkpoint job needs an output directory")?;
        let goal = spec.goals.first().copied().unwrap_or(0);
        let meta = checkpoint::write_fresh(
            out,
            spec.kind,
            &spec.config,
            &spec.scene,
            &spec.goals,
            |model| {
                if self.policy_scale == 1.0 {
                    Ok(())
                } else {
                    sharpen_policy(model, &spec.scene, goal, self.policy_scale)
                }
            },
        )?;
        Ok(JobOutput::Checkpoint(Box::new(meta)))
    }
}

/// Makes a fresh model's greedy policy decisive and input-dependent (for the HTTP tests and
/// `hausr bench act`'s agreement figures). A random network's logits are dominated by a part
/// shared by every input, so one action wins everywhere; centring them over the scene's states
/// (for `goal`) leaves the per-state part, which `scale` then blows up.
pub fn sharpen_policy(
    model: &HausrModel,
    scene: &Scene,
    goal: usize,
    scale: f64,
) -> anyhow::Result<()> {
    let resolution = model.resolution as u32;
    let frames = if model.config.encoder.is_pretrained() {
        crate::env::SceneFrames::colour(scene, resolution)
    } else {
        crate::env::SceneFrames::new(scene, resolution)
    };
    let bank = crate::nets::FrameBank::new(&frames, model.device())?;
    let states = tch::Tensor::arange(scene.len() as i64, (tch::Kind::Int64, model.device()));
    let stacks = states.unsqueeze(1).repeat([1, crate::nets::STACK]);
    tch::no_grad(|| {
        let goal = tch::Tensor::from_slice(&[goal as i64]);
        let goal_features = model
            .ac
            .embed(&bank.goal_stacks(&goal))
            .expand([scene.len() as i64, -1], false);
        let logits = model
            .ac
            .heads(&model.ac.embed(&bank.states(&stacks)), &goal_features)
            .logits;
        let mean = logits.mean_dim(0, false, tch::Kind::Float);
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
