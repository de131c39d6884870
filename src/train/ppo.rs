//! PPO's aids to the paper's single pass (Schulman et al.): several passes over shuffled
//! minibatches with a clipped probability ratio, and advantages normalised over the batch. Off
//! by default (`epochs` 1, `normalize_advantages` false), so the update is Algorithm 2's.

use tch::{Kind, Tensor};

use super::group::Aborted;
use super::learners::Learner;
use super::plan::Plan;
use crate::domain::UpdateConfig;

/// Minibatches per pass: one for the paper's single pass.
pub(super) fn minibatches(update: &UpdateConfig) -> usize {
    if update.epochs > 1 {
        update.minibatches.max(1)
    } else {
        1
    }
}

/// Length of minibatch `k` of `minibatches` over `size` samples; the last takes the rest.
pub(super) fn minibatch_len(size: usize, minibatches: usize, k: usize) -> usize {
    let base = size / minibatches;
    if k + 1 == minibatches {
        size - base * k
    } else {
        base
    }
}

/// Learner `rank`'s share of minibatch `k` of every learner's: its gradient's weight in the
/// group's sum, so the sum is the gradient of the mean over the whole minibatch.
pub(super) fn minibatch_weight(plan: &Plan, rank: usize, k: usize) -> f64 {
    let t_max = plan.config.update.t_max;
    let minibatches = minibatches(&plan.config.update);
    let length = |rank| minibatch_len(plan.agent_count(rank) * t_max, minibatches, k);
    let total: usize = (0..plan.learners).map(length).sum();
    length(rank) as f64 / total.max(1) as f64
}

/// The policy-gradient loss: the paper's `-log π · Â`, or on a clipped pass PPO's clipped
/// surrogate against the rollout's `old_log_probs`.
pub(super) fn policy_loss(
    chosen: &Tensor,
    advantage: &Tensor,
    old_log_probs: impl FnOnce() -> Tensor,
    clip_ratio: Option<f64>,
) -> Tensor {
    match clip_ratio {
        Some(clip_ratio) => {
            let ratio = (chosen - old_log_probs()).exp();
            let clipped = ratio.clamp(1.0 - clip_ratio, 1.0 + clip_ratio);
            -(&ratio * advantage)
                .min_other(&(clipped * advantage))
                .mean(Kind::Float)
        }
        None => -(chosen * advantage).mean(Kind::Float),
    }
}

/// `advantages` less their mean, over their standard deviation, both taken over every
/// learner's samples: the update normalises as one batch would.
pub(super) fn normalize(learner: &Learner, advantages: &Tensor) -> Result<Tensor, Aborted> {
    let mut moments = [
        advantages.sum(Kind::Float).double_value(&[]) as f32,
        advantages.square().sum(Kind::Float).double_value(&[]) as f32,
        advantages.numel() as f32,
    ];
    learner.all_reduce(&mut moments)?;
    let [sum, squares, n] = moments.map(f64::from);
    let mean = sum / n;
    let variance = ((squares - n * mean * mean) / (n - 1.0).max(1.0)).max(0.0);
    Ok((advantages - mean) / (variance.sqrt() + 1e-8))
}
