//! How long a job will take on this server. Two sources: rates measured at start-up, by
//! training the presets that fit this device for a few updates ([`calibrate`]), and the rate
//! of the last finished job of every other shape. A job's time is its set-up plus its budget
//! (frames, transitions or episodes) at the rate of jobs of its shape.
//!
//! Jobs running at once slow each other down (they share memory bandwidth and caches), so a
//! shape is measured alone and, when the pool can run several such jobs, that many at once;
//! a job queued beside others is estimated at the shared rate.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;
use tokio::sync::watch;

use crate::domain::{DeviceChoice, JobConfig, JobKind, Method, Preset, ProgressReport};
use crate::scene::render::{self, RenderOptions};
use crate::scene::Scene;
use crate::train::{self, NoProgress, Progress};

/// Whether a job runs by itself or beside as many others as the pool holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Load {
    Alone,
    Shared,
}

/// Seconds a job of one shape takes: `setup + budget × per_step`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rate {
    pub setup_seconds: f64,
    pub seconds_per_step: f64,
}

impl Rate {
    pub fn seconds(&self, budget: u64) -> f64 {
        self.setup_seconds + budget as f64 * self.seconds_per_step
    }
}

/// Measured and observed rates, by job shape.
#[derive(Debug)]
pub struct RateBook {
    cuda_available: bool,
    measured: Mutex<HashMap<(String, Load), Rate>>,
    observed: Mutex<HashMap<String, Rate>>,
    /// False while a calibration runs; estimates wait for it (briefly) rather than say nothing.
    ready: watch::Sender<bool>,
}

/// Longest an estimate waits for a start-up calibration to finish.
const CALIBRATION_WAIT: Duration = Duration::from_secs(60);

impl RateBook {
    pub fn new(cuda_available: bool) -> RateBook {
        RateBook {
            cuda_available,
            measured: Mutex::default(),
            observed: Mutex::default(),
            ready: watch::Sender::new(true),
        }
    }

    /// What a job's duration depends on besides its budget: the work it does per step and
    /// where. Two jobs of one shape run at one rate.
    pub fn shape(&self, kind: JobKind, config: &JobConfig) -> String {
        let on_gpu = self.on_gpu(config);
        let (run, update) = (&config.run, &config.update);
        let cores = self.cores_of(config);
        let shape = match kind {
            JobKind::Pretrain => serde_json::json!({
                "work": "pretrain", "gpu": on_gpu, "cores": cores, "resolution": run.resolution,
                "net": config.net, "agents": run.agents, "batch_size": config.pretrain.batch_size,
                "pretrain_updates": config.pretrain.pretrain_updates.map(|u| (u, run.steps)),
            }),
            JobKind::Evaluate => serde_json::json!({
                "work": "evaluate", "gpu": on_gpu, "resolution": run.resolution, "net": config.net,
                "max_steps": run.max_steps, "greedy": config.evaluation.greedy,
            }),
            JobKind::Capture => serde_json::json!({ "work": "capture" }),
            JobKind::Planner => {
                serde_json::json!({ "work": "planner", "resolution": run.resolution })
            }
            JobKind::Train | JobKind::Baseline | JobKind::Finetune => serde_json::json!({
                "work": "train", "gpu": on_gpu, "cores": cores, "resolution": run.resolution,
                "net": config.net, "agents": run.agents, "t_max": update.t_max,
                "epochs": update.epochs, "minibatches": update.minibatches,
                "pose": config.aids.pose_weight > 0.0 || config.aids.relative_pose_weight > 0.0,
                "auxiliary": config.goals.auxiliary_goals > 0.0,
                "freeze_siamese": config.aids.freeze_siamese,
            }),
        };
        shape.to_string()
    }

    fn on_gpu(&self, config: &JobConfig) -> bool {
        match config.run.device {
            DeviceChoice::Cpu => false,
            DeviceChoice::Cuda => true,
            DeviceChoice::Auto => self.cuda_available,
        }
    }

    /// Cores a job takes: one beside its GPU, its learners on a CPU.
    pub fn cores_of(&self, config: &JobConfig) -> usize {
        if self.on_gpu(config) {
            1
        } else {
            config.cores().max(1)
        }
    }

    /// A job's budget in the unit its rate counts: transitions, frames, or episodes.
    pub fn budget(kind: JobKind, config: &JobConfig, goals: usize) -> u64 {
        match kind {
            JobKind::Evaluate => (config.evaluation.episodes * goals) as u64,
            _ => config.run.steps,
        }
    }

