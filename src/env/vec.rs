//! M environments with their own goals, stepped together, resetting themselves when an episode
//! ends, and writing their observations into caller-owned batches for the networks.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::nav::{EnvConfig, EnvError, NavEnv, STACK};
use super::preprocess::SceneFrames;
use crate::scene::{Action, Scene};

/// An episode that just ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeEnd {
    pub env: usize,
    pub goal: usize,
    pub start: usize,
    pub length: u32,
    pub episode_return: f32,
    pub success: bool,
    /// Shortest path from the episode's start to its goal.
    pub shortest: u32,
}

impl EpisodeEnd {
    /// Success weighted by path length (Anderson et al. 2018).
    pub fn spl(&self) -> f64 {
        if self.success {
            f64::from(self.shortest) / f64::from(self.length.max(self.shortest)).max(1.0)
        } else {
            0.0
        }
    }
}

pub struct VecNavEnv {
    envs: Vec<NavEnv>,
    rngs: Vec<ChaCha8Rng>,
    returns: Vec<f32>,
}

impl VecNavEnv {
    /// One environment per entry of `goals`, each with its own RNG stream derived from `seed`.
    /// Each visit sees one of its state's views, drawn ([`NavEnv::draw_views`]).
    pub fn new(
        scene: Arc<Scene>,
        goals: &[usize],
        config: EnvConfig,
        seed: u64,
    ) -> Result<VecNavEnv, EnvError> {
        let mut envs = Vec::with_capacity(goals.len());
        let mut rngs = Vec::with_capacity(goals.len());
        for (index, &goal) in goals.iter().enumerate() {
            let mut env = NavEnv::new(scene.clone(), goal, config)?;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            rng.set_stream(index as u64 + 1);
            draw_views(&mut env, &mut rng);
            env.reset(&mut rng);
            envs.push(env);
            rngs.push(rng);
        }
        Ok(VecNavEnv {
            returns: vec![0.0; envs.len()],
            envs,
            rngs,
        })
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    pub fn envs(&self) -> &[NavEnv] {
        &self.envs
    }

    /// Writes each environment's current goal.
    pub fn write_goals(&self, goals: &mut [usize]) {
        for (goal, env) in goals.iter_mut().zip(&self.envs) {
            *goal = env.goal();
        }
    }

    /// Replaces environment `index` by `env` and starts a new episode in it.
    pub fn replace(&mut self, index: usize, mut env: NavEnv) {
        draw_views(&mut env, &mut self.rngs[index]);
        env.reset(&mut self.rngs[index]);
        self.envs[index] = env;
        self.returns[index] = 0.0;
    }

    /// Replaces environment `index`'s goal and starts a new episode for it.
    pub fn set_goal(&mut self, index: usize, goal: usize) -> Result<(), EnvError> {
        let config = *self.envs[index].config();
        let mut env = NavEnv::new(self.envs[index].scene().clone(), goal, config)?;
        draw_views(&mut env, &mut self.rngs[index]);
        env.reset(&mut self.rngs[index]);
        self.envs[index] = env;
        self.returns[index] = 0.0;
        Ok(())
    }

    /// Steps every environment with its action (`actions[i]` an action index), writing rewards,
    /// done flags (1.0 = the episode ended, so the next state's value must not be bootstrapped)
    /// and the stack each step arrived at (`[M, 4]`, before any reset: the terminal state when
    /// an episode ended), and appending finished episodes to `ended`. Finished environments
    /// reset at once, so their observations are the next episode's first.
    pub fn step(
        &mut self,
        actions: &[i64],
        rewards: &mut [f32],
        dones: &mut [f32],
        next_stacks: &mut [i64],
        ended: &mut Vec<EpisodeEnd>,
    ) {
        assert_eq!(actions.len(), self.envs.len(), "one action per environment");
        for (index, env) in self.envs.iter_mut().enumerate() {
            let action = Action::from_index(actions[index] as usize).expect("action index 0..4");
            let outcome = env.step(action);
            for (d, s) in next_stacks[index * STACK..(index + 1) * STACK]
                .iter_mut()
                .zip(env.stack())
            {
                *d = i64::from(*s);
            }
            rewards[index] = outcome.reward;
            self.returns[index] += outcome.reward;
            if outcome.done {
                dones[index] = 1.0;
                let start = env.start();
                ended.push(EpisodeEnd {
                    env: index,
                    goal: env.goal(),
                    start,
                    length: outcome.steps,
                    episode_return: self.returns[index],
                    success: outcome.reached_goal,
                    shortest: env.scene().distance(start, env.goal()).unwrap_or(0),
                });
                self.returns[index] = 0.0;
                env.reset(&mut self.rngs[index]);
            } else {
                dones[index] = 0.0;
            }
        }
    }

    /// Writes every environment's stack of frame numbers, `[M, 4]`, oldest first.
    pub fn write_stack_indices(&self, out: &mut [i64]) {
        for (env, dst) in self.envs.iter().zip(out.chunks_exact_mut(STACK)) {
            for (d, s) in dst.iter_mut().zip(env.stack()) {
                *d = i64::from(*s);
            }
        }
    }

    /// Writes every environment's stacked frames, `[M, 4, R, R]` 8-bit grayscale.
    pub fn write_observations(&self, frames: &SceneFrames, out: &mut [u8]) {
        let per_env = STACK * frames.frame_len();
        for (env, dst) in self.envs.iter().zip(out.chunks_exact_mut(per_env)) {
            frames.write_stack(env.stack(), dst);
        }
    }

    pub fn goals(&self) -> Vec<usize> {
        self.envs.iter().map(NavEnv::goal).collect()
    }

    pub fn states(&self) -> Vec<usize> {
        self.envs.iter().map(NavEnv::state).collect()
    }
}

/// Turns on `env`'s view draws, seeded from `rng`; draws nothing from `rng` in a scene of one
/// view a state, so that training there is what it was.
fn draw_views(env: &mut NavEnv, rng: &mut ChaCha8Rng) {
    if env.scene().has_more_views() {
        env.draw_views(rng.gen());
    }
}
