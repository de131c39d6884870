//! Scenes loaded into memory. A scene's archive takes a while to decode and its views are
//! large, so the few in use are kept (least recently used goes first), each loaded once even
//! when many requests ask at the same time. Stored scenes never change, so an entry is never
//! stale; a deleted scene is evicted.

use std::num::NonZeroUsize;
use std::sync::{Arc, Mutex, OnceLock};

use lru::LruCache;
use tokio::sync::OnceCell;

use crate::domain::DEFAULT_RESOLUTION;
use crate::env::goal_match::GoalViews;
use crate::scene::Scene;
use crate::store::files::DataDir;
use crate::store::{Id, Store, StoreError};

/// A scene in memory, with its views made ready for goal matching on first use.
#[derive(Debug)]
pub struct LoadedScene {
    pub scene: Arc<Scene>,
    goal_views: OnceLock<GoalViews>,
}

impl LoadedScene {
    pub fn new(scene: Arc<Scene>) -> LoadedScene {
        LoadedScene {
            scene,
            goal_views: OnceLock::new(),
        }
    }

    /// Every view as goal matching compares it, at the paper's resolution. Blocking (it
    /// preprocesses every view the first time).
    pub fn goal_views(&self) -> &GoalViews {
        self.goal_views
            .get_or_init(|| GoalViews::new(&self.scene, DEFAULT_RESOLUTION))
    }
}

/// A scene's place in the cache, there before its load finishes so that concurrent requests
/// share one load.
type Slot = Arc<OnceCell<Arc<LoadedScene>>>;

/// Loaded scenes, at most `capacity` of them.
#[derive(Debug, Clone)]
pub struct SceneCache {
    dir: DataDir,
    /// Where a scene this process has no file of is fetched from.
    store: Option<Store>,
    entries: Arc<Mutex<LruCache<Id, Slot>>>,
}

impl SceneCache {
    /// Scenes of the data dir `dir` alone.
    pub fn new(dir: DataDir, capacity: usize) -> SceneCache {
        SceneCache {
            dir,
            store: None,
            entries: slots(capacity),
        }
    }

    /// Scenes of `store`, fetched from its object store when missing locally.
    pub fn for_store(store: &Store, capacity: usize) -> SceneCache {
        SceneCache {
            dir: store.dir().clone(),
            store: Some(store.clone()),
            entries: slots(capacity),
        }
    }

    /// The stored scene `id`, loading it on a blocking thread when it is not in memory. The
    /// caller has checked that the scene's row exists.
    pub async fn get(&self, id: Id) -> Result<Arc<LoadedScene>, StoreError> {
        let slot = self.slot(id);
        let loaded = slot
            .get_or_try_init(|| async move {
                let path = match &self.store {
                    Some(store) => store.scene_path(id).await?,
                    None => self.dir.scene_file(id),
                };
                let scene = tokio::task::spawn_blocking(move || Scene::load(&path))
                    .await
                    .map_err(|e| {
                        StoreError::corrupt(format!("loading scene {id} panicked: {e}"))
                    })??;
                Ok::<_, StoreError>(Arc::new(LoadedScene::new(Arc::new(scene))))
            })
            .await;
        match loaded {
            Ok(loaded) => Ok(loaded.clone()),
            Err(e) => {
                self.evict(id);
                Err(e)
            }
        }
    }

    /// Puts a scene that is already in memory (just uploaded) into the cache.
    pub fn insert(&self, id: Id, scene: Arc<Scene>) {
        let slot = self.slot(id);
        let _ = slot.set(Arc::new(LoadedScene::new(scene)));
    }

    pub fn evict(&self, id: Id) {
        self.entries.lock().expect("scene cache lock").pop(&id);
    }

    /// The slot for `id`, marked most recently used; evicts the least recently used beyond
    /// the capacity (holders of its `Arc` keep their copy).
    fn slot(&self, id: Id) -> Slot {
        let mut entries = self.entries.lock().expect("scene cache lock");
        entries.get_or_insert(id, Slot::default).clone()
    }
}

fn slots(capacity: usize) -> Arc<Mutex<LruCache<Id, Slot>>> {
    let capacity = NonZeroUsize::new(capacity).unwrap_or(NonZeroUsize::MIN);
    Arc::new(Mutex::new(LruCache::new(capacity)))
}
