//! Turning a job request (the body of `POST /jobs`) into a job to queue. Everything that can be
//! known before the job runs is checked here, each failure naming its reason, so a job that
//! gets queued fails only for reasons no one could have foreseen.

use serde::Deserialize;
use serde_json::{Map, Value};

use crate::domain::{CheckpointMeta, DeviceChoice, JobConfig, JobKind, Preset, SceneRecord};
use crate::store::jobs::{JobRoom, NewJob};
use crate::store::scenes::SceneSource;
use crate::store::{Id, Store, StoreError};
use crate::train::checkpoint::Checkpoint;

/// A job as asked for. `goals` items are state numbers or goal ids of the scene; `config` keys
/// are the CLI's flags. `scenes` lists several rooms instead of one `scene` and its `goals`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobRequest {
    pub kind: String,
    #[serde(default)]
    pub scene: Option<String>,
    #[serde(default)]
    pub goals: Option<Vec<Value>>,
    #[serde(default)]
    pub scenes: Option<Vec<SceneRequest>>,
    #[serde(default)]
    pub checkpoint: Option<String>,
    #[serde(default)]
    pub config: Option<Value>,
}

/// One room of a job: a scene id, and its goals and held-out goals (state numbers or goal ids
/// of that scene).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneRequest {
    pub scene: String,
    #[serde(default)]
    pub goals: Option<Vec<Value>>,
    #[serde(default)]
    pub held_out_goals: Option<Vec<Value>>,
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
    /// one for the device it asks for (its `device` key, else this machine's), which in a
    /// `captured` room on a CPU is `capture`.
    pub fn preset_for(&self, overrides: &Map<String, Value>, captured: bool) -> Preset {
        let device = overrides
            .get("device")
            .and_then(Value::as_str)
            .and_then(|d| d.parse::<DeviceChoice>().ok())
            .unwrap_or_default();
        self.preset
            .unwrap_or_else(|| match Preset::for_device(device, self.cuda_available) {
                Preset::Cpu if captured => Preset::Capture,
                preset => preset,
            })
    }
}

/// A room as asked for, with the name its errors go by (`scenes[1]: …`; nothing for `scene`).
struct Entry {
    label: String,
    scene: String,
    goals: Option<Vec<Value>>,
    held_out_goals: Option<Vec<Value>>,
}

impl Entry {
    fn invalid<T>(&self, reason: impl std::fmt::Display) -> Result<T, SubmitError> {
        invalid(format!("{}{reason}", self.label))
    }
}

/// Checks a request against the store and resolves it into a job.
pub async fn prepare(
    request: JobRequest,
    store: &Store,
    defaults: &SubmitDefaults,
) -> Result<NewJob, SubmitError> {
    if JobKind::parse(&request.kind) == Some(JobKind::Capture) {
        return invalid(
            "capture jobs are queued by uploading a capture to POST /scenes, not by POST /jobs"
                .to_string(),
        );
    }
    let Some(kind) = JobKind::parse(&request.kind) else {
        let known: Vec<_> = JobKind::ALL.iter().map(|k| k.name()).collect();
        return invalid(format!(
            "unknown job kind '{}'; expected one of {}",
            request.kind,
            known.join(", ")
        ));
    };
    if kind == JobKind::Planner {
        if request.checkpoint.is_some() {
            return invalid(
                "a planner job takes no checkpoint: it maps its scene and writes its own at once"
                    .to_string(),
            );
        }
        if request.scenes.as_ref().is_some_and(|list| list.len() > 1) {
            return invalid(
                "a planner maps one room: give \"scene\" and \"goals\" (queue one planner job per room)"
                    .to_string(),
            );
        }
    }
    let checkpoint = match &request.checkpoint {
        Some(text) => Some(checkpoint_for(kind, text, store).await?),
        None if kind.needs_checkpoint() => {
            return invalid(format!("a {} job needs a checkpoint", kind.name()));
        }
        None => None,
    };
    let entries = entries(
        kind,
        request.scene,
        request.scenes,
        request.goals,
        checkpoint.as_ref().map(|(record, _)| record),
    )?;
    let meta = checkpoint.as_ref().map(|(_, opened)| &opened.meta);
    let captured = kind != JobKind::Planner && every_room_captured(&entries, store).await?;
    let config = job_config(kind, request.config, meta, defaults, captured)?;
    let mut rooms: Vec<JobRoom> = Vec::with_capacity(entries.len());
    for (index, entry) in entries.iter().enumerate() {
        let room = resolve_room(entry, index, kind, meta, &rooms, store).await?;
        rooms.push(room);
    }
    if let Some(meta) = meta {
        check_pretrained_house(kind, meta, &rooms, store).await?;
        check_rehearsed_rooms(kind, meta, &rooms, store).await?;
    }
    let first = &rooms[0];
    Ok(NewJob {
        kind,
        scene: first.scene,
        goals: first.goals.clone(),
        rooms,
        checkpoint: checkpoint.map(|(record, _)| record.id),
        config,
        expected_seconds: None,
    })
}

