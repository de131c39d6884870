//! Checkpoints: a directory holding `weights.safetensors` (every network's parameters under
//! their `nn::Path` names, loadable from Python's `safetensors`), `optimizer.safetensors` (the
//! RMSProp state, so training resumes where it stopped) and `meta.json` (what produced it).
//!
//! Each file is written to a temporary name and renamed into place, and `meta.json` goes last:
//! a directory whose `meta.json` parses is complete, whatever happened during the write.

use std::path::{Path, PathBuf};

use anyhow::Context;

use tch::{Device, Kind, Tensor};

use super::rmsprop::RmsProp;
use crate::domain::{CheckpointMeta, JobConfig, JobKind, Method};
use crate::nets::HausrModel;
use crate::scene::Scene;

pub const WEIGHTS_FILE: &str = "weights.safetensors";
pub const OPTIMIZER_FILE: &str = "optimizer.safetensors";
/// The file a planner checkpoint holds in place of weights.
pub const PLANNER_FILE: &str = "planner.json";

use crate::domain::META_FILE;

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
        let weights = weights_file(&meta);
        if !dir.join(weights).is_file() {
            anyhow::bail!("{}: checkpoint has no {weights}", dir.display());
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

    /// The file that holds what the checkpoint learned: its networks' weights, or a
    /// planner's [`PLANNER_FILE`].
    pub fn weights_path(&self) -> PathBuf {
        self.dir.join(weights_file(&self.meta))
    }

    pub fn is_planner(&self) -> bool {
        self.meta.method == Some(Method::Planner)
    }

    pub fn optimizer_path(&self) -> PathBuf {
        self.dir.join(OPTIMIZER_FILE)
    }

    /// The checkpoint's networks on `device`, in `kind` (`Kind::Float`, or `Kind::BFloat16`
    /// for a faster forward).
    pub fn load_model(&self, device: Device, kind: Kind) -> anyhow::Result<HausrModel> {
        load_model(&self.meta, &self.weights_path(), device, kind)
    }
}

/// The name of the file a checkpoint of `meta` holds its weights in (a planner, its map's file).
pub fn weights_file(meta: &CheckpointMeta) -> &'static str {
    if meta.method == Some(Method::Planner) {
        PLANNER_FILE
    } else {
        WEIGHTS_FILE
    }
}

/// Networks of the shapes `meta` records, loaded from `weights`, cast to `kind`.
pub fn load_model(
    meta: &CheckpointMeta,
    weights: &Path,
    device: Device,
    kind: Kind,
) -> anyhow::Result<HausrModel> {
    let mut model = HausrModel::with_rooms(&meta.net, meta.resolution, device, &meta.branch_keys());
    model.load(weights)?;
    match kind {
        Kind::Float => {}
        Kind::BFloat16 => model.vs.bfloat16(),
        other => anyhow::bail!("networks run in f32 or bf16, not {other:?}"),
    }
    Ok(model)
}

/// Writes weights and optimizer state (with `extra` training-only tensors beside it, such as
/// the pose heads), then the metadata that marks the checkpoint complete.
pub fn save(
    dir: &Path,
    model: &HausrModel,
    optimizers: &[&RmsProp],
    extra: &[(String, Tensor)],
    meta: &CheckpointMeta,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_atomic(&dir.join(WEIGHTS_FILE), |temp| model.save(temp))?;
    let mut state: Vec<(String, Tensor)> = optimizers.iter().flat_map(|o| o.state()).collect();
    state.extend(extra.iter().map(|(n, t)| (n.clone(), t.shallow_clone())));
    if !state.is_empty() {
        write_atomic(&dir.join(OPTIMIZER_FILE), |temp| {
            Tensor::write_safetensors(&state, temp).map_err(Into::into)
        })?;
    }
    write_meta(dir, meta)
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

/// Writes a checkpoint of freshly initialised networks (seeded by the config's `seed`) into
/// `out`, as if a job of `kind` had just finished: for benchmarks and tests that need a servable
/// checkpoint at once. `edit` may change the weights before they are written.
pub fn write_fresh(
    out: &Path,
    kind: JobKind,
    config: &JobConfig,
    scene: &Scene,
    goals: &[usize],
    edit: impl FnOnce(&HausrModel) -> anyhow::Result<()>,
) -> anyhow::Result<CheckpointMeta> {
    tch::manual_seed(config.run.seed as i64);
    let model = HausrModel::new(&config.net, config.run.resolution, Device::Cpu);
    edit(&model)?;
    let method = match kind {
        JobKind::Pretrain | JobKind::Evaluate | JobKind::Capture => None,
        JobKind::Planner => {
            anyhow::bail!("a planner checkpoint has no networks to write fresh: run a planner job")
        }
        JobKind::Baseline => Some(Method::Baseline),
        JobKind::Train | JobKind::Finetune => Some(Method::Hausr),
    };
    let meta = CheckpointMeta {
        method,
        goals: goals.to_vec(),
        steps: config.run.steps,
        // Calibrated as a trained checkpoint is, on its goals (a pretrain checkpoint has none).
        arrival: method.and_then(|_| {
            crate::env::arrival::calibrate(
                scene,
                &crate::env::SceneFrames::at_version(
                    scene,
                    config.run.resolution,
                    config.run.preprocessing,
                ),
                config.run.preprocessing,
                goals,
            )
        }),
        ..CheckpointMeta::new(kind, config, scene.name(), scene.len())
    };
    save(out, &model, &[], &[], &meta)?;
    Ok(meta)
}
