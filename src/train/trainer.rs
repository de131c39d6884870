//! Async-USR (Siriwardhana et al., Algorithm 2): an advantage actor-critic whose policy
//! gradient uses the hybrid advantage λ·Âψ + ÂV, with a successor-feature head ψ trained by TD
//! on the pretrained φ, and ω trained alongside on the observed rewards. One update is
//! [`Trainer::step`]: rollout → n-step targets → hybrid advantage → losses → optimiser steps.
//!
//! The M agents are stepped together and their rollouts applied as one batched synchronous
//! update (A2C) rather than as M asynchronous per-thread updates (A3C): one batched
//! forward/backward is several times faster than M threads of batch-1 passes
//! (`docs/training.md`). On a CPU each of the job's cores runs a learner with its share of the
//! agents ([`super::learners`], [`super::run`] around this update).
//!
//! With [`Method::Baseline`](crate::domain::Method::Baseline) the same loop trains the siamese
//! A3C of Zhu et al.: λ = 0 and no ψ loss. The aids each live in a file of their own and enter
//! here through one interface, [`super::aid`] (their parameters, the frames a minibatch trains
//! on, a rollout's targets, the returns' rewards, loss terms by name). PPO is a mode of the
//! update, one call per phase ([`super::ppo`]: advantages, the passes over minibatches, the
//! policy term), and [`super::episodes`] chooses the episodes (auxiliary and rehearsal goals).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use super::aid::{Minibatch, RolloutView, Setup};
use super::aids::Aids;
use super::episodes;
use super::goals::RolloutGoals;
use super::learners::{sum_gradients, Learner, Summary};
use super::optimizers::Optimizers;
use super::phases::{Phase, PhaseTimes};
use super::phi_cache::PhiCache;
use super::plan::{Plan, Start};
use super::ppo;
use super::rollout::{self, RolloutBuffers};
use super::stats::{LossSums, MinibatchLosses};
use crate::domain::JobConfig;
use crate::env::{EnvConfig, EpisodeEnd, VecNavEnv};
use crate::nets::ActorCriticOutput;
use crate::nets::{FrameBank, REPR, REWARD};
use crate::nets::{HausrModel, RewardNet, ACTIONS, STACK};

/// Mixed into the seed of the auxiliary-goal draws, so they do not repeat the start states'.
const AUXILIARY_GOAL_STREAM: u64 = 0x9e37_79b9_7f4a_7c15;
/// Mixed into the seed of the action and minibatch draws.
const POLICY_STREAM: u64 = 0x6a09_e667_f3bc_c909;
/// Learner r's streams are the seed's mixed with r times this (learner 0 keeps the seed's).
const LEARNER_STREAM: u64 = 0xbb67_ae85_84ca_a73b;

/// One rollout's network outputs, recorded without gradients while the weights were fixed.
struct Rollout {
    goals: RolloutGoals,
    /// `[T, M]` log π of the actions taken.
    old_log_probs: Tensor,
    /// `[T, M]`
    values: Tensor,
    /// `[T, M, d]` the ψ head's output.
    psi: Tensor,
    /// `[M]` V of the state after the last step.
    bootstrap_value: Tensor,
    /// `[M, d]`
    bootstrap_psi: Tensor,
}

/// What the update trains on: a rollout's samples, advantages and targets, on the device.
struct Batch {
    size: i64,
    /// `[B, 4]` frame-stack indices of s_t (host).
    stacks: Tensor,
    actions: Tensor,
    old_log_probs: Tensor,
    advantages: Tensor,
    returns: Tensor,
    /// ψ's TD targets in the head's units (HAUSR only).
    psi_target: Option<Tensor>,
    /// φ(s_{t+1}) for ω's update (HAUSR only).
    phi_next: Option<Tensor>,
    rewards: Tensor,
    /// Distinct goals of the rollout: their stacks, frames and states; `slots` maps each
    /// sample to one of them.
    goal_stacks: Tensor,
    goal_frames: Tensor,
    goal_states: Tensor,
    slots: Tensor,
    /// `[B]` each sample's goal state.
    agent_goal_states: Tensor,
    lambda: f64,
    value_advantage_scale: f64,
    psi_advantage_scale: Option<f64>,
    rollout_goals: usize,
}

