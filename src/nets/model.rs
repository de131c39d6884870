//! All HAUSR networks in one `VarStore`, under stable top-level names: `repr` (state
//! representation), `reward` (ω), `ac` (actor-critic). A checkpoint's `weights.safetensors`
//! is exactly this store.

use std::path::Path;

use anyhow::Context;
use tch::{nn, Device, Kind, Tensor};

use super::{ActorCritic, RewardNet, StateRepresentation, STACK};
use crate::domain::NetConfig;
use crate::env::SceneFrames;

pub const REPR: &str = "repr";
pub const REWARD: &str = "reward";
pub const ACTOR_CRITIC: &str = "ac";

pub struct HausrModel {
    pub vs: nn::VarStore,
    pub repr: StateRepresentation,
    pub reward: RewardNet,
    pub ac: ActorCritic,
    pub config: NetConfig,
    pub resolution: i64,
}

impl HausrModel {
    pub fn new(config: &NetConfig, resolution: u32, device: Device) -> HausrModel {
        HausrModel::with_rooms(config, resolution, device, &[])
    }

    /// A model whose actor-critic has a branch per room key (see [`ActorCritic`]).
    pub fn with_rooms(
        config: &NetConfig,
        resolution: u32,
        device: Device,
        room_keys: &[String],
    ) -> HausrModel {
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let resolution = i64::from(resolution);
        HausrModel {
            repr: StateRepresentation::new(&root / REPR, resolution, config),
            reward: RewardNet::new(&root / REWARD, resolution, config),
            ac: ActorCritic::with_rooms(&root / ACTOR_CRITIC, resolution, config, room_keys),
            config: config.clone(),
            resolution,
            vs,
        }
    }

    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// Variables whose name starts with `group.` (e.g. `ac`), sorted by name so optimizer
    /// state lines up across runs.
    pub fn group(&self, group: &str) -> Vec<(String, Tensor)> {
        let prefix = format!("{group}.");
        let mut vars: Vec<(String, Tensor)> = self
            .vs
            .variables()
            .into_iter()
            .filter(|(name, _)| name.starts_with(&prefix))
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        vars
    }

    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        self.vs
            .save(path)
            .with_context(|| format!("writing weights to {}", path.display()))
    }

    pub fn load(&mut self, path: &Path) -> anyhow::Result<()> {
        self.vs
            .load(path)
            .with_context(|| format!("loading weights from {}", path.display()))
    }

    /// Loads only the variables of the given groups (e.g. `repr` and `reward` from a pretrain
    /// checkpoint, whose actor-critic may have another shape and was never trained anyway).
    pub fn load_groups(&mut self, path: &Path, groups: &[&str]) -> anyhow::Result<()> {
        let saved = Tensor::read_safetensors(path)
            .with_context(|| format!("loading weights from {}", path.display()))?;
        let saved: std::collections::HashMap<String, Tensor> = saved.into_iter().collect();
        for group in groups {
            for (name, mut variable) in self.group(group) {
                let source = saved
                    .get(&name)
                    .with_context(|| format!("{}: no tensor '{name}'", path.display()))?;
                copy_saved(path, &name, source, &mut variable)?;
            }
        }
        Ok(())
    }

    /// Loads every variable `path` holds under the same name and shape, and starts each room
    /// branch it lacks from the `scene` branch (a room new to the network begins as the
    /// scene-independent policy). Errors when anything but a room branch is missing.
    pub fn load_adding_rooms(&mut self, path: &Path) -> anyhow::Result<Vec<String>> {
        let saved = Tensor::read_safetensors(path)
            .with_context(|| format!("loading weights from {}", path.display()))?;
        let saved: std::collections::HashMap<String, Tensor> = saved.into_iter().collect();
        let mut added = Vec::new();
        for (name, mut variable) in self.vs.variables() {
            let source = match saved.get(&name) {
                Some(source) => source.shallow_clone(),
                None => match branch_source(&name) {
                    Some(generic) => {
                        added.push(name.clone());
                        saved
                            .get(&generic)
                            .with_context(|| format!("{}: no tensor '{generic}'", path.display()))?
                            .shallow_clone()
                    }
                    None => anyhow::bail!("{}: no tensor '{name}'", path.display()),
                },
            };
            copy_saved(path, &name, &source, &mut variable)?;
        }
        added.sort();
        Ok(added)
    }

    /// Starts the actor-critic's siamese tower from the pretrained state encoder, so its
    /// features tell states apart from the first update.
    pub fn init_siamese_from_encoder(&mut self) {
        if self.config.fusion == crate::domain::Fusion::Early {
            // Its tower takes the goal's frame beside the state's: not the encoder's input.
            return;
        }
        let vars = self.vs.variables();
        tch::no_grad(|| {
            for (name, mut target) in vars.iter().map(|(n, t)| (n.clone(), t.shallow_clone())) {
                if let Some(rest) = name.strip_prefix("ac.siamese.") {
                    if let Some(source) = vars.get(&format!("repr.encoder.{rest}")) {
                        if source.size() == target.size() {
                            target.copy_(source);
                        }
                    }
                }
            }
        });
    }

    /// Copies every parameter of another model of the same shape (fine-tuning, inference
    /// replicas).
    pub fn copy_from(&mut self, other: &HausrModel) -> anyhow::Result<()> {
        self.vs
            .copy(&other.vs)
            .context("copying weights between models")
    }
}

