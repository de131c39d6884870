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

#[cfg(test)]
mod tests {
    use super::*;

    /// An aid that owns `parameters` and adds `add` to the frames, then multiplies them by
    /// `scale`.
    struct Fake {
        parameters: Vec<(String, Tensor)>,
        add: f64,
        scale: f64,
    }

    impl Aid for Fake {
        fn parameters(&self) -> Vec<(String, Tensor)> {
            (self.parameters.iter())
                .map(|(name, t)| (name.clone(), t.shallow_clone()))
                .collect()
        }

        fn frames(&mut self, frames: Tensor) -> Tensor {
            (frames + self.add) * self.scale
        }
    }

    #[test]
    fn each_aid_with_parameters_is_a_group_and_frames_pass_the_aids_in_order() {
        let owned = vec![("fake.w".to_string(), Tensor::from_slice(&[1.0f32]))];
        let mut aids = Aids(vec![
            Box::new(Fake {
                parameters: owned,
                add: 1.0,
                scale: 1.0,
            }),
            Box::new(Fake {
                parameters: Vec::new(),
                add: 0.0,
                scale: 2.0,
            }),
        ]);
        let groups = aids.parameter_groups();
        assert_eq!(groups.len(), 1);
        assert_eq!(groups[0][0].0, "fake.w");
        assert_eq!(aids.parameters().len(), 1);
        // (3 + 1) × 2, not 3 × 2 + 1.
        let frames = aids.frames(Tensor::from_slice(&[3.0f32]));
        assert_eq!(frames.double_value(&[0]), 8.0);
    }
}
