//! Serving trained policies (`POST /act`): [`InferenceService`] loads a checkpoint the first
//! time a request names it, into one owning inference thread per model ([`batcher`]) fed by a
//! bounded queue, and caches each model's goal embeddings.
//!
//! The request path stays cheap and never blocks: a loaded model is found in memory, the goal's
//! siamese features come from the cache (keyed by goal id, goal state or the goal image's
//! bytes), and a full queue is refused at once ([`InferError::Busy`], `503` with
//! `Retry-After`) instead of queueing latency without bound. Everything the model sees is
//! checked here first, so a bad request can never reach libtorch.
//!
//! [`act`] resolves and answers a `/act` request: the checkpoint, its branch for the room, the
//! goal, the frames and the episode.

pub mod act;
mod batch_size;
mod batcher;
pub mod decode_pool;
mod encoded;
pub mod episodes;
pub mod goal_check;
pub mod planner;
mod precision;

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::{oneshot, OnceCell};

pub use batch_size::batch_bucket;
pub use batcher::{embed_goals, policy, policy_routed, warm_up, BatchStats, Output};
use batcher::{Job, JobGoal, RequestFrames, ThreadConfig};
use decode_pool::{DecodeFailed, DecodePool};
use lru::LruCache;
pub use precision::{cpu_has_bf16, ModelFrames, Precision, PrecisionChoice};

use crate::domain::ArrivalCalibration;
use crate::domain::DeviceChoice;
use crate::domain::NORMALISED_PREPROCESSING;
use crate::domain::{CheckpointMeta, JobKind};
use crate::domain::{FrameFormat, MIN_RESOLUTION};
use crate::env::arrival::frame_distance;
use crate::env::normalise;
use crate::nets::STACK;
use crate::scene_cache::SceneCache;
use crate::store::{Id, Store, StoreError};
use crate::train::checkpoint::Checkpoint;

/// How `/act` serves models.
#[derive(Debug, Clone)]
pub struct InferenceSettings {
    /// Requests waiting per model before `/act` answers `503`.
    pub queue_capacity: usize,
    /// Most requests in one forward.
    pub max_batch: usize,
    /// libtorch intra-op threads of each inference thread (`None`: libtorch's default, one per
    /// core). One by default: the cores are shared with training workers, and an OpenMP team
    /// as wide as the machine stalls at every barrier when another process holds a core
    /// (measured in docs/serving.md). See [`batcher`] on why this is per thread.
    pub threads: Option<usize>,
    pub device: DeviceChoice,
    /// Models kept loaded (least recently used is dropped first).
    pub max_models: usize,
    /// Goal embeddings cached per model.
    pub goal_cache: usize,
    /// Preprocessed frames cached, keyed by the image as sent: a robot sends its last four
    /// views at every step, three of which it sent the step before, so each step decodes one.
    pub frame_cache: usize,
    /// Numeric precision of the served forward (resolved per model's device at load).
    pub precision: PrecisionChoice,
    /// How long "the newest checkpoint of scene S" is remembered before asking the database
    /// again: a robot calling 100 times a second should not cost 100 queries a second.
    pub newest_ttl: Duration,
    /// Threads decoding `/act`'s images (`None`: one per core). They share the cores with the
    /// inference thread and the HTTP workers, but each request's frames decode side by side,
    /// and a flood of new frames queues for them instead of starting a thread per frame.
    pub decode_threads: Option<usize>,
    /// `/act` episodes kept (the least recently used is dropped beyond), and how long one
    /// lives without a step.
    pub episodes: usize,
    pub episode_idle: Duration,
}

impl InferenceSettings {
    /// Cores one busy inference thread keeps to itself: its libtorch threads when it computes
    /// on the CPU (all of them for libtorch's default), none when a GPU does the work.
    pub fn cpu_cores_busy(&self, cores: usize) -> usize {
        match self.device.resolve() {
            Ok(tch::Device::Cpu) => self.threads.unwrap_or(cores).min(cores),
            _ => 0,
        }
    }