/// The `scene` branch's variable that a room branch's variable `name` starts from (see
/// [`HausrModel::load_adding_rooms`]); `None` when `name` is not in a room branch.
pub fn branch_source(name: &str) -> Option<String> {
    let rest = name.strip_prefix(&format!("{ACTOR_CRITIC}.rooms."))?;
    let suffix = rest.rsplit('.').next().unwrap_or_default();
    Some(format!("{ACTOR_CRITIC}.scene.{suffix}"))
}

/// Copies the tensor saved in `path` as `name` into `variable`, which must have its shape.
fn copy_saved(
    path: &Path,
    name: &str,
    source: &Tensor,
    variable: &mut Tensor,
) -> anyhow::Result<()> {
    if source.size() != variable.size() {
        anyhow::bail!(
            "{}: '{name}' has shape {:?}, the network expects {:?}",
            path.display(),
            source.size(),
            variable.size()
        );
    }
    tch::no_grad(|| variable.copy_(&source.to_device(variable.device())));
    Ok(())
}

/// A scene's preprocessed frames as one `[N, R, R]` u8 tensor on the model's device; state
/// and goal batches are gathered from it by index, so no frame is copied on the host. With
/// colour frames (preprocessing version 4, the pretrained encoder) it holds each frame's
/// encoder features `[N, 1280]` instead, computed once ([`super::encoder::view_features`]),
/// and its batches are features `[B, 4, 1280]` that every network's first layer takes.
pub struct FrameBank {
    frames: Tensor,
    /// `[N]` i64: the state each frame shows.
    states: Tensor,
    /// The shape of one frame in a batch: `[R, R]`, or `[1280]` for features.
    unit: Vec<i64>,
    /// Whether `frames` holds 8-bit pixels (scaled to [0, 1] when gathered).
    pixels: bool,
}

impl FrameBank {
    /// The bank of `frames`; colour frames are encoded by the pretrained encoder, which fails
    /// when it is not installed (the error says what to install).
    pub fn new(frames: &SceneFrames, device: Device) -> anyhow::Result<FrameBank> {
        let resolution = i64::from(frames.resolution());
        let states: Vec<i64> = (0..frames.len())
            .map(|f| frames.state_of(f) as i64)
            .collect();
        let states = Tensor::from_slice(&states).to_device(device);
        if frames.channels() == 3 {
            let features = super::encoder::view_features(frames)?;
            return Ok(FrameBank {
                frames: features.to_device(device),
                states,
                unit: vec![crate::domain::ENCODER_FEATURES],
                pixels: false,
            });
        }
        let tensor = Tensor::from_slice(frames.as_slice())
            .reshape([frames.len() as i64, resolution, resolution])
            .to_device(device);
        Ok(FrameBank {
            frames: tensor,
            states,
            unit: vec![resolution, resolution],
            pixels: true,
        })
    }

    /// The state each of `frames` (i64 frame numbers, any shape) shows, on the bank's device.
    pub fn state_of(&self, frames: &Tensor) -> Tensor {
        self.states
            .index_select(0, &frames.reshape([-1]).to_device(self.states.device()))
            .reshape(frames.size())
    }

    /// Frames `indices` gathered into `[leading…, unit…]` floats.
    fn gather(&self, indices: &Tensor, leading: &[i64]) -> Tensor {
        let shape: Vec<i64> = leading.iter().chain(&self.unit).copied().collect();
        let picked = self
            .frames
            .index_select(0, &indices.reshape([-1]).to_device(self.frames.device()))
            .reshape(shape.as_slice());
        if self.pixels {
            super::frames_to_float(&picked)
        } else {
            picked
        }
    }

    /// States from stacks of frame numbers `[B, 4]` (i64, oldest first): floats `[B, 4, R, R]`
    /// (or features `[B, 4, 1280]`).
    pub fn states(&self, stacks: &Tensor) -> Tensor {
        self.gather(stacks, &[stacks.size()[0], STACK])
    }

    /// Goal frames stacked four times `[G, 4, R, R]`, as the siamese tower takes them.
    pub fn goal_stacks(&self, goals: &Tensor) -> Tensor {
        let mut shape = vec![-1, STACK];
        shape.extend(self.unit.iter().map(|_| -1));
        self.goal_frames(goals).expand(shape.as_slice(), false)
    }

    /// Single goal frames `[G, 1, R, R]`, as the reward network takes them.
    pub fn goal_frames(&self, goals: &Tensor) -> Tensor {
        self.gather(goals, &[goals.size()[0], 1])
    }

    pub fn len(&self) -> i64 {
        self.frames.size()[0]
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Raw 8-bit frames `[B, 4, R, R]` from a host buffer (the `/act` fast path).
pub fn frames_from_u8(pixels: &[u8], batch: i64, resolution: i64, device: Device) -> Tensor {
    super::frames_to_float(
        &Tensor::from_slice(pixels)
            .reshape([batch, STACK, resolution, resolution])
            .to_device(device),
    )
    .to_kind(Kind::Float)
}
