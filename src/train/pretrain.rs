//! State representation and reward prediction learning (Siriwardhana et al., Algorithm 1):
//! random-policy rollouts for each training goal fill a transition history; minibatches drawn
//! from it train φ with the autoencoder, forward- and inverse-dynamics losses, and ω with
//! (r − φ(s_{t+1})·ω_g)², φ held fixed in the latter.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::bail;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::nn::OptimizerConfig;
use tch::{Kind, Tensor};

use super::checkpoint;
use super::progress::Progress;
use super::rooms::{House, Room};
use super::Stopped;
use crate::domain::{CheckpointMeta, JobConfig, JobKind, ProgressReport};
use crate::env::STACK;
use crate::env::{EnvConfig, NavEnv, SceneFrames};
use crate::nets::FrameBank;
use crate::nets::{HausrModel, RewardNet};
use crate::scene::{Action, Scene};

/// Reconstructions kept for the paper's reconstruction figure.
const RECONSTRUCTIONS: usize = 4;
/// Share of each reward minibatch drawn from goal-reaching transitions. A random walk reaches
/// the goal once in hundreds of steps; without this, ω learns "−0.01 everywhere".
const POSITIVE_SHARE: f64 = 0.25;

/// One remembered transition; frames stay indices into the scene.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Transition {
    pub goal_slot: usize,
    stack: [u32; STACK],
    action: u8,
    reward: f32,
    next_stack: [u32; STACK],
}

