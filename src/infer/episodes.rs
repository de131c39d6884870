//! `/act` episodes: the server keeps a robot's last four frames, so each step sends only its new
//! frame (a quarter of the bytes and decodes of a four-frame request). An episode names its
//! checkpoint, branch and goal when it starts; a step names only the episode. Episodes live in
//! this process's memory: one idle for [`InferenceSettings::episode_idle`](super::InferenceSettings),
//! one pushed out by newer ones, or one asked of another replica or after a restart is unknown,
//! and the robot starts again by sending its window.
//!
//! Steps of one episode are sequential (a robot waits for its action before it moves); two
//! concurrent steps of the same episode would each see the window before the other's frame.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use lru::LruCache;

use super::GoalKey;
use crate::nets::STACK;
use crate::store::Id;

/// What a step of an episode acts with.
#[derive(Clone)]
pub struct Episode {
    pub checkpoint: Id,
    /// Why that checkpoint (how the first request named it).
    pub chosen_by: String,
    pub alias: Option<String>,
    pub scene: Option<Id>,
    pub scene_known: Option<bool>,
    pub route: i64,
    /// The goal's cache key and preprocessed frame (re-embedded if its features were evicted).
    pub goal: GoalKey,
    pub goal_frame: Arc<[u8]>,
    /// The last four preprocessed frames, oldest first.
    pub frames: [Arc<[u8]>; STACK as usize],
    pub steps: u64,
    /// A planner's belief and goal (`None` for a network's episode).
    pub navigation: Option<crate::planner::Navigation>,
    last_used: Instant,
}

impl Episode {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        checkpoint: Id,
        chosen_by: String,
        alias: Option<String>,
        scene: Option<Id>,
        scene_known: Option<bool>,
        route: i64,
        goal: GoalKey,
        goal_frame: Arc<[u8]>,
        frames: [Arc<[u8]>; STACK as usize],
    ) -> Episode {
        Episode {
            checkpoint,
            chosen_by,
            alias,
            scene,
            scene_known,
            route,
            goal,
            goal_frame,
            frames,
            steps: 1,
            navigation: None,
            last_used: Instant::now(),
        }
    }

    /// The window after the robot's newest frame: the oldest drops out.
    pub fn push(&mut self, frame: Arc<[u8]>) {
        self.frames.rotate_left(1);
        self.frames[STACK as usize - 1] = frame;
        self.steps += 1;
    }

    /// The window as the model takes it, `4×R×R` bytes.
    pub fn window(&self) -> Vec<u8> {
        let mut pixels = Vec::with_capacity(self.frames.iter().map(|f| f.len()).sum());
        for frame in &self.frames {
            pixels.extend_from_slice(frame);
        }
        pixels
    }
}

/// The episodes of this process.
pub struct Episodes {
    entries: Mutex<LruCache<Id, Episode>>,
    idle: Duration,
}

impl Episodes {
    pub fn new(capacity: usize, idle: Duration) -> Episodes {
        Episodes {
            entries: Mutex::new(super::bounded(capacity)),
            idle,
        }
    }

    pub fn idle(&self) -> Duration {
        self.idle
    }

    /// Starts an episode; its id.
    pub fn start(&self, episode: Episode) -> Id {
        let id = Id::new();
        self.entries.lock().expect("episodes lock").put(id, episode);
        id
    }

    /// The episode, if this process knows it and it has not been idle too long.
    pub fn get(&self, id: Id) -> Option<Episode> {
        let mut entries = self.entries.lock().expect("episodes lock");
        let episode = entries.get(&id)?.clone();
        if episode.last_used.elapsed() > self.idle {
            entries.pop(&id);
            return None;
        }
        Some(episode)
    }

    /// Stores the episode after a step.
    pub fn update(&self, id: Id, mut episode: Episode) {
        episode.last_used = Instant::now();
        self.entries.lock().expect("episodes lock").put(id, episode);
    }
}