    /// Decoding threads: [`InferenceSettings::decode_threads`] resolved on `cores`.
    pub fn decoders(&self, cores: usize) -> usize {
        self.decode_threads
            .filter(|&n| n > 0)
            .unwrap_or(cores)
            .max(1)
    }
}

impl Default for InferenceSettings {
    fn default() -> Self {
        InferenceSettings {
            queue_capacity: 256,
            max_batch: 64,
            threads: Some(1),
            device: DeviceChoice::Auto,
            max_models: 4,
            goal_cache: 1024,
            frame_cache: 2048,
            precision: PrecisionChoice::Auto,
            newest_ttl: Duration::from_secs(1),
            decode_threads: None,
            episodes: 4096,
            episode_idle: Duration::from_secs(300),
        }
    }
}

/// Why a policy query failed; the API maps these onto HTTP statuses.
#[derive(Debug, thiserror::Error)]
pub enum InferError {
    /// A checkpoint, scene or goal the request names does not exist.
    #[error("{0}")]
    Unknown(String),
    /// The request cannot be served as asked (wrong sizes, a goal of another scene, a
    /// checkpoint without a policy).
    #[error("{0}")]
    Invalid(String),
    /// The model's queue is full.
    #[error("{detail}")]
    Busy { detail: String, retry_after: u64 },
    #[error("{0}")]
    Internal(String),
}

impl From<StoreError> for InferError {
    fn from(error: StoreError) -> InferError {
        match error {
            StoreError::NotFound { .. } => InferError::Unknown(error.to_string()),
            other => InferError::Internal(other.to_string()),
        }
    }
}

/// How a goal is named, as the cache key of its embedding. Image goals are keyed by the
/// image's exact bytes (as sent, base64), so equal keys are equal images: no hash collision can
/// hand one goal's features to another.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum GoalKey {
    Id(Id),
    /// A state of a scene (the request's, else the checkpoint's).
    State(Id, u32),
    Image(Arc<str>),
}

/// A goal as the model needs it: cached features (with the frame they came from, which the
/// arrival signal compares the robot's view with), or its preprocessed frame (`R×R`) to embed
/// (the features are then cached under `key`).
pub enum Goal {
    Cached(CachedGoal),
    Frame { key: GoalKey, frame: Vec<u8> },
}

/// A goal's siamese features and its preprocessed frame.
#[derive(Clone)]
pub struct CachedGoal {
    pub features: Arc<[f32]>,
    pub frame: Arc<[u8]>,
}

/// Whether the robot is at its goal, by the checkpoint's [`ArrivalCalibration`].
#[derive(Debug, Clone, Copy)]
pub struct Arrival {
    /// Mean absolute difference (0–255) of the newest frame and the goal's.
    pub distance: f64,
    pub probability: f64,
    pub arrived: bool,
}

/// A model's answer: the policy's output and the arrival signal.
pub struct Answer {
    pub output: Output,
    pub arrival: Arrival,
}

/// A model on its inference thread.
pub struct LoadedModel {
    pub id: Id,
    pub meta: CheckpointMeta,
    /// The scene of the checkpoint's row (`None` once that scene is deleted).
    pub scene: Option<Id>,
    /// What this model's forward runs in.
    pub precision: Precision,
    queue: SyncSender<Job>,
    depth: Arc<AtomicUsize>,
    capacity: usize,
    goals: Mutex<LruCache<GoalKey, CachedGoal>>,
    stats: Arc<BatchStats>,
    refused: AtomicU64,
    /// The checkpoint's arrival calibration, or the fallback for checkpoints without one.
    pub arrival: ArrivalCalibration,
    /// Keys of colour frames' bytes, under which the inference thread keeps their encoder
    /// features (models behind the pretrained encoder).
    frame_keys: encoded::FrameKeys,
}

impl LoadedModel {
    pub fn resolution(&self) -> u32 {
        self.meta.resolution
    }

