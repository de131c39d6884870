//! A snapshot of a running job, as the trainer reports it and the store records it.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// A snapshot of a running job. `metrics` holds named scalars: `episode_return`,
/// `episode_length`, `success_rate` (moving windows), `value_loss`, `psi_loss`, `policy_loss`,
/// `entropy`, `grad_norm`, `learning_rate`, `lambda`, and for pretraining `autoencoder_loss`,
/// `forward_loss`, `inverse_loss`, `reward_loss`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProgressReport {
    /// Environment steps (or pretraining updates) done so far.
    pub step: u64,
    /// The budget `step` counts towards.
    pub total: u64,
    pub frames_per_second: f64,
    pub metrics: BTreeMap<String, f64>,
}

impl ProgressReport {
    /// Done fraction, 0..=1.
    pub fn fraction(&self) -> f64 {
        if self.total == 0 {
            1.0
        } else {
            (self.step as f64 / self.total as f64).clamp(0.0, 1.0)
        }
    }
}
