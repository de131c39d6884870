//! `hausr bench train`: training frames/s on N cores next to the compute bound — forward+backward
//! samples/s of the same actor-critic at a learner's minibatch size, N one-thread loops at once,
//! measured in the same process — so the gap is the trainer's own overhead (HAUSR's extra
//! networks: φ of the next states and the reward network's update; the learners' gradient
//! exchange). The bound embeds as many goals per minibatch as the timed run's learners had
//! (their trained goals and the auxiliary ones), since each embeds them, with gradients, in
//! every minibatch.
//!
//! On N > 1 cores it also runs N one-core jobs of the job's agents / N at once, each on its
//! own: the learners with nothing to exchange. N times the slowest of them is what the job
//! could reach if its exchange were free, the ceiling of splitting its agents N ways.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Instant;

use tch::{Device, Kind, Tensor};

use crate::domain::{JobConfig, Method, ProgressReport};
use crate::nets::HausrModel;
use crate::scene::Scene;
use crate::train::{self, Progress};

pub struct TrainSpeed {
    /// Cores the job used (its learners on a CPU).
    pub cores: usize,
    pub training_frames_per_second: f64,
    /// Actor-critic forward+backward samples/s at a learner's minibatch size, summed over
    /// `cores` one-thread loops running at once.
    pub bound_samples_per_second: f64,
    /// Rollout-side forward (no gradient) samples/s at a learner's share of the agents,
    /// summed likewise.
    pub acting_samples_per_second: f64,
    /// Distinct goals per learner's rollout in the timed run, as the bound embeds per
    /// minibatch.
    pub goals_per_update: usize,
    /// `cores` times the slowest frames/s of `cores` one-core jobs of a learner's agents run
    /// at once (none on one core).
    pub ceiling_frames_per_second: Option<f64>,
    /// Milliseconds per update of each phase (`ms_rollout`, …), the learners' mean, over the
    /// same updates as the frames/s.
    pub phases: Vec<(String, f64)>,
}

/// Frames/s between the first report (after the first update, whose allocations and one-off
/// setup are not the steady state) and the last.
#[derive(Default)]
struct SteadyRate {
    first: Option<(u64, Instant)>,
    last: Option<(u64, Instant)>,
    rollout_goals: Vec<f64>,
    first_metrics: BTreeMap<String, f64>,
    last_metrics: BTreeMap<String, f64>,
}

impl Progress for SteadyRate {
    fn report(&mut self, report: &ProgressReport) {
        let now = (report.step, Instant::now());
        if self.first.is_none() {
            self.first = Some(now);
            self.first_metrics = report.metrics.clone();
        }
        self.last = Some(now);
        self.last_metrics = report.metrics.clone();
        if let Some(&goals) = report.metrics.get("rollout_goals") {
            self.rollout_goals.push(goals);
        }
    }
}

impl SteadyRate {
    fn goals_per_update(&self) -> Option<usize> {
        let n = self.rollout_goals.len();
        (n > 0).then(|| (self.rollout_goals.iter().sum::<f64>() / n as f64).round() as usize)
    }

    /// Each phase's milliseconds per update between the first report and the last: the
    /// reports carry means since the start, so the totals are differenced.
    fn phases(&self) -> Vec<(String, f64)> {
        let updates = |m: &BTreeMap<String, f64>| m.get("updates").copied().unwrap_or(0.0);
        let (u0, u1) = (updates(&self.first_metrics), updates(&self.last_metrics));
        train::phases::keys()
            .filter_map(|key| Some((key, *self.last_metrics.get(key)?)))
            .map(|(key, last)| {
                let first = self.first_metrics.get(key).copied().unwrap_or(0.0);
                let steady = if u1 > u0 {
                    (last * u1 - first * u0) / (u1 - u0)
                } else {
                    last
                };
                (key.to_string(), steady)
            })
            .collect()
    }

    fn frames_per_second(&self) -> f64 {
        match (self.first, self.last) {
            (Some((s0, t0)), Some((s1, t1))) if s1 > s0 => {
                (s1 - s0) as f64 / (t1 - t0).as_secs_f64().max(1e-9)
            }
            _ => 0.0,
        }
    }
}

/// Trains `updates` updates with `config` (its `threads` are the cores) and measures the
/// compute bound on as many cores.
pub fn measure(
    scene: &Arc<Scene>,
    goals: &[usize],
    config: &JobConfig,
    updates: u64,
) -> anyhow::Result<TrainSpeed> {
    let device = config.run.device.resolve()?;
    let cores = if device == Device::Cpu {
        config.cores().clamp(1, config.run.agents)
    } else {
        1
    };
    let dir = tempfile::tempdir()?;
    let sink = steady_run(scene, goals, config, updates, &dir.path().join("speed"))?;
    let goal_count = sink.goals_per_update().unwrap_or(goals.len()).max(1);
    // Each core runs a learner's share of the work: its agents, its minibatches.
    let agents = config.run.agents.div_ceil(cores);
    let ceiling = if cores > 1 {
        Some(exchange_free_ceiling(
            scene,
            goals,
            config,
            cores,
            updates,
            dir.path(),
        )?)
    } else {
        None
    };
    let start = std::sync::Barrier::new(cores);
    let rates: Vec<(f64, f64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..cores)
            .map(|_| {
                let start = &start;
                scope.spawn(move || {
                    crate::device::set_torch_threads(if device == Device::Cpu {
                        1
                    } else {
                        config.cores()
                    });
                    networks_only(config, agents, goal_count, device, start)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("bound thread"))
            .collect()
    });
    Ok(TrainSpeed {
        cores,
        training_frames_per_second: sink.frames_per_second(),
        bound_samples_per_second: rates.iter().map(|r| r.0).sum(),
        acting_samples_per_second: rates.iter().map(|r| r.1).sum(),
        goals_per_update: goal_count,
        ceiling_frames_per_second: ceiling,
        phases: sink.phases(),
    })
}

/// `cores` times the slowest frames/s of `cores` one-core jobs, each of a learner's share of
/// the agents, run at once in `dir`.
fn exchange_free_ceiling(
    scene: &Arc<Scene>,
    goals: &[usize],
    config: &JobConfig,
    cores: usize,
    updates: u64,
    dir: &std::path::Path,
) -> anyhow::Result<f64> {
    let mut alone = config.clone();
    alone.run.threads = Some(1);
    alone.run.agents = config.run.agents.div_ceil(cores);
    let rates = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..cores)
            .map(|i| {
                let (alone, out) = (&alone, dir.join(format!("alone-{i}")));
                scope.spawn(move || steady_run(scene, goals, alone, updates, &out))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| Ok(h.join().expect("one-core job")?.frames_per_second()))
            .collect::<anyhow::Result<Vec<f64>>>()
    })?;
    Ok(cores as f64 * rates.into_iter().fold(f64::INFINITY, f64::min))
}

