//! Evaluation as in the paper: per goal, episodes from uniformly drawn reachable starts, success
//! = the goal within 500 steps, actions sampled from π (or greedy). Per goal we report success
//! rate, mean episode length, mean length ÷ shortest path on successes, and SPL, and a
//! uniformly random policy's figures on the very same starts beside them.

use std::path::Path;
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

use super::checkpoint::Checkpoint;
use super::progress::Progress;
use super::Stopped;
use crate::domain::{JobConfig, ProgressReport, RoomRoute};
use crate::env::STACK;
use crate::env::{EnvConfig, NavEnv, SceneFrames};
use crate::nets::FrameBank;
use crate::nets::HausrModel;
use crate::scene::{Action, Scene};

mod planner;
pub use planner::{evaluate_checkpoint, evaluate_planner, PlannerWalk};

/// Episodes run side by side in one batched forward pass.
const CONCURRENT_EPISODES: usize = 512;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GoalEvaluation {
    pub goal: usize,
    /// Whether the checkpoint was trained on this goal.
    pub trained: bool,
    pub episodes: usize,
    pub success_rate: f64,
    /// Mean steps per episode; failures count with the step limit.
    pub mean_length: f64,
    /// Mean of length ÷ shortest path over successful episodes (`None`: no success).
    pub length_ratio: Option<f64>,
    pub spl: f64,
    /// Mean shortest path from the starts drawn.
    pub mean_shortest: f64,
    /// Success under a real robot's protocol: the episode ends at the first state where
    /// `/act` would answer `arrived` (the checkpoint's calibration), and succeeds only if that
    /// state is the goal; reaching the goal without `arrived` fails. `None` for the random walk.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped_success_rate: Option<f64>,
    /// `arrived` over every state the episodes visited (the goal included when reached): of the
    /// states called arrived, the share that were the goal; of the goal visits, the share called
    /// arrived. `None` when nothing was called arrived (precision) or the goal never reached.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arrival_precision: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arrival_recall: Option<f64>,
    /// `arrived` over the (state, goal) pairs of the room, each state's view against the goal's:
    /// of the states called arrived, the share that is the goal (`None`: none called); and 1
    /// when the goal's own view is called arrived, else 0. `None` for the random walk.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_precision: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_recall: Option<f64>,
}

/// Means over a set of goals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationSummary {
    pub goals: usize,
    pub success_rate: f64,
    pub mean_length: f64,
    pub length_ratio: Option<f64>,
    pub spl: f64,
    /// Means over the goals that have them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped_success_rate: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arrival_precision: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arrival_recall: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_precision: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pair_recall: Option<f64>,
}

/// The mean of the values present, if any.
fn mean_of(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let present: Vec<f64> = values.flatten().collect();
    (!present.is_empty()).then(|| present.iter().sum::<f64>() / present.len() as f64)
}

