//! Imitation of the shortest path, an aid of training only: a cross-entropy term that pulls
//! the policy, on every state a rollout visited, towards the actions that bring the agent one
//! step closer to its goal (issue 36's "teacher for the learner").
//!
//! Why: the rewards say only at the end of an episode whether the agent walked well, and the
//! shaping only after each step; the scene's shortest paths say before the step which moves
//! are best, for every state the learner reaches. The teacher reads the true state (the
//! stack's newest frame's) and the scene's graph, as the shaping does; acting never uses it.

use tch::{Kind, Tensor};

use super::aid::{Aid, Minibatch, Setup, Term};
use super::plan::Plan;
use super::rollout::RolloutBuffers;
use crate::nets::ACTIONS;
use crate::scene::Action;

/// The teacher's distribution over the actions at `state` towards `goal`: its mass spread
/// evenly over the actions whose next state (`step(state, action)`) is one step nearer the goal
/// by `distance`; `None` at the goal, where the goal cannot be reached, or where no action
/// comes nearer.
pub(crate) fn shortest_path_target(
    state: usize,
    goal: usize,
    step: impl Fn(usize, Action) -> usize,
    distance: impl Fn(usize, usize) -> Option<u32>,
) -> Option<[f32; Action::COUNT]> {
    let here = distance(state, goal)?;
    let closer = Action::ALL.map(|action| {
        here > 0 && distance(step(state, action), goal).is_some_and(|d| d + 1 == here)
    });
    let count = closer.iter().filter(|&&c| c).count();
    (count > 0).then(|| closer.map(|c| if c { 1.0 / count as f32 } else { 0.0 }))
}

/// The imitation aid, at its weight.
struct Imitation {
    weight: f64,
}

/// The imitation aid, when the job weighs it (`imitation_weight`).
pub(super) fn aid(setup: &Setup) -> anyhow::Result<Option<Box<dyn Aid>>> {
    let weight = setup.plan.config.aids.imitation_weight;
    Ok((weight > 0.0).then(|| Box::new(Imitation { weight }) as Box<dyn Aid>))
}

impl Aid for Imitation {
    /// `imitation_loss`: the cross-entropy to the shortest path's actions.
    fn terms(&self, minibatch: &Minibatch) -> Vec<Term> {
        let value = loss(
            minibatch.plan,
            minibatch.buffers,
            minibatch.samples,
            minibatch.log_probs,
        );
        vec![Term {
            name: "imitation_loss",
            value,
            weight: self.weight,
        }]
    }
}

/// The imitation term on the minibatch's samples (indices into the rollout's `buffers`): the
/// cross-entropy of the policy's `log_probs` `[b, 4]` to the shortest-path targets, averaged
/// over the samples that have one (zero when none has). States and goals are in the house's
/// numbering, so a state of one room and a goal of another have no path and no term.
fn loss(plan: &Plan, buffers: &RolloutBuffers, samples: &[i64], log_probs: &Tensor) -> Tensor {
    let stack = crate::env::STACK;
    let scene = &plan.scene;
    let mut targets = vec![0.0f32; samples.len() * Action::COUNT];
    let mut mask = vec![0.0f32; samples.len()];
    for (k, &sample) in samples.iter().enumerate() {
        let i = sample as usize;
        // A stack's newest frame is one of its state's views.
        let state = plan
            .frames
            .state_of(buffers.stacks[i * stack + stack - 1] as usize);
        let target = shortest_path_target(
            state,
            buffers.goals[i],
            |s, a| scene.step(s, a),
            |from, to| scene.distance(from, to),
        );
        if let Some(target) = target {
            targets[k * Action::COUNT..(k + 1) * Action::COUNT].copy_from_slice(&target);
            mask[k] = 1.0;
        }
    }
    let device = log_probs.device();
    let targets = Tensor::from_slice(&targets)
        .reshape([samples.len() as i64, ACTIONS])
        .to_device(device);
    let mask = Tensor::from_slice(&mask).to_device(device);
    let cross_entropy = -(targets * log_probs).sum_dim_intlist([-1].as_slice(), false, Kind::Float);
    (cross_entropy * &mask).sum(Kind::Float) / mask.sum(Kind::Float).clamp_min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Distances;

    /// A corridor of three cells x = 0, 1, 2 with two headings, east and west: state 2x + h
    /// (h = 0 east, 1 west). Forward moves along the heading, backward against it (blocked at
    /// the ends), and either turn flips the heading.
    fn corridor() -> Vec<[Option<u32>; 4]> {
        (0..6u32)
            .map(|s| {
                let (x, h) = (s / 2, s % 2);
                let along = |dx: i32| {
                    let to = x as i32 + dx;
                    (0..3).contains(&to).then_some(2 * to as u32 + h)
                };
                let (ahead, behind) = if h == 0 { (1, -1) } else { (-1, 1) };
                let turned = Some(2 * x + 1 - h);
                [along(ahead), along(behind), turned, turned]
            })
            .collect()
    }

    fn target(state: usize, goal: usize) -> Option<[f32; 4]> {
        let next = corridor();
        let distances = Distances::compute(&next);
        let step = |s: usize, a: Action| next[s][a.index()].map_or(s, |t| t as usize);
        shortest_path_target(state, goal, step, |a, b| distances.get(a, b))
    }

    #[test]
    fn the_target_spreads_its_mass_over_the_actions_one_step_nearer() {
        let third = 1.0 / 3.0;
        // Goal: the east end facing east (state 4).
        // (0, east): only forward comes nearer (2 → 1 steps); the turns go to (0, west), 3.
        assert_eq!(target(0, 4), Some([1.0, 0.0, 0.0, 0.0]));
        // (0, west), 3 steps: backward to (1, west) and either turn to (0, east) are 2 steps;
        // forward is blocked and stays.
        assert_eq!(target(1, 4), Some([0.0, third, third, third]));
        // (1, east), 1 step: forward arrives.
        assert_eq!(target(2, 4), Some([1.0, 0.0, 0.0, 0.0]));
        // (2, west), 1 step: either turn arrives; backward is blocked, forward goes away.
        assert_eq!(target(5, 4), Some([0.0, 0.0, 0.5, 0.5]));
        // At the goal nothing comes nearer: no term.
        assert_eq!(target(4, 4), None);
    }

    #[test]
    fn no_target_where_the_goal_cannot_be_reached() {
        let next = corridor();
        let distances = Distances::compute(&next);
        let step = |s: usize, a: Action| next[s][a.index()].map_or(s, |t| t as usize);
        assert_eq!(shortest_path_target(0, 4, step, |_, _| None), None);
        // A state of another room (here: any state past the corridor) has no path to it.
        let far = |a: usize, b: usize| (a < 6 && b < 6).then(|| distances.get(a, b)).flatten();
        assert_eq!(shortest_path_target(0, 9, step, far), None);
    }
}
