//! A planner job: nothing to learn. It builds the planner's map of its room, fits its
//! "arrived" ([`crate::planner::calibrate`]) and writes a checkpoint of method `planner` in
//! seconds: `meta.json` and `planner.json`, the scene it maps and the settings it localises
//! with. The scene's views stay in the store; the map is rebuilt from them where it is served.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::checkpoint::{write_atomic, write_meta, PLANNER_FILE};
use super::rooms::Room;
use super::Progress;
use crate::domain::{
    ArrivalCalibration, CheckpointMeta, JobConfig, JobKind, Method, PlannerConfig, ProgressReport,
    SceneRecord,
};
use crate::planner::{calibrate, Map};
use crate::scene::{Action, Scene};

/// What a planner checkpoint holds: the scene it maps and how it localises there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerFile {
    /// The scene's key (its id in the store) and what it was when the map was made.
    pub scene: String,
    pub scene_name: String,
    pub states: usize,
    pub total_views: usize,
    pub resolution: u32,
    pub settings: PlannerConfig,
    pub arrival: ArrivalCalibration,
}

/// Why `scene` cannot be a planner's map, if it cannot.
pub fn unplannable(scene: &Scene) -> Option<String> {
    no_transitions(scene.name(), scene.len(), scene.blocked_moves())
}

/// Why a scene of `states` states with `blocked_moves` blocked (state, action) pairs cannot be
/// planned on, if it cannot: the job's submission checks the stored scene's counts by it.
pub fn no_transitions(name: &str, states: usize, blocked_moves: usize) -> Option<String> {
    (blocked_moves >= states * Action::COUNT).then(|| {
        format!(
            "scene '{name}' has no transitions (every move of its {states} states is blocked): the planner walks the transition table"
        )
    })
}

/// Writes the planner checkpoint of `rooms` (one room, with goals) into `out`.
pub fn write_planner(
    rooms: &[Room],
    config: &JobConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> anyhow::Result<CheckpointMeta> {
    config.validate().map_err(anyhow::Error::msg)?;
    let [room] = rooms else {
        anyhow::bail!(
            "a planner maps one room; the job names {} (queue one planner job per room)",
            rooms.len()
        );
    };
    anyhow::ensure!(
        !room.goals.is_empty(),
        "a planner job needs goals: the states (or goal ids) it will be asked to reach"
    );
    if let Some(why) = unplannable(&room.scene) {
        anyhow::bail!(why);
    }
    let scene = &room.scene;
    let map = Map::new(scene, config.run.resolution, &config.planner);
    let arrival = calibrate::calibrate(&map, scene, &room.goals, config.run.seed)
        .ok_or_else(|| anyhow::anyhow!("no goal of the job is a state of its scene"))?;
    let file = PlannerFile {
        scene: room.key.clone(),
        scene_name: scene.name().to_owned(),
        states: scene.len(),
        total_views: scene.total_views(),
        resolution: config.run.resolution,
        settings: config.planner.clone(),
        arrival: arrival.clone(),
    };
    let mut metrics = std::collections::BTreeMap::new();
    metrics.insert(
        "arrival_precision".to_owned(),
        arrival.precision.unwrap_or(0.0),
    );
    metrics.insert("arrival_recall".to_owned(), arrival.recall.unwrap_or(0.0));
    let meta = CheckpointMeta {
        method: Some(Method::Planner),
        goals: room.goals.clone(),
        steps: 0,
        total_steps: 0,
        metrics,
        arrival: Some(arrival),
        scenes: vec![SceneRecord {
            key: room.key.clone(),
            name: scene.name().to_owned(),
            states: scene.len(),
            goals: room.goals.clone(),
            held_out_goals: None,
        }],
        ..CheckpointMeta::new(JobKind::Planner, config, scene.name(), scene.len())
    };
    std::fs::create_dir_all(out)?;
    let text = serde_json::to_string_pretty(&file)?;
    write_atomic(&out.join(PLANNER_FILE), |temp| {
        Ok(std::fs::write(temp, text)?)
    })?;
    write_meta(out, &meta)?;
    progress.report(&ProgressReport {
        step: 0,
        total: 0,
        frames_per_second: 0.0,
        metrics: meta.metrics.clone(),
    });
    Ok(meta)
}

/// The planner file of the checkpoint in `dir`.
pub fn read_planner(dir: &Path) -> anyhow::Result<PlannerFile> {
    let path = dir.join(PLANNER_FILE);
    let text =
        std::fs::read_to_string(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: malformed: {e}", path.display()))
}