    /// Seconds the job should take here, or `None` when no job of its shape was measured.
    pub fn estimate(
        &self,
        kind: JobKind,
        config: &JobConfig,
        goals: usize,
        load: Load,
    ) -> Option<f64> {
        let shape = self.shape(kind, config);
        let measured = self.measured.lock().expect("rates lock");
        let other = match load {
            Load::Alone => Load::Shared,
            Load::Shared => Load::Alone,
        };
        let rate = measured
            .get(&(shape.clone(), load))
            .or_else(|| measured.get(&(shape.clone(), other)))
            .copied()
            .or_else(|| {
                let observed = self.observed.lock().expect("rates lock");
                observed.get(&shape).copied()
            })?;
        Some(rate.seconds(Self::budget(kind, config, goals)))
    }

    /// Whether no calibration is running.
    pub fn is_ready(&self) -> bool {
        *self.ready.borrow()
    }

    /// Marks a calibration as begun, before it is scheduled, so that nothing sees the book as
    /// ready in between.
    pub fn begin_calibration(&self) {
        let _ = self.ready.send_replace(false);
    }

    /// Returns once no calibration runs (or a minute has passed).
    pub async fn wait_ready(&self) {
        let mut ready = self.ready.subscribe();
        let _ = tokio::time::timeout(CALIBRATION_WAIT, ready.wait_for(|ready| *ready)).await;
    }

    /// [`RateBook::estimate`], once a calibration in progress has finished (or a minute has
    /// passed).
    pub async fn estimate_when_ready(
        &self,
        kind: JobKind,
        config: &JobConfig,
        goals: usize,
        load: Load,
    ) -> Option<f64> {
        self.wait_ready().await;
        self.estimate(kind, config, goals, load)
    }

    /// Records what a job that ran from start to end took, as the rate of its shape (a
    /// start-up measurement of the shape stays preferred: it knows the load).
    pub fn observe(&self, kind: JobKind, config: &JobConfig, goals: usize, took: Duration) {
        let budget = Self::budget(kind, config, goals).max(1);
        let rate = Rate {
            setup_seconds: 0.0,
            seconds_per_step: took.as_secs_f64() / budget as f64,
        };
        let shape = self.shape(kind, config);
        self.observed
            .lock()
            .expect("rates lock")
            .insert(shape, rate);
    }

    fn measure(&self, kind: JobKind, config: &JobConfig, load: Load, rate: Rate) {
        let shape = self.shape(kind, config);
        self.measured
            .lock()
            .expect("rates lock")
            .insert((shape, load), rate);
    }
}

/// The presets worth measuring on this device: those a job gets without asking, and the demo.
/// The paper's sizes take minutes per update on a CPU, too long to measure at every start.
pub fn presets_to_measure(cuda_available: bool) -> Vec<Preset> {
    if cuda_available {
        vec![Preset::Paper, Preset::Cpu, Preset::Quick]
    } else {
        vec![Preset::Cpu, Preset::Quick]
    }
}

/// Training updates timed per measurement (after one that warms up).
const TIMED_UPDATES: u64 = 6;
/// Episode length of the timed updates: about a trained agent's in a ~190-state room.
const TRAINED_EPISODE_STEPS: u32 = 10;
/// Pretraining transitions timed per measurement.
const TIMED_TRANSITIONS: u64 = 2_000;

