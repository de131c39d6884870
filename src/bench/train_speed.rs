//! `hausr bench train`: training frames/s of the paper-sized configuration next to the compute
//! bound — forward+backward samples/s of the same actor-critic at the same minibatch size,
//! measured in the same process — so the gap is the trainer's own overhead (and HAUSR's extra
//! networks: φ of the next states and the reward network's update). The bound embeds as many
//! goals per minibatch as the timed run's rollouts had (its trained goals and the auxiliary
//! ones), since the trainer embeds each of them, with gradients, in every minibatch.

use std::sync::Arc;
use std::time::Instant;

use tch::{Device, Kind, Tensor};

use crate::nets::HausrModel;
use crate::scene::Scene;
use crate::spec::{JobConfig, Method, ProgressReport};
use crate::train::{self, Progress};

pub struct TrainSpeed {
    pub training_frames_per_second: f64,
    /// Actor-critic forward+backward samples/s at the update's minibatch size.
    pub bound_samples_per_second: f64,
    /// Rollout-side forward (no gradient) samples/s at batch `agents`.
    pub acting_samples_per_second: f64,
    /// Distinct goals per rollout in the timed run, as the bound embeds per minibatch.
    pub goals_per_update: usize,
}

/// Frames/s between the first report (after the first update, whose allocations and one-off
/// setup are not the steady state) and the last.
#[derive(Default)]
struct SteadyRate {
    first: Option<(u64, Instant)>,
    last: Option<(u64, Instant)>,
    rollout_goals: Vec<f64>,
}

impl Progress for SteadyRate {
    fn report(&mut self, report: &ProgressReport) {
        let now = (report.step, Instant::now());
        if self.first.is_none() {
            self.first = Some(now);
        }
        self.last = Some(now);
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

    fn frames_per_second(&self) -> f64 {
        match (self.first, self.last) {
            (Some((s0, t0)), Some((s1, t1))) if s1 > s0 => {
                (s1 - s0) as f64 / (t1 - t0).as_secs_f64().max(1e-9)
            }
            _ => 0.0,
        }
    }
}

pub fn measure(
    scene: &Arc<Scene>,
    goals: &[usize],
    config: &JobConfig,
    updates: u64,
) -> anyhow::Result<TrainSpeed> {
    let device = config.run.device.resolve()?;
    crate::device::set_torch_threads(
        config
            .run
            .threads
            .unwrap_or_else(crate::device::available_cores),
    );
    let dir = tempfile::tempdir()?;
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
        &dir.path().join("speed"),
        &mut sink,
    )?;
    let goal_count = sink.goals_per_update().unwrap_or(goals.len()).max(1);
    // The update runs forward+backward on minibatches, so that is the batch the bound uses.
    let minibatches = if config.update.epochs > 1 {
        config.update.minibatches.max(1)
    } else {
        1
    };
    let batch = (config.run.agents * config.update.t_max / minibatches).max(1) as i64;
    let model = HausrModel::new(&config.net, config.run.resolution, device);
    let r = i64::from(config.run.resolution);
    let states = Tensor::rand([batch, 4, r, r], (Kind::Float, device));
    let goals_t = Tensor::rand([goal_count as i64, 4, r, r], (Kind::Float, device));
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
    let started = Instant::now();
    let repeats = 3 * minibatches as i64;
    for _ in 0..repeats {
        step(&model);
    }
    sync(device);
    let bound = (batch * repeats) as f64 / started.elapsed().as_secs_f64();
    let acting_states = Tensor::rand([config.run.agents as i64, 4, r, r], (Kind::Float, device));
    let started = Instant::now();
    let acting_repeats = 20;
    tch::no_grad(|| {
        let g = model
            .ac
            .embed(&goals_t)
            .index_select(0, &slots.narrow(0, 0, config.run.agents as i64));
        for _ in 0..acting_repeats {
            let _ = model.ac.heads(&model.ac.embed(&acting_states), &g);
        }
    });
    sync(device);
    let acting = (config.run.agents * acting_repeats) as f64 / started.elapsed().as_secs_f64();

    Ok(TrainSpeed {
        training_frames_per_second: sink.frames_per_second(),
        bound_samples_per_second: bound,
        acting_samples_per_second: acting,
        goals_per_update: goal_count,
    })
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
