//! One navigation environment (the MDP of the paper): reach a goal state; +1 on arrival (the
//! episode ends), −0.01 for every other step; episodes are cut at a step limit; starts are drawn
//! uniformly among the states that can reach the goal and are not it. The observation is the
//! last four frames, oldest first, filled with the start's at reset; frames stay numbers into
//! [`SceneFrames`](super::SceneFrames) until a batch is written. A state's frame is its best
//! view, or, once [`NavEnv::draw_views`] is on, one of its views drawn at each visit.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scene::{Action, Scene};

/// Frames stacked into one state, as in the paper.
pub const STACK: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EnvConfig {
    /// Steps after which an episode is cut (5,000 in training, 500 in evaluation).
    pub max_steps: u32,
    pub goal_reward: f32,
    pub step_reward: f32,
}

impl EnvConfig {
    pub const TRAINING_MAX_STEPS: u32 = 5_000;
    pub const EVALUATION_MAX_STEPS: u32 = 500;

    pub fn training() -> EnvConfig {
        EnvConfig {
            max_steps: Self::TRAINING_MAX_STEPS,
            goal_reward: 1.0,
            step_reward: -0.01,
        }
    }

    /// Training's, with a job's step limit when it sets one.
    pub fn training_with(max_steps: Option<u32>) -> EnvConfig {
        EnvConfig {
            max_steps: max_steps.unwrap_or(Self::TRAINING_MAX_STEPS),
            ..Self::training()
        }
    }

    pub fn evaluation() -> EnvConfig {
        EnvConfig {
            max_steps: Self::EVALUATION_MAX_STEPS,
            ..Self::training()
        }
    }
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self::training()
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum EnvError {
    #[error("goal state {goal} is out of range: the scene has states 0..{states}")]
    GoalOutOfRange { goal: usize, states: usize },
    #[error("goal state {goal} cannot be reached from any other state")]
    UnreachableGoal { goal: usize },
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    pub reward: f32,
    /// The episode is over: the goal was reached or the step limit hit.
    pub done: bool,
    pub reached_goal: bool,
    /// Steps taken in this episode so far, this one included.
    pub steps: u32,
}

#[derive(Debug, Clone)]
pub struct NavEnv {
    scene: Arc<Scene>,
    goal: u32,
    starts: Arc<[u32]>,
    config: EnvConfig,
    state: u32,
    /// Last `STACK` frames (numbers into `SceneFrames`), oldest first.
    history: [u32; STACK],
    steps: u32,
    start: u32,
    /// Draws the view each visit sees, when views are drawn.
    view_draws: Option<ChaCha8Rng>,
}

impl NavEnv {
    pub fn new(scene: Arc<Scene>, goal: usize, config: EnvConfig) -> Result<NavEnv, EnvError> {
        Self::with_starts(scene, goal, config, |_| true)
    }

    /// Like [`new`](Self::new), with episodes starting only from the reachable states that
    /// `keep` accepts (all of them if it accepts none).
    pub fn with_starts(
        scene: Arc<Scene>,
        goal: usize,
        config: EnvConfig,
        keep: impl Fn(usize) -> bool,
    ) -> Result<NavEnv, EnvError> {
        if goal >= scene.len() {
            return Err(EnvError::GoalOutOfRange {
                goal,
                states: scene.len(),
            });
        }
        let all = scene.start_states(goal);
        let kept: Vec<usize> = all.iter().copied().filter(|&s| keep(s)).collect();
        let starts: Arc<[u32]> = if kept.is_empty() { all } else { kept }
            .into_iter()
            .map(|s| s as u32)
            .collect();
        if starts.is_empty() {
            return Err(EnvError::UnreachableGoal { goal });
        }
        let first = starts[0];
        Ok(NavEnv {
            scene,
            goal: goal as u32,
            starts,
            config,
            state: first,
            history: [first; STACK],
            steps: 0,
            start: first,
            view_draws: None,
        })
    }

    /// Starts an episode from a uniformly drawn start state; returns it.
    pub fn reset(&mut self, rng: &mut impl Rng) -> usize {
        let start = self.starts[rng.gen_range(0..self.starts.len())];
        self.reset_to(start as usize);
        start as usize
    }

    /// From now on, each visit to a state sees one of its views drawn uniformly from a stream
    /// seeded by `seed`, instead of its best view. Nothing is drawn in a scene of one view a
    /// state, so episodes there stay what they were.
    pub fn draw_views(&mut self, seed: u64) {
        if self.scene.has_more_views() {
            self.view_draws = Some(ChaCha8Rng::seed_from_u64(seed));
        }
    }

    /// The frame a visit to `state` sees.
    #[inline]
    fn visit(&mut self, state: usize) -> u32 {
        let views = self.scene.view_count(state);
        match &mut self.view_draws {
            Some(rng) if views > 1 => self.scene.view_index(state, rng.gen_range(0..views)) as u32,
            _ => state as u32,
        }
    }

    /// Starts an episode from `state` (which must be a valid state index).
    pub fn reset_to(&mut self, state: usize) {
        let frame = self.visit(state);
        let state = state as u32;
        self.state = state;
        self.start = state;
        self.history = [frame; STACK];
        self.steps = 0;
    }

    #[inline]
    pub fn step(&mut self, action: Action) -> StepOutcome {
        let next = self.scene.step(self.state as usize, action) as u32;
        let frame = self.visit(next as usize);
        self.state = next;
        self.history.copy_within(1.., 0);
        self.history[STACK - 1] = frame;
        self.steps += 1;
        let reached_goal = next == self.goal;
        StepOutcome {
            reward: if reached_goal {
                self.config.goal_reward
            } else {
                self.config.step_reward
            },
            done: reached_goal || self.steps >= self.config.max_steps,
            reached_goal,
            steps: self.steps,
        }
    }

    pub fn state(&self) -> usize {
        self.state as usize
    }

    pub fn goal(&self) -> usize {
        self.goal as usize
    }

    /// The state the current episode started from.
    pub fn start(&self) -> usize {
        self.start as usize
    }

    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// The last four frames (numbers into `SceneFrames`), oldest first: the states' own
    /// numbers unless views are drawn.
    #[inline]
    pub fn stack(&self) -> &[u32; STACK] {
        &self.history
    }

    pub fn start_states(&self) -> &[u32] {
        &self.starts
    }

    pub fn config(&self) -> &EnvConfig {
        &self.config
    }

    pub fn scene(&self) -> &Arc<Scene> {
        &self.scene
    }
}
