//! `hausr bench train`: training frames/s of the paper-sized configuration next to the compute
//! bound — forward+backward samples/s of the same actor-critic at the same batch, measured in
//! the same process — so the gap is the trainer's own overhead.

use std::sync::Arc;
use std::time::Instant;

use tch::{Device, Kind, Tensor};

use crate::nets::HausrModel;
use crate::scene::Scene;
use crate::train::{self, JobConfig, Method, Progress, ProgressReport};

pub struct TrainSpeed {
    pub training_frames_per_second: f64,
    /// Actor-critic forward+backward samples/s at batch `agents × t_max`.
    pub bound_samples_per_second: f64,
    /// Rollout-side forward (no gradient) samples/s at batch `agents`.
    pub acting_samples_per_second: f64,
}

struct LastReport(Option<ProgressReport>);

impl Progress for LastReport {
    fn report(&mut self, report: &ProgressReport) {
        self.0 = Some(report.clone());
    }
}

pub fn measure(
    scene: &Arc<Scene>,
    goals: &[usize],
    config: &JobConfig,
    updates: u64,
) -> anyhow::Result<TrainSpeed> {
    let device = config.device.resolve()?;
    crate::device::set_torch_threads(
        config
            .threads
            .unwrap_or_else(crate::device::available_cores),
    );
    let batch = (config.agents * config.t_max) as i64;
    let model = HausrModel::new(&config.net, config.resolution, device);
    let r = i64::from(config.resolution);
    let states = Tensor::rand([batch, 4, r, r], (Kind::Float, device));
    let goals_t = Tensor::rand([goals.len() as i64, 4, r, r], (Kind::Float, device));
    let slots = Tensor::arange(batch, (Kind::Int64, device)).remainder(goals.len() as i64);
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
    let repeats = 3;
    for _ in 0..repeats {
        step(&model);
    }
    sync(device);
    let bound = (batch * repeats) as f64 / started.elapsed().as_secs_f64();
    let acting_states = Tensor::rand([config.agents as i64, 4, r, r], (Kind::Float, device));
    let started = Instant::now();
    let acting_repeats = 20;
    tch::no_grad(|| {
        let g = model
            .ac
            .embed(&goals_t)
            .index_select(0, &slots.narrow(0, 0, config.agents as i64));
        for _ in 0..acting_repeats {
            let _ = model.ac.heads(&model.ac.embed(&acting_states), &g);
        }
    });
    sync(device);
    let acting = (config.agents * acting_repeats) as f64 / started.elapsed().as_secs_f64();

    let dir = tempfile::tempdir()?;
    let mut run_config = config.clone();
    run_config.steps = (config.agents * config.t_max) as u64 * updates;
    run_config.report_every = 1;
    run_config.checkpoint_every = u64::MAX / 2;
    let mut sink = LastReport(None);
    train::train(
        scene,
        goals,
        Method::Hausr,
        &run_config,
        None,
        &dir.path().join("speed"),
        &mut sink,
    )?;
    Ok(TrainSpeed {
        training_frames_per_second: sink.0.map_or(0.0, |r| r.frames_per_second),
        bound_samples_per_second: bound,
        acting_samples_per_second: acting,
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