    /// What one of the model's frames is: grey, or colour for the pretrained encoder.
    pub fn format(&self) -> FrameFormat {
        FrameFormat::of(self.meta.resolution, self.meta.provenance.preprocessing)
    }

    /// Bytes of one preprocessed frame.
    pub fn frame_len(&self) -> usize {
        self.format().bytes()
    }

    /// Requests waiting for the model now.
    pub fn queue_depth(&self) -> usize {
        self.depth.load(Ordering::Relaxed)
    }

    pub fn cached_goal(&self, key: &GoalKey) -> Option<CachedGoal> {
        self.goals
            .lock()
            .expect("goal cache lock")
            .get(key)
            .cloned()
    }

    /// The arrival signal of a newest frame against a goal frame.
    pub fn arrival_of(&self, newest: &[u8], goal: &[u8]) -> Arrival {
        let distance = frame_distance(newest, goal);
        Arrival {
            distance,
            probability: self.arrival.probability(distance),
            arrived: self.arrival.arrived(distance),
        }
    }

    /// A request's four frames as the inference thread takes them: grey ones converted for the
    /// forward here, on the request's thread; colour ones keyed for the encoder's features.
    fn prepare(&self, frames: Vec<u8>) -> RequestFrames {
        if self.format().colour {
            RequestFrames::Colour(encoded::ColourFrames::new(
                frames,
                self.frame_len(),
                &self.frame_keys,
            ))
        } else {
            RequestFrames::Grey(ModelFrames::prepare(
                &frames,
                self.meta.resolution,
                self.precision,
            ))
        }
    }

    /// Queues one request and waits for its answer: `frames` is four preprocessed frames,
    /// oldest first (`4×R×R`), acted on through branch `route` ([`crate::domain::RoomRoute`]).
    pub async fn act(&self, frames: Vec<u8>, goal: Goal, route: i64) -> Result<Answer, InferError> {
        let frame_len = self.frame_len();
        if frames.len() != STACK as usize * frame_len {
            return Err(InferError::Invalid(format!(
                "expected {STACK} frames of {}, got {} bytes",
                self.format().describe(),
                frames.len(),
            )));
        }
        // A version-3 model takes each frame normalised; robots send version 2's frames.
        let normalised = self.meta.provenance.preprocessing == NORMALISED_PREPROCESSING;
        let frames = if normalised {
            frames.chunks_exact(frame_len).flat_map(normalise).collect()
        } else {
            frames
        };
        let newest = &frames[(STACK as usize - 1) * frame_len..];
        let (job_goal, key, arrival) = match goal {
            Goal::Cached(cached) => {
                if cached.features.len() as i64
                    != self.meta.net.embedding_width(self.meta.resolution, STACK)
                {
                    return Err(InferError::Internal(
                        "cached goal features of the wrong width".into(),
                    ));
                }
                let arrival = self.arrival_of(newest, &cached.frame);
                (JobGoal::Features(cached.features), None, arrival)
            }
            Goal::Frame { key, frame } => {
                if frame.len() != frame_len {
                    return Err(InferError::Invalid(format!(
                        "the goal frame has {} bytes; the model takes {frame_len}",
                        frame.len()
                    )));
                }
                let frame = if normalised { normalise(&frame) } else { frame };
                let arrival = self.arrival_of(newest, &frame);
                let kept: Arc<[u8]> = frame.as_slice().into();
                (JobGoal::Frame(frame), Some((key, kept)), arrival)
            }
        };
        let (reply, answer) = oneshot::channel();
        self.depth.fetch_add(1, Ordering::Relaxed);
        let job = Job {
            frames: self.prepare(frames),
            goal: job_goal,
            route,
            reply,
        };
        match self.queue.try_send(job) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.depth.fetch_sub(1, Ordering::Relaxed);
                self.refused.fetch_add(1, Ordering::Relaxed);
                return Err(InferError::Busy {
                    detail: format!(
                        "checkpoint {} has {} requests waiting, its queue's limit; retry shortly",
                        self.id, self.capacity
                    ),
                    retry_after: 1,
                });
            }
            Err(TrySendError::Disconnected(_)) => {
                self.depth.fetch_sub(1, Ordering::Relaxed);
                return Err(InferError::Internal(format!(
                    "the inference thread of checkpoint {} has stopped",
                    self.id
                )));
            }
        }
        let output = answer
            .await
            .map_err(|_| {
                InferError::Internal(format!(
                    "the inference thread of checkpoint {} dropped a request",
                    self.id
                ))
            })?
            .map_err(InferError::Internal)?;
        if let (Some((key, frame)), Some(features)) = (key, &output.goal_features) {
            self.goals.lock().expect("goal cache lock").put(
                key,
                CachedGoal {
                    features: features.clone(),
                    frame,
                },
            );
        }
        Ok(Answer { output, arrival })
    }
}

