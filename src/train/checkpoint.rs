//! Checkpoints: a directory holding `weights.safetensors` (every network's parameters under
//! their `nn::Path` names, loadable from Python's `safetensors`), `optimizer.safetensors` (the
//! RMSProp state, so training resumes where it stopped) and `meta.json` (what produced it).
//!
//! Each file is written to a temporary name and renamed into place, and `meta.json` goes last:
//! a directory whose `meta.json` parses is complete, whatever happened during the write.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use super::config::{JobConfig, JobKind, Method};
use crate::nets::NetConfig;

pub const WEIGHTS_FILE: &str = "weights.safetensors";
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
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
}

impl CheckpointMeta {
    pub const VERSION: u32 = 1;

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

/// A checkpoint directory on disk.
#[derive(Debug, Clone)]
pub struct Checkpoint {
    pub dir: PathBuf,
    pub meta: CheckpointMeta,
}

impl Checkpoint {
    /// Opens a checkpoint directory (or the directory holding a given `meta.json`).
    pub fn open(path: &Path) -> anyhow::Result<Checkpoint> {
        let dir = if path.file_name().is_some_and(|n| n == META_FILE) {
            path.parent().unwrap_or(Path::new(".")).to_path_buf()
        } else {
            path.to_path_buf()
        };
        let meta_path = dir.join(META_FILE);
        let text = std::fs::read_to_string(&meta_path).with_context(|| {
            format!(
                "{}: not a checkpoint (no readable {META_FILE})",
                dir.display()
            )
        })?;
        let meta: CheckpointMeta = serde_json::from_str(&text)
            .with_context(|| format!("{}: malformed checkpoint metadata", meta_path.display()))?;
        if !dir.join(WEIGHTS_FILE).is_file() {
            anyhow::bail!("{}: checkpoint has no {WEIGHTS_FILE}", dir.display());
        }
        Ok(Checkpoint { dir, meta })
    }

    /// Opens `path` if it holds a complete checkpoint, `None` if it holds none yet.
    pub fn open_if_present(path: &Path) -> anyhow::Result<Option<Checkpoint>> {
        if path.join(META_FILE).is_file() {
            Checkpoint::open(path).map(Some)
        } else {
            Ok(None)
        }
    }

    pub fn weights_path(&self) -> PathBuf {
        self.dir.join(WEIGHTS_FILE)
    }

    pub fn optimizer_path(&self) -> PathBuf {
        self.dir.join(OPTIMIZER_FILE)
    }
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&Path) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    // The temporary name keeps the extension: tch picks the weights format by it.
    let temp = dir.join(format!(".tmp-{}.{name}", std::process::id()));
    let result = write(&temp).and_then(|()| {
        std::fs::File::open(&temp)?.sync_all()?;
        std::fs::rename(&temp, path).with_context(|| format!("renaming into {}", path.display()))
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&temp);
    }
    result
}

/// Writes the metadata last, which marks the checkpoint complete.
pub fn write_meta(dir: &Path, meta: &CheckpointMeta) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(meta)?;
    write_atomic(&dir.join(META_FILE), |temp| Ok(std::fs::write(temp, text)?))
}

/// Now, as RFC 3339 UTC.
pub fn now_rfc3339() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Secs, true)
}
