//! The one interface through which an aid to training enters the update ([`Aid`]); the list
//! of them is `AIDS` in [`super::aids`]. An aid may own parameters (trained by the
//! actor-critic's loss, in an optimiser group of their own, kept in the checkpoint's optimizer
//! file), change the frames a minibatch trains on, prepare targets from a rollout, shape the
//! rewards the returns learn from, and add named loss terms to each minibatch's loss; each
//! term's name is the metric it is reported as.
//!
//! With an aid off, its constructor returns `None`: the update is then the paper's, and no
//! term, parameter or draw of it is left behind.

use tch::{Device, Tensor};

use super::plan::Plan;
use super::rollout::RolloutBuffers;
use crate::nets::FrameBank;

/// What an aid is built from: the run's plan and what is this learner's.
pub(super) struct Setup<'s> {
    pub(super) plan: &'s Plan,
    pub(super) device: Device,
    /// This learner's seed, for an aid that draws (mixed with a stream of its own).
    pub(super) seed: u64,
    /// Per local agent: whether it rehearses a known room.
    pub(super) rehearsing: &'s [bool],
}

/// One rollout as the update trains on it, before its returns and minibatches.
pub(super) struct RolloutView<'r> {
    pub(super) plan: &'r Plan,
    pub(super) bank: &'r FrameBank,
    pub(super) buffers: &'r RolloutBuffers,
    /// `[B, STACK]` every sample's frame-stack indices (host).
    pub(super) stacks: &'r Tensor,
    /// The rollout's distinct goals' stacks, and each sample's slot among them.
    pub(super) goal_stacks: &'r Tensor,
    pub(super) slots: &'r Tensor,
    /// Per sample: the branch it went through.
    pub(super) routes: &'r [i64],
}

/// What an aid reads of one minibatch.
pub(super) struct Minibatch<'m> {
    pub(super) plan: &'m Plan,
    pub(super) bank: &'m FrameBank,
    pub(super) buffers: &'m RolloutBuffers,
    /// The minibatch's samples: indices into the rollout (host), and on the device.
    pub(super) samples: &'m [i64],
    pub(super) index: &'m Tensor,
    /// `[b, STACK]` their frame-stack indices (host).
    pub(super) stacks: &'m Tensor,
    /// `[b, d]` their tower features.
    pub(super) state_features: &'m Tensor,
    /// `[g, d]` tower features of the rollout's distinct goals, taken at `goal_states`.
    pub(super) goal_features: &'m Tensor,
    pub(super) goal_states: &'m Tensor,
    /// `[b, h]` fused (state, goal) features.
    pub(super) shared: &'m Tensor,
    /// `[B]` every sample's goal state.
    pub(super) agent_goals: &'m Tensor,
    /// `[b, 4]` the policy's log-probabilities.
    pub(super) log_probs: &'m Tensor,
}

/// A loss term: `value` is reported under `name`, and `value × weight` joins the loss.
pub(super) struct Term {
    pub(super) name: &'static str,
    pub(super) value: Tensor,
    pub(super) weight: f64,
}

/// An aid to training. Every hook has a default that does nothing: an aid writes those it uses.
pub(super) trait Aid: Send {
    /// Parameters it trains with the actor-critic's loss, under names of its own.
    fn parameters(&self) -> Vec<(String, Tensor)> {
        Vec::new()
    }

    /// Restores its parameters from a checkpoint's optimizer file, where present.
    fn load(&self, _saved: &[(String, Tensor)]) {}

    /// The frames (`[b, C, R, R]`) a minibatch trains on, states and goals alike.
    fn frames(&mut self, frames: Tensor) -> Tensor {
        frames
    }

    /// Targets of a rollout, before its returns and minibatches.
    fn prepare(&mut self, _rollout: &RolloutView) {}

    /// The rewards (`rewards`, the rollout's own as it comes) that the returns and so the
    /// value path learn from; ω keeps learning the rollout's own.
    fn value_rewards(&self, _rollout: &RolloutView, _rewards: &mut [f32]) {}

    /// Its loss terms on a minibatch.
    fn terms(&self, _minibatch: &Minibatch) -> Vec<Term> {
        Vec::new()
    }
}