/// Trains `updates` updates with `config` into `out`, reporting after each.
fn steady_run(
    scene: &Arc<Scene>,
    goals: &[usize],
    config: &JobConfig,
    updates: u64,
    out: &std::path::Path,
) -> anyhow::Result<SteadyRate> {
    let mut run_config = config.clone();
    run_config.run.steps = (config.run.agents * config.update.t_max) as u64 * (updates + 1);
    run_config.run.report_every = 1;
    run_config.run.checkpoint_every = u64::MAX / 2;
    let mut sink = SteadyRate::default();
    train::train(
        scene,
        goals,
        Method::Hausr,
        &run_config,
        None,
        out,
        &mut sink,
    )?;
    Ok(sink)
}

/// One core's forward+backward samples/s at a minibatch of `agents` × t_max / minibatches,
/// embedding `goal_count` goals each time, and its acting samples/s at batch `agents`; the
/// timing starts when every core's loop is ready.
/// `count` random four-frame inputs of the networks: frames `[count, 4, R, R]`, or the
/// pretrained encoder's features `[count, 4, 1280]` (which training reads from its table).
fn random_input(config: &JobConfig, count: i64, device: Device) -> Tensor {
    let r = i64::from(config.run.resolution);
    if config.net.encoder.is_pretrained() {
        Tensor::rand(
            [count, 4, crate::domain::ENCODER_FEATURES],
            (Kind::Float, device),
        )
    } else {
        Tensor::rand([count, 4, r, r], (Kind::Float, device))
    }
}

fn networks_only(
    config: &JobConfig,
    agents: usize,
    goal_count: usize,
    device: Device,
    start: &std::sync::Barrier,
) -> (f64, f64) {
    let update = &config.update;
    // The update runs forward+backward on minibatches, so that is the batch the bound uses.
    let minibatches = if update.epochs > 1 {
        update.minibatches.max(1)
    } else {
        1
    };
    let batch = (agents * update.t_max / minibatches).max(1) as i64;
    let model = HausrModel::new(&config.net, config.run.resolution, device);
    let states = random_input(config, batch, device);
    let goals_t = random_input(config, goal_count as i64, device);
    let slots = Tensor::arange(batch, (Kind::Int64, device)).remainder(goal_count as i64);
    let step = |model: &HausrModel| {
        let g = model.ac.embed(&goals_t).index_select(0, &slots);
        let out = model.ac.heads(&model.ac.embed(&states), &g);
        let loss = out.logits.log_softmax(-1, Kind::Float).mean(Kind::Float)
            + out.value.square().mean(Kind::Float)
            + out.psi.square().mean(Kind::Float);
        model
            .vs
            .trainable_variables()
            .iter_mut()
            .for_each(|v| v.zero_grad());
        loss.backward();
    };
    step(&model);
    start.wait();
    let started = Instant::now();
    let repeats = 3 * minibatches as i64;
    for _ in 0..repeats {
        step(&model);
    }
    sync(device);
    let bound = (batch * repeats) as f64 / started.elapsed().as_secs_f64();
    let acting_states = random_input(config, agents as i64, device);
    let acting_slots =
        Tensor::arange(agents as i64, (Kind::Int64, device)).remainder(goal_count as i64);
    start.wait();
    let started = Instant::now();
    let acting_repeats = 20;
    tch::no_grad(|| {
        let g = model.ac.embed(&goals_t).index_select(0, &acting_slots);
        for _ in 0..acting_repeats {
            let _ = model.ac.heads(&model.ac.embed(&acting_states), &g);
        }
    });
    sync(device);
    let acting = (agents * acting_repeats) as f64 / started.elapsed().as_secs_f64();
    (bound, acting)
}

impl TrainSpeed {
    /// Frames/s training would reach if it did nothing but the networks' work: every frame is
    /// acted on once (no gradient) and trained on `epochs` times (forward+backward).
    pub fn frames_per_second_bound(&self, epochs: usize) -> f64 {
        1.0 / (epochs.max(1) as f64 / self.bound_samples_per_second
            + 1.0 / self.acting_samples_per_second)
    }
}

fn sync(device: Device) {
    if let Device::Cuda(i) = device {
        tch::Cuda::synchronize(i as i64);
    }
}