/// Names a preprocessed frame in the [`FrameCache`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameKey {
    format: FrameFormat,
    len: usize,
    hash: u64,
}

/// Preprocessed frames by the image text that produced them. Keys are a SipHash of the text
/// under a key drawn at start-up, so no client can aim a collision at another's frames, and an
/// accidental one among a few thousand entries has odds near 2⁻⁵³; storing the texts
/// themselves instead would cost ~35 kB per entry.
pub struct FrameCache {
    hasher: std::collections::hash_map::RandomState,
    entries: Mutex<LruCache<FrameKey, Arc<[u8]>>>,
}

impl FrameCache {
    pub fn new(capacity: usize) -> FrameCache {
        FrameCache {
            hasher: Default::default(),
            entries: Mutex::new(bounded(capacity)),
        }
    }

    pub fn key(&self, format: FrameFormat, text: &str) -> FrameKey {
        use std::hash::BuildHasher;
        FrameKey {
            format,
            len: text.len(),
            hash: self.hasher.hash_one(text),
        }
    }

    pub fn get(&self, key: &FrameKey) -> Option<Arc<[u8]>> {
        self.entries
            .lock()
            .expect("frame cache lock")
            .get(key)
            .cloned()
    }

    pub fn insert(&self, key: FrameKey, frame: Arc<[u8]>) {
        self.entries
            .lock()
            .expect("frame cache lock")
            .put(key, frame);
    }
}

/// A least-recently-used map of at most `capacity` entries (at least one).
pub(crate) fn bounded<K: std::hash::Hash + Eq, V>(capacity: usize) -> LruCache<K, V> {
    LruCache::new(std::num::NonZeroUsize::new(capacity).unwrap_or(std::num::NonZeroUsize::MIN))
}

type Slot = Arc<OnceCell<Arc<LoadedModel>>>;

/// Every loaded model, and how to load more.
pub struct InferenceService {
    store: Store,
    scenes: SceneCache,
    settings: InferenceSettings,
    models: Mutex<LruCache<Id, Slot>>,
    newest: Mutex<std::collections::HashMap<Id, (Id, Instant)>>,
    frames: FrameCache,
    decoders: DecodePool,
    aliases: Mutex<std::collections::HashMap<String, (Id, Instant)>>,
    episodes: episodes::Episodes,
    goal_checks: goal_check::GoalChecks,
    planners: planner::Planners,
}

/// What serves a checkpoint: a network on its inference thread, or a planner's map.
pub enum Served {
    Model(Arc<LoadedModel>),
    Planner(Arc<planner::LoadedPlanner>),
}

impl InferenceService {
    pub fn new(
        store: Store,
        scenes: SceneCache,
        settings: InferenceSettings,
    ) -> std::io::Result<InferenceService> {
        Ok(InferenceService {
            models: Mutex::new(bounded(settings.max_models)),
            newest: Mutex::new(Default::default()),
            frames: FrameCache::new(settings.frame_cache),
            aliases: Mutex::new(Default::default()),
            episodes: episodes::Episodes::new(settings.episodes, settings.episode_idle),
            goal_checks: Mutex::new(bounded(settings.goal_cache)),
            planners: planner::Planners::new(settings.max_models),
            decoders: DecodePool::new(settings.decoders(crate::device::available_cores()))?,
            store,
            scenes,
            settings,
        })
    }

