//! The inference thread of one loaded model. tch tensors are neither `Send`-safe to share nor
//! `Sync`, so the model lives on this one thread, which owns it from load to drop; requests
//! reach it over a bounded channel and answers go back on oneshot channels.
//!
//! Batching is opportunistic: the thread blocks for one request, then takes whatever else is
//! already waiting (up to the batch cap) and runs one forward for all of them. It never waits
//! for a batch to fill, so a lone robot pays no batching delay, and under load the batch grows
//! by itself to whatever arrived during the previous forward.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::Receiver;
use std::sync::Arc;

use tch::{Device, Kind, Tensor};
use tokio::sync::oneshot;

use super::batch_size::batch_bucket;
use super::encoded::{ColourFrames, EncodedFrames};
use super::precision::{ModelFrames, Precision};
use crate::domain::{CheckpointMeta, ENCODER_FEATURES};
use crate::nets::{channels_last, frames_to_float, HausrModel, ACTIONS, STACK};

/// The goal of one request: features from the cache, or the goal's preprocessed frame
/// (`R×R`) to embed in this batch.
pub(super) enum JobGoal {
    Features(Arc<[f32]>),
    Frame(Vec<u8>),
}

/// A request's four frames as its model takes them: grey frames prepared for the forward, or
/// colour frames for the pretrained encoder.
pub(super) enum RequestFrames {
    Grey(ModelFrames),
    Colour(ColourFrames),
}

/// One request: its four frames, prepared for the model, and a goal.
pub(super) struct Job {
    pub frames: RequestFrames,
    pub goal: JobGoal,
    /// The actor-critic branch it acts through (`domain::RoomRoute`); 0: the checkpoint's only
    /// room, or the scene-independent branch.
    pub route: i64,
    pub reply: oneshot::Sender<Result<Output, String>>,
}

/// The policy's answer to one request.
#[derive(Debug, Clone)]
pub struct Output {
    pub probabilities: [f32; 4],
    pub value: f32,
    /// The goal's siamese features when this batch computed them (to be cached).
    pub goal_features: Option<Arc<[f32]>>,
    /// Requests in the forward that answered this one.
    pub batch: usize,
}

/// Counters the thread keeps for `/metrics`.
#[derive(Debug, Default)]
pub struct BatchStats {
    pub batches: AtomicU64,
    pub requests: AtomicU64,
    /// Goals embedded (cache misses reaching the model).
    pub goal_embeddings: AtomicU64,
    pub failures: AtomicU64,
}

pub(super) struct ThreadConfig {
    pub meta: CheckpointMeta,
    pub weights: PathBuf,
    pub device: Device,
    pub threads: Option<usize>,
    pub precision: Precision,
    pub max_batch: usize,
    pub name: String,
    /// Frames whose encoder features the thread keeps (models behind the pretrained encoder).
    pub encoded_frames: usize,
}

/// Starts the thread; the returned receiver says whether the weights loaded. The thread ends
/// when every sender of `jobs` is gone (the model was evicted and its last request answered).
pub(super) fn spawn(
    config: ThreadConfig,
    jobs: Receiver<Job>,
    depth: Arc<AtomicUsize>,
    stats: Arc<BatchStats>,
) -> Result<oneshot::Receiver<Result<(), String>>, String> {
    let (ready, loaded) = oneshot::channel();
    std::thread::Builder::new()
        .name(config.name.clone())
        .spawn(move || {
            if let Some(threads) = config.threads {
                // libtorch documents this setter as process-wide: it stores the count every
                // thread picks up on its first parallel op, and training jobs set it too. With
                // the OpenMP backend a thread then keeps the count it last set for itself, so
                // setting it here, on the thread that runs every forward of this model, is what
                // keeps `/act` at its configured width whatever the jobs chose.
                tch::set_num_threads(threads.max(1) as i32);
            }
            let loaded = catch_unwind(|| {
                let model = load(&config)?;
                let encoded = if model.config.encoder.is_pretrained() {
                    Some(EncodedFrames::open(config.encoded_frames)?)
                } else {
                    None
                };
                Ok::<_, String>((model, encoded))
            });
            let (model, mut encoded) = match loaded {
                Ok(Ok(loaded)) => loaded,
                Ok(Err(e)) => {
                    let _ = ready.send(Err(e));
                    return;
                }
                Err(panic) => {
                    let _ = ready.send(Err(format!(
                        "loading the model panicked: {}",
                        panic_text(&panic)
                    )));
                    return;
                }
            };
            let warmed = catch_unwind(AssertUnwindSafe(|| {
                let _no_grad = tch::no_grad_guard();
                match &encoded {
                    Some(encoded) => {
                        warm_up_encoded(&model, encoded, config.precision, config.max_batch.max(1))
                    }
                    None => warm_up(&model, config.precision, config.max_batch.max(1)),
                }
            }))
            .unwrap_or_else(|panic| {
                Err(format!(
                    "warming the model up panicked: {}",
                    panic_text(&panic)
                ))
            });
            if let Err(e) = warmed {
                let _ = ready.send(Err(e));
                return;
            }
            if ready.send(Ok(())).is_err() {
                return;
            }
            serve(
                &model,
                encoded.as_mut(),
                config.precision,
                &jobs,
                config.max_batch.max(1),
                &depth,
                &stats,
            );
        })
        .map_err(|e| format!("starting an inference thread: {e}"))?;
    Ok(loaded)
}