/// The hybrid advantage of a rollout and what ψ and ω train on.
struct SuccessorTargets {
    advantages: Tensor,
    psi_target: Option<Tensor>,
    phi_next: Option<Tensor>,
    psi_advantage_scale: Option<f64>,
}

/// One learner's training loop and everything it mutates. Alone, or as the lead of a group,
/// it also reports and writes checkpoints ([`super::run`], which keeps what the reports need);
/// a follower only learns.
pub(super) struct Trainer<'a> {
    pub(super) plan: &'a Plan,
    pub(super) config: &'a JobConfig,
    pub(super) learner: Learner<'a>,
    device: Device,
    bank: FrameBank,
    pub(super) model: HausrModel,
    pub(super) optimizers: Optimizers,
    /// The job's aids that are on ([`super::aids`]).
    pub(super) aids: Aids,
    phi_cache: PhiCache,
    /// Per local agent: whether it rehearses a known room.
    rehearsing: Vec<bool>,
    /// Global indices of this learner's agents, one per environment.
    agents: Vec<usize>,
    envs: VecNavEnv,
    env_config: EnvConfig,
    goal_rng: ChaCha8Rng,
    /// Draws actions and minibatch orders.
    policy_rng: ChaCha8Rng,
    buffers: RolloutBuffers,
    goal_slots: Vec<i64>,
    /// Per local agent: whether it acts through the scene-independent branch.
    independent: Vec<bool>,
    /// Per sample of the rollout: the branch it went through (see [`House::route`]).
    ///
    /// [`House::route`]: super::rooms::House::route
    routes: Vec<i64>,
    pub(super) steps: u64,
    pub(super) updates: u64,
    times: PhaseTimes,
}

