//! Reward shaping (Ng et al.'s potential-based form, the potential being minus the grid
//! distance to the goal): a denser signal for the value path that leaves the optimal policy
//! unchanged. ω keeps predicting the task's own reward.

use std::borrow::Cow;

use super::plan::Plan;
use super::rollout::{self, RolloutBuffers};

/// The rewards the returns are computed from: the rollout's own, plus the shaping term at
/// `weight` (0 = off, the paper's).
pub(super) fn value_rewards<'b>(
    buffers: &'b RolloutBuffers,
    plan: &Plan,
    weight: f64,
    gamma: f64,
) -> Cow<'b, [f32]> {
    if weight > 0.0 {
        let shaping = rollout::distance_shaping(
            buffers,
            // A stack's newest frame is one of its state's views.
            |from, to| plan.scene.distance(plan.frames.state_of(from), to),
            weight as f32,
            gamma as f32,
        );
        let shaped = buffers.rewards.iter().zip(&shaping).map(|(r, f)| r + f);
        Cow::Owned(shaped.collect())
    } else {
        Cow::Borrowed(&buffers.rewards)
    }
}
