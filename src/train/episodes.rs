//! Which episode an agent runs next. Most agents chase one goal of the job and their
//! environment restarts on it; two aids choose otherwise: auxiliary agents chase random states
//! of the scene, and rehearsal agents (or every agent, when the job has more goals than agents)
//! draw a new goal each episode.

use anyhow::Context;
use rand_chacha::ChaCha8Rng;

use super::plan::{draw, Plan};
use crate::env::{EnvConfig, NavEnv, VecNavEnv};

/// The environments of the learner's `agents`, each on its first goal (drawn from `rng`).
pub(super) fn first_episodes(
    plan: &Plan,
    agents: &[usize],
    rng: &mut ChaCha8Rng,
    env_config: EnvConfig,
    seed: u64,
) -> anyhow::Result<VecNavEnv> {
    let agent_goals: Vec<usize> = agents
        .iter()
        .map(|&agent| plan.first_goal(agent, rng))
        .collect();
    let mut envs = VecNavEnv::new(plan.scene.clone(), &agent_goals, env_config, seed)
        .context("setting up the training environments")?;
    for (index, (&agent, &goal)) in agents.iter().zip(&agent_goals).enumerate() {
        if !plan.is_job_agent(agent) {
            envs.replace(index, plan.auxiliary_env(goal, env_config));
        } else if plan.is_rehearsal_agent(agent) {
            envs.replace(index, plan.job_env(goal, true, env_config));
        }
    }
    Ok(envs)
}

/// The environment of `agent`'s next episode, where an aid draws it; `None` restarts the
/// agent on its goal.
pub(super) fn next_episode(
    plan: &Plan,
    rng: &mut ChaCha8Rng,
    agent: usize,
    rehearsing: bool,
    env_config: EnvConfig,
) -> Option<NavEnv> {
    if !plan.is_job_agent(agent) {
        let goal = draw(rng, &plan.auxiliary_pool);
        return Some(plan.auxiliary_env(goal, env_config));
    }
    if rehearsing || plan.goals_outnumber_agents() {
        // A few agents rehearse every known goal (or chase every one of more goals than there
        // are agents), one episode at a time.
        let goals = if rehearsing {
            &plan.rehearsal_goals
        } else {
            &plan.goals
        };
        let goal = draw(rng, goals);
        return Some(plan.job_env(goal, rehearsing, env_config));
    }
    None
}