/// The rooms a request names: its `scenes` list, or its one `scene` (else the checkpoint's).
fn entries(
    kind: JobKind,
    scene: Option<String>,
    scenes: Option<Vec<SceneRequest>>,
    goals: Option<Vec<Value>>,
    checkpoint: Option<&crate::store::checkpoints::CheckpointRecord>,
) -> Result<Vec<Entry>, SubmitError> {
    Ok(match (scene, scenes) {
        (Some(_), Some(_)) => {
            return invalid("give \"scene\" (one room) or \"scenes\" (a list of rooms), not both")
        }
        (None, Some(list)) => {
            if list.is_empty() {
                return invalid(
                    "scenes is empty: list at least one {\"scene\": id, \"goals\": [...]}",
                );
            }
            if goals.is_some() {
                return invalid(
                    "with \"scenes\", goals go in each entry: {\"scene\": id, \"goals\": [...]}",
                );
            }
            if kind == JobKind::Evaluate && list.len() > 1 {
                return invalid(format!(
                    "an evaluate job evaluates in one scene; scenes lists {} (queue one evaluate job per scene)",
                    list.len()
                ));
            }
            list.into_iter()
                .enumerate()
                .map(|(i, entry)| Entry {
                    label: format!("scenes[{i}]: "),
                    scene: entry.scene,
                    goals: entry.goals,
                    held_out_goals: entry.held_out_goals,
                })
                .collect()
        }
        (Some(text), None) => vec![Entry {
            label: String::new(),
            scene: text,
            goals,
            held_out_goals: None,
        }],
        (None, None) => match checkpoint {
            Some(record) => match record.scene {
                Some(scene) => vec![Entry {
                    label: String::new(),
                    scene: scene.to_string(),
                    goals,
                    held_out_goals: None,
                }],
                None => {
                    return invalid("scene is required: the checkpoint's scene has been deleted")
                }
            },
            None => return invalid("scene is required"),
        },
    })
}

/// One entry checked against the store: its scene, goals and held-out goals, and, for a room
/// the checkpoint knows, the same state count. `before` are the entries resolved so far.
async fn resolve_room(
    entry: &Entry,
    index: usize,
    kind: JobKind,
    meta: Option<&CheckpointMeta>,
    before: &[JobRoom],
    store: &Store,
) -> Result<JobRoom, SubmitError> {
    let scene_id = entry.scene.parse::<Id>().or_else(|_| {
        entry.invalid(format!(
            "scene '{}' is not an id (expected a UUID)",
            entry.scene
        ))
    })?;
    if let Some(first) = before.iter().position(|r| r.scene == scene_id) {
        return entry.invalid(format!(
            "scene {scene_id} is listed twice (also scenes[{first}])"
        ));
    }
    let scene = match store.scene(scene_id).await {
        Ok(scene) => scene,
        Err(StoreError::NotFound { .. }) => {
            return entry.invalid(format!("scene {scene_id} does not exist"))
        }
        Err(e) => return Err(e.into()),
    };
    if kind == JobKind::Planner {
        let (states, blocked) = (scene.states as usize, scene.blocked_moves as usize);
        if let Some(why) = crate::train::planner_job::no_transitions(&scene.name, states, blocked) {
            return entry.invalid(why);
        }
    }
    // The checkpoint's record of this room, when it trained there.
    let known = meta.and_then(|meta| known_room(meta, &scene_id.to_string(), index));
    if let Some(known) = &known {
        // A room the checkpoint knows keeps its state numbering; a train or baseline job
        // starts from a pretrain checkpoint's representation only, in any room.
        let checks = kind.needs_checkpoint();
        if checks && known.states != scene.states as usize {
            return entry.invalid(format!(
                "the checkpoint was trained on scene '{}' with {} states; scene {scene_id} has {}",
                known.name, known.states, scene.states
            ));
        }
    }
    let goals = match entry.goals.as_ref().filter(|g| !g.is_empty()) {
        Some(items) => {
            let mut states = Vec::with_capacity(items.len());
            for item in items {
                states.push(goal_state(entry, item, scene_id, scene.states, store).await?);
            }
            states
        }
        None => match (kind, &known) {
            (JobKind::Evaluate, Some(known)) => known.goals.clone(),
            _ => store
                .goals(scene_id)
                .await?
                .into_iter()
                .map(|g| g.state as usize)
                .collect(),
        },
    };
    let goals = dedup(goals);
    if goals.is_empty() {
        return entry.invalid(format!(
            "no goals: give \"goals\" (state numbers or goal ids) or register goals for scene {scene_id} first"
        ));
    }
    if let Some(&outside) = goals.iter().find(|&&g| g >= scene.states as usize) {
        return entry.invalid(format!(
            "goal state {outside} is not in scene {scene_id} (states 0..{})",
            scene.states - 1
        ));
    }
    let mut held_out_goals = Vec::new();
    for item in entry.held_out_goals.iter().flatten() {
        held_out_goals.push(goal_state(entry, item, scene_id, scene.states, store).await?);
    }
    Ok(JobRoom {
        scene: scene_id,
        name: scene.name,
        goals,
        held_out_goals: dedup(held_out_goals),
    })
}