fn load(config: &ThreadConfig) -> Result<HausrModel, String> {
    crate::train::checkpoint::load_model(
        &config.meta,
        &config.weights,
        config.device,
        config.precision.kind(),
    )
    .map_err(|e| format!("{e:#}"))
}

fn serve(
    model: &HausrModel,
    mut encoded: Option<&mut EncodedFrames>,
    precision: Precision,
    jobs: &Receiver<Job>,
    max_batch: usize,
    depth: &AtomicUsize,
    stats: &BatchStats,
) {
    let _no_grad = tch::no_grad_guard();
    let mut batch: Vec<Job> = Vec::with_capacity(max_batch);
    while let Ok(first) = jobs.recv() {
        batch.push(first);
        while batch.len() < max_batch {
            match jobs.try_recv() {
                Ok(job) => batch.push(job),
                Err(_) => break,
            }
        }
        depth.fetch_sub(batch.len(), Ordering::Relaxed);
        // A caller that gave up (request timeout, client gone) needs no forward.
        batch.retain(|job| !job.reply.is_closed());
        if batch.is_empty() {
            continue;
        }
        stats.batches.fetch_add(1, Ordering::Relaxed);
        stats
            .requests
            .fetch_add(batch.len() as u64, Ordering::Relaxed);
        // A libtorch error panics inside tch's non-`f_` calls; it must fail this batch's
        // requests, not the thread (and with it every later request for this model).
        let result = catch_unwind(AssertUnwindSafe(|| {
            forward(model, encoded.as_deref_mut(), precision, &batch, stats)
        }))
        .unwrap_or_else(|panic| Err(format!("the forward pass panicked: {}", panic_text(&panic))));
        match result {
            Ok(outputs) => {
                for (job, output) in batch.drain(..).zip(outputs) {
                    let _ = job.reply.send(Ok(output));
                }
            }
            Err(error) => {
                stats.failures.fetch_add(1, Ordering::Relaxed);
                tracing::error!(%error, "an /act batch failed");
                for job in batch.drain(..) {
                    let _ = job.reply.send(Err(error.clone()));
                }
            }
        }
    }
}

