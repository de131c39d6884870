//! The `planner` method: a navigator with no network. A scene is a map (every state's views,
//! the transition table, shortest paths), so a robot can work out where it is by comparing
//! what it sees with the views, and follow the shortest path to its goal's state.
//!
//! - **Localising** ([`belief`]): a belief over the scene's states. Each frame multiplies it
//!   by a likelihood from the frame's distance to each state's nearest view, by the one rule
//!   goal matching uses ([`crate::env::goal_match`]); each move pushes it through the
//!   transition table, allowing that the move may not have happened.
//! - **Choosing** ([`choose`]): the move that shortens the expected path to the goal most
//!   over the belief; while no state holds [`PlannerConfig::planner_confidence`] of it, the
//!   move whose outcomes best tell the likely states apart (least expected entropy).
//! - **Arriving** ([`calibrate`]): the belief in the goal's state, with a threshold fitted
//!   on episodes in the map observed through views it does not localise against.
//!
//! It sits beside `nets`: it reads scenes and the environment's frames, and `train` (its
//! evaluation), `infer` and the benchmarks use it.

pub mod belief;
pub mod calibrate;
pub mod choose;

use belief::Belief;

use crate::domain::PlannerConfig;
use crate::env::goal_match::{mean_abs_diff, GoalViews};
use crate::scene::{Action, Distances, Scene};

/// What the planner knows of a scene, computed once: its views as goal matching compares them,
/// where every move leads, shortest paths and how alike every two states' best views are.
pub struct Map {
    views: GoalViews,
    /// `next[s][a]`: where action `a` leads from `s` (a blocked move stays).
    next: Vec<[u32; 4]>,
    distances: Distances,
    /// Mean absolute difference of the best views of states `i` and `j` at `i × states + j`.
    between: Vec<f32>,
    settings: PlannerConfig,
}

/// One step's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    pub action: Action,
    /// The most likely state and the belief it holds.
    pub state: usize,
    pub confidence: f32,
    /// The belief in the goal's state.
    pub goal_belief: f32,
    /// The frame's distance to its nearest state (grey levels, normalised frames).
    pub nearest_distance: f32,
    /// Whether the frame matched no state ([`PlannerConfig::planner_far_distance`]) and so
    /// left the belief as it was.
    pub far: bool,
    /// Whether the action was chosen to tell likely states apart rather than to approach.
    pub exploring: bool,
}

/// One episode's navigation: the belief, the goal, and the move last answered.
#[derive(Debug, Clone)]
pub struct Navigation {
    pub belief: Belief,
    pub goal: usize,
    pub answered: Option<Action>,
}

impl Map {
    /// The map of `scene` at `resolution` (frames are preprocessed as version 2, then
    /// normalised as goal matching does).
    pub fn new(scene: &Scene, resolution: u32, settings: &PlannerConfig) -> Map {
        let views = GoalViews::new(scene, resolution);
        let next = (0..scene.len())
            .map(|s| Action::ALL.map(|a| scene.step(s, a) as u32))
            .collect();
        let between = pairwise(&views);
        Map {
            views,
            next,
            distances: scene.distances().clone(),
            between,
            settings: settings.clone(),
        }
    }

    pub fn states(&self) -> usize {
        self.next.len()
    }

    pub fn resolution(&self) -> u32 {
        self.views.resolution()
    }

    pub fn settings(&self) -> &PlannerConfig {
        &self.settings
    }

    /// The goal-matching views the map localises against.
    pub fn views(&self) -> &GoalViews {
        &self.views
    }

    pub fn next(&self, state: usize, action: Action) -> usize {
        self.next[state][action.index()] as usize
    }

    /// Steps from `from` to `to` (`None`: unreachable).
    pub fn distance(&self, from: usize, to: usize) -> Option<u32> {
        self.distances.get(from, to)
    }

    /// How unlike the best views of states `a` and `b` are.
    pub fn between(&self, a: usize, b: usize) -> f32 {
        self.between[a * self.states() + b]
    }

    /// A new episode towards `goal`: nothing seen yet, every state as likely.
    pub fn start(&self, goal: usize) -> Navigation {
        assert!(
            goal < self.states(),
            "goal {goal} is not a state of the map"
        );
        Navigation {
            belief: Belief::uniform(self.states()),
            goal,
            answered: None,
        }
    }

    /// One step of an episode: the move the robot made since the last answer (`taken`, else
    /// the one answered; none on the first step), then its new frame (version-2 preprocessed at
    /// [`Map::resolution`]), then the next move.
    pub fn step(&self, nav: &mut Navigation, frame: &[u8], taken: Option<Action>) -> Decision {
        if let Some(action) = taken.or(nav.answered) {
            nav.belief.predict(self, action);
        }
        let seen = nav.belief.observe(self, frame);
        let (action, exploring) = choose::action(self, &nav.belief, nav.goal);
        nav.answered = Some(action);
        let (state, confidence) = nav.belief.most_likely();
        Decision {
            action,
            state,
            confidence,
            goal_belief: nav.belief.of(nav.goal),
            nearest_distance: seen.nearest_distance,
            far: seen.far,
            exploring,
        }
    }

    /// Localises from a window of frames alone (oldest first), whose moves between are
    /// unknown: any move, or none, may have come between two frames.
    pub fn localise_window(&self, frames: &[&[u8]], goal: usize) -> (Navigation, Decision) {
        let mut nav = self.start(goal);
        let mut far = false;
        let mut nearest = f32::INFINITY;
        for (i, frame) in frames.iter().enumerate() {
            if i > 0 {
                nav.belief.predict_unknown(self);
            }
            let seen = nav.belief.observe(self, frame);
            (far, nearest) = (seen.far, seen.nearest_distance);
        }
        let (action, exploring) = choose::action(self, &nav.belief, goal);
        nav.answered = Some(action);
        let (state, confidence) = nav.belief.most_likely();
        let decision = Decision {
            action,
            state,
            confidence,
            goal_belief: nav.belief.of(goal),
            nearest_distance: nearest,
            far,
            exploring,
        };
        (nav, decision)
    }
}

/// The distance between every two states' best views, computed on every core.
fn pairwise(views: &GoalViews) -> Vec<f32> {
    let n = views.states();
    let frames = views.frames();
    let mut between = vec![0f32; n * n];
    let workers = crate::device::available_cores().clamp(1, 8);
    let rows_per = n.div_ceil(workers).max(1);
    std::thread::scope(|scope| {
        for (chunk, rows) in between.chunks_mut(rows_per * n.max(1)).enumerate() {
            scope.spawn(move || {
                for (r, row) in rows.chunks_mut(n).enumerate() {
                    let i = chunk * rows_per + r;
                    for (j, cell) in row.iter_mut().enumerate() {
                        *cell = mean_abs_diff(frames.frame(i), frames.frame(j));
                    }
                }
            });
        }
    });
    between
}
