//! What a training run keeps count of between reports: the losses of an update's minibatches
//! and moving windows of episode outcomes.

use std::collections::BTreeMap;

use tch::Tensor;

use super::progress::Window;
use crate::env::EpisodeEnd;

/// Episodes the moving-window metrics average over.
const METRIC_WINDOW: usize = 200;

/// Sums of one update's minibatch losses. Terms a run may lack (ψ's, each aid's) are summed by
/// the name they are reported under, and absent when the run has no such term.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct LossSums {
    pub(crate) count: f64,
    pub(crate) policy: f64,
    pub(crate) value: f64,
    pub(crate) terms: BTreeMap<&'static str, f64>,
    pub(crate) entropy: f64,
    pub(crate) grad_norm: f64,
}

/// One minibatch's losses.
pub(crate) struct MinibatchLosses<'a> {
    pub(crate) policy: &'a Tensor,
    pub(crate) value: &'a Tensor,
    /// ψ's and the aids' terms, by the names they are reported under.
    pub(crate) terms: &'a [(&'static str, Tensor)],
    pub(crate) entropy: &'a Tensor,
    pub(crate) grad_norm: f64,
}

impl LossSums {
    pub(crate) fn add(&mut self, losses: &MinibatchLosses) {
        self.count += 1.0;
        self.policy += losses.policy.double_value(&[]);
        self.value += losses.value.double_value(&[]);
        for (name, term) in losses.terms {
            *self.terms.entry(name).or_insert(0.0) += term.double_value(&[]);
        }
        self.entropy += losses.entropy.double_value(&[]);
        self.grad_norm += losses.grad_norm;
    }

    /// Adds another learner's sums of the same update.
    pub(crate) fn merge(&mut self, other: &LossSums) {
        self.count += other.count;
        self.policy += other.policy;
        self.value += other.value;
        for (name, term) in &other.terms {
            *self.terms.entry(name).or_insert(0.0) += term;
        }
        self.entropy += other.entropy;
        self.grad_norm += other.grad_norm;
    }

    pub(crate) fn means(&self) -> BTreeMap<String, f64> {
        let n = self.count.max(1.0);
        let mut m = BTreeMap::new();
        m.insert("policy_loss".into(), self.policy / n);
        m.insert("value_loss".into(), self.value / n);
        for (name, term) in &self.terms {
            m.insert((*name).into(), term / n);
        }
        m.insert("entropy".into(), self.entropy / n);
        m.insert("grad_norm".into(), self.grad_norm / n);
        m
    }
}

/// Moving windows of episode outcomes.
pub(crate) struct TrainingStats {
    returns: Window,
    lengths: Window,
    successes: Window,
    spl: Window,
    episodes: u64,
}

impl Default for TrainingStats {
    fn default() -> Self {
        TrainingStats {
            returns: Window::new(METRIC_WINDOW),
            lengths: Window::new(METRIC_WINDOW),
            successes: Window::new(METRIC_WINDOW),
            spl: Window::new(METRIC_WINDOW),
            episodes: 0,
        }
    }
}

impl TrainingStats {
    pub(crate) fn record(&mut self, episode: &EpisodeEnd) {
        self.episodes += 1;
        self.returns.push(f64::from(episode.episode_return));
        self.lengths.push(f64::from(episode.length));
        self.successes.push(if episode.success { 1.0 } else { 0.0 });
        self.spl.push(episode.spl());
    }

    pub(crate) fn metrics(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        m.insert("episodes".into(), self.episodes as f64);
        for (name, window) in [
            ("episode_return", &self.returns),
            ("episode_length", &self.lengths),
            ("success_rate", &self.successes),
            ("spl", &self.spl),
        ] {
            if let Some(mean) = window.mean() {
                m.insert(name.into(), mean);
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn losses<'a>(scalar: &'a Tensor, terms: &'a [(&'static str, Tensor)]) -> MinibatchLosses<'a> {
        MinibatchLosses {
            policy: scalar,
            value: scalar,
            terms,
            entropy: scalar,
            grad_norm: 1.0,
        }
    }

    #[test]
    fn named_terms_are_summed_merged_and_reported_under_their_names() {
        let one = Tensor::from(1.0f32);
        let term = |name, value: f32| (name, Tensor::from(value));
        let mut sums = LossSums::default();
        sums.add(&losses(
            &one,
            &[term("psi_loss", 1.0), term("pose_loss", 2.0)],
        ));
        sums.add(&losses(&one, &[term("psi_loss", 3.0)]));
        let mut other = LossSums::default();
        other.add(&losses(&one, &[term("imitation_loss", 6.0)]));
        sums.merge(&other);
        let means = sums.means();
        assert_eq!(means["psi_loss"], 4.0 / 3.0);
        assert_eq!(means["pose_loss"], 2.0 / 3.0);
        assert_eq!(means["imitation_loss"], 2.0);
        assert_eq!(means["policy_loss"], 1.0);
        // A term no minibatch had is absent, not zero.
        assert!(!means.contains_key("distillation_loss"));
    }
}