/// One forward for the whole batch, exactly as evaluation acts: state = the four frames as
/// floats in [0, 1] (or, behind the pretrained encoder, their features); goal = the goal frame
/// stacked four times; both through the siamese tower, then the heads; π = softmax of the logits.
fn forward(
    model: &HausrModel,
    encoded: Option<&mut EncodedFrames>,
    precision: Precision,
    batch: &[Job],
    stats: &BatchStats,
) -> Result<Vec<Output>, String> {
    let r = model.resolution;
    let colour = encoded.is_some();
    let frame_len = (r * r) as usize * if colour { 3 } else { 1 };
    let features = model.ac.embedding_width() as usize;
    let b = batch.len();
    for job in batch {
        let goal_ok = match &job.goal {
            JobGoal::Features(f) => f.len() == features,
            JobGoal::Frame(frame) => frame.len() == frame_len,
        };
        let frames_ok = match &job.frames {
            RequestFrames::Grey(frames) if !colour => {
                if frames.precision() != precision {
                    return Err("a request reached the model prepared for another precision".into());
                }
                frames.len() == STACK as usize * frame_len
            }
            RequestFrames::Colour(frames) if colour => frames.len() == STACK as usize * frame_len,
            _ => false,
        };
        if !frames_ok || !goal_ok {
            return Err("a request reached the model with inputs of the wrong size".into());
        }
    }
    let goal_frames: Vec<&[u8]> = batch
        .iter()
        .filter_map(|job| match &job.goal {
            JobGoal::Frame(frame) => Some(frame.as_slice()),
            JobGoal::Features(_) => None,
        })
        .collect();
    let computed: Vec<Arc<[f32]>> = if goal_frames.is_empty() {
        Vec::new()
    } else {
        stats
            .goal_embeddings
            .fetch_add(goal_frames.len() as u64, Ordering::Relaxed);
        let embedded = match encoded.as_deref() {
            Some(encoded) => embed_encoded_goals(model, precision, &encoded.encode(&goal_frames)?)?,
            None => embed_goals(model, precision, &goal_frames.concat())?,
        };
        embedded.chunks_exact(features).map(Arc::from).collect()
    };
    let mut goal_host = Vec::with_capacity(b * features);
    let mut next_miss = computed.iter();
    let mut fresh: Vec<Option<Arc<[f32]>>> = Vec::with_capacity(b);
    for job in batch {
        match &job.goal {
            JobGoal::Features(f) => {
                goal_host.extend_from_slice(f);
                fresh.push(None);
            }
            JobGoal::Frame(_) => {
                let f = next_miss.next().ok_or("goal features went missing")?;
                goal_host.extend_from_slice(f);
                fresh.push(Some(f.clone()));
            }
        }
    }
    let routes: Vec<i64> = batch.iter().map(|job| job.route).collect();
    let (probabilities, values) = match encoded {
        Some(encoded) => {
            let frames: Vec<&ColourFrames> = batch
                .iter()
                .filter_map(|job| match &job.frames {
                    RequestFrames::Colour(frames) => Some(frames),
                    RequestFrames::Grey(_) => None,
                })
                .collect();
            let states = encoded.states(&frames)?;
            policy_of_features(model, precision, states, &goal_host, &routes)?
        }
        None => {
            let frames: Vec<&ModelFrames> = batch
                .iter()
                .filter_map(|job| match &job.frames {
                    RequestFrames::Grey(frames) => Some(frames),
                    RequestFrames::Colour(_) => None,
                })
                .collect();
            policy_routed(model, &frames, &goal_host, &routes)?
        }
    };
    Ok(fresh
        .into_iter()
        .enumerate()
        .map(|(i, goal_features)| {
            let mut p = [0f32; 4];
            p.copy_from_slice(&probabilities[i * 4..i * 4 + 4]);
            Output {
                probabilities: p,
                value: values[i],
                goal_features,
                batch: b,
            }
        })
        .collect())
}

/// Siamese features (`G × feature_dim`, row-major) of goal frames (`G×R×R`), each stacked four
/// times as training stacks goals.
pub fn embed_goals(
    model: &HausrModel,
    precision: Precision,
    goal_frames: &[u8],
) -> Result<Vec<f32>, String> {
    let r = model.resolution;
    let count = goal_frames.len() as i64 / (r * r);
    let mut goals = Tensor::from_slice(goal_frames)
        .f_view([count, 1, r, r])
        .map_err(tch_error)?;
    let padded = batch_bucket(count as usize) as i64;
    if padded > count {
        goals = Tensor::cat(
            &[
                goals,
                Tensor::zeros([padded - count, 1, r, r], (Kind::Uint8, Device::Cpu)),
            ],
            0,
        );
    }
    let goals = frames_to_float(&channels_last(
        &goals
            .to_device(model.device())
            .expand([-1, STACK, -1, -1], false),
    ))
    .to_kind(precision.kind());
    host_f32(&model.ac.embed(&goals).narrow(0, 0, count))
}