/// Measures each preset's pretraining and training rates in the demo room (rendered small: the
/// networks see it at their own resolution, and its size sets how many goals each update
/// embeds, as a user's room would): training alone and, where the pool runs several such jobs
/// at once, that many side by side.
/// `jobs_at_once` is the pool's workers; `cores` the cores they share. The book counts as
/// calibrating from [`RateBook::begin_calibration`] (called here too) until this returns.
pub fn calibrate(
    book: &Arc<RateBook>,
    presets: &[Preset],
    jobs_at_once: usize,
    cores: usize,
) -> anyhow::Result<()> {
    book.begin_calibration();
    let _ready = ReadyOnDrop(book.clone());
    let scene = Arc::new(render::generate(
        render::DEFAULT_LAYOUT,
        &RenderOptions {
            width: 160,
            height: 120,
            ..RenderOptions::default()
        },
    )?);
    // Five goals, as the measured protocol of docs/training.md trains.
    let goals: Vec<usize> = (0..5).map(|i| i * scene.len() / 5).collect();
    for &preset in presets {
        let started = Instant::now();
        let pretrain = preset.config(JobKind::Pretrain);
        let rate = time_pretraining(&scene, &goals, &pretrain)?;
        book.measure(JobKind::Pretrain, &pretrain, Load::Alone, rate);

        let training = preset.config(JobKind::Train);
        let job_cores = book.cores_of(&training);
        let side_by_side = jobs_at_once.min(cores / job_cores);
        // Side by side first: the first training in a process runs slow for a while (its
        // memory is new), and the figure alone is the one a job queued by itself gets.
        let shared = if side_by_side > 1 {
            Some(time_training(&scene, &goals, &training, side_by_side)?)
        } else {
            None
        };
        let alone = time_training(&scene, &goals, &training, 1)?;
        book.measure(JobKind::Train, &training, Load::Alone, alone);
        if let Some(shared) = shared {
            book.measure(JobKind::Train, &training, Load::Shared, shared);
            // Pretraining beside other jobs slows down alike.
            let slowdown = shared.seconds_per_step / alone.seconds_per_step;
            let pretrain_shared = Rate {
                seconds_per_step: rate.seconds_per_step * slowdown,
                ..rate
            };
            book.measure(JobKind::Pretrain, &pretrain, Load::Shared, pretrain_shared);
        }
        let shared_frames_per_second = shared.map(|s| 1.0 / s.seconds_per_step);
        tracing::info!(
            preset = preset.name(),
            frames_per_second = 1.0 / alone.seconds_per_step,
            side_by_side,
            frames_per_second_side_by_side = shared_frames_per_second,
            transitions_per_second = 1.0 / rate.seconds_per_step,
            seconds = started.elapsed().as_secs_f64(),
            "measured a preset's speed on this server"
        );
    }
    Ok(())
}

struct ReadyOnDrop(Arc<RateBook>);

impl Drop for ReadyOnDrop {
    fn drop(&mut self) {
        let _ = self.0.ready.send_replace(true);
    }
}

fn time_pretraining(
    scene: &Arc<Scene>,
    goals: &[usize],
    config: &JobConfig,
) -> anyhow::Result<Rate> {
    let dir = tempfile::tempdir()?;
    let mut timed = config.clone();
    timed.run.steps = TIMED_TRANSITIONS.min(config.run.steps);
    let started = Instant::now();
    train::pretrain(
        scene,
        goals,
        &timed,
        &dir.path().join("pretrain"),
        &mut NoProgress,
    )?;
    Ok(Rate {
        setup_seconds: 0.0,
        seconds_per_step: started.elapsed().as_secs_f64() / timed.run.steps as f64,
    })
}

/// Trains `runs` copies at once for a few updates each; the rate is their mean.
fn time_training(
    scene: &Arc<Scene>,
    goals: &[usize],
    config: &JobConfig,
    runs: usize,
) -> anyhow::Result<Rate> {
    let mut timed = config.clone();
    let frames_per_update = (config.run.agents * config.update.t_max) as u64;
    timed.run.steps = frames_per_update * (TIMED_UPDATES + 1);
    timed.run.report_every = 1;
    timed.run.checkpoint_every = u64::MAX / 2;
    // Timed at a trained agent's episode lengths: every new episode brings a goal to embed,
    // so updates cost more once episodes are short, which they are for most of a run.
    timed.run.max_steps = Some(TRAINED_EPISODE_STEPS);
    timed.goals.auxiliary_max_steps = TRAINED_EPISODE_STEPS;
    let rates: Vec<anyhow::Result<Rate>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..runs)
            .map(|_| {
                let timed = &timed;
                scope.spawn(move || {
                    let dir = tempfile::tempdir()?;
                    let mut clock = UpdateClock::new();
                    train::train(
                        scene,
                        goals,
                        Method::Hausr,
                        timed,
                        None,
                        &dir.path().join("train"),
                        &mut clock,
                    )?;
                    clock.rate()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a timing run panicked")))
            })
            .collect()
    });
    let rates = rates.into_iter().collect::<anyhow::Result<Vec<Rate>>>()?;
    let n = rates.len() as f64;
    Ok(Rate {
        setup_seconds: rates.iter().map(|r| r.setup_seconds).sum::<f64>() / n,
        seconds_per_step: rates.iter().map(|r| r.seconds_per_step).sum::<f64>() / n,
    })
}