    pub fn settings(&self) -> &InferenceSettings {
        &self.settings
    }

    pub fn scenes(&self) -> &SceneCache {
        &self.scenes
    }

    pub fn store(&self) -> &Store {
        &self.store
    }

    pub fn frames(&self) -> &FrameCache {
        &self.frames
    }

    pub fn episodes(&self) -> &episodes::Episodes {
        &self.episodes
    }

    /// The checkpoint alias `name` points at, remembered for [`InferenceSettings::newest_ttl`]
    /// (a robot acting 100 times a second through an alias costs no query per step; a moved
    /// alias is seen within that time by every replica, at once by this one).
    pub async fn resolve_alias(&self, name: &str) -> Result<Id, InferError> {
        if let Some((id, at)) = self.aliases.lock().expect("aliases lock").get(name) {
            if at.elapsed() < self.settings.newest_ttl {
                return Ok(*id);
            }
        }
        let alias = self.store.alias(name).await.map_err(|e| match e {
            StoreError::NotFound { .. } => InferError::Unknown(format!(
                "\"checkpoint\": '{name}' is not an id (a UUID), and no alias has that name (PUT /aliases/{name} makes one)"
            )),
            other => other.into(),
        })?;
        self.aliases
            .lock()
            .expect("aliases lock")
            .insert(name.to_owned(), (alias.checkpoint, Instant::now()));
        Ok(alias.checkpoint)
    }

    /// Drops what this process remembers of alias `name` (it was moved or deleted here).
    pub fn forget_alias(&self, name: &str) {
        self.aliases.lock().expect("aliases lock").remove(name);
    }

    /// Runs `decode` on one of the [`InferenceSettings::decoders`] decoding threads.
    pub async fn decode<T: Send + 'static>(
        &self,
        decode: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, DecodeFailed> {
        self.decoders.run(decode).await
    }

    /// What serves checkpoint `id`: its planner's map, or its model ([`InferenceService::model`]).
    pub async fn served(&self, id: Id) -> Result<Served, InferError> {
        if let Some(planner) = self.planners.get(id) {
            return Ok(Served::Planner(planner));
        }
        let loaded = self
            .models
            .lock()
            .expect("models lock")
            .get(&id)
            .and_then(|slot| slot.get().cloned());
        if let Some(model) = loaded {
            return Ok(Served::Model(model));
        }
        let record = self.store.checkpoint(id).await.map_err(|e| match e {
            StoreError::NotFound { .. } => {
                InferError::Unknown(format!("checkpoint {id} does not exist"))
            }
            other => other.into(),
        })?;
        if record.method == Some(crate::domain::Method::Planner) {
            let planner = self
                .planners
                .load(id, record.scene, &self.store, &self.scenes)
                .await?;
            return Ok(Served::Planner(planner));
        }
        self.model(id).await.map(Served::Model)
    }

    /// The model of checkpoint `id`, loading it onto a new inference thread on first use.
    /// Concurrent first requests share one load.
    pub async fn model(&self, id: Id) -> Result<Arc<LoadedModel>, InferError> {
        let slot = {
            let mut models = self.models.lock().expect("models lock");
            models.get_or_insert(id, Slot::default).clone()
        };
        if let Some(model) = slot.get() {
            return Ok(model.clone());
        }
        let loaded = slot.get_or_try_init(|| self.load(id)).await;
        match loaded {
            Ok(model) => Ok(model.clone()),
            Err(e) => {
                // A failed load is not remembered: the next request tries again.
                let mut models = self.models.lock().expect("models lock");
                if models.get(&id).is_some_and(|s| Arc::ptr_eq(s, &slot)) {
                    models.pop(&id);
                }
                Err(e)
            }
        }
    }

