//! What a job does, which advantage trains its actor-critic, and where it asks to run.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// What a job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobKind {
    Pretrain,
    Train,
    Baseline,
    Finetune,
    Evaluate,
    /// Builds a scene from an uploaded walk-through capture (queued by `POST /scenes`, not by
    /// `POST /jobs`).
    Capture,
}

impl JobKind {
    /// The kinds `POST /jobs` queues: training and evaluation (with a [`crate::domain::JobConfig`]).
    pub const ALL: [JobKind; 5] = [
        JobKind::Pretrain,
        JobKind::Train,
        JobKind::Baseline,
        JobKind::Finetune,
        JobKind::Evaluate,
    ];

    pub fn name(self) -> &'static str {
        match self {
            JobKind::Pretrain => "pretrain",
            JobKind::Train => "train",
            JobKind::Baseline => "baseline",
            JobKind::Finetune => "finetune",
            JobKind::Evaluate => "evaluate",
            JobKind::Capture => "capture",
        }
    }

    /// Every kind a job row may have: [`JobKind::ALL`] and capture.
    pub const EVERY: [JobKind; 6] = [
        JobKind::Pretrain,
        JobKind::Train,
        JobKind::Baseline,
        JobKind::Finetune,
        JobKind::Evaluate,
        JobKind::Capture,
    ];

    pub fn parse(name: &str) -> Option<JobKind> {
        Self::EVERY.into_iter().find(|k| k.name() == name)
    }

    /// Whether the job needs a checkpoint to start from.
    pub fn needs_checkpoint(self) -> bool {
        matches!(self, JobKind::Finetune | JobKind::Evaluate)
    }

    /// Whether the job writes a checkpoint.
    pub fn writes_checkpoint(self) -> bool {
        !matches!(self, JobKind::Evaluate | JobKind::Capture)
    }

    /// Whether the job trains or evaluates a policy (runs with a `JobConfig`); a capture job
    /// builds a scene instead.
    pub fn is_training(self) -> bool {
        self != JobKind::Capture
    }
}

/// The actor-critic's advantage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// λ·Âψ + ÂV with the ψ TD loss: the paper's method.
    Hausr,
    /// λ = 0 and no ψ head in the loss: the siamese A3C of Zhu et al.
    Baseline,
}

impl Method {
    pub const ALL: [Method; 2] = [Method::Hausr, Method::Baseline];

    pub fn name(self) -> &'static str {
        match self {
            Method::Hausr => "hausr",
            Method::Baseline => "baseline",
        }
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown method '{s}': expected hausr or baseline"))
    }
}

/// A device choice as given on the command line or in a job config; `crate::device` resolves
/// it to a libtorch device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    Cpu,
    Cuda,
    #[default]
    Auto,
}

impl FromStr for DeviceChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "cpu" => Ok(DeviceChoice::Cpu),
            "cuda" | "gpu" => Ok(DeviceChoice::Cuda),
            "auto" => Ok(DeviceChoice::Auto),
            other => Err(format!(
                "unknown device '{other}': expected cpu, cuda or auto"
            )),
        }
    }
}
