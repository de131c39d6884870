//! Turning a job request (the body of `POST /jobs`) into a job to queue. Everything that can be
//! known before the job runs is checked here, each failure naming its reason, so a job that
//! gets queued fails only for reasons no one could have foreseen.

use serde::Deserialize;
use serde_json::{Map, Value};

use crate::spec::{DeviceChoice, JobConfig, JobKind, Preset};
use crate::store::jobs::NewJob;
use crate::store::{Id, Store, StoreError};
use crate::train::Checkpoint;

/// A job as asked for. `goals` items are state numbers or goal ids of the scene; `config` keys
/// are the CLI's flags.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobRequest {
    pub kind: String,
    #[serde(default)]
    pub scene: Option<String>,
    #[serde(default)]
    pub goals: Option<Vec<Value>>,
    #[serde(default)]
    pub checkpoint: Option<String>,
    #[serde(default)]
    pub config: Option<Value>,
}

#[derive(Debug, thiserror::Error)]
pub enum SubmitError {
    /// The request cannot become a job; the message says why.
    #[error("{0}")]
    Invalid(String),
    #[error(transparent)]
    Store(#[from] StoreError),
}

fn invalid<T>(reason: impl Into<String>) -> Result<T, SubmitError> {
    Err(SubmitError::Invalid(reason.into()))
}

/// Most libtorch threads a job may ask for.
pub const MAX_JOB_THREADS: usize = 1024;

/// Server-wide choices applied to jobs that leave them unset.
#[derive(Debug, Clone, Default)]
pub struct SubmitDefaults {
    /// libtorch threads per job (`config.run.threads`), over the preset's.
    pub job_threads: Option<usize>,
    /// The preset of jobs that name none and start from no checkpoint that names one
    /// (`None`: the one that fits the job's device).
    pub preset: Option<Preset>,
    /// Whether `device: auto` finds a GPU here.
    pub cuda_available: bool,
}

impl SubmitDefaults {
    /// The preset a job with these overrides gets when it names none: the server's, else the
    /// one for the device it asks for (its `device` key, else this machine's).
    pub fn preset_for(&self, overrides: &Map<String, Value>) -> Preset {
        let device = overrides
            .get("device")
            .and_then(Value::as_str)
            .and_then(|d| d.parse::<DeviceChoice>().ok())
            .unwrap_or_default();
        self.preset
            .unwrap_or_else(|| Preset::for_device(device, self.cuda_available))
    }
}

/// Checks a request against the store and resolves it into a job.
pub async fn prepare(
    request: JobRequest,
    store: &Store,
    defaults: &SubmitDefaults,
) -> Result<NewJob, SubmitError> {
    let Some(kind) = JobKind::parse(&request.kind) else {
        let known: Vec<_> = JobKind::ALL.iter().map(|k| k.name()).collect();
        return invalid(format!(
            "unknown job kind '{}'; expected one of {}",
            request.kind,
            known.join(", ")
        ));
    };
    let checkpoint = match &request.checkpoint {
        Some(text) => Some(checkpoint_for(kind, text, store).await?),
        None if kind.needs_checkpoint() => {
            return invalid(format!("a {} job needs a checkpoint", kind.name()));
        }
        None => None,
    };
    let scene_id = match (&request.scene, &checkpoint) {
        (Some(text), _) => parse_id("scene", text)?,
        (None, Some((record, _))) => match record.scene {
            Some(scene) => scene,
            None => return invalid("scene is required: the checkpoint's scene has been deleted"),
        },
        (None, None) => return invalid("scene is required"),
    };
    let scene = match store.scene(scene_id).await {
        Ok(scene) => scene,
        Err(StoreError::NotFound { .. }) => {
            return invalid(format!("scene {scene_id} does not exist"))
        }
        Err(e) => return Err(e.into()),
    };
    let meta = checkpoint.as_ref().map(|(_, opened)| &opened.meta);
    if let Some(meta) = meta {
        if kind.needs_checkpoint() && meta.scene_states != scene.states as usize {
            return invalid(format!(
                "the checkpoint was trained on scene '{}' with {} states; scene {scene_id} has {}",
                meta.scene_name, meta.scene_states, scene.states
            ));
        }
    }
    let config = job_config(kind, request.config, meta, defaults)?;

    let goals = match request.goals.filter(|g| !g.is_empty()) {
        Some(items) => {
            let mut states = Vec::with_capacity(items.len());
            for item in &items {
                states.push(goal_state(item, scene_id, scene.states, store).await?);
            }
            states
        }
        None => match (kind, meta) {
            (JobKind::Evaluate, Some(meta)) => meta.goals.clone(),
            _ => store
                .goals(scene_id)
                .await?
                .into_iter()
                .map(|g| g.state as usize)
                .collect(),
        },
    };
    let mut seen = std::collections::HashSet::new();
    let goals: Vec<usize> = goals.into_iter().filter(|g| seen.insert(*g)).collect();
    if goals.is_empty() {
        return invalid(format!(
            "no goals: give \"goals\" (state numbers or goal ids) or register goals for scene {scene_id} first"
        ));
    }
    if let Some(&outside) = goals.iter().find(|&&g| g >= scene.states as usize) {
        return invalid(format!(
            "goal state {outside} is not in scene {scene_id} (states 0..{})",
            scene.states - 1
        ));
    }
    Ok(NewJob {
        kind,
        scene: scene_id,
        goals,
        checkpoint: checkpoint.map(|(record, _)| record.id),
        config,
        expected_seconds: None,
    })
}

fn parse_id(what: &str, text: &str) -> Result<Id, SubmitError> {
    text.parse()
        .or_else(|_| invalid(format!("{what} '{text}' is not an id (expected a UUID)")))
}

/// The checkpoint a job starts from: registered, on disk, and of a kind the job can start from.
async fn checkpoint_for(
    kind: JobKind,
    text: &str,
    store: &Store,
) -> Result<(crate::store::checkpoints::CheckpointRecord, Checkpoint), SubmitError> {
    if kind == JobKind::Pretrain {
        return invalid("a pretrain job starts from scratch and takes no checkpoint");
    }
    let id = parse_id("checkpoint", text)?;
    let record = match store.checkpoint(id).await {
        Ok(record) => record,
        Err(StoreError::NotFound { .. }) => {
            return invalid(format!("checkpoint {id} does not exist"))
        }
        Err(e) => return Err(e.into()),
    };
    let wants_pretrained = matches!(kind, JobKind::Train | JobKind::Baseline);
    if wants_pretrained && record.kind != JobKind::Pretrain {
        return invalid(format!(
            "a {} job starts from a pretrain checkpoint, and {id} is a {} checkpoint (continue it with a finetune job)",
            kind.name(),
            record.kind.name()
        ));
    }
    if !wants_pretrained && record.kind == JobKind::Pretrain {
        return invalid(format!(
            "a {} job needs a trained policy, and {id} is a pretrain checkpoint (train from it first)",
            kind.name()
        ));
    }
    let dir = store.checkpoint_path(id).await?;
    let opened = tokio::task::spawn_blocking(move || Checkpoint::open(&dir))
        .await
        .map_err(|e| StoreError::corrupt(format!("opening a checkpoint panicked: {e}")))?;
    match opened {
        Ok(opened) => Ok((record, opened)),
        Err(e) => invalid(format!("checkpoint {id} cannot be read: {e:#}")),
    }
}

/// The job's configuration: the request's overrides on its preset, on the checkpoint's
/// networks when it starts from one ([`JobConfig::for_job_on`]).
pub fn job_config(
    kind: JobKind,
    overrides: Option<Value>,
    meta: Option<&crate::spec::CheckpointMeta>,
    defaults: &SubmitDefaults,
) -> Result<JobConfig, SubmitError> {
    let overrides = match overrides {
        None | Some(Value::Null) => Map::new(),
        Some(Value::Object(map)) => map,
        Some(_) => return invalid("config must be a JSON object"),
    };
    let default = defaults.preset_for(&overrides);
    let mut config =
        JobConfig::for_job_on(kind, &overrides, default, meta).map_err(SubmitError::Invalid)?;
    if !overrides.contains_key("threads") {
        if let Some(threads) = defaults.job_threads {
            config.run.threads = Some(threads);
        }
    } else if let Some(threads) = config.run.threads {
        // libtorch takes an i32 and builds the pool when the job starts: an absurd count
        // would truncate to 0 (libtorch aborts the process) or spawn threads without end.
        if !(1..=MAX_JOB_THREADS).contains(&threads) {
            return invalid(format!(
                "config key 'threads' must be between 1 and {MAX_JOB_THREADS}, got {threads}"
            ));
        }
    }
    Ok(config)
}

/// The state a goal item names: a state number of the scene or the id of one of its goals.
async fn goal_state(
    item: &Value,
    scene: Id,
    states: u32,
    store: &Store,
) -> Result<usize, SubmitError> {
    match item {
        Value::Number(n) => match n.as_u64() {
            Some(state) if state < u64::from(states) => Ok(state as usize),
            Some(state) => invalid(format!(
                "goal state {state} is not in scene {scene} (states 0..{})",
                states - 1
            )),
            None => invalid(format!(
                "goal {n} is not a state number (a non-negative integer)"
            )),
        },
        Value::String(text) => {
            let Ok(id) = text.parse::<Id>() else {
                return invalid(format!(
                    "goal '{text}' is neither a state number nor a goal id"
                ));
            };
            match store.goal(id).await {
                Ok(goal) if goal.scene == scene => Ok(goal.state as usize),
                Ok(goal) => invalid(format!(
                    "goal {id} belongs to scene {}, not to scene {scene}",
                    goal.scene
                )),
                Err(StoreError::NotFound { .. }) => invalid(format!("goal {id} does not exist")),
                Err(e) => Err(e.into()),
            }
        }
        other => invalid(format!(
            "goal {other} is neither a state number nor a goal id"
        )),
    }
}