    /// The newest checkpoint holding a policy for `scene` (finished ones first), remembered for
    /// [`InferenceSettings::newest_ttl`].
    pub async fn newest_for_scene(&self, scene: Id) -> Result<Id, InferError> {
        if let Some((id, at)) = self.newest.lock().expect("newest lock").get(&scene) {
            if at.elapsed() < self.settings.newest_ttl {
                return Ok(*id);
            }
        }
        self.store.scene(scene).await.map_err(|e| match e {
            StoreError::NotFound { .. } => {
                InferError::Unknown(format!("scene {scene} does not exist"))
            }
            other => other.into(),
        })?;
        let record = self
            .store
            .newest_policy_checkpoint(scene)
            .await?
            .ok_or_else(|| {
                InferError::Invalid(format!(
                    "scene {scene} has no trained checkpoint yet (queue a train job first)"
                ))
            })?;
        self.newest
            .lock()
            .expect("newest lock")
            .insert(scene, (record.id, Instant::now()));
        Ok(record.id)
    }

    async fn load(&self, id: Id) -> Result<Arc<LoadedModel>, InferError> {
        let record = self.store.checkpoint(id).await.map_err(|e| match e {
            StoreError::NotFound { .. } => {
                InferError::Unknown(format!("checkpoint {id} does not exist"))
            }
            other => other.into(),
        })?;
        let checkpoint = open_checkpoint(&self.store, id, Ok).await?;
        let meta = checkpoint.meta.clone();
        if checkpoint.is_planner() {
            return Err(InferError::Internal(format!(
                "checkpoint {id} is a planner: it has no model (InferenceService::served serves it)"
            )));
        }
        if meta.net.encoder.is_pretrained() {
            crate::nets::encoder::locate().map_err(|missing| {
                InferError::Invalid(format!(
                    "checkpoint {id} sees frames through the pretrained encoder '{}' (net.encoder), which this server lacks: {missing}",
                    meta.net.encoder.name()
                ))
            })?;
        }
        if let Some(why) = meta.provenance.unservable() {
            return Err(InferError::Invalid(format!(
                "checkpoint {id} cannot be served here: {why}"
            )));
        }
        if meta.kind == JobKind::Pretrain {
            return Err(InferError::Invalid(format!(
                "checkpoint {id} is a pretrain checkpoint: it holds no trained policy (use a train, baseline or finetune checkpoint)"
            )));
        }
        // The constructors assert on these; a hand-edited meta.json must not panic the server.
        meta.net.validate().map_err(|e| {
            InferError::Internal(format!(
                "checkpoint {id} has an invalid network config: {e}"
            ))
        })?;
        if meta.resolution < MIN_RESOLUTION {
            return Err(InferError::Internal(format!(
                "checkpoint {id} has resolution {} (below the smallest the network takes, {MIN_RESOLUTION})",
                meta.resolution
            )));
        }
        let device = self
            .settings
            .device
            .resolve()
            .map_err(|e| InferError::Internal(format!("{e:#}")))?;
        let precision = self.settings.precision.resolve(device);
        let (queue, jobs) = sync_channel(self.settings.queue_capacity.max(1));
        let depth = Arc::new(AtomicUsize::new(0));
        let stats = Arc::new(BatchStats::default());
        let ready = batcher::spawn(
            ThreadConfig {
                meta: meta.clone(),
                weights: checkpoint.weights_path(),
                device,
                threads: self.settings.threads,
                precision,
                max_batch: self.settings.max_batch,
                name: format!("act-{}", &id.to_string()[..8]),
                encoded_frames: self.settings.frame_cache,
            },
            jobs,
            depth.clone(),
            stats.clone(),
        )
        .map_err(InferError::Internal)?;
        ready
            .await
            .map_err(|_| {
                InferError::Internal(format!(
                    "the inference thread of checkpoint {id} ended while loading"
                ))
            })?
            .map_err(|e| InferError::Internal(format!("loading checkpoint {id}: {e}")))?;
        let meta_arrival = meta
            .arrival
            .clone()
            .unwrap_or_else(ArrivalCalibration::fallback);
        tracing::info!(checkpoint = %id, resolution = meta.resolution, ?device, precision = precision.name(), "loaded a model for /act");
        Ok(Arc::new(LoadedModel {
            id,
            scene: record.scene,
            precision,
            capacity: self.settings.queue_capacity.max(1),
            goals: Mutex::new(bounded(self.settings.goal_cache)),
            meta,
            queue,
            depth,
            stats,
            refused: AtomicU64::new(0),
            arrival: meta_arrival,
            frame_keys: Default::default(),
        }))
    }