/// Runs Algorithm 1 and writes a checkpoint (all networks; the actor-critic untouched) to `out`.
pub fn pretrain(
    scene: &Arc<Scene>,
    goals: &[usize],
    config: &JobConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> anyhow::Result<CheckpointMeta> {
    let room = Room::new(scene.name(), scene.clone(), goals.to_vec());
    pretrain_rooms(&[room], config, out, progress)
}

/// [`pretrain`] over several rooms: the transitions are shared out over every room's goals,
/// and the checkpoint records the rooms.
pub fn pretrain_rooms(
    rooms: &[Room],
    config: &JobConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> anyhow::Result<CheckpointMeta> {
    config.validate().map_err(anyhow::Error::msg)?;
    if rooms.iter().all(|room| room.goals.is_empty()) {
        bail!("pretraining needs at least one goal");
    }
    let house = House::new(rooms, &[], None)?;
    let (scene, goals) = (&house.scene, house.goals(false));
    crate::device::set_torch_threads(
        config
            .run
            .threads
            .unwrap_or_else(crate::device::available_cores),
    );
    let device = config.run.device.resolve()?;
    tch::manual_seed(config.run.seed as i64);
    let mut rng = ChaCha8Rng::seed_from_u64(config.run.seed);

    // Lines 1–4: random rollouts for every goal into the history H.
    let history = random_rollouts(scene, &goals, config.run.steps, config, &mut rng)?;
    let frames = SceneFrames::at_version(scene, config.run.resolution, config.run.preprocessing);
    let bank = FrameBank::new(&frames, device)?;
    let model = HausrModel::new(&config.net, config.run.resolution, device);
    // Lines 5–10: minibatch descent.
    let updates = config
        .pretrain
        .pretrain_updates
        .unwrap_or((history.len() / config.pretrain.batch_size).max(1) as u64);
    let descent = Descent {
        model: &model,
        bank: &bank,
        history: &history,
        goals: &goals,
        config,
    };
    let mut metrics = descent.run(updates, &mut rng, progress, true)?;
    let phi_separation = tch::no_grad(|| phi_separation(&model, &bank));
    metrics.insert("phi_min_distance".into(), phi_separation.0);
    metrics.insert("phi_mean_distance".into(), phi_separation.1);
    let scenes = house.records(&goals, None, false);
    let meta = CheckpointMeta {
        goals: goals.clone(),
        // Progress counts gradient updates (the collected transitions are in the metrics).
        steps: updates,
        updates,
        total_steps: updates,
        metrics,
        held_out_goals: house.held_out_of(&scenes),
        scenes,
        ..CheckpointMeta::new(JobKind::Pretrain, config, scene.name(), scene.len())
    };
    checkpoint::save(out, &model, &[], &[], &meta)?;
    save_reconstructions(
        &model,
        &bank,
        &frames,
        scene.len(),
        &out.join("reconstructions"),
    )?;
    progress.checkpoint_written(out, updates);
    Ok(meta)
}

/// Lines 5–10 of Algorithm 1 over a history: φ by its three losses, ω against the fixed φ.
pub(crate) struct Descent<'a> {
    pub model: &'a HausrModel,
    pub bank: &'a FrameBank,
    pub history: &'a [Transition],
    /// The goal of each transition's `goal_slot`.
    pub goals: &'a [usize],
    pub config: &'a JobConfig,
}

impl Descent<'_> {
    /// `updates` minibatch steps with Adam over the representation and reward networks (the
    /// actor-critic gets no gradients, and Adam skips parameters without one). With `report`,
    /// each hundredth is a progress report; without, the job is still asked whether to stop.
    pub fn run(
        &self,
        updates: u64,
        rng: &mut ChaCha8Rng,
        progress: &mut dyn Progress,
        report: bool,
    ) -> anyhow::Result<BTreeMap<String, f64>> {
        let (model, bank, history, config) = (self.model, self.bank, self.history, self.config);
        let device = model.device();
        let positives: Vec<usize> = (0..history.len())
            .filter(|&i| history[i].reward > 0.0)
            .collect();
        let mut optimizer =
            tch::nn::Adam::default().build(&model.vs, config.pretrain.pretrain_learning_rate)?;
        let goal_states =
            Tensor::from_slice(&self.goals.iter().map(|&g| g as i64).collect::<Vec<_>>());
        let goal_frames = bank.goal_frames(&goal_states);
        let batch = config.pretrain.batch_size;
        let started = Instant::now();
        let report_every = (updates / 100).max(1);
        let mut metrics = BTreeMap::new();
        let mut stack_buffer = vec![0i64; batch * STACK];
        let mut next_buffer = vec![0i64; batch * STACK];
        let mut reward_stack = vec![0i64; batch * STACK];
        for update in 1..=updates {
            let mut actions = Vec::with_capacity(batch);
            let mut rewards = Vec::with_capacity(batch);
            let mut slots = Vec::with_capacity(batch);
            for b in 0..batch {
                let t = &history[rng.gen_range(0..history.len())];
                fill(&mut stack_buffer[b * STACK..], &t.stack);
                fill(&mut next_buffer[b * STACK..], &t.next_stack);
                actions.push(i64::from(t.action));
                // The reward half of the batch over-samples the rare goal arrivals.
                let r = if !positives.is_empty() && rng.gen_bool(POSITIVE_SHARE) {
                    &history[positives[rng.gen_range(0..positives.len())]]
                } else {
                    t
                };
                fill(&mut reward_stack[b * STACK..], &r.next_stack);
                rewards.push(r.reward);
                slots.push(r.goal_slot as i64);
            }
            let stacks = |buffer: &[i64]| Tensor::from_slice(buffer).reshape([batch as i64, 4]);
            let states = bank.states(&stacks(&stack_buffer));
            let next_states = bank.states(&stacks(&next_buffer));
            let actions = Tensor::from_slice(&actions).to_device(device);
            let losses = model.repr.losses(&states, &actions, &next_states);

            let reward_arrivals = bank.states(&stacks(&reward_stack));
            let phi = tch::no_grad(|| model.repr.phi(&reward_arrivals));
            let omega = model
                .reward
                .omega(&goal_frames)
                .index_select(0, &Tensor::from_slice(&slots).to_device(device));
            let reward_loss = (Tensor::from_slice(&rewards).to_device(device)
                - RewardNet::predict(&phi, &omega))
            .square()
            .mean(Kind::Float);
            let total = losses.total() + &reward_loss;
            optimizer.backward_step(&total);

            if update % report_every == 0 || update == updates {
                metrics.insert(
                    "autoencoder_loss".to_string(),
                    losses.autoencoder.double_value(&[]),
                );
                metrics.insert("forward_loss".to_string(), losses.forward.double_value(&[]));
                metrics.insert("inverse_loss".to_string(), losses.inverse.double_value(&[]));
                metrics.insert("reward_loss".to_string(), reward_loss.double_value(&[]));
                metrics.insert("transitions".to_string(), history.len() as f64);
                metrics.insert("goal_arrivals".to_string(), positives.len() as f64);
                if report {
                    progress.report(&ProgressReport {
                        step: update,
                        total: updates,
                        frames_per_second: (update as usize * batch) as f64
                            / started.elapsed().as_secs_f64().max(1e-9),
                        metrics: metrics.clone(),
                    });
                }
                if progress.should_stop() {
                    return Err(Stopped {
                        steps: if report { update } else { 0 },
                    }
                    .into());
                }
            }
        }
        Ok(metrics)
    }
}

/// Algorithm 1, lines 1–4: `steps` random-policy transitions, shared out over the goals, into
/// the history H.
pub(crate) fn random_rollouts(
    scene: &Arc<Scene>,
    goals: &[usize],
    steps: u64,
    config: &JobConfig,
    rng: &mut ChaCha8Rng,
) -> anyhow::Result<Vec<Transition>> {
    let per_goal = (steps as usize / goals.len()).max(1);
    let env_config = EnvConfig::training_with(config.run.max_steps);
    let mut history = Vec::with_capacity(per_goal * goals.len());
    for (slot, &goal) in goals.iter().enumerate() {
        let mut env = NavEnv::new(scene.clone(), goal, env_config)?;
        env.reset(rng);
        for _ in 0..per_goal {
            let stack = *env.stack();
            let action = rng.gen_range(0..Action::COUNT);
            let outcome = env.step(Action::ALL[action]);
            history.push(Transition {
                goal_slot: slot,
                stack,
                action: action as u8,
                reward: outcome.reward,
                next_stack: *env.stack(),
            });
            if outcome.done {
                env.reset(rng);
            }
        }
    }
    Ok(history)
}

