//! The one list of the aids to training ([`AIDS`]) and the job's aids that are on ([`Aids`]),
//! which the update calls through the interface of [`super::aid`] ("Writing an aid" in
//! `docs/architecture.md`).

use tch::Tensor;

use super::aid::{Aid, Minibatch, RolloutView, Setup};
use super::{augment, distill, imitation, pose, shaping};

/// How an aid is built: `None` when the job has it off.
type Constructor = fn(&Setup) -> anyhow::Result<Option<Box<dyn Aid>>>;

/// Every aid, in the order their terms join the loss (`tests/golden.rs` pins that order).
const AIDS: [Constructor; 5] = [
    shaping::aid,
    pose::aid,
    distill::aid,
    imitation::aid,
    augment::aid,
];

/// The job's aids that are on.
pub(super) struct Aids(Vec<Box<dyn Aid>>);

impl Aids {
    /// The aids on in `setup`'s job, built in [`AIDS`]' order (which is also the order in
    /// which those with parameters draw their initial weights).
    pub(super) fn new(setup: &Setup) -> anyhow::Result<Aids> {
        let mut aids = Vec::new();
        for constructor in AIDS {
            aids.extend(constructor(setup)?);
        }
        Ok(Aids(aids))
    }

    /// Each aid's parameters that has any, one optimiser group per aid.
    pub(super) fn parameter_groups(&self) -> Vec<Vec<(String, Tensor)>> {
        let groups = self.0.iter().map(|aid| aid.parameters());
        groups.filter(|group| !group.is_empty()).collect()
    }

    /// Every aid's parameters, for the checkpoint.
    pub(super) fn parameters(&self) -> Vec<(String, Tensor)> {
        self.0.iter().flat_map(|aid| aid.parameters()).collect()
    }

    pub(super) fn load(&self, saved: &[(String, Tensor)]) {
        for aid in &self.0 {
            aid.load(saved);
        }
    }

    pub(super) fn frames(&mut self, frames: Tensor) -> Tensor {
        self.0
            .iter_mut()
            .fold(frames, |frames, aid| aid.frames(frames))
    }

    pub(super) fn prepare(&mut self, rollout: &RolloutView) {
        for aid in &mut self.0 {
            aid.prepare(rollout);
        }
    }

    /// The rewards the returns are computed from: the rollout's own, as the aids shape them.
    pub(super) fn value_rewards(&self, rollout: &RolloutView) -> Vec<f32> {
        let mut rewards = rollout.buffers.rewards.clone();
        for aid in &self.0 {
            aid.value_rewards(rollout, &mut rewards);
        }
        rewards
    }

    /// Adds every aid's terms on `minibatch` to `loss`, in order; the terms, for the report.
    pub(super) fn add_terms(
        &self,
        loss: &mut Tensor,
        minibatch: &Minibatch,
    ) -> Vec<(&'static str, Tensor)> {
        let mut terms = Vec::new();
        for term in self.0.iter().flat_map(|aid| aid.terms(minibatch)) {
            *loss += &term.value * term.weight;
            terms.push((term.name, term.value));
        }
        terms
    }
}
