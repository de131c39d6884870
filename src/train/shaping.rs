//! Reward shaping (Ng et al.'s potential-based form, the potential being minus the grid
//! distance to the goal): a denser signal for the value path that leaves the optimal policy
//! unchanged. ω keeps predicting the task's own reward.

use super::aid::{Aid, RolloutView, Setup};
use super::rollout::RolloutBuffers;

/// The shaping aid: its coefficient and the discount its potential difference uses.
struct Shaping {
    weight: f32,
    gamma: f32,
}

/// The shaping aid, when the job weighs it (`reward_shaping`; 0 = off, the paper's).
pub(super) fn aid(setup: &Setup) -> anyhow::Result<Option<Box<dyn Aid>>> {
    let config = &setup.plan.config;
    let (weight, gamma) = (config.aids.reward_shaping, config.update.gamma);
    let shaping = Shaping {
        weight: weight as f32,
        gamma: gamma as f32,
    };
    Ok((weight > 0.0).then(|| Box::new(shaping) as Box<dyn Aid>))
}

impl Aid for Shaping {
    /// The rollout's rewards plus the shaping term.
    fn value_rewards(&self, rollout: &RolloutView, rewards: &mut [f32]) {
        let plan = rollout.plan;
        let shaping = distance_shaping(
            rollout.buffers,
            // A stack's newest frame is one of its state's views.
            |from, to| plan.scene.distance(plan.frames.state_of(from), to),
            self.weight,
            self.gamma,
        );
        for (reward, shaped) in rewards.iter_mut().zip(&shaping) {
            *reward += shaped;
        }
    }
}

/// Potential-based reward shaping (Ng, Harada & Russell 1999) with the potential
/// Φ(s) = −c·d(s, g), d the scene's shortest-path steps to the goal:
/// F_t = γΦ(s_{t+1}) − Φ(s_t) = c·(d(s_t, g) − γ·d(s_{t+1}, g)), one per step of the buffers.
/// A shaping of this form leaves the optimal policy unchanged; it tells the learner at every
/// step whether it came closer, as Habitat's geodesic-distance reward does. Steps between states
/// with no path to the goal get none.
fn distance_shaping(
    buffers: &RolloutBuffers,
    distance: impl Fn(usize, usize) -> Option<u32>,
    coefficient: f32,
    gamma: f32,
) -> Vec<f32> {
    let stack = crate::env::STACK;
    let current = |stacks: &[i64], i: usize| stacks[i * stack + stack - 1] as usize;
    (0..buffers.rewards.len())
        .map(|i| {
            let goal = buffers.goals[i];
            match (
                distance(current(&buffers.stacks, i), goal),
                distance(current(&buffers.next_stacks, i), goal),
            ) {
                (Some(before), Some(after)) => coefficient * (before as f32 - gamma * after as f32),
                _ => 0.0,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_shaping_rewards_progress_towards_the_goal() {
        // T = 1, M = 3 on a line 0 - 1 - 2 - 3, goal 3: a step closer, a step away, arrival.
        let mut buffers = RolloutBuffers::new(1, 3);
        let stacks = |states: [i64; 3]| states.iter().flat_map(|&s| [s; 4]).collect::<Vec<_>>();
        buffers.stacks = stacks([1, 1, 2]);
        buffers.next_stacks = stacks([2, 0, 3]);
        buffers.goals = vec![3; 3];
        let distance = |from: usize, to: usize| Some(to.abs_diff(from) as u32);
        let shaping = distance_shaping(&buffers, distance, 0.1, 0.9);
        let expected = [0.1 * (2.0 - 0.9), 0.1 * (2.0 - 0.9 * 3.0), 0.1 * 1.0];
        for (got, want) in shaping.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
        let unreachable = distance_shaping(&buffers, |_, _| None, 0.1, 0.9);
        assert_eq!(unreachable, vec![0.0; 3]);
    }
}