/// Siamese features (`G × feature_dim`) of goals given as their encoder features (`[1280]`
/// each), each stacked four times as training stacks goals.
fn embed_encoded_goals(
    model: &HausrModel,
    precision: Precision,
    goals: &[Tensor],
) -> Result<Vec<f32>, String> {
    let count = goals.len() as i64;
    let padded = batch_bucket(goals.len()) as i64;
    let mut rows: Vec<Tensor> = goals.iter().map(Tensor::shallow_clone).collect();
    rows.resize_with(padded as usize, || {
        Tensor::zeros([ENCODER_FEATURES], (Kind::Float, Device::Cpu))
    });
    let goals = Tensor::f_stack(&rows, 0)
        .map_err(tch_error)?
        .unsqueeze(1)
        .expand([-1, STACK, -1], false)
        .to_device(model.device())
        .to_kind(precision.kind());
    host_f32(&model.ac.embed(&goals).narrow(0, 0, count))
}

/// Runs the policy and the goal embedding once at every batch size [`batch_bucket`] gives up to
/// `max_batch`, so no request pays for building kernels.
pub fn warm_up(model: &HausrModel, precision: Precision, max_batch: usize) -> Result<(), String> {
    let r = model.resolution as usize;
    let features = model.ac.embedding_width() as usize;
    let frames = ModelFrames::prepare(&vec![0u8; STACK as usize * r * r], r as u32, precision);
    let mut size = 1;
    while size <= batch_bucket(max_batch) {
        let size_now = batch_bucket(size);
        policy(
            model,
            &vec![&frames; size_now],
            &vec![0.0; size_now * features],
        )?;
        embed_goals(model, precision, &vec![0u8; size_now * r * r])?;
        size = size_now + 1;
    }
    Ok(())
}

/// [`warm_up`] for a model behind the pretrained encoder: the encoder at each of its sizes,
/// then the policy and the goal embedding on features at every batch size.
fn warm_up_encoded(
    model: &HausrModel,
    encoded: &EncodedFrames,
    precision: Precision,
    max_batch: usize,
) -> Result<(), String> {
    encoded.warm_up()?;
    let features = model.ac.embedding_width() as usize;
    let mut size = 1;
    while size <= batch_bucket(max_batch) {
        let size_now = batch_bucket(size);
        let states = Tensor::zeros(
            [size_now as i64, STACK, ENCODER_FEATURES],
            (Kind::Float, Device::Cpu),
        );
        policy_of_features(
            model,
            precision,
            states,
            &vec![0.0; size_now * features],
            &[],
        )?;
        let goals: Vec<Tensor> = (0..size_now)
            .map(|_| Tensor::zeros([ENCODER_FEATURES], (Kind::Float, Device::Cpu)))
            .collect();
        embed_encoded_goals(model, precision, &goals)?;
        size = size_now + 1;
    }
    Ok(())
}

/// The policy over a batch: one request's prepared frames per row, `goal_features`
/// `B×feature_dim`; returns π (`B×4`, row-major) and V (`B`). This is the whole per-batch work of
/// the inference thread, so `hausr bench act` times exactly it as the raw forward.
pub fn policy(
    model: &HausrModel,
    frames: &[&ModelFrames],
    goal_features: &[f32],
) -> Result<(Vec<f32>, Vec<f32>), String> {
    policy_routed(model, frames, goal_features, &[])
}

/// [`policy`] with each row through its own branch of the actor-critic: `routes` holds one
/// per row, or none (every row through branch 0). Padding rows go through branch 0.
pub fn policy_routed(
    model: &HausrModel,
    frames: &[&ModelFrames],
    goal_features: &[f32],
    routes: &[i64],
) -> Result<(Vec<f32>, Vec<f32>), String> {
    let r = model.resolution;
    let b = frames.len() as i64;
    let precision = frames
        .first()
        .map(|f| f.precision())
        .ok_or("an empty batch reached the model")?;
    if frames
        .iter()
        .any(|f| f.len() as i64 != STACK * r * r || f.precision() != precision)
    {
        return Err("a batch reached the model with inputs of the wrong size".into());
    }
    let mut rows: Vec<&Tensor> = frames.iter().map(|f| f.tensor()).collect();
    let padded = batch_bucket(frames.len()) as i64;
    rows.resize(padded as usize, rows[rows.len() - 1]);
    // NCHW sizes over NHWC storage: channels-last, as `nets::channels_last` makes it.
    let states = Tensor::f_stack(&rows, 0)
        .map_err(tch_error)?
        .permute([0, 3, 1, 2])
        .to_device(model.device());
    heads(
        model,
        precision,
        &model.ac.embed(&states),
        b,
        goal_features,
        routes,
    )
}

