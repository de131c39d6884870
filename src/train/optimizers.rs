//! The optimisers of a run and where their state starts: fresh, or the checkpoint's when the
//! shapes match.

use tch::Tensor;

use super::aids::Aids;
use super::plan::{Plan, Start};
use super::rmsprop::RmsProp;
use crate::nets::HausrModel;
use crate::nets::{branch_source, ACTOR_CRITIC, REWARD};

/// The optimisers of a run: the actor-critic's, ω's, and one per aid with parameters of its
/// own, which the actor-critic's loss trains.
pub(super) struct Optimizers {
    pub(super) actor_critic: RmsProp,
    pub(super) reward: RmsProp,
    pub(super) aids: Vec<RmsProp>,
}

impl Optimizers {
    /// The optimizers, with the state of the checkpoint the run starts from when it has one of
    /// the same shapes (and the `aids`' parameters restored from it). The `added` room
    /// branches, which start as copies of the scene-independent branch, start from its
    /// optimizer state too.
    pub(super) fn new(
        plan: &Plan,
        model: &HausrModel,
        added: &[String],
        aids: &Aids,
    ) -> Optimizers {
        let update = &plan.config.update;
        let rmsprop = |params| RmsProp::new(params, update.rmsprop_decay, update.rmsprop_epsilon);
        let mut ac_parameters = model.group(ACTOR_CRITIC);
        if plan.config.aids.freeze_siamese {
            let siamese = format!("{ACTOR_CRITIC}.siamese.");
            ac_parameters.retain_mut(|(name, variable)| {
                let frozen = name.starts_with(&siamese);
                if frozen {
                    // No gradient flows into the tower, which also saves its backward pass.
                    let _ = variable.set_requires_grad(false);
                }
                !frozen
            });
        }
        let mut actor_critic = rmsprop(ac_parameters);
        if !plan.new_branches.is_empty() {
            let share = plan.config.rooms.shared_layers_rate;
            let own = format!("{ACTOR_CRITIC}.scene.");
            actor_critic.share_rates(|name| {
                let new = plan.new_branches.iter().any(|b| name.starts_with(b));
                if new || name.starts_with(&own) {
                    1.0
                } else {
                    share
                }
            });
        }
        let reward = rmsprop(model.group(REWARD));
        let mut optimizers = Optimizers {
            actor_critic,
            reward,
            aids: aids.parameter_groups().into_iter().map(rmsprop).collect(),
        };
        let saved = match &plan.start {
            Start::Resume(c) | Start::Trained(c) => Some(c.optimizer_path()),
            Start::Pretrained(c) => Some(c.optimizer_path()).filter(|p| p.is_file()),
            Start::Fresh => None,
        };
        if let Some(Ok(mut saved)) = saved.map(Tensor::read_safetensors) {
            let aliases: Vec<(String, Tensor)> = added
                .iter()
                .filter_map(|name| {
                    let source = format!("rmsprop.{}", branch_source(name)?);
                    let (_, state) = saved.iter().find(|(n, _)| *n == source)?;
                    Some((format!("rmsprop.{name}"), state.shallow_clone()))
                })
                .collect();
            saved.extend(aliases);
            optimizers.actor_critic.load_state(&saved);
            optimizers.reward.load_state(&saved);
            aids.load(&saved);
            for optimizer in &mut optimizers.aids {
                optimizer.load_state(&saved);
            }
        }
        optimizers
    }

    /// The optimizers whose state a checkpoint keeps.
    pub(super) fn all(&self) -> Vec<&RmsProp> {
        let mut all = vec![&self.actor_critic, &self.reward];
        all.extend(&self.aids);
        all
    }

    /// Clears the gradients the actor-critic's loss fills.
    pub(super) fn zero_actor_critic(&mut self) {
        self.actor_critic.zero_grad();
        for optimizer in &mut self.aids {
            optimizer.zero_grad();
        }
    }

    /// The optimisers the actor-critic's loss reaches, whose gradients the learners sum.
    pub(super) fn actor_critic_side(&mut self) -> Vec<&mut RmsProp> {
        let mut exchanged = vec![&mut self.actor_critic];
        exchanged.extend(&mut self.aids);
        exchanged
    }

    /// Clips and applies the actor-critic side's gradients; the actor-critic's norm before
    /// clipping.
    pub(super) fn step_actor_critic(&mut self, grad_clip: f64, learning_rate: f64) -> f64 {
        let grad_norm = self.actor_critic.clip_grad_norm(grad_clip);
        self.actor_critic.step(learning_rate);
        for optimizer in &mut self.aids {
            optimizer.clip_grad_norm(grad_clip);
            optimizer.step(learning_rate);
        }
        grad_norm
    }
}
