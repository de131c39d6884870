//! The goals of a training run: each rollout's distinct goals (embedded once, referred to by
//! slot) and the lineage's record of which states were never trained towards.

use tch::{Device, Tensor};

/// The distinct goals of one rollout, each embedded once while the weights are fixed; samples
/// refer to them by slot.
#[derive(Default)]
pub(super) struct RolloutGoals {
    states: Vec<usize>,
    /// `[slots, d]` features of `states`, in order.
    features: Option<Tensor>,
}

impl RolloutGoals {
    /// Writes each agent's slot into `slots`, embedding (with `embed`, over a `[k]` tensor of
    /// states) the goals seen for the first time.
    pub(super) fn slots(
        &mut self,
        goals: &[usize],
        slots: &mut [i64],
        embed: impl Fn(&Tensor) -> Tensor,
    ) {
        let mut missing: Vec<i64> = Vec::new();
        for (slot, &goal) in slots.iter_mut().zip(goals) {
            *slot = match self.states.iter().position(|&g| g == goal) {
                Some(index) => index as i64,
                None => {
                    self.states.push(goal);
                    missing.push(goal as i64);
                    (self.states.len() - 1) as i64
                }
            };
        }
        if !missing.is_empty() {
            let new = embed(&Tensor::from_slice(&missing));
            self.features = Some(match self.features.take() {
                Some(old) => Tensor::cat(&[old, new], 0),
                None => new,
            });
        }
    }

    /// Features for each of `slots`.
    pub(super) fn gather(&self, slots: &[i64], device: Device) -> Tensor {
        let features = self.features.as_ref().expect("slots were assigned first");
        features.index_select(0, &Tensor::from_slice(slots).to_device(device))
    }

    /// Distinct goals so far.
    pub(super) fn len(&self) -> usize {
        self.states.len()
    }

    pub(super) fn states_tensor(&self) -> Tensor {
        Tensor::from_slice(&self.states.iter().map(|&g| g as i64).collect::<Vec<_>>())
    }
}

/// The states a checkpoint was never trained towards, if auxiliary goals were drawn anywhere in
/// its lineage (`None` otherwise: then only its goals were trained on). `held_out` is this job's
/// list when it draws auxiliary goals; a state stays held out only if no job drew it or trained
/// on it.
pub(super) fn lineage_held_out(
    inherited: Option<Vec<usize>>,
    held_out: Option<&[usize]>,
    lineage_goals: &[usize],
) -> Option<Vec<usize>> {
    let mut states: Vec<usize> = match (inherited, held_out) {
        (None, None) => return None,
        (Some(inherited), None) => inherited,
        (None, Some(held_out)) => held_out.to_vec(),
        (Some(inherited), Some(held_out)) => inherited
            .into_iter()
            .filter(|g| held_out.contains(g))
            .collect(),
    };
    states.retain(|g| !lineage_goals.contains(g));
    states.sort_unstable();
    states.dedup();
    Some(states)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    #[test]
    fn held_out_goals_follow_the_lineage() {
        // No auxiliary goals anywhere: only the goals were trained on.
        assert_eq!(lineage_held_out(None, None, &[1, 2]), None);
        // This job draws auxiliary goals: its held-out list, less the goals it trains on.
        assert_eq!(
            lineage_held_out(None, Some(&[5, 3, 2, 3]), &[1, 2]),
            Some(vec![3, 5])
        );
        // A parent drew them; this job does not: the parent's list stands, less new goals.
        assert_eq!(
            lineage_held_out(Some(vec![3, 5, 7]), None, &[7]),
            Some(vec![3, 5])
        );
        // Both drew them: a state stays unseen only if neither job could draw it.
        assert_eq!(
            lineage_held_out(Some(vec![3, 5, 7]), Some(&[5, 7, 9]), &[]),
            Some(vec![5, 7])
        );
    }

    #[test]
    fn rollout_goals_embed_each_goal_once() {
        let mut goals = RolloutGoals::default();
        let embedded = std::cell::RefCell::new(Vec::new());
        let embed = |states: &Tensor| {
            let states: Vec<i64> = Vec::try_from(states).unwrap();
            embedded.borrow_mut().extend(states.iter().copied());
            Tensor::from_slice(&states)
                .to_kind(Kind::Float)
                .unsqueeze(1)
        };
        let mut slots = [0i64; 3];
        goals.slots(&[7, 9, 7], &mut slots, embed);
        assert_eq!(slots, [0, 1, 0]);
        goals.slots(&[9, 4, 7], &mut slots, embed);
        assert_eq!(slots, [1, 2, 0]);
        assert_eq!(*embedded.borrow(), vec![7, 9, 4]);
        let gathered: Vec<f32> =
            Vec::try_from(goals.gather(&[2, 0, 1], Device::Cpu).squeeze_dim(1)).unwrap();
        assert_eq!(gathered, vec![4.0, 7.0, 9.0]);
        let states: Vec<i64> = Vec::try_from(goals.states_tensor()).unwrap();
        assert_eq!(states, vec![7, 9, 4]);
    }
}