impl EvaluationSummary {
    pub fn of(rows: &[&GoalEvaluation]) -> Option<EvaluationSummary> {
        if rows.is_empty() {
            return None;
        }
        let n = rows.len() as f64;
        let ratios: Vec<f64> = rows.iter().filter_map(|r| r.length_ratio).collect();
        Some(EvaluationSummary {
            goals: rows.len(),
            success_rate: rows.iter().map(|r| r.success_rate).sum::<f64>() / n,
            mean_length: rows.iter().map(|r| r.mean_length).sum::<f64>() / n,
            length_ratio: (!ratios.is_empty())
                .then(|| ratios.iter().sum::<f64>() / ratios.len() as f64),
            spl: rows.iter().map(|r| r.spl).sum::<f64>() / n,
            stopped_success_rate: mean_of(rows.iter().map(|r| r.stopped_success_rate)),
            arrival_precision: mean_of(rows.iter().map(|r| r.arrival_precision)),
            arrival_recall: mean_of(rows.iter().map(|r| r.arrival_recall)),
            pair_precision: mean_of(rows.iter().map(|r| r.pair_precision)),
            pair_recall: mean_of(rows.iter().map(|r| r.pair_recall)),
        })
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationReport {
    pub checkpoint: Option<String>,
    /// The room evaluated, as the job named it (`None`: the checkpoint's own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub room: Option<String>,
    /// Whether the checkpoint trained in that room (else it is zero-shot, through the
    /// scene-independent branch).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub room_known: Option<bool>,
    pub greedy: bool,
    pub episodes: usize,
    pub max_steps: u32,
    pub goals: Vec<GoalEvaluation>,
    /// A uniformly random policy on the same starts.
    pub random: Vec<GoalEvaluation>,
    pub trained_mean: Option<EvaluationSummary>,
    pub unseen_mean: Option<EvaluationSummary>,
    pub random_trained_mean: Option<EvaluationSummary>,
    pub random_unseen_mean: Option<EvaluationSummary>,
}

impl EvaluationReport {
    pub(super) fn new(
        checkpoint: Option<String>,
        config: &JobConfig,
        max_steps: u32,
        goals: Vec<GoalEvaluation>,
        random: Vec<GoalEvaluation>,
    ) -> EvaluationReport {
        let split = |rows: &[GoalEvaluation], trained: bool| {
            EvaluationSummary::of(
                &rows
                    .iter()
                    .filter(|r| r.trained == trained)
                    .collect::<Vec<_>>(),
            )
        };
        EvaluationReport {
            checkpoint,
            room: None,
            room_known: None,
            greedy: config.evaluation.greedy,
            episodes: config.evaluation.episodes,
            max_steps,
            trained_mean: split(&goals, true),
            unseen_mean: split(&goals, false),
            random_trained_mean: split(&random, true),
            random_unseen_mean: split(&random, false),
            goals,
            random,
        }
    }

    /// A fixed-width table of policy and random figures per goal, for the terminal.
    pub fn table(&self) -> String {
        let mut out = String::from(
            "goal  trained  success  mean_len  len/shortest    spl  | random: success  mean_len    spl\n",
        );
        for (row, random) in self.goals.iter().zip(&self.random) {
            out += &format!(
                "{:>4}  {:>7}  {:>7.2}  {:>8.1}  {:>12}  {:>5.3}  |         {:>7.2}  {:>8.1}  {:>5.3}\n",
                row.goal,
                if row.trained { "yes" } else { "no" },
                row.success_rate,
                row.mean_length,
                row.length_ratio.map_or("-".to_string(), |r| format!("{r:.2}")),
                row.spl,
                random.success_rate,
                random.mean_length,
                random.spl
            );
        }
        for (label, policy, random) in [
            ("trained", &self.trained_mean, &self.random_trained_mean),
            ("unseen", &self.unseen_mean, &self.random_unseen_mean),
        ] {
            if let (Some(p), Some(r)) = (policy, random) {
                out += &format!(
                    "mean over {} {label} goals: success {:.2}, length {:.1}, len/shortest {}, SPL {:.3} | random: success {:.2}, SPL {:.3}\n",
                    p.goals,
                    p.success_rate,
                    p.mean_length,
                    p.length_ratio.map_or("-".into(), |r| format!("{r:.2}")),
                    p.spl,
                    r.success_rate,
                    r.spl
                );
                if let Some(stopped) = p.stopped_success_rate {
                    let figure = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.3}"));
                    out += &format!(
                        "  robot protocol (stops on arrived): success {stopped:.2}; arrival precision {}, recall {} over the states visited\n",
                        figure(p.arrival_precision),
                        figure(p.arrival_recall)
                    );
                }
            }
        }
        out
    }
}

/// One episode to run.
#[derive(Debug, Clone, Copy)]
struct Episode {
    goal_index: usize,
    start: usize,
}

#[derive(Debug, Clone, Copy, Default)]
struct Outcome {
    success: bool,
    length: u32,
    shortest: u32,
    /// Under the robot's protocol (`None`: not measured).
    stopped_at_goal: Option<bool>,
}

/// Arrival counts of one goal's episodes: (arrived at the goal, arrived elsewhere, at the goal
/// but not arrived).
type ArrivalCounts = (u64, u64, u64);

/// Evaluates the checkpoint at `checkpoint` on `goals` of the scene it was trained on; goals
/// outside its training goals are marked unseen.
pub fn evaluate(
    scene: &Arc<Scene>,
    goals: &[usize],
    checkpoint: &Path,
    config: &JobConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<EvaluationReport> {
    evaluate_in(None, scene, goals, checkpoint, config, progress)
}

/// Evaluates the checkpoint in room `key` (see [`RoomRoute::of`]): in a room it trained in,
/// through that room's branch, with goals marked trained or unseen as they were; in a room it
/// never saw, through the scene-independent branch, every goal unseen.
pub fn evaluate_in(
    key: Option<&str>,
    scene: &Arc<Scene>,
    goals: &[usize],
    checkpoint: &Path,
    config: &JobConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<EvaluationReport> {
    config.validate().map_err(anyhow::Error::msg)?;
    let checkpoint = Checkpoint::open(checkpoint)?;
    let meta = &checkpoint.meta;
    let route = RoomRoute::of(meta, key);
    let trained: Vec<usize> = match route.room {
        Some(room) => {
            let record = meta.scenes.get(room);
            let states = record.map_or(meta.scene_states, |r| r.states);
            if states != scene.len() {
                anyhow::bail!(
                    "checkpoint was trained on scene '{}' with {states} states; this scene has {}",
                    record.map_or(meta.scene_name.as_str(), |r| r.name.as_str()),
                    scene.len()
                );
            }
            goals
                .iter()
                .copied()
                .filter(|&g| match record {
                    Some(r) if meta.has_room_branches() => {
                        r.goals.contains(&g)
                            || r.held_out_goals.as_ref().is_some_and(|h| !h.contains(&g))
                    }
                    _ => meta.trained_on(g),
                })
                .collect()
        }
        None => Vec::new(),
    };
    evaluate_route(
        &checkpoint,
        &route,
        key,
        scene,
        goals,
        &trained,
        config,
        progress,
    )
}

/// Evaluates the checkpoint through room `key`'s branch in `scene`, another grid of that same
/// room (the exact grid of a room whose training scene was built from a capture), where goals
/// are states of `scene` and `trained` marks those it trained on. A checkpoint that never saw
/// the room goes through its scene-independent branch, as [`evaluate_in`] does. A checkpoint that never saw
/// the room goes through its scene-independent branch, as [`evaluate_in`] does.
pub fn evaluate_as(
    key: &str,
    scene: &Arc<Scene>,
    goals: &[usize],
    trained: &[usize],
    checkpoint: &Path,
    config: &JobConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<EvaluationReport> {
    config.validate().map_err(anyhow::Error::msg)?;
    let checkpoint = Checkpoint::open(checkpoint)?;
    let route = RoomRoute::of(&checkpoint.meta, Some(key));
    // A checkpoint that never saw the room reads it zero-shot: every goal unseen.
    let trained = if route.known { trained } else { &[] };
    evaluate_route(
        &checkpoint,
        &route,
        Some(key),
        scene,
        goals,
        trained,
        config,
        progress,
    )
}

#[allow(clippy::too_many_arguments)]
fn evaluate_route(
    checkpoint: &Checkpoint,
    route: &RoomRoute,
    key: Option<&str>,
    scene: &Arc<Scene>,
    goals: &[usize],
    trained: &[usize],
    config: &JobConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<EvaluationReport> {
    let meta = &checkpoint.meta;
    crate::device::set_torch_threads(
        config
            .run
            .threads
            .unwrap_or_else(crate::device::available_cores),
    );
    let device = config.run.device.resolve()?;
    let model = checkpoint.load_model(device, Kind::Float)?;
    let frames = SceneFrames::at_version(scene, meta.resolution, meta.provenance.preprocessing);
    let bank = FrameBank::new(&frames, device)?;
    let calibration = meta
        .arrival
        .clone()
        .unwrap_or_else(crate::domain::ArrivalCalibration::fallback);
    let mut report = evaluate_with(
        &model,
        &bank,
        scene,
        goals,
        trained,
        route.route,
        Some((&calibration, &frames)),
        config,
        progress,
    )?;
    report.checkpoint = Some(checkpoint.dir.display().to_string());
    report.room = key.map(str::to_string);
    report.room_known = Some(route.known);
    Ok(report)
}

/// Evaluates a model held in memory (used during training benchmarks); `trained` marks goals.
pub fn evaluate_model(
    model: &HausrModel,
    bank: &FrameBank,
    scene: &Arc<Scene>,
    goals: &[usize],
    trained: &[usize],
    config: &JobConfig,
) -> anyhow::Result<EvaluationReport> {
    evaluate_with(
        model,
        bank,
        scene,
        goals,
        trained,
        0,
        None,
        config,
        &mut super::NoProgress,
    )
}

/// The policy's and a random walk's episodes from the same starts, per goal.
#[allow(clippy::too_many_arguments)]
fn evaluate_with(
    model: &HausrModel,
    bank: &FrameBank,
    scene: &Arc<Scene>,
    goals: &[usize],
    trained: &[usize],
    route: i64,
    arrival: Option<(&crate::domain::ArrivalCalibration, &SceneFrames)>,
    config: &JobConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<EvaluationReport> {
    let max_steps = config
        .run
        .max_steps
        .unwrap_or(EnvConfig::EVALUATION_MAX_STEPS);
    let episodes_per_goal = config.evaluation.episodes;
    let episodes = draw_episodes(scene, goals, episodes_per_goal, config.run.seed)?;
    // Whether `/act` would answer `arrived` at each state, per goal.
    let arrived: Option<Vec<Vec<bool>>> = arrival.map(|(calibration, frames)| {
        goals
            .iter()
            .map(|&goal| {
                (0..frames.state_count())
                    .map(|state| {
                        calibration.arrived(crate::env::arrival::frame_distance(
                            frames.frame(state),
                            frames.frame(goal),
                        ))
                    })
                    .collect()
            })
            .collect()
    });
    let (policy, counts) = run_policy(
        model,
        bank,
        scene,
        goals,
        &episodes,
        route,
        max_steps,
        arrived.as_deref(),
        config,
        progress,
    )?;
    let random = run_random(scene, goals, &episodes, max_steps, config.run.seed);
    Ok(EvaluationReport::new(
        None,
        config,
        max_steps,
        summarize(
            goals,
            trained,
            &episodes,
            &policy,
            episodes_per_goal,
            counts.as_deref(),
            arrived.as_deref(),
        ),
        summarize(
            goals,
            trained,
            &episodes,
            &random,
            episodes_per_goal,
            None,
            None,
        ),
    ))
}

/// The random policy alone, on the starts `evaluate` would draw with the same seed.
pub fn random_policy_evaluation(
    scene: &Arc<Scene>,
    goals: &[usize],
    trained: &[usize],
    episodes_per_goal: usize,
    max_steps: u32,
    seed: u64,
) -> anyhow::Result<Vec<GoalEvaluation>> {
    let episodes = draw_episodes(scene, goals, episodes_per_goal, seed)?;
    let random = run_random(scene, goals, &episodes, max_steps, seed);
    Ok(summarize(
        goals,
        trained,
        &episodes,
        &random,
        episodes_per_goal,
        None,
        None,
    ))
}

fn draw_episodes(
    scene: &Arc<Scene>,
    goals: &[usize],
    per_goal: usize,
    seed: u64,
) -> anyhow::Result<Vec<Episode>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_e7a1);
    let mut episodes = Vec::with_capacity(goals.len() * per_goal);
    for (goal_index, &goal) in goals.iter().enumerate() {
        let env = NavEnv::new(scene.clone(), goal, EnvConfig::evaluation())?;
        let starts = env.start_states();
        for _ in 0..per_goal {
            episodes.push(Episode {
                goal_index,
                start: starts[rng.gen_range(0..starts.len())] as usize,
            });
        }
    }
    Ok(episodes)
}

/// The policy's actions for the episodes whose frame stacks are `stacks` (`STACK` per
/// episode) and whose goals are `slots` of `goal_features`: the most probable, or drawn.
fn choose_actions(
    model: &HausrModel,
    bank: &FrameBank,
    goal_features: &Tensor,
    stacks: &[i64],
    slots: &[i64],
    route: i64,
    greedy: bool,
) -> Vec<i64> {
    let n = slots.len() as i64;
    tch::no_grad(|| {
        let states = bank.states(&Tensor::from_slice(stacks).reshape([n, STACK as i64]));
        let slot_tensor = Tensor::from_slice(slots).to_device(model.device());
        let (logits, _) = model.ac.policy_value(
            &model.ac.embed(&states),
            &goal_features.index_select(0, &slot_tensor),
            &[route],
        );
        let actions = if greedy {
            logits.argmax(-1, false)
        } else {
            logits
                .softmax(-1, Kind::Float)
                .multinomial(1, true)
                .squeeze_dim(-1)
        };
        Vec::try_from(actions.to_device(tch::Device::Cpu)).expect("actions")
    })
}

#[allow(clippy::too_many_arguments)]
fn run_policy(
    model: &HausrModel,
    bank: &FrameBank,
    scene: &Arc<Scene>,
    goals: &[usize],
    episodes: &[Episode],
    route: i64,
    max_steps: u32,
    arrived: Option<&[Vec<bool>]>,
    config: &JobConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<(Vec<Outcome>, Option<Vec<ArrivalCounts>>)> {
    let mut counts = vec![(0u64, 0u64, 0u64); goals.len()];
    // Per episode, the robot protocol's verdict once its first `arrived` came.
    let mut stopped: Vec<Option<bool>> = vec![None; episodes.len()];
    let env_config = EnvConfig {
        max_steps,
        ..EnvConfig::evaluation()
    };
    let goal_states = Tensor::from_slice(&goals.iter().map(|&g| g as i64).collect::<Vec<_>>());
    let goal_features = tch::no_grad(|| model.ac.embed(&bank.goal_stacks(&goal_states)));
    let mut outcomes = vec![Outcome::default(); episodes.len()];
    let mut done_count = 0;
    for chunk_start in (0..episodes.len()).step_by(CONCURRENT_EPISODES) {
        let chunk = &episodes[chunk_start..(chunk_start + CONCURRENT_EPISODES).min(episodes.len())];
        let mut active: Vec<(usize, NavEnv)> = chunk
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let mut env = NavEnv::new(scene.clone(), goals[e.goal_index], env_config)
                    .expect("goal checked");
                env.reset_to(e.start);
                (chunk_start + i, env)
            })
            .collect();
        let mut stacks = Vec::with_capacity(active.len() * STACK);
        let mut slots = Vec::with_capacity(active.len());
        while !active.is_empty() {
            stacks.clear();
            slots.clear();
            for (index, env) in &active {
                stacks.extend(env.stack().iter().map(|&s| i64::from(s)));
                let goal_index = episodes[*index].goal_index;
                slots.push(goal_index as i64);
                // An active episode is never at its goal: `arrived` here is a false one.
                if arrived.is_some_and(|a| a[goal_index][env.state()]) {
                    counts[goal_index].1 += 1;
                    stopped[*index].get_or_insert(false);
                }
            }
            let greedy = config.evaluation.greedy;
            let actions =
                choose_actions(model, bank, &goal_features, &stacks, &slots, route, greedy);
            let mut still = Vec::with_capacity(active.len());
            for ((index, mut env), action) in active.into_iter().zip(actions) {
                let outcome = env.step(Action::ALL[action as usize]);
                if outcome.done {
                    let goal_index = episodes[index].goal_index;
                    let stopped_at_goal = arrived.map(|a| {
                        if outcome.reached_goal {
                            let at_goal = a[goal_index][env.state()];
                            if at_goal {
                                counts[goal_index].0 += 1;
                            } else {
                                counts[goal_index].2 += 1;
                            }
                            *stopped[index].get_or_insert(at_goal)
                        } else {
                            false
                        }
                    });
                    outcomes[index] = Outcome {
                        success: outcome.reached_goal,
                        length: outcome.steps,
                        shortest: scene
                            .distance(episodes[index].start, env.goal())
                            .unwrap_or(0),
                        stopped_at_goal,
                    };
                    done_count += 1;
                } else {
                    still.push((index, env));
                }
            }
            active = still;
        }
        progress.report(&ProgressReport {
            step: done_count as u64,
            total: episodes.len() as u64,
            frames_per_second: 0.0,
            metrics: Default::default(),
        });
        if progress.should_stop() {
            return Err(Stopped {
                steps: done_count as u64,
            }
            .into());
        }
    }
    Ok((outcomes, arrived.map(|_| counts)))
}

fn run_random(
    scene: &Arc<Scene>,
    goals: &[usize],
    episodes: &[Episode],
    max_steps: u32,
    seed: u64,
) -> Vec<Outcome> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0a4d_0a4d);
    episodes
        .iter()
        .map(|episode| {
            let goal = goals[episode.goal_index];
            let mut state = episode.start;
            let mut length = 0;
            while length < max_steps && state != goal {
                state = scene.step(state, Action::ALL[rng.gen_range(0..Action::COUNT)]);
                length += 1;
            }
            Outcome {
                success: state == goal,
                length,
                shortest: scene.distance(episode.start, goal).unwrap_or(0),
                stopped_at_goal: None,
            }
        })
        .collect()
}

/// The figures every evaluation reports over a set of episodes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeFigures {
    pub success_rate: f64,
    /// Failures count with their (cut) length.
    pub mean_length: f64,
    /// Mean of length ÷ shortest over successes; `None` without one.
    pub length_ratio: Option<f64>,
    /// Success weighted by path length (Anderson et al. 2018).
    pub spl: f64,
}

