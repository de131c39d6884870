//! Where a learner's time goes, phase by phase, reported with the run's metrics as mean
//! milliseconds per update (`ms_rollout`, …, averaged over the learners), so that
//! `hausr bench train` can say what does not shrink with more cores.

use std::collections::BTreeMap;
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Phase {
    Rollout,
    Targets,
    /// Losses of the minibatches, goal embeddings included.
    Forward,
    Backward,
    /// The group's gradient sum, waiting for the other learners included.
    Exchange,
    /// Zeroing, clipping and the RMSProp steps.
    Optimizer,
    /// The reward network's update.
    Reward,
}

const PHASES: [(Phase, &str); 7] = [
    (Phase::Rollout, "ms_rollout"),
    (Phase::Targets, "ms_targets"),
    (Phase::Forward, "ms_forward"),
    (Phase::Backward, "ms_backward"),
    (Phase::Exchange, "ms_exchange"),
    (Phase::Optimizer, "ms_optimizer"),
    (Phase::Reward, "ms_reward"),
];

/// Seconds spent per phase since the run (or the resume) started.
#[derive(Clone, Debug, Default)]
pub(crate) struct PhaseTimes {
    seconds: [f64; PHASES.len()],
    updates: u64,
}

impl PhaseTimes {
    /// Adds the time since `since` to `phase` and returns now, the next phase's start.
    pub(crate) fn lap(&mut self, phase: Phase, since: Instant) -> Instant {
        let now = Instant::now();
        self.seconds[phase as usize] += (now - since).as_secs_f64();
        now
    }

    pub(crate) fn end_update(&mut self) {
        self.updates += 1;
    }

    /// Mean milliseconds per update of each phase, averaged over the learners' times.
    pub(crate) fn metrics(all: &[&PhaseTimes]) -> BTreeMap<String, f64> {
        let updates: u64 = all.iter().map(|t| t.updates).sum();
        let per_update = 1e3 / updates.max(1) as f64;
        PHASES
            .iter()
            .map(|&(phase, key)| {
                let total: f64 = all.iter().map(|t| t.seconds[phase as usize]).sum();
                (key.to_string(), total * per_update)
            })
            .collect()
    }
}

/// The keys [`PhaseTimes::metrics`] reports, in the order of an update.
pub(crate) fn keys() -> impl Iterator<Item = &'static str> {
    PHASES.iter().map(|&(_, key)| key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_are_milliseconds_per_update_averaged_over_learners() {
        let mut a = PhaseTimes::default();
        let mut b = PhaseTimes::default();
        a.seconds[Phase::Backward as usize] = 2.0;
        b.seconds[Phase::Backward as usize] = 4.0;
        for _ in 0..10 {
            a.end_update();
            b.end_update();
        }
        let metrics = PhaseTimes::metrics(&[&a, &b]);
        assert_eq!(metrics["ms_backward"], 300.0);
        assert_eq!(metrics["ms_rollout"], 0.0);
        assert_eq!(metrics.len(), PHASES.len());
    }
}