async fn check_pretrained_house(
    kind: JobKind,
    meta: &CheckpointMeta,
    rooms: &[JobRoom],
    store: &Store,
) -> Result<(), SubmitError> {
    // A train or baseline job starts from a pretrain checkpoint of the same house, or, when it
    // was pretrained over several rooms, of rooms among them (see train::plan).
    if matches!(kind, JobKind::Train | JobKind::Baseline) {
        if meta.scenes.len() > 1 {
            for room in rooms {
                let states = store.scene(room.scene).await?.states as usize;
                let key = room.scene.to_string();
                if !meta
                    .scenes
                    .iter()
                    .any(|r| r.key == key && r.states == states)
                {
                    return invalid(format!(
                        "the pretrain checkpoint was made on {} rooms, and scene {key} ({states} states) is not one of them (train in rooms it was pretrained on)",
                        meta.scenes.len()
                    ));
                }
            }
            return Ok(());
        }
        let mut states = 0;
        for room in rooms {
            states += store.scene(room.scene).await?.states as usize;
        }
        if states != meta.scene_states {
            let pretrained = if meta.scenes.is_empty() {
                format!("scene '{}'", meta.scene_name)
            } else {
                let names: Vec<String> = meta
                    .scenes
                    .iter()
                    .map(|r| format!("{} ('{}')", r.key, r.name))
                    .collect();
                format!("scenes {}", names.join(", "))
            };
            return invalid(format!(
                "the pretrain checkpoint was made on {pretrained} with {} states; this job's rooms have {states} (train in the rooms it was pretrained on)",
                meta.scene_states
            ));
        }
    }
    Ok(())
}

async fn check_rehearsed_rooms(
    kind: JobKind,
    meta: &CheckpointMeta,
    rooms: &[JobRoom],
    store: &Store,
) -> Result<(), SubmitError> {
    // A finetune keeps training the checkpoint's rooms the job does not name: their scenes
    // must still be there.
    if kind == JobKind::Finetune {
        for record in &meta.scenes {
            if rooms.iter().any(|r| r.scene.to_string() == record.key) {
                continue;
            }
            let missing = match record.key.parse::<Id>() {
                Ok(id) => match store.scene(id).await {
                    Ok(scene) if scene.states as usize == record.states => false,
                    Ok(_) | Err(StoreError::NotFound { .. }) => true,
                    Err(e) => return Err(e.into()),
                },
                Err(_) => true,
            };
            if missing {
                return invalid(format!(
                    "the checkpoint was trained in room '{}' ({}), which is not a scene in the store (or no longer has {} states); a finetune keeps training it there, so name it in \"scenes\" or restore it",
                    record.key, record.name, record.states
                ));
            }
        }
    }
    Ok(())
}

