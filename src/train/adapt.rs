//! Adapting a trained checkpoint to rooms it never saw, before a fine-tune trains there: a short
//! pass of Algorithm 1 from the checkpoint's own φ and ω, on random walks in the new rooms (and,
//! for a share, in the rooms it knows, so that φ stays what their ψ heads were trained on).

use std::path::{Path, PathBuf};

use anyhow::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use super::checkpoint::{self, Checkpoint};
use super::pretrain::{random_rollouts, Descent};
use super::progress::Progress;
use super::rooms::House;
use crate::domain::JobConfig;
use crate::env::SceneFrames;
use crate::nets::FrameBank;

/// The adaptation's figures (losses, time taken) go into the fine-tune's metrics under this.
pub const ADAPTATION_PREFIX: &str = "adaptation_";

/// Mixed into the seed of the adaptation's random walks.
const ADAPTATION_STREAM: u64 = 0x3c6e_f372_fe94_f82b;

/// Where a fine-tune keeps its adapted networks until it ends: inside its own checkpoint
/// directory, so that a restarted job finds them and does not adapt twice.
pub fn adapted_dir(out: &Path) -> PathBuf {
    out.join("adapted")
}

/// The checkpoint `trained` with φ and ω adapted to the house's new rooms, written to
/// [`adapted_dir`] (or found there); `trained` itself when the config asks for no adaptation.
pub(crate) fn adapt(
    trained: &Checkpoint,
    house: &House,
    frames: &SceneFrames,
    config: &JobConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> anyhow::Result<Checkpoint> {
    let rooms = &config.rooms;
    if rooms.adaptation_updates == 0 || rooms.adaptation_transitions == 0 {
        return Ok(trained.clone());
    }
    let dir = adapted_dir(out);
    if let Some(done) = Checkpoint::open_if_present(&dir)? {
        return Ok(done);
    }
    crate::device::set_torch_threads(config.cores());
    let device = config.run.device.resolve()?;
    let model = trained.load_model(device, Kind::Float)?;
    let new_goals: Vec<usize> = house
        .new_rooms()
        .flat_map(|p| p.room.goals.iter().map(|&g| p.global(g)))
        .collect();
    let known_goals: Vec<usize> = house
        .rooms
        .iter()
        .filter(|p| p.known)
        .flat_map(|p| p.room.goals.iter().map(|&g| p.global(g)))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(config.run.seed ^ ADAPTATION_STREAM);
    let mut history = random_rollouts(
        &house.scene,
        &new_goals,
        rooms.adaptation_transitions,
        config,
        &mut rng,
    )?;
    let mut goals = new_goals;
    if !known_goals.is_empty() && rooms.rehearsal_share > 0.0 {
        let share = rooms.rehearsal_share;
        let steps = (rooms.adaptation_transitions as f64 * share / (1.0 - share)).round() as u64;
        let slot = goals.len();
        history.extend(
            random_rollouts(&house.scene, &known_goals, steps.max(1), config, &mut rng)?
                .into_iter()
                .map(|mut t| {
                    t.goal_slot += slot;
                    t
                }),
        );
        goals.extend(known_goals);
    }
    let bank = FrameBank::new(frames, device)?;
    let descent = Descent {
        model: &model,
        bank: &bank,
        history: &history,
        goals: &goals,
        config,
    };
    let started = std::time::Instant::now();
    let mut metrics = descent.run(rooms.adaptation_updates, &mut rng, progress, false)?;
    metrics.insert("seconds".into(), started.elapsed().as_secs_f64());
    let mut meta = trained.meta.clone();
    meta.metrics
        .retain(|key, _| !key.starts_with(ADAPTATION_PREFIX));
    for (key, value) in metrics {
        meta.metrics
            .insert(format!("{ADAPTATION_PREFIX}{key}"), value);
    }
    // The fine-tune goes on from the trained optimizer's state: restarted from zero, RMSProp's
    // first steps move every weight by up to ten times the rate, and the rooms it knew are lost.
    let optimizer = trained.optimizer_path();
    let state = if optimizer.is_file() {
        Tensor::read_safetensors(&optimizer)
            .with_context(|| format!("reading {}", optimizer.display()))?
    } else {
        Vec::new()
    };
    checkpoint::save(&dir, &model, &[], &state, &meta)?;
    Checkpoint::open(&dir)
}
