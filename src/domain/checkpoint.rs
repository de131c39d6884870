//! What a checkpoint says about itself (`meta.json`): the job that wrote it, its networks'
//! sizes, the scene and goals it was trained on, and how far it got.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::arrival::ArrivalCalibration;
use super::config::JobConfig;
use super::kind::{JobKind, Method};
use super::net::NetConfig;
use super::preprocessing::{PREPROCESSING_VERSION, SERVED_PREPROCESSING};

/// The file of a checkpoint directory that says what it is (`meta.json`), written last.
pub const META_FILE: &str = "meta.json";

/// What a checkpoint is and where it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Format version of this metadata.
    pub version: u32,
    /// The job kind that wrote it.
    pub kind: JobKind,
    /// Which advantage trained the actor-critic (`None` for a pretrain checkpoint).
    pub method: Option<Method>,
    pub net: NetConfig,
    pub resolution: u32,
    pub scene_name: String,
    pub scene_states: usize,
    /// Goals the checkpoint was trained on (all of its lineage's, newest last).
    pub goals: Vec<usize>,
    /// Environment steps of this job so far.
    pub steps: u64,
    /// Optimizer updates of this job so far.
    pub updates: u64,
    /// Budget of the job that wrote it; `steps == total_steps` when it finished.
    pub total_steps: u64,
    pub metrics: BTreeMap<String, f64>,
    /// The checkpoint this one started from (pretrained or fine-tuned from).
    pub parent: Option<String>,
    /// The configuration of the job that wrote it.
    pub config: JobConfig,
    pub created_at: String,
    /// Set when auxiliary goals were drawn anywhere in the lineage: then every state of the
    /// scene was a potential training goal except these, the only ones never trained on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_goals: Option<Vec<usize>>,
    /// The rooms it was trained on, in the order their states are numbered: `goals` and
    /// `held_out_goals` count states over all of them, room k's first state being the sum of
    /// the state counts before it. Empty in checkpoints written before rooms were recorded,
    /// which know one scene, the one `scene_name` names.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub scenes: Vec<SceneRecord>,
    /// What built it: `hausr_version` (the crate's), `git_commit` (the commit the binary was
    /// built from, "unknown" outside git) and the preprocessing its frames went through.
    /// Checkpoints written before these were recorded read as "unknown" code and the current
    /// preprocessing ([`PREPROCESSING_VERSION`]).
    #[serde(default)]
    pub provenance: Provenance,
    /// How `/act` says "arrived" for it; `None` in pretrain checkpoints and in checkpoints
    /// written before arrival was calibrated (those get [`ArrivalCalibration::fallback`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arrival: Option<ArrivalCalibration>,
}

/// The code and preprocessing that made a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    pub hausr_version: String,
    pub git_commit: String,
    pub preprocessing: u32,
}

impl Default for Provenance {
    /// A checkpoint from before provenance was recorded.
    fn default() -> Self {
        Provenance {
            hausr_version: "unknown".into(),
            git_commit: "unknown".into(),
            preprocessing: PREPROCESSING_VERSION,
        }
    }
}

impl Provenance {
    /// This build's, training on frames of preprocessing version `preprocessing`.
    pub fn current(preprocessing: u32) -> Provenance {
        Provenance {
            hausr_version: env!("CARGO_PKG_VERSION").into(),
            git_commit: GIT_COMMIT.into(),
            preprocessing,
        }
    }

    /// Why this server cannot serve a checkpoint of this provenance, if it cannot.
    pub fn unservable(&self) -> Option<String> {
        (!SERVED_PREPROCESSING.contains(&self.preprocessing)).then(|| {
            format!(
                "it was trained on frames of preprocessing version {}, and this server (hausr {}, commit {}) produces only versions {SERVED_PREPROCESSING:?}; serve it with the hausr that trained it (commit {}) or fine-tune it here",
                self.preprocessing,
                env!("CARGO_PKG_VERSION"),
                GIT_COMMIT,
                self.git_commit
            )
        })
    }
}

/// The git commit this binary was built from (build.rs), "unknown" outside git.
pub const GIT_COMMIT: &str = match option_env!("HAUSR_GIT_COMMIT") {
    Some(commit) => commit,
    None => "unknown",
};

/// One room of a checkpoint: which scene, and what it was trained on there.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SceneRecord {
    /// The scene's id in the store (or, for jobs run from the CLI, its file's name).
    pub key: String,
    pub name: String,
    pub states: usize,
    /// Goals trained on in this room, as its own state numbers.
    pub goals: Vec<usize>,
    /// Set when auxiliary goals were drawn in this room: its states never trained towards.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_out_goals: Option<Vec<usize>>,
}

impl CheckpointMeta {
    pub const VERSION: u32 = 1;

    /// The metadata of a job of `kind` run with `config` on a scene, made now, before its
    /// first step: no method, goals, metrics or parent yet.
    pub fn new(
        kind: JobKind,
        config: &JobConfig,
        scene_name: &str,
        scene_states: usize,
    ) -> CheckpointMeta {
        CheckpointMeta {
            version: CheckpointMeta::VERSION,
            kind,
            method: None,
            net: config.net.clone(),
            resolution: config.run.resolution,
            scene_name: scene_name.to_string(),
            scene_states,
            goals: Vec::new(),
            steps: 0,
            updates: 0,
            total_steps: config.run.steps,
            metrics: BTreeMap::new(),
            parent: None,
            config: config.clone(),
            created_at: now_rfc3339(),
            held_out_goals: None,
            scenes: Vec::new(),
            provenance: Provenance::current(config.run.preprocessing),
            arrival: None,
        }
    }

    /// Whether the actor-critic has a branch per room beside the scene-independent one, which
    /// then trained on every room and serves rooms it never saw. A checkpoint of one room has
    /// only the one branch, that room's.
    pub fn has_room_branches(&self) -> bool {
        self.scenes.len() > 1
    }

    /// The keys of the rooms whose branches the actor-critic has, in checkpoint order.
    pub fn branch_keys(&self) -> Vec<String> {
        if self.has_room_branches() {
            self.scenes.iter().map(|room| room.key.clone()).collect()
        } else {
            Vec::new()
        }
    }

    /// Which room `key` is, if the checkpoint was trained there.
    pub fn room(&self, key: &str) -> Option<usize> {
        self.scenes.iter().position(|room| room.key == key)
    }

    pub fn is_finished(&self) -> bool {
        self.steps >= self.total_steps
    }

    /// Whether the networks were trained towards `goal`: one of the lineage's goals, or, with
    /// auxiliary goals, any state not held out.
    pub fn trained_on(&self, goal: usize) -> bool {
        self.goals.contains(&goal)
            || self
                .held_out_goals
                .as_ref()
                .is_some_and(|held_out| !held_out.contains(&goal))
    }
}

/// Now, as RFC 3339 UTC.
pub fn now_rfc3339() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true)
}