/// Without repeats, in first-seen order.
fn dedup(states: Vec<usize>) -> Vec<usize> {
    let mut seen = std::collections::HashSet::new();
    states.into_iter().filter(|g| seen.insert(*g)).collect()
}

/// The checkpoint's record of room `key`, the job's `index`th: by key among its rooms, or, for
/// a checkpoint that did not record its one room, that room for the job's first.
fn known_room(meta: &CheckpointMeta, key: &str, index: usize) -> Option<SceneRecord> {
    if meta.scenes.is_empty() {
        return (index == 0).then(|| SceneRecord {
            key: key.to_owned(),
            name: meta.scene_name.clone(),
            states: meta.scene_states,
            goals: meta.goals.clone(),
            held_out_goals: meta.held_out_goals.clone(),
        });
    }
    meta.room(key).map(|room| meta.scenes[room].clone())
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
    // An alias (`PUT /aliases/{name}`) names a checkpoint wherever an id does.
    let id = match store.resolve_checkpoint(text).await {
        Ok((id, _)) => id,
        Err(StoreError::NotFound { .. }) => {
            return invalid(format!(
                "checkpoint '{text}' is neither a checkpoint id (a UUID) nor an alias"
            ))
        }
        Err(e) => return Err(e.into()),
    };
    let record = match store.checkpoint(id).await {
        Ok(record) => record,
        Err(StoreError::NotFound { .. }) => {
            return invalid(format!("checkpoint {id} does not exist"))
        }
        Err(e) => return Err(e.into()),
    };
    if kind != JobKind::Evaluate && record.method == Some(crate::domain::Method::Planner) {
        return invalid(format!(
            "checkpoint {id} is a planner: it has no network for a {} job to start from (evaluate it, or queue a new planner job)",
            kind.name()
        ));
    }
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

/// Whether every room a job names was built from a capture (its default preset is then
/// `capture`). A scene that is no id or does not exist is not, and its room's resolution says
/// what is wrong with it.
async fn every_room_captured(entries: &[Entry], store: &Store) -> Result<bool, SubmitError> {
    for entry in entries {
        let Ok(id) = entry.scene.parse::<Id>() else {
            return Ok(false);
        };
        match store.scene(id).await {
            Ok(scene) if scene.source_format == SceneSource::Capture => {}
            Ok(_) | Err(StoreError::NotFound { .. }) => return Ok(false),
            Err(e) => return Err(e.into()),
        }
    }
    Ok(!entries.is_empty())
}

/// The job's configuration: the request's overrides on its preset, on the checkpoint's
/// networks when it starts from one ([`JobConfig::for_job_on`]).
pub fn job_config(
    kind: JobKind,
    overrides: Option<Value>,
    meta: Option<&crate::domain::CheckpointMeta>,
    defaults: &SubmitDefaults,
    captured: bool,
) -> Result<JobConfig, SubmitError> {
    let overrides = match overrides {
        None | Some(Value::Null) => Map::new(),
        Some(Value::Object(map)) => map,
        Some(_) => return invalid("config must be a JSON object"),
    };
    let default = defaults.preset_for(&overrides, captured);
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
    entry: &Entry,
    item: &Value,
    scene: Id,
    states: u32,
    store: &Store,
) -> Result<usize, SubmitError> {
    match item {
        Value::Number(n) => match n.as_u64() {
            Some(state) if state < u64::from(states) => Ok(state as usize),
            Some(state) => entry.invalid(format!(
                "goal state {state} is not in scene {scene} (states 0..{})",
                states - 1
            )),
            None => entry.invalid(format!(
                "goal {n} is not a state number (a non-negative integer)"
            )),
        },
        Value::String(text) => {
            let Ok(id) = text.parse::<Id>() else {
                return entry.invalid(format!(
                    "goal '{text}' is neither a state number nor a goal id"
                ));
            };
            match store.goal(id).await {
                Ok(goal) if goal.scene == scene => Ok(goal.state as usize),
                Ok(goal) => entry.invalid(format!(
                    "goal {id} belongs to scene {}, not to scene {scene}",
                    goal.scene
                )),
                Err(StoreError::NotFound { .. }) => {
                    entry.invalid(format!("goal {id} does not exist"))
                }
                Err(e) => Err(e.into()),
            }
        }
        other => entry.invalid(format!(
            "goal {other} is neither a state number nor a goal id"
        )),
    }
}