impl<'a> Trainer<'a> {
    pub(super) fn new(plan: &'a Plan, learner: Learner<'a>) -> anyhow::Result<Trainer<'a>> {
        let config = &plan.config;
        let device = plan.device;
        tch::manual_seed(config.run.seed as i64);
        let bank = FrameBank::new(&plan.frames, device)?;
        let (steps, updates) = match &plan.start {
            Start::Resume(c) => (c.meta.steps, c.meta.updates),
            _ => (0, 0),
        };
        // A resumed run draws fresh episodes from a seed moved on by its progress.
        let seed = config.run.seed ^ (learner.rank as u64).wrapping_mul(LEARNER_STREAM) ^ steps;
        let agents = plan.agents_of(learner.rank);
        let rehearsing: Vec<bool> = agents.iter().map(|&a| plan.is_rehearsal_agent(a)).collect();
        // The networks first, then the aids: the order in which they draw initial weights.
        let (model, added) = Self::start_model(plan)?;
        let aids = Aids::new(&Setup {
            plan,
            device,
            seed,
            rehearsing: &rehearsing,
        })?;
        let optimizers = Optimizers::new(plan, &model, &added, &aids);
        let mut goal_rng = ChaCha8Rng::seed_from_u64(seed ^ AUXILIARY_GOAL_STREAM);
        let env_config = EnvConfig::training_with(config.run.max_steps);
        let envs = episodes::first_episodes(plan, &agents, &mut goal_rng, env_config, seed)?;
        let (t_max, local_agents) = (config.update.t_max, agents.len());
        Ok(Trainer {
            plan,
            config,
            learner,
            device,
            bank,
            phi_cache: PhiCache::new(config.net.feature_dim, device),
            rehearsing,
            model,
            optimizers,
            aids,
            independent: agents.iter().map(|&a| plan.is_independent(a)).collect(),
            agents,
            envs,
            env_config,
            goal_rng,
            policy_rng: ChaCha8Rng::seed_from_u64(seed ^ POLICY_STREAM),
            buffers: RolloutBuffers::new(t_max, local_agents),
            goal_slots: vec![0; t_max * local_agents],
            routes: vec![0; t_max * local_agents],
            steps,
            updates,
            times: PhaseTimes::default(),
        })
    }

    /// The networks as the run starts them, and the room branches added to a trained
    /// checkpoint's.
    fn start_model(plan: &Plan) -> anyhow::Result<(HausrModel, Vec<String>)> {
        let config = &plan.config;
        let mut model = HausrModel::with_rooms(
            &config.net,
            config.run.resolution,
            plan.device,
            &plan.branch_keys(),
        );
        let mut added = Vec::new();
        match &plan.start {
            Start::Resume(c) => model.load(&c.weights_path())?,
            Start::Trained(c) => added = model.load_adding_rooms(&c.weights_path())?,
            Start::Pretrained(c) => {
                model.load_groups(&c.weights_path(), &[REPR, REWARD])?;
                model.init_siamese_from_encoder();
            }
            Start::Fresh => {}
        }
        Ok((model, added))
    }

    /// One update of every learner: rollout, targets, the actor-critic's passes, ω.
    pub(super) fn step(&mut self) -> anyhow::Result<Summary> {
        let started = Instant::now();
        let (rollout, episodes) = self.rollout()?;
        let rolled_out = self.times.lap(Phase::Rollout, started);
        let batch = self.targets(rollout)?;
        self.times.lap(Phase::Targets, rolled_out);
        let learning_rate = self.learning_rate();
        let losses = self.update(&batch, learning_rate)?;
        let updated = Instant::now();
        let reward_loss = self.update_reward(&batch, learning_rate)?;
        self.times.lap(Phase::Reward, updated);
        self.times.end_update();
        self.updates += 1;
        Ok(Summary {
            episodes,
            losses,
            reward_loss,
            learning_rate,
            lambda: batch.lambda,
            value_advantage_scale: batch.value_advantage_scale,
            psi_advantage_scale: batch.psi_advantage_scale,
            rollout_goals: batch.rollout_goals,
            times: self.times.clone(),
        })
    }

    /// Steps this learner's agents `t_max` times with the current policy, recording into the
    /// buffers; returns the episodes that ended, marked whether they chased a job goal.
    fn rollout(&mut self) -> anyhow::Result<(Rollout, Vec<(bool, EpisodeEnd)>)> {
        let t_max = self.config.update.t_max;
        let agents = self.agents.len();
        let stack = STACK as usize;
        let mut goals = RolloutGoals::default();
        let mut now = Now::new(agents);
        let mut actions = vec![0i64; agents];
        let mut ended: Vec<EpisodeEnd> = Vec::new();
        let _no_grad = tch::no_grad_guard();
        let mut log_probs = Vec::with_capacity(t_max);
        let mut values = Vec::with_capacity(t_max);
        let mut psis = Vec::with_capacity(t_max);
        for t in 0..t_max {
            let output = self.heads_now(&mut goals, &mut now);
            let chosen = sample_actions(&mut self.policy_rng, &output.logits, &mut actions)?;
            let range = t * agents..(t + 1) * agents;
            self.goal_slots[range.clone()].copy_from_slice(&now.slots);
            self.routes[range.clone()].copy_from_slice(&now.routes);
            let buffers = &mut self.buffers;
            let stack_range = range.start * stack..range.end * stack;
            buffers.stacks[stack_range.clone()].copy_from_slice(&now.stacks);
            buffers.actions[range.clone()].copy_from_slice(&actions);
            buffers.goals[range.clone()].copy_from_slice(&now.goals);
            let ended_before = ended.len();
            self.envs.step(
                &actions,
                &mut buffers.rewards[range.clone()],
                &mut buffers.dones[range],
                &mut buffers.next_stacks[stack_range],
                &mut ended,
            );
            self.next_episodes(&ended[ended_before..]);
            log_probs.push(chosen);
            values.push(output.value);
            psis.push(output.psi);
        }
        // The heads on the state after the last step, which the returns bootstrap from.
        let last = self.heads_now(&mut goals, &mut now);
        // Every learner counts the whole job's frames, so they agree on when it ends.
        self.steps += (self.config.run.agents * t_max) as u64;
        let episodes = ended
            .into_iter()
            .map(|episode| (self.plan.is_job_agent(self.agents[episode.env]), episode))
            .collect();
        let rollout = Rollout {
            goals,
            old_log_probs: Tensor::stack(&log_probs, 0),
            values: Tensor::stack(&values, 0),
            psi: Tensor::stack(&psis, 0),
            bootstrap_value: last.value,
            bootstrap_psi: last.psi,
        };
        Ok((rollout, episodes))
    }

    /// The heads on every agent's state as the environments stand, towards its goal (each
    /// distinct goal embedded once into `goals`); `now` receives what they read. A rollout's
    /// steps and the bootstrap after its last are both this.
    fn heads_now(&self, goals: &mut RolloutGoals, now: &mut Now) -> ActorCriticOutput {
        let (model, bank) = (&self.model, &self.bank);
        self.envs.write_stack_indices(&mut now.stacks);
        self.envs.write_goals(&mut now.goals);
        let embed_goals = |states: &Tensor| model.ac.embed(&bank.goal_stacks(states));
        goals.slots(&now.goals, &mut now.slots, embed_goals);
        let agents = now.goals.len() as i64;
        let stacks = Tensor::from_slice(&now.stacks).reshape([agents, STACK]);
        let agent_goals = now.goals.iter().zip(&self.independent);
        for (route, (&goal, &independent)) in now.routes.iter_mut().zip(agent_goals) {
            *route = self.plan.house.route(goal, independent);
        }
        model.ac.heads_routed(
            &model.ac.embed(&bank.states(&stacks)),
            &goals.gather(&now.slots, self.device),
            &now.routes,
        )
    }

    /// Starts the next episode of each agent whose episode `ended`, where an aid draws it
    /// ([`episodes::next_episode`]); the others restart on their goal by themselves.
    fn next_episodes(&mut self, ended: &[EpisodeEnd]) {
        for episode in ended {
            let (agent, rehearsing) = (self.agents[episode.env], self.rehearsing[episode.env]);
            let (plan, env_config) = (self.plan, self.env_config);
            let next =
                episodes::next_episode(plan, &mut self.goal_rng, agent, rehearsing, env_config);
            if let Some(env) = next {
                self.envs.replace(episode.env, env);
            }
        }
    }

    /// Returns, ÂV, Âψ and ψ's targets of a rollout: the batch the update trains on.
    fn targets(&mut self, rollout: Rollout) -> anyhow::Result<Batch> {
        let config = self.config;
        let (t_max, agents) = (config.update.t_max, self.agents.len());
        let gamma = config.update.gamma;
        let (device, buffers) = (self.device, &self.buffers);
        let size = (agents * t_max) as i64;
        // Each distinct goal of the rollout is embedded once per minibatch, with gradients.
        let goal_states = rollout.goals.states_tensor();
        let goal_stacks = self.bank.goal_stacks(&goal_states);
        let goal_frames = self.bank.goal_frames(&goal_states);
        let slots = Tensor::from_slice(&self.goal_slots).to_device(device);
        let agent_goal_states =
            Tensor::from_slice(&buffers.goals.iter().map(|&g| g as i64).collect::<Vec<_>>())
                .to_device(device);
        let bootstrap: Vec<f32> = Vec::try_from(rollout.bootstrap_value.to_device(Device::Cpu))?;
        let stacks = Tensor::from_slice(&buffers.stacks).reshape([size, STACK]);
        let view = RolloutView {
            plan: self.plan,
            bank: &self.bank,
            buffers,
            stacks: &stacks,
            goal_stacks: &goal_stacks,
            slots: &slots,
            routes: &self.routes,
        };
        self.aids.prepare(&view);
        // Shaping enters the value path only: ω keeps predicting the task's reward.
        let value_rewards = self.aids.value_rewards(&view);
        let returns_host =
            rollout::n_step_returns(&value_rewards, &buffers.dones, &bootstrap, gamma as f32);
        let returns = Tensor::from_slice(&returns_host).to_device(device);
        let value_advantage = &returns - rollout.values.reshape([size]);
        let lambda = if self.plan.uses_psi() {
            config.lambda_at(self.updates)
        } else {
            0.0
        };
        let value_advantage_scale = value_advantage.abs().mean(Kind::Float).double_value(&[]);
        let successor = tch::no_grad(|| {
            self.successor_targets(&rollout, &goal_frames, &slots, &value_advantage, lambda)
        });
        let advantages = ppo::advantages(&config.update, &self.learner, successor.advantages)?;
        let buffers = &self.buffers;
        Ok(Batch {
            size,
            stacks,
            actions: Tensor::from_slice(&buffers.actions).to_device(device),
            old_log_probs: rollout.old_log_probs.reshape([size]),
            advantages,
            returns,
            psi_target: successor.psi_target,
            phi_next: successor.phi_next,
            rewards: Tensor::from_slice(&buffers.rewards).to_device(device),
            goal_stacks,
            goal_frames,
            goal_states: goal_states.to_device(device),
            slots,
            agent_goal_states,
            lambda,
            value_advantage_scale,
            psi_advantage_scale: successor.psi_advantage_scale,
            rollout_goals: rollout.goals.len(),
        })
    }

    /// The hybrid advantage λ·Âψ + ÂV with ψ's TD targets and φ(s_{t+1}) (HAUSR), or ÂV
    /// alone (the baseline). Âψ = ψ-predicted return under ω, per the paper's eq. 9.
    fn successor_targets(
        &mut self,
        rollout: &Rollout,
        goal_frames: &Tensor,
        slots: &Tensor,
        value_advantage: &Tensor,
        lambda: f64,
    ) -> SuccessorTargets {
        if !self.plan.uses_psi() {
            return SuccessorTargets {
                advantages: value_advantage.shallow_clone(),
                psi_target: None,
                phi_next: None,
                psi_advantage_scale: None,
            };
        }
        let config = self.config;
        let (t_max, agents) = (config.update.t_max as i64, self.agents.len() as i64);
        let (size, d, gamma) = (t_max * agents, config.net.feature_dim, config.update.gamma);
        let buffers = &self.buffers;
        let dones = Tensor::from_slice(&buffers.dones).to_device(self.device);
        // The head predicts ψ in the units `psi_scale` says; Âψ and the TD targets are
        // computed on ψ itself, and the target goes back into the head's units.
        let psi_scale = config.psi_scale();
        let psi = &rollout.psi * psi_scale;
        let bootstrap_psi = &rollout.bootstrap_psi * psi_scale;
        let (model, bank) = (&self.model, &self.bank);
        let phi_next = self.phi_cache.phi(&buffers.next_stacks, |stacks| {
            model.repr.phi(&bank.states(stacks))
        });
        let omega = model.reward.omega(goal_frames).index_select(0, slots);
        let target = rollout::psi_targets(
            &phi_next.reshape([t_max, agents, d]),
            &dones.reshape([t_max, agents]),
            &bootstrap_psi,
            gamma,
        )
        .reshape([size, d]);
        let psi_advantage = if config.successor.psi_advantage_n_step {
            rollout::psi_advantage_n_step(&target, &psi.reshape([size, d]), &omega)
        } else {
            rollout::psi_advantage(
                &phi_next,
                &psi.reshape([size, d]),
                &rollout::shift_next(&psi, &bootstrap_psi).reshape([size, d]),
                &dones,
                &omega,
                gamma,
            )
        };
        // What λ weighs: Âψ's size beside ÂV's says how much of the policy gradient the
        // successor features steer.
        let psi_advantage_scale = Some(psi_advantage.abs().mean(Kind::Float).double_value(&[]));
        SuccessorTargets {
            advantages: psi_advantage * lambda + value_advantage,
            psi_target: Some(target / psi_scale),
            phi_next: Some(phi_next),
            psi_advantage_scale,
        }
    }

    /// The learning rate of the update about to run, annealed over the budget when asked.
    fn learning_rate(&self) -> f64 {
        let update = &self.config.update;
        if update.anneal_learning_rate {
            let frames = (self.config.run.agents * update.t_max) as u64;
            let done = (self.steps - frames) as f64 / self.config.run.steps as f64;
            update.learning_rate * (1.0 - done).max(0.0)
        } else {
            update.learning_rate
        }
    }

    /// One pass over the batch (the paper), or PPO's several passes over shuffled minibatches.
    fn update(&mut self, batch: &Batch, learning_rate: f64) -> anyhow::Result<LossSums> {
        let rank = self.learner.rank;
        let schedule = ppo::schedule(self.plan, rank, batch.size, &mut self.policy_rng);
        let mut sums = LossSums::default();
        for samples in &schedule {
            self.minibatch_step(batch, samples, learning_rate, &mut sums)?;
        }
        Ok(sums)
    }

    /// The loss on the samples at `samples`, then the group's summed gradient (this learner's
    /// weighted by its weight) and the optimiser step, each phase timed.
    fn minibatch_step(
        &mut self,
        batch: &Batch,
        samples: &ppo::Samples,
        learning_rate: f64,
        sums: &mut LossSums,
    ) -> anyhow::Result<()> {
        let started = Instant::now();
        let weight = samples.weight;
        let (mut loss, terms) = self.minibatch_loss(batch, &samples.samples, samples.clip);
        let computed = self.times.lap(Phase::Forward, started);
        self.optimizers.zero_actor_critic();
        let zeroed = self.times.lap(Phase::Optimizer, computed);
        // Weighted here, so that the group's sum of the gradients is the minibatch's mean.
        if weight != 1.0 {
            loss *= weight;
        }
        loss.backward();
        let backward = self.times.lap(Phase::Backward, zeroed);
        sum_gradients(&self.learner, &mut self.optimizers.actor_critic_side())?;
        let summed = self.times.lap(Phase::Exchange, backward);
        let grad_norm =
            (self.optimizers).step_actor_critic(self.config.update.grad_clip, learning_rate);
        self.times.lap(Phase::Optimizer, summed);
        sums.add(&MinibatchLosses {
            policy: &terms.policy,
            value: &terms.value,
            terms: &terms.named,
            entropy: &terms.entropy,
            grad_norm,
        });
        Ok(())
    }

    /// Algorithm 2's loss on the samples at `samples`: the policy gradient with the hybrid
    /// advantage, V's and ψ's regressions and the entropy bonus, plus each aid's term.
    fn minibatch_loss(
        &mut self,
        batch: &Batch,
        samples: &[i64],
        clip: Option<f64>,
    ) -> (Tensor, Terms) {
        let config = self.config;
        let index = Tensor::from_slice(samples);
        let index_device = index.to_device(self.device);
        let routes: Vec<i64> = samples.iter().map(|&i| self.routes[i as usize]).collect();
        let minibatch_stacks = batch.stacks.index_select(0, &index);
        let goal_stacks = self.aids.frames(batch.goal_stacks.shallow_clone());
        let states = self.aids.frames(self.bank.states(&minibatch_stacks));
        let model = &self.model;
        let goal_features = model.ac.embed(&goal_stacks);
        let state_features = model.ac.embed(&states);
        let output = model.ac.heads_routed(
            &state_features,
            &goal_features.index_select(0, &batch.slots.index_select(0, &index_device)),
            &routes,
        );
        let log_probs = output.logits.log_softmax(-1, Kind::Float);
        let chosen = log_probs
            .gather(
                1,
                &batch.actions.index_select(0, &index_device).unsqueeze(-1),
                false,
            )
            .squeeze_dim(-1);
        let advantage = batch.advantages.index_select(0, &index_device);
        let policy = ppo::policy_loss(
            &chosen,
            &advantage,
            || batch.old_log_probs.index_select(0, &index_device),
            clip,
        );
        let value = (&output.value - batch.returns.index_select(0, &index_device))
            .square()
            .mean(Kind::Float);
        let entropy = -(log_probs.exp() * &log_probs)
            .sum_dim_intlist([-1].as_slice(), false, Kind::Float)
            .mean(Kind::Float);
        let mut loss =
            &policy + &value * config.update.value_weight - &entropy * config.update.entropy_beta;
        let mut named = Vec::new();
        if let Some(target) = &batch.psi_target {
            // Averaged over ψ's dimensions, so its weight means the same at any width.
            let psi = (&output.psi - target.index_select(0, &index_device))
                .square()
                .mean(Kind::Float);
            loss += &psi * config.successor.psi_weight;
            named.push(("psi_loss", psi));
        }
        named.extend(self.aids.add_terms(
            &mut loss,
            &Minibatch {
                plan: self.plan,
                bank: &self.bank,
                buffers: &self.buffers,
                samples,
                index: &index_device,
                stacks: &minibatch_stacks,
                state_features: &state_features,
                goal_features: &goal_features,
                goal_states: &batch.goal_states,
                shared: &output.shared,
                agent_goals: &batch.agent_goal_states,
                log_probs: &log_probs,
            },
        ));
        let terms = Terms {
            policy,
            value,
            entropy,
            named,
        };
        (loss, terms)
    }

    /// ω keeps training on the rewards seen, against the frozen φ (Algorithm 1's loss).
    fn update_reward(&mut self, batch: &Batch, learning_rate: f64) -> anyhow::Result<Option<f64>> {
        let Some(phi_next) = batch.phi_next.as_ref() else {
            return Ok(None);
        };
        let omega = self
            .model
            .reward
            .omega(&batch.goal_frames)
            .index_select(0, &batch.slots);
        let loss = (&batch.rewards - RewardNet::predict(phi_next, &omega))
            .square()
            .mean(Kind::Float);
        let optimizer = &mut self.optimizers.reward;
        optimizer.zero_grad();
        let weight = self.agents.len() as f64 / self.config.run.agents as f64;
        (&loss * weight).backward();
        sum_gradients(&self.learner, &mut [&mut *optimizer])?;
        optimizer.clip_grad_norm(self.config.update.grad_clip);
        optimizer.step(learning_rate);
        Ok(Some(loss.double_value(&[])))
    }
}