    /// Loaded models (those still loading are left out).
    pub fn loaded(&self) -> Vec<Arc<LoadedModel>> {
        let models = self.models.lock().expect("models lock");
        models
            .iter()
            .filter_map(|(_, slot)| slot.get().cloned())
            .collect()
    }

    /// `/act`'s figures in the Prometheus text format, per loaded model.
    pub fn write_metrics(&self, out: &mut String) {
        let models = self.loaded();
        let gauge = |out: &mut String,
                     name: &str,
                     kind: &str,
                     help: &str,
                     value: &dyn Fn(&LoadedModel) -> f64| {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
            for model in &models {
                let _ = writeln!(
                    out,
                    "{name}{{checkpoint=\"{}\"}} {}",
                    model.id,
                    value(model)
                );
            }
        };
        let _ = writeln!(
            out,
            "# HELP hausr_act_models_loaded Models loaded for /act.\n# TYPE hausr_act_models_loaded gauge\nhausr_act_models_loaded {}",
            models.len()
        );
        let _ = writeln!(
            out,
            "# HELP hausr_act_model_info A loaded model and the precision its forward runs in.\n# TYPE hausr_act_model_info gauge"
        );
        for model in &models {
            let _ = writeln!(
                out,
                "hausr_act_model_info{{checkpoint=\"{}\",precision=\"{}\",resolution=\"{}\"}} 1",
                model.id,
                model.precision.name(),
                model.meta.resolution
            );
        }
        gauge(
            out,
            "hausr_act_queue_depth",
            "gauge",
            "/act requests waiting for the model.",
            &|m| m.queue_depth() as f64,
        );
        gauge(
            out,
            "hausr_act_batches_total",
            "counter",
            "Forward passes run for /act.",
            &|m| m.stats.batches.load(Ordering::Relaxed) as f64,
        );
        gauge(
            out,
            "hausr_act_batched_requests_total",
            "counter",
            "/act requests answered by a forward pass.",
            &|m| m.stats.requests.load(Ordering::Relaxed) as f64,
        );
        gauge(
            out,
            "hausr_act_goal_embeddings_total",
            "counter",
            "Goals embedded (goal cache misses).",
            &|m| m.stats.goal_embeddings.load(Ordering::Relaxed) as f64,
        );
        gauge(
            out,
            "hausr_act_refused_total",
            "counter",
            "/act requests refused with 503 because the queue was full.",
            &|m| m.refused.load(Ordering::Relaxed) as f64,
        );
        gauge(
            out,
            "hausr_act_failed_batches_total",
            "counter",
            "Forward passes that failed.",
            &|m| m.stats.failures.load(Ordering::Relaxed) as f64,
        );
    }
}

/// Opens registered checkpoint `id` on a blocking thread and reads from it what `read` takes;
/// a checkpoint that does not open is an internal error naming it.
async fn open_checkpoint<T: Send + 'static>(
    store: &Store,
    id: Id,
    read: impl FnOnce(Checkpoint) -> anyhow::Result<T> + Send + 'static,
) -> Result<T, InferError> {
    let dir = store.checkpoint_path(id).await?;
    tokio::task::spawn_blocking(move || read(Checkpoint::open(&dir)?))
        .await
        .map_err(|e| InferError::Internal(format!("opening checkpoint {id} panicked: {e}")))?
        .map_err(|e| {
            InferError::Internal(format!(
                "checkpoint {id} is registered but unreadable: {e:#}"
            ))
        })
}
