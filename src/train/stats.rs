//! What a training run keeps count of between reports: the losses of an update's minibatches
//! and moving windows of episode outcomes.

use std::collections::BTreeMap;

use tch::Tensor;

use super::progress::Window;
use crate::env::EpisodeEnd;

/// Episodes the moving-window metrics average over.
const METRIC_WINDOW: usize = 200;

/// Sums of one update's minibatch losses; ψ, pose, distillation and imitation are absent when the run has
/// no such term.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct LossSums {
    pub(crate) count: f64,
    pub(crate) policy: f64,
    pub(crate) value: f64,
    pub(crate) psi: Option<f64>,
    pub(crate) pose: Option<f64>,
    pub(crate) distillation: Option<f64>,
    pub(crate) imitation: Option<f64>,
    pub(crate) entropy: f64,
    pub(crate) grad_norm: f64,
}

/// One minibatch's losses.
pub(crate) struct MinibatchLosses<'a> {
    pub(crate) policy: &'a Tensor,
    pub(crate) value: &'a Tensor,
    pub(crate) psi: Option<&'a Tensor>,
    pub(crate) pose: Option<&'a Tensor>,
    pub(crate) distillation: Option<&'a Tensor>,
    pub(crate) imitation: Option<&'a Tensor>,
    pub(crate) entropy: &'a Tensor,
    pub(crate) grad_norm: f64,
}

impl LossSums {
    pub(crate) fn add(&mut self, losses: &MinibatchLosses) {
        self.count += 1.0;
        self.policy += losses.policy.double_value(&[]);
        self.value += losses.value.double_value(&[]);
        if let Some(psi) = losses.psi {
            *self.psi.get_or_insert(0.0) += psi.double_value(&[]);
        }
        if let Some(pose) = losses.pose {
            *self.pose.get_or_insert(0.0) += pose.double_value(&[]);
        }
        if let Some(distillation) = losses.distillation {
            *self.distillation.get_or_insert(0.0) += distillation.double_value(&[]);
        }
        if let Some(imitation) = losses.imitation {
            *self.imitation.get_or_insert(0.0) += imitation.double_value(&[]);
        }
        self.entropy += losses.entropy.double_value(&[]);
        self.grad_norm += losses.grad_norm;
    }

    /// Adds another learner's sums of the same update.
    pub(crate) fn merge(&mut self, other: &LossSums) {
        self.count += other.count;
        self.policy += other.policy;
        self.value += other.value;
        if let Some(psi) = other.psi {
            *self.psi.get_or_insert(0.0) += psi;
        }
        if let Some(pose) = other.pose {
            *self.pose.get_or_insert(0.0) += pose;
        }
        if let Some(distillation) = other.distillation {
            *self.distillation.get_or_insert(0.0) += distillation;
        }
        if let Some(imitation) = other.imitation {
            *self.imitation.get_or_insert(0.0) += imitation;
        }
        self.entropy += other.entropy;
        self.grad_norm += other.grad_norm;
    }

    pub(crate) fn means(&self) -> BTreeMap<String, f64> {
        let n = self.count.max(1.0);
        let mut m = BTreeMap::new();
        m.insert("policy_loss".into(), self.policy / n);
        m.insert("value_loss".into(), self.value / n);
        if let Some(psi) = self.psi {
            m.insert("psi_loss".into(), psi / n);
        }
        if let Some(pose) = self.pose {
            m.insert("pose_loss".into(), pose / n);
        }
        if let Some(distillation) = self.distillation {
            m.insert("distillation_loss".into(), distillation / n);
        }
        if let Some(imitation) = self.imitation {
            m.insert("imitation_loss".into(), imitation / n);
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