/// Every agent's frame-stack indices, goal, goal slot and branch as the environments stand.
struct Now {
    stacks: Vec<i64>,
    goals: Vec<usize>,
    slots: Vec<i64>,
    routes: Vec<i64>,
}

impl Now {
    fn new(agents: usize) -> Now {
        Now {
            stacks: vec![0; agents * STACK as usize],
            goals: vec![0; agents],
            slots: vec![0; agents],
            routes: vec![0; agents],
        }
    }
}

/// The loss terms of one minibatch, for the report.
struct Terms {
    policy: Tensor,
    value: Tensor,
    entropy: Tensor,
    /// ψ's term and the aids', by the names they are reported under.
    named: Vec<(&'static str, Tensor)>,
}

/// Draws each agent's action from the policy's `logits` `[M, 4]` into `actions`; the log π of
/// the actions drawn.
fn sample_actions(
    rng: &mut ChaCha8Rng,
    logits: &Tensor,
    actions: &mut [i64],
) -> anyhow::Result<Tensor> {
    let probabilities: Vec<f32> = Vec::try_from(
        logits
            .softmax(-1, Kind::Float)
            .to_device(Device::Cpu)
            .reshape([-1]),
    )?;
    for (action, p) in actions
        .iter_mut()
        .zip(probabilities.chunks_exact(ACTIONS as usize))
    {
        *action = sample(rng, p);
    }
    let taken = Tensor::from_slice(actions).to_device(logits.device());
    Ok(logits
        .log_softmax(-1, Kind::Float)
        .gather(1, &taken.unsqueeze(-1), false)
        .squeeze_dim(-1))
}

/// An index drawn from the distribution `p` (probabilities summing to about one).
fn sample(rng: &mut ChaCha8Rng, p: &[f32]) -> i64 {
    let u = rng.gen::<f32>() * p.iter().sum::<f32>();
    let mut cumulative = 0.0;
    for (i, &pi) in p.iter().enumerate() {
        cumulative += pi;
        if u < cumulative {
            return i as i64;
        }
    }
    (p.len() - 1) as i64
}
