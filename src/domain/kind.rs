//! What a job does, which advantage trains its actor-critic, where it asks to run, and the
//! names of the presets its settings start from (their values: [`super::preset`]).

use std::fmt;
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
    /// Writes a checkpoint of the planner method (no network) for its room at once.
    Planner,
    /// Builds a scene from an uploaded walk-through capture (queued by `POST /scenes`, not by
    /// `POST /jobs`).
    Capture,
}

impl JobKind {
    /// The kinds `POST /jobs` queues: training and evaluation (with a [`crate::domain::JobConfig`]).
    pub const ALL: [JobKind; 6] = [
        JobKind::Pretrain,
        JobKind::Train,
        JobKind::Baseline,
        JobKind::Finetune,
        JobKind::Evaluate,
        JobKind::Planner,
    ];

    pub fn name(self) -> &'static str {
        match self {
            JobKind::Pretrain => "pretrain",
            JobKind::Train => "train",
            JobKind::Baseline => "baseline",
            JobKind::Finetune => "finetune",
            JobKind::Evaluate => "evaluate",
            JobKind::Planner => "planner",
            JobKind::Capture => "capture",
        }
    }

    /// Every kind a job row may have: [`JobKind::ALL`] and capture.
    pub const EVERY: [JobKind; 7] = [
        JobKind::Pretrain,
        JobKind::Train,
        JobKind::Baseline,
        JobKind::Finetune,
        JobKind::Evaluate,
        JobKind::Planner,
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
    /// No network: localise against the scene's views and follow the shortest path
    /// (`crate::planner`).
    Planner,
}

impl Method {
    pub const ALL: [Method; 3] = [Method::Hausr, Method::Baseline, Method::Planner];

    pub fn name(self) -> &'static str {
        match self {
            Method::Hausr => "hausr",
            Method::Baseline => "baseline",
            Method::Planner => "planner",
        }
    }

    /// Whether it trains an actor-critic (the planner has no network).
    pub fn learns(self) -> bool {
        self != Method::Planner
    }
}

impl FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown method '{s}': expected hausr, baseline or planner"))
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

/// A named starting point for a job's settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The configuration measured to learn in about 20 minutes on one CPU core.
    Cpu,
    /// The paper's network sizes and 110 px input, for a GPU.
    Paper,
    /// A demo that finishes in a couple of minutes on a small room.
    Quick,
    /// `cpu` with the levers measured best on captured rooms: a job on a captured scene that
    /// names no preset gets it on a CPU.
    Capture,
}

impl Preset {
    pub const ALL: [Preset; 4] = [Preset::Cpu, Preset::Paper, Preset::Quick, Preset::Capture];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Cpu => "cpu",
            Preset::Paper => "paper",
            Preset::Quick => "quick",
            Preset::Capture => "capture",
        }
    }

    pub fn parse(name: &str) -> Option<Preset> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The known names, for error messages.
    pub fn names() -> String {
        Self::ALL.map(Preset::name).join(", ")
    }

    /// The preset a config object names with its `preset` key, if any.
    pub fn named_in(config: &serde_json::Value) -> Result<Option<Preset>, String> {
        match config.get("preset") {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(serde_json::Value::String(name)) => name.parse().map(Some),
            Some(other) => Err(format!(
                "config key 'preset' must be a preset name ({}), got {other}",
                Preset::names()
            )),
        }
    }

    /// One line saying what it is for.
    pub fn summary(self) -> &'static str {
        match self {
            Preset::Cpu => "48 px, small networks, one core per job: learns a ~190-state room in about 20 CPU-minutes",
            Preset::Paper => "the paper's network sizes at 110 px and 2 M frames: for a GPU (hours on a CPU)",
            Preset::Quick => "36 px, tiny networks, 150 k frames: a demo of a few minutes that beats a random walk",
            Preset::Capture => "cpu, and for a captured room: frames normalised (preprocessing 3), every view of a state, shifted, rotated and relit variants, and imitation of the map's shortest paths; the default for a captured scene on a CPU",
        }
    }

    /// The preset a job gets when it names none: `paper` where its networks run on a GPU,
    /// `cpu` elsewhere.
    pub fn for_device(device: DeviceChoice, cuda_available: bool) -> Preset {
        match device {
            DeviceChoice::Cuda => Preset::Paper,
            DeviceChoice::Auto if cuda_available => Preset::Paper,
            DeviceChoice::Cpu | DeviceChoice::Auto => Preset::Cpu,
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::parse(s)
            .ok_or_else(|| format!("unknown preset '{s}'; known presets: {}", Preset::names()))
    }
}