/// Times a training run's reports: the steady rate from the first report to the last, and
/// the set-up before the first update.
struct UpdateClock {
    started: Instant,
    reports: Vec<(u64, Instant)>,
}

impl UpdateClock {
    fn new() -> UpdateClock {
        UpdateClock {
            started: Instant::now(),
            reports: Vec::new(),
        }
    }

    fn rate(&self) -> anyhow::Result<Rate> {
        let (Some(&(s0, t0)), Some(&(s1, t1))) = (self.reports.first(), self.reports.last()) else {
            anyhow::bail!("the timing run reported nothing");
        };
        anyhow::ensure!(s1 > s0, "the timing run reported one update only");
        let per_step = (t1 - t0).as_secs_f64() / (s1 - s0) as f64;
        let first = (t0 - self.started).as_secs_f64();
        Ok(Rate {
            setup_seconds: (first - s0 as f64 * per_step).max(0.0),
            seconds_per_step: per_step,
        })
    }
}

impl Progress for UpdateClock {
    fn report(&mut self, report: &ProgressReport) {
        self.reports.push((report.step, Instant::now()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimates_come_from_the_load_measured_else_the_other_else_the_last_job() {
        let book = RateBook::new(false);
        let train = Preset::Cpu.config(JobKind::Train);
        assert_eq!(book.estimate(JobKind::Train, &train, 5, Load::Alone), None);
        let alone = Rate {
            setup_seconds: 2.0,
            seconds_per_step: 0.001,
        };
        book.measure(JobKind::Train, &train, Load::Alone, alone);
        let seconds = 2.0 + train.run.steps as f64 * 0.001;
        assert_eq!(
            book.estimate(JobKind::Train, &train, 5, Load::Alone),
            Some(seconds)
        );
        assert_eq!(
            book.estimate(JobKind::Baseline, &train, 5, Load::Shared),
            Some(seconds)
        );
        let shared = Rate {
            seconds_per_step: 0.002,
            ..alone
        };
        book.measure(JobKind::Train, &train, Load::Shared, shared);
        assert_eq!(
            book.estimate(JobKind::Train, &train, 5, Load::Shared),
            Some(2.0 + train.run.steps as f64 * 0.002)
        );
        // Another shape: nothing, until a job like it has run.
        let quick = Preset::Quick.config(JobKind::Train);
        assert_eq!(book.estimate(JobKind::Train, &quick, 5, Load::Alone), None);
        book.observe(JobKind::Train, &quick, 5, Duration::from_secs(30));
        assert_eq!(
            book.estimate(JobKind::Train, &quick, 5, Load::Shared),
            Some(30.0)
        );
        let mut longer = quick.clone();
        longer.run.steps *= 2;
        assert_eq!(
            book.estimate(JobKind::Train, &longer, 5, Load::Alone),
            Some(60.0)
        );
        // An evaluation's budget is its episodes over all of its goals.
        let evaluate = Preset::Quick.config(JobKind::Evaluate);
        book.observe(JobKind::Evaluate, &evaluate, 2, Duration::from_secs(10));
        assert_eq!(
            book.estimate(JobKind::Evaluate, &evaluate, 4, Load::Alone),
            Some(20.0)
        );
    }

    #[test]
    fn the_shape_is_what_the_rate_depends_on() {
        let book = RateBook::new(false);
        let config = Preset::Cpu.config(JobKind::Train);
        let shape = |c: &JobConfig| book.shape(JobKind::Train, c);
        let mut longer = config.clone();
        longer.run.steps *= 3;
        longer.run.seed = 9;
        assert_eq!(
            shape(&config),
            shape(&longer),
            "budget and seed do not change the rate"
        );
        let mut wider = config.clone();
        wider.net.hidden_dim *= 2;
        assert_ne!(shape(&config), shape(&wider));
        let mut two_cores = config.clone();
        two_cores.run.threads = Some(2);
        assert_ne!(shape(&config), shape(&two_cores));
        assert_ne!(shape(&config), book.shape(JobKind::Pretrain, &config));
        assert_eq!(book.cores_of(&config), 1);
        let mut gpu = config;
        gpu.run.device = DeviceChoice::Cuda;
        gpu.run.threads = Some(4);
        assert_eq!(book.cores_of(&gpu), 1, "a GPU job takes one core");
    }
}