/// The policy over a batch of states given as encoder features `[B, 4, 1280]` (f32).
fn policy_of_features(
    model: &HausrModel,
    precision: Precision,
    states: Tensor,
    goal_features: &[f32],
    routes: &[i64],
) -> Result<(Vec<f32>, Vec<f32>), String> {
    let b = states.size()[0];
    let padded = batch_bucket(b as usize) as i64;
    let states = if padded > b {
        Tensor::cat(
            &[
                states,
                Tensor::zeros(
                    [padded - b, STACK, ENCODER_FEATURES],
                    (Kind::Float, Device::Cpu),
                ),
            ],
            0,
        )
    } else {
        states
    };
    let states = states.to_device(model.device()).to_kind(precision.kind());
    heads(
        model,
        precision,
        &model.ac.embed(&states),
        b,
        goal_features,
        routes,
    )
}

/// π and V of `b` requests from their states' siamese features (padded to a batch size) and
/// their goals' (`b × feature_dim`), each row through the branch `routes` names.
fn heads(
    model: &HausrModel,
    precision: Precision,
    state_features: &Tensor,
    b: i64,
    goal_features: &[f32],
    routes: &[i64],
) -> Result<(Vec<f32>, Vec<f32>), String> {
    let device = model.device();
    let features = model.ac.embedding_width();
    let padded = state_features.size()[0];
    if goal_features.len() as i64 != b * features {
        return Err("a batch reached the model with inputs of the wrong size".into());
    }
    if !routes.is_empty() && routes.len() as i64 != b {
        return Err("a batch reached the model with a route count unlike its rows".into());
    }
    let max_route = model.ac.room_count() as i64;
    if let Some(bad) = routes.iter().find(|&&r| r < 0 || r > max_route) {
        return Err(format!(
            "a request asked for branch {bad}; the model has branches 0..={max_route}"
        ));
    }
    let mut goal_features = Tensor::from_slice(goal_features)
        .f_view([b, features])
        .map_err(tch_error)?;
    if padded > b {
        goal_features = Tensor::cat(
            &[
                goal_features,
                Tensor::zeros([padded - b, features], (Kind::Float, Device::Cpu)),
            ],
            0,
        );
    }
    let goal_features = goal_features.to_device(device).to_kind(precision.kind());
    // One route for all rows when they agree (one branch's matmul), else one per row.
    let route: Vec<i64> = match routes.first() {
        None => Vec::new(),
        Some(&first) if routes.iter().all(|&r| r == first) => vec![first],
        Some(_) => {
            let mut route = routes.to_vec();
            route.resize(padded as usize, 0);
            route
        }
    };
    let (logits, value) = model
        .ac
        .policy_value(state_features, &goal_features, &route);
    let (logits, value) = (logits.narrow(0, 0, b), value.narrow(0, 0, b));
    let probabilities = host_f32(&logits.f_softmax(-1, Kind::Float).map_err(tch_error)?)?;
    let values = host_f32(&value)?;
    if probabilities.len() as i64 != b * ACTIONS || values.len() as i64 != b {
        return Err("the model's output has an unexpected shape".into());
    }
    Ok((probabilities, values))
}

/// A tensor's values on the host, flattened.
fn host_f32(tensor: &Tensor) -> Result<Vec<f32>, String> {
    let flat = tensor
        .f_to_device(Device::Cpu)
        .and_then(|t| t.f_to_kind(Kind::Float))
        .and_then(|t| t.f_contiguous())
        .and_then(|t| t.f_view([-1]))
        .map_err(tch_error)?;
    Vec::<f32>::try_from(&flat).map_err(tch_error)
}

fn tch_error(e: tch::TchError) -> String {
    format!("libtorch: {e}")
}

fn panic_text(panic: &Box<dyn std::any::Any + Send>) -> String {
    panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(no message)".into())
}
