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

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use rand::SeedableRng;

    use std::sync::Arc;

    use super::*;
    use crate::domain::{DeviceChoice, JobConfig, Method};
    use crate::scene::render::{generate, RenderOptions};
    use crate::train::{NoProgress, Room};

    /// What the auxiliary agents draw, observed: every goal the plan draws for them over many
    /// episodes, at the start and at each episode's end, is a reachable state that is not held
    /// out, and every such state is drawn.
    #[test]
    fn auxiliary_agents_never_draw_a_held_out_goal() {
        let options = RenderOptions {
            width: 64,
            height: 48,
            ..RenderOptions::default()
        };
        let scene = Arc::new(generate("tiny", &options).unwrap());
        let held_out = [25, 30];
        let mut config = JobConfig::default();
        config.run.agents = 8;
        config.run.device = DeviceChoice::Cpu;
        config.run.resolution = 36;
        config.goals.auxiliary_goals = 0.5;
        config.goals.held_out_goals = held_out.to_vec();
        let out = tempfile::tempdir().unwrap();
        let room = Room::new("tiny", scene.clone(), vec![3, 10]);
        let plan = Plan::new(
            &[room],
            &[],
            Method::Hausr,
            &config,
            None,
            out.path(),
            &mut NoProgress,
        )
        .unwrap();
        assert_eq!(plan.auxiliary_agents, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let env_config = EnvConfig::default();
        let mut drawn = BTreeSet::new();
        for _ in 0..500 {
            for agent in 4..8 {
                drawn.insert(plan.first_goal(agent, &mut rng));
                drawn.insert(next_episode_goal(&plan, &mut rng, agent, env_config));
            }
        }
        let allowed: BTreeSet<usize> = (0..scene.len())
            .filter(|g| !held_out.contains(g) && !scene.start_states(*g).is_empty())
            .collect();
        assert!(
            drawn.iter().all(|g| !held_out.contains(g)),
            "held-out goals drawn: {drawn:?}"
        );
        assert_eq!(drawn, allowed);
    }

    /// The goal of the episode the plan gives an auxiliary agent next.
    fn next_episode_goal(
        plan: &Plan,
        rng: &mut ChaCha8Rng,
        agent: usize,
        env_config: EnvConfig,
    ) -> usize {
        next_episode(plan, rng, agent, false, env_config)
            .expect("an auxiliary agent always gets a new episode")
            .goal()
    }
}