fn fill(dst: &mut [i64], stack: &[u32; STACK]) {
    for (d, s) in dst.iter_mut().zip(stack) {
        *d = i64::from(*s);
    }
}

/// States whose φ the separation compares at most: their distance matrix is 64 MB, where a
/// pretrain over hundreds of rooms' states would need tens of gigabytes.
const SEPARATION_STATES: i64 = 4096;

/// Smallest and mean distance between the unit φ of the states (a still stack of each one's
/// frame): a φ that tells states apart has a minimum well above zero. Over more than
/// `SEPARATION_STATES` states, over that many spread evenly through them (the minimum is then
/// the sample's).
fn phi_separation(model: &HausrModel, bank: &FrameBank) -> (f64, f64) {
    phi_separation_over(model, bank, SEPARATION_STATES)
}

fn phi_separation_over(model: &HausrModel, bank: &FrameBank, most: i64) -> (f64, f64) {
    let states = bank.len();
    let count = states.min(most);
    let sample = Tensor::from_slice(&(0..count).map(|k| k * states / count).collect::<Vec<_>>());
    let phi = Tensor::cat(
        &sample
            .split(512, 0)
            .iter()
            .map(|chunk| {
                let stacks = chunk.unsqueeze(-1).repeat([1, STACK as i64]);
                model.repr.phi(&bank.states(&stacks))
            })
            .collect::<Vec<_>>(),
        0,
    );
    let distances = Tensor::cdist(&phi, &phi, 2.0, None::<i64>);
    let off_diagonal = &distances + Tensor::eye(count, (Kind::Float, phi.device())) * 1e9;
    let min = off_diagonal.min().double_value(&[]);
    let mean = distances.sum(Kind::Float).double_value(&[]) / ((count * (count - 1)).max(1) as f64);
    (min, mean)
}

/// Writes `real_<state>.png` and `reconstruction_<state>.png` for a few states spread over the
/// scene (last frame of a still stack), as in the paper's reconstruction figure.
fn save_reconstructions(
    model: &HausrModel,
    bank: &FrameBank,
    frames: &SceneFrames,
    states: usize,
    dir: &Path,
) -> anyhow::Result<()> {
    if frames.channels() != 1 {
        // A pretrained encoder's autoencoder reconstructs features, not pictures.
        return Ok(());
    }
    std::fs::create_dir_all(dir)?;
    let r = frames.resolution();
    for k in 0..RECONSTRUCTIONS.min(states) {
        let state = k * states / RECONSTRUCTIONS.min(states);
        let stacks = Tensor::from_slice(&[state as i64; STACK]).reshape([1, STACK as i64]);
        let reconstruction = tch::no_grad(|| model.repr.reconstruct(&bank.states(&stacks)));
        let last = (reconstruction.get(0).get(STACK as i64 - 1) * 255.0)
            .clamp(0.0, 255.0)
            .to_kind(Kind::Uint8)
            .to_device(tch::Device::Cpu)
            .contiguous();
        let pixels: Vec<u8> = Vec::try_from(last.reshape([-1]))?;
        for (name, data) in [
            ("real", frames.frame(state).to_vec()),
            ("reconstruction", pixels),
        ] {
            let image = image::GrayImage::from_raw(r, r, data).expect("frame size");
            let path = dir.join(format!("{name}_{state}.png"));
            checkpoint::write_atomic(&path, |temp| {
                image.save_with_format(temp, image::ImageFormat::Png)?;
                Ok(())
            })?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::{JobKind, Preset};
    use crate::env::SceneFrames;
    use crate::scene::render::{self, RenderOptions};

    #[test]
    fn phi_separation_over_a_sample_is_that_of_the_sampled_states() {
        let options = RenderOptions {
            width: 64,
            height: 48,
            ..RenderOptions::default()
        };
        let scene = render::generate("tiny", &options).unwrap();
        let config = Preset::Quick.config(JobKind::Pretrain);
        let model = HausrModel::new(&config.net, config.run.resolution, tch::Device::Cpu);
        let frames =
            SceneFrames::at_version(&scene, config.run.resolution, config.run.preprocessing);
        let bank = FrameBank::new(&frames, tch::Device::Cpu).unwrap();
        let n = bank.len();
        let (min, mean) = tch::no_grad(|| phi_separation_over(&model, &bank, n));
        let (sample_min, sample_mean) = tch::no_grad(|| phi_separation_over(&model, &bank, n / 2));
        assert!(min > 0.0 && mean > min, "{min} {mean}");
        // A sample's closest pair is a pair of the whole, so never closer than the whole's.
        assert!(sample_min >= min, "{sample_min} < {min}");
        assert!(sample_mean > 0.0 && sample_mean.is_finite());
        assert_ne!((sample_min, sample_mean), (min, mean));
    }
}
