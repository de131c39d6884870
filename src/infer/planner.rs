//! Serving planner checkpoints: the map of the checkpoint's scene, built once when a request
//! first names it (its views come from the scene cache), and kept beside the loaded models.
//! A step costs one pass over the map's views and runs on the request's own thread: there is
//! no network to batch for.

use std::sync::{Arc, Mutex};

use lru::LruCache;

use super::{Arrival, InferError};
use crate::domain::{ArrivalCalibration, CheckpointMeta};
use crate::planner::{Decision, Map};
use crate::scene_cache::SceneCache;
use crate::store::{Id, Store, StoreError};
use crate::train::planner_job::{read_planner, PlannerFile};

/// A planner checkpoint ready to answer.
pub struct LoadedPlanner {
    pub id: Id,
    pub meta: CheckpointMeta,
    /// The scene it maps.
    pub scene: Id,
    pub map: Map,
    pub file: PlannerFile,
}

impl LoadedPlanner {
    pub fn resolution(&self) -> u32 {
        self.map.resolution()
    }

    pub fn arrival(&self) -> &ArrivalCalibration {
        &self.file.arrival
    }

    /// The arrival signal of a decision: `1 − belief in the goal's state` against the
    /// checkpoint's calibration.
    pub fn arrival_of(&self, decision: &Decision) -> Arrival {
        let distance = 1.0 - f64::from(decision.goal_belief);
        Arrival {
            distance,
            probability: self.file.arrival.probability(distance),
            arrived: self.file.arrival.arrived(distance),
        }
    }
}

/// Loaded planners, least recently used dropped first.
pub struct Planners {
    entries: Mutex<LruCache<Id, Arc<LoadedPlanner>>>,
}

impl Planners {
    pub fn new(capacity: usize) -> Planners {
        Planners {
            entries: Mutex::new(super::bounded(capacity)),
        }
    }

    pub fn get(&self, id: Id) -> Option<Arc<LoadedPlanner>> {
        self.entries
            .lock()
            .expect("planners lock")
            .get(&id)
            .cloned()
    }

    /// Loads the planner of checkpoint `id` (registered with `scene`) and keeps it.
    pub async fn load(
        &self,
        id: Id,
        scene: Option<Id>,
        store: &Store,
        scenes: &SceneCache,
    ) -> Result<Arc<LoadedPlanner>, InferError> {
        let scene = scene.ok_or_else(|| {
            InferError::Invalid(format!(
                "planner checkpoint {id} maps a scene that has been deleted: a planner localises against its scene's views (queue a planner job on a stored scene)"
            ))
        })?;
        let (meta, file) = super::open_checkpoint(store, id, |checkpoint| {
            let file = read_planner(&checkpoint.dir)?;
            Ok((checkpoint.meta, file))
        })
        .await?;
        let loaded = scenes.get(scene).await.map_err(|e| match e {
            StoreError::NotFound { .. } => InferError::Invalid(format!(
                "planner checkpoint {id} maps scene {scene}, which has been deleted"
            )),
            other => other.into(),
        })?;
        if loaded.scene.len() != file.states {
            return Err(InferError::Internal(format!(
                "planner checkpoint {id} mapped {} states of scene {scene}, which has {}",
                file.states,
                loaded.scene.len()
            )));
        }
        let settings = file.settings.clone();
        let resolution = file.resolution;
        let view_scene = loaded.scene.clone();
        let map = tokio::task::spawn_blocking(move || Map::new(&view_scene, resolution, &settings))
            .await
            .map_err(|e| {
                InferError::Internal(format!("building planner {id}'s map panicked: {e}"))
            })?;
        tracing::info!(checkpoint = %id, states = map.states(), resolution, "loaded a planner for /act");
        let planner = Arc::new(LoadedPlanner {
            id,
            meta,
            scene,
            map,
            file,
        });
        self.entries
            .lock()
            .expect("planners lock")
            .put(id, planner.clone());
        Ok(planner)
    }
}