impl EpisodeFigures {
    /// From `(success, length, shortest)` per episode.
    pub fn of(episodes: impl Iterator<Item = (bool, u32, u32)>) -> EpisodeFigures {
        let (mut count, mut successes, mut lengths, mut ratios, mut spl) =
            (0usize, 0usize, 0.0, 0.0, 0.0);
        for (success, length, shortest) in episodes {
            count += 1;
            lengths += f64::from(length);
            if success {
                successes += 1;
                ratios += f64::from(length) / f64::from(shortest.max(1));
                spl += f64::from(shortest) / f64::from(length.max(shortest).max(1));
            }
        }
        let n = count.max(1) as f64;
        EpisodeFigures {
            success_rate: successes as f64 / n,
            mean_length: lengths / n,
            length_ratio: (successes > 0).then(|| ratios / successes as f64),
            spl: spl / n,
        }
    }
}

fn summarize(
    goals: &[usize],
    trained: &[usize],
    episodes: &[Episode],
    outcomes: &[Outcome],
    per_goal: usize,
    arrival: Option<&[ArrivalCounts]>,
    arrived: Option<&[Vec<bool>]>,
) -> Vec<GoalEvaluation> {
    goals
        .iter()
        .enumerate()
        .map(|(goal_index, &goal)| {
            let rows: Vec<&Outcome> = episodes
                .iter()
                .zip(outcomes)
                .filter(|(e, _)| e.goal_index == goal_index)
                .map(|(_, o)| o)
                .collect();
            let figures =
                EpisodeFigures::of(rows.iter().map(|o| (o.success, o.length, o.shortest)));
            let n = rows.len().max(1) as f64;
            let counts = arrival.map(|c| c[goal_index]);
            let called = arrived.map(|a| &a[goal_index]);
            GoalEvaluation {
                goal,
                trained: trained.contains(&goal),
                episodes: per_goal,
                success_rate: figures.success_rate,
                mean_length: figures.mean_length,
                length_ratio: figures.length_ratio,
                spl: figures.spl,
                mean_shortest: rows.iter().map(|o| f64::from(o.shortest)).sum::<f64>() / n,
                stopped_success_rate: arrival.map(|_| {
                    rows.iter()
                        .filter(|o| o.stopped_at_goal == Some(true))
                        .count() as f64
                        / n
                }),
                arrival_precision: counts
                    .and_then(|(tp, fp, _)| (tp + fp > 0).then(|| tp as f64 / (tp + fp) as f64)),
                arrival_recall: counts.and_then(|(tp, _, missed)| {
                    (tp + missed > 0).then(|| tp as f64 / (tp + missed) as f64)
                }),
                pair_precision: called.and_then(|c| {
                    let n = c.iter().filter(|&&a| a).count();
                    (n > 0).then(|| f64::from(u8::from(c[goal])) / n as f64)
                }),
                pair_recall: called.map(|c| f64::from(u8::from(c[goal]))),
            }
        })
        .collect()
}
