//! "Have I arrived?": how a checkpoint turns the distance between the robot's newest frame and
//! its goal frame into a probability and a yes/no. The calibration is fitted when the checkpoint
//! is written, on the rooms' views against the goals it was trained on
//! ([`crate::env::arrival::calibrate`]), and stored in `meta.json`, so every `/act` answer of that
//! checkpoint uses the same numbers.
//!
//! The signal is the mean absolute difference (0–255) of the two preprocessed frames, the one
//! goal images are matched to views with: the policy has no stop action, and the reward network
//! exists only for HAUSR checkpoints, while this works for every kind, costs `R²` operations per
//! request and was measured (docs/training.md, "Arriving").

use serde::{Deserialize, Serialize};

/// What the arrival signal is computed from (the only kind so far).
pub const ARRIVAL_SIGNAL: &str = "frame-distance";

/// A logistic curve over the frame distance `d`: `p = 1 / (1 + exp(-(bias + slope·d)))`,
/// `arrived` when `p ≥ threshold`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArrivalCalibration {
    /// [`ARRIVAL_SIGNAL`].
    pub signal: String,
    pub bias: f64,
    /// Negative: the farther the frame from the goal's, the less likely the robot is there.
    pub slope: f64,
    /// The probability at and above which `arrived` is true.
    pub threshold: f64,
    /// The frame distance the threshold corresponds to (`arrived` iff `d ≤ max_distance`).
    pub max_distance: f64,
    /// On the (state, trained goal) pairs it was fitted on, with `arrived` at `threshold`:
    /// of the states called arrived, the share that were the goal; and of the goal states, the
    /// share called arrived.
    /// (`None` for [`ArrivalCalibration::fallback`], fitted on nothing.)
    pub precision: Option<f64>,
    pub recall: Option<f64>,
    /// (state, goal) pairs it was fitted on, and of those, the goal states.
    pub pairs: u64,
    pub positives: u64,
    /// Whether some threshold reached the target precision (0.95) on those pairs; `false`:
    /// none did, and the threshold is the most precise one (`None`: fitted before this was
    /// recorded, or the fallback).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reached_target_precision: Option<bool>,
}

impl ArrivalCalibration {
    /// The probability that a frame at distance `distance` from the goal's is the goal.
    pub fn probability(&self, distance: f64) -> f64 {
        1.0 / (1.0 + (-(self.bias + self.slope * distance)).exp())
    }

    /// Whether a frame at `distance` counts as arrived.
    pub fn arrived(&self, distance: f64) -> bool {
        distance <= self.max_distance
    }

    /// The calibration of a checkpoint that was written without one (before arrival was
    /// recorded): `d ≤ 2` gray levels is the goal, the tolerance of a JPEG's fast decode against
    /// the exact frame (docs/serving.md), with a steep curve around it.
    pub fn fallback() -> ArrivalCalibration {
        ArrivalCalibration {
            signal: ARRIVAL_SIGNAL.to_owned(),
            bias: 6.0,
            slope: -3.0,
            threshold: 0.5,
            max_distance: 2.0,
            precision: None,
            recall: None,
            pairs: 0,
            positives: 0,
            reached_target_precision: None,
        }
    }
}
