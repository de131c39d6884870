//! Async-USR (Siriwardhana et al., Algorithm 2): an advantage actor-critic whose policy
//! gradient uses the hybrid advantage λ·Âψ + ÂV, with a successor-feature head ψ trained by TD
//! on the pretrained φ, and ω trained alongside on the observed rewards.
//!
//! The M agents are stepped together and their rollouts applied as one batched synchronous
//! update (A2C) rather than as M asynchronous per-thread updates (A3C): one batched
//! forward/backward over M·t_max samples is several times faster than M threads each running
//! batch-1 passes (measured in `docs/training.md`). On a CPU the job's `threads` cores each run
//! a learner with its own share of the agents and a one-thread libtorch, and the learners sum
//! their gradients before every optimiser step ([`super::group`]): one update over all M
//! agents, computed on every core, where libtorch's own threads would wait at the barriers of
//! these small layers.
//!
//! With [`Method::Baseline`] the same loop trains the siamese A3C of Zhu et al.: λ = 0 and no
//! ψ loss.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{mpsc, Arc};
use std::time::Instant;

use anyhow::Context;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};

use super::checkpoint;
use super::distill::{Teacher, TeacherTargets};
use super::goals::RolloutGoals;
use super::group::{Aborted, Group};
use super::phases::{Phase, PhaseTimes};
use super::phi_cache::PhiCache;
use super::plan::{draw, Plan, Start};
use super::pose::PoseHeads;
use super::progress::Progress;
use super::rmsprop::RmsProp;
use super::rollout::{self, RolloutBuffers};
use super::rooms::Room;
use super::stats::{LossSums, MinibatchLosses, TrainingStats};
use super::Stopped;
use crate::env::{EnvConfig, EpisodeEnd, VecNavEnv};
use crate::nets::model::{branch_source, FrameBank, ACTOR_CRITIC, REPR, REWARD};
use crate::nets::{HausrModel, RewardNet, ACTIONS, STACK};
use crate::scene::Scene;
use crate::spec::{CheckpointMeta, JobConfig, Method, ProgressReport};

/// Mixed into the seed of the auxiliary-goal draws, so they do not repeat the start states'.
const AUXILIARY_GOAL_STREAM: u64 = 0x9e37_79b9_7f4a_7c15;
/// Mixed into the seed of the action and minibatch draws.
const POLICY_STREAM: u64 = 0x6a09_e667_f3bc_c909;
/// Learner r's streams are the seed's mixed with r times this (learner 0 keeps the seed's).
const LEARNER_STREAM: u64 = 0xbb67_ae85_84ca_a73b;

/// Trains (or fine-tunes) the actor-critic on `goals` of one scene and writes checkpoints into
/// `out`: [`train_rooms`] with one room, keyed by the scene's name.
pub fn train(
    scene: &Arc<Scene>,
    goals: &[usize],
    method: Method,
    config: &JobConfig,
    init: Option<&Path>,
    out: &Path,
    progress: &mut dyn Progress,
) -> anyhow::Result<CheckpointMeta> {
    let room = Room::new(scene.name(), scene.clone(), goals.to_vec());
    train_rooms(&[room], &[], method, config, init, out, progress)
}

/// Trains (or fine-tunes) the actor-critic over `rooms` and writes checkpoints into `out`.
///
/// `init` is where the networks start: a pretrain checkpoint (its encoder also seeds the
/// siamese tower), or for fine-tuning a trained checkpoint (with its optimizer state when the
/// shapes match). If `out` already holds an unfinished checkpoint of the same kind, training
/// resumes from it instead: weights, optimizer state and step count.
///
/// A fine-tune may add rooms the checkpoint never saw: the state representation first adapts
/// to their views, each gets a branch, and the checkpoint's other rooms, which must be among
/// `rehearsal`, keep training on their goals with a share of the agents.
pub fn train_rooms(
    rooms: &[Room],
    rehearsal: &[Room],
    method: Method,
    config: &JobConfig,
    init: Option<&Path>,
    out: &Path,
    progress: &mut dyn Progress,
) -> anyhow::Result<CheckpointMeta> {
    let plan = Plan::new(rooms, rehearsal, method, config, init, out, progress)?;
    if plan.learners == 1 {
        return Trainer::new(&plan, Learner::alone())?.lead(progress);
    }
    let group = Group::new(plan.learners);
    let (to_lead, from_followers) = mpsc::channel();
    // Built one after another on this thread: each seeds libtorch's generator before drawing
    // its initial weights, so every learner starts from the same ones.
    let lead = Trainer::new(&plan, Learner::lead(&group, from_followers))?;
    let followers = (1..plan.learners)
        .map(|rank| Trainer::new(&plan, Learner::follower(rank, &group, to_lead.clone())))
        .collect::<anyhow::Result<Vec<_>>>()?;
    drop(to_lead);
    std::thread::scope(|scope| {
        let handles: Vec<_> = followers
            .into_iter()
            .map(|follower| scope.spawn(move || follower.follow()))
            .collect();
        let led = lead.lead(progress);
        // A follower's own failure is the cause when the lead only saw the group break.
        let mut cause = None;
        for handle in handles {
            match handle.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) if e.downcast_ref::<Aborted>().is_none() => {
                    cause.get_or_insert(e);
                }
                Ok(Err(_)) => {}
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
        match (led, cause) {
            (Err(e), Some(cause)) if e.downcast_ref::<Aborted>().is_some() => Err(cause),
            (led, _) => led,
        }
    })
}

/// Which learner a [`Trainer`] is, and how it reaches the others of its job.
struct Learner<'g> {
    rank: usize,
    group: Option<&'g Group>,
    /// A follower's line to the lead, which reports and checkpoints for the job.
    to_lead: Option<mpsc::Sender<Summary>>,
    from_followers: Option<mpsc::Receiver<Summary>>,
}

impl<'g> Learner<'g> {
    fn alone() -> Learner<'g> {
        Learner {
            rank: 0,
            group: None,
            to_lead: None,
            from_followers: None,
        }
    }

    fn lead(group: &'g Group, from_followers: mpsc::Receiver<Summary>) -> Learner<'g> {
        Learner {
            rank: 0,
            group: Some(group),
            to_lead: None,
            from_followers: Some(from_followers),
        }
    }

    fn follower(rank: usize, group: &'g Group, to_lead: mpsc::Sender<Summary>) -> Learner<'g> {
        Learner {
            rank,
            group: Some(group),
            to_lead: Some(to_lead),
            from_followers: None,
        }
    }

    /// Sums `data` over the learners (a no-op alone).
    fn all_reduce(&self, data: &mut [f32]) -> Result<(), Aborted> {
        match self.group {
            Some(group) => group.all_reduce(self.rank, data),
            None => Ok(()),
        }
    }
}

/// What one learner's update saw, for the lead's report.
struct Summary {
    /// Episodes that ended, each marked whether its agent chased one of the job's goals.
    episodes: Vec<(bool, EpisodeEnd)>,
    losses: LossSums,
    reward_loss: Option<f64>,
    value_advantage_scale: f64,
    psi_advantage_scale: Option<f64>,
    rollout_goals: usize,
    /// The learner's time per phase since the run started.
    times: PhaseTimes,
}

/// The optimisers of a run: the actor-critic's, ω's, and the pose heads' when they are on.
struct Optimizers {
    actor_critic: RmsProp,
    reward: RmsProp,
    pose: Option<RmsProp>,
}

impl Optimizers {
    /// The optimizers whose state a checkpoint keeps.
    fn all(&self) -> Vec<&RmsProp> {
        let mut all = vec![&self.actor_critic, &self.reward];
        all.extend(self.pose.as_ref());
        all
    }
}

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
    /// The checkpoint's policy on the rehearsal agents' samples, when the job distils.
    teacher: Option<TeacherTargets>,
}

/// One learner's training loop and everything it mutates. Alone, or as the lead of a group,
/// it also reports and writes checkpoints; a follower only learns.
struct Trainer<'a> {
    plan: &'a Plan,
    config: &'a JobConfig,
    learner: Learner<'a>,
    device: Device,
    bank: FrameBank,
    model: HausrModel,
    optimizers: Optimizers,
    pose_heads: Option<PoseHeads>,
    phi_cache: PhiCache,
    /// The checkpoint's policy, frozen, when the job distils it into its rehearsal.
    teacher: Option<Teacher>,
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
    routes: Vec<i64>,
    stats: TrainingStats,
    auxiliary_stats: TrainingStats,
    /// The job's episodes room by room, when there are several rooms.
    room_stats: Vec<TrainingStats>,
    steps: u64,
    updates: u64,
    started: Instant,
    steps_at_start: u64,
    next_report: u64,
    next_checkpoint: u64,
    last_losses: BTreeMap<String, f64>,
    times: PhaseTimes,
}

impl<'a> Trainer<'a> {
    fn new(plan: &'a Plan, learner: Learner<'a>) -> anyhow::Result<Trainer<'a>> {
        let config = &plan.config;
        let device = plan.device;
        tch::manual_seed(config.run.seed as i64);
        let bank = FrameBank::new(&plan.frames, device);
        let mut model = HausrModel::with_rooms(
            &config.net,
            config.run.resolution,
            device,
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
        let (optimizers, pose_heads) = Self::optimizers(plan, &model, &added, device);
        let (steps, updates) = match &plan.start {
            Start::Resume(c) => (c.meta.steps, c.meta.updates),
            _ => (0, 0),
        };
        // A resumed run draws fresh episodes from a seed moved on by its progress.
        let seed = config.run.seed ^ (learner.rank as u64).wrapping_mul(LEARNER_STREAM) ^ steps;
        let mut goal_rng = ChaCha8Rng::seed_from_u64(seed ^ AUXILIARY_GOAL_STREAM);
        let agents = plan.agents_of(learner.rank);
        let agent_goals: Vec<usize> = agents
            .iter()
            .map(|&agent| plan.first_goal(agent, &mut goal_rng))
            .collect();
        let env_config = EnvConfig::training_with(config.run.max_steps);
        let mut envs = VecNavEnv::new(plan.scene.clone(), &agent_goals, env_config, seed)
            .context("setting up the training environments")?;
        for (index, (&agent, &goal)) in agents.iter().zip(&agent_goals).enumerate() {
            if !plan.is_job_agent(agent) {
                envs.replace(index, plan.auxiliary_env(goal, env_config));
            } else if plan.is_rehearsal_agent(agent) {
                envs.replace(index, plan.job_env(goal, true, env_config));
            }
        }
        let (t_max, local_agents) = (config.update.t_max, agents.len());
        let independent = agents.iter().map(|&a| plan.is_independent(a)).collect();
        let rehearsing = agents.iter().map(|&a| plan.is_rehearsal_agent(a)).collect();
        let teacher = match &plan.teacher_weights {
            Some(weights) => Some(Teacher::new(
                weights,
                &config.net,
                config.run.resolution,
                &plan.branch_keys(),
                device,
            )?),
            None => None,
        };
        Ok(Trainer {
            plan,
            config,
            learner,
            device,
            bank,
            phi_cache: PhiCache::new(config.net.feature_dim, device),
            teacher,
            rehearsing,
            model,
            optimizers,
            pose_heads,
            agents,
            envs,
            env_config,
            goal_rng,
            policy_rng: ChaCha8Rng::seed_from_u64(seed ^ POLICY_STREAM),
            buffers: RolloutBuffers::new(t_max, local_agents),
            goal_slots: vec![0; t_max * local_agents],
            independent,
            routes: vec![0; t_max * local_agents],
            stats: TrainingStats::default(),
            auxiliary_stats: TrainingStats::default(),
            room_stats: if plan.house.rooms.len() > 1 {
                plan.house
                    .rooms
                    .iter()
                    .map(|_| TrainingStats::default())
                    .collect()
            } else {
                Vec::new()
            },
            steps,
            updates,
            started: Instant::now(),
            steps_at_start: steps,
            next_report: steps + config.run.report_every,
            next_checkpoint: steps + config.run.checkpoint_every,
            last_losses: BTreeMap::new(),
            times: PhaseTimes::default(),
        })
    }

    /// The optimizers (and pose heads), with the state of the checkpoint the run starts from
    /// when it has one of the same shapes. The `added` room branches, which start as copies of
    /// the scene-independent branch, start from its optimizer state too.
    fn optimizers(
        plan: &Plan,
        model: &HausrModel,
        added: &[String],
        device: Device,
    ) -> (Optimizers, Option<PoseHeads>) {
        let update = &plan.config.update;
        let rmsprop = |params| RmsProp::new(params, update.rmsprop_decay, update.rmsprop_epsilon);
        let mut ac_parameters = model.group(ACTOR_CRITIC);
        if plan.config.aids.freeze_siamese {
            let siamese = format!("{ACTOR_CRITIC}.siamese.");
            ac_parameters.retain_mut(|(name, variable)| {
                let frozen = name.starts_with(&siamese);
                if frozen {
                    // No gradient flows into the tower, which also saves its backward pass.
                    let _ = variable.set_requires_grad(false);
                }
                !frozen
            });
        }
        let mut actor_critic = rmsprop(ac_parameters);
        if !plan.new_branches.is_empty() {
            let share = plan.config.rooms.shared_layers_rate;
            let own = format!("{ACTOR_CRITIC}.scene.");
            actor_critic.share_rates(|name| {
                let new = plan.new_branches.iter().any(|b| name.starts_with(b));
                if new || name.starts_with(&own) {
                    1.0
                } else {
                    share
                }
            });
        }
        let reward = rmsprop(model.group(REWARD));
        let net = &plan.config.net;
        let pose_heads = plan
            .uses_pose()
            .then(|| PoseHeads::new(&plan.scene, net.feature_dim, net.hidden_dim, device));
        let mut optimizers = Optimizers {
            actor_critic,
            reward,
            pose: pose_heads.as_ref().map(|heads| rmsprop(heads.parameters())),
        };
        let saved = match &plan.start {
            Start::Resume(c) | Start::Trained(c) => Some(c.optimizer_path()),
            Start::Pretrained(c) => Some(c.optimizer_path()).filter(|p| p.is_file()),
            Start::Fresh => None,
        };
        if let Some(Ok(mut saved)) = saved.map(Tensor::read_safetensors) {
            let aliases: Vec<(String, Tensor)> = added
                .iter()
                .filter_map(|name| {
                    let source = format!("rmsprop.{}", branch_source(name)?);
                    let (_, state) = saved.iter().find(|(n, _)| *n == source)?;
                    Some((format!("rmsprop.{name}"), state.shallow_clone()))
                })
                .collect();
            saved.extend(aliases);
            optimizers.actor_critic.load_state(&saved);
            optimizers.reward.load_state(&saved);
            if let (Some(heads), Some(optimizer)) = (&pose_heads, optimizers.pose.as_mut()) {
                heads.load(&saved);
                optimizer.load_state(&saved);
            }
        }
        (optimizers, pose_heads)
    }

    /// resume → rollout → targets → update → report → checkpoint, until the budget is spent.
    fn lead(mut self, progress: &mut dyn Progress) -> anyhow::Result<CheckpointMeta> {
        let leaving = self.learner.group.map(Group::guard);
        self.plan.use_threads();
        let total = self.config.run.steps;
        while self.steps < total {
            let summary = self.step()?;
            self.gather(summary)?;
            if self.steps >= self.next_report || self.steps >= total {
                self.next_report = self.steps + self.config.run.report_every;
                self.report(progress);
            }
            if self.agree_to_stop(progress.should_stop())? {
                self.checkpoint(self.steps.min(total), progress)?;
                return Err(Stopped { steps: self.steps }.into());
            }
            if self.steps >= self.next_checkpoint && self.steps < total {
                self.next_checkpoint = self.steps + self.config.run.checkpoint_every;
                self.checkpoint(self.steps, progress)?;
            }
        }
        // The adapted networks served the start only; the finished checkpoint holds them.
        let adapted = super::adapt::adapted_dir(&self.plan.out);
        if adapted.exists() {
            std::fs::remove_dir_all(&adapted)
                .with_context(|| format!("removing {}", adapted.display()))?;
        }
        let meta = self.checkpoint(self.steps, progress)?;
        if let Some(guard) = leaving {
            guard.disarm();
        }
        Ok(meta)
    }

    /// A follower's loop: the lead's without reports and checkpoints.
    fn follow(mut self) -> anyhow::Result<()> {
        let group = self.learner.group.expect("a follower belongs to a group");
        let leaving = group.guard();
        self.plan.use_threads();
        while self.steps < self.config.run.steps {
            let summary = self.step()?;
            let to_lead = self
                .learner
                .to_lead
                .as_ref()
                .expect("a follower has a lead");
            to_lead.send(summary).map_err(|_| Aborted)?;
            if self.agree_to_stop(false)? {
                break;
            }
        }
        leaving.disarm();
        Ok(())
    }

    /// One update of every learner: rollout, targets, the actor-critic's passes, ω.
    fn step(&mut self) -> anyhow::Result<Summary> {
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
        self.last_losses = BTreeMap::from([
            ("learning_rate".to_string(), learning_rate),
            ("lambda".to_string(), batch.lambda),
        ]);
        Ok(Summary {
            episodes,
            losses,
            reward_loss,
            value_advantage_scale: batch.value_advantage_scale,
            psi_advantage_scale: batch.psi_advantage_scale,
            rollout_goals: batch.rollout_goals,
            times: self.times.clone(),
        })
    }

    /// The lead's view of the update: its own summary and every follower's, merged.
    fn gather(&mut self, own: Summary) -> anyhow::Result<()> {
        let mut summaries = vec![own];
        if let Some(followers) = &self.learner.from_followers {
            for _ in 1..self.plan.learners {
                summaries.push(followers.recv().map_err(|_| Aborted)?);
            }
        }
        let n = summaries.len() as f64;
        let mut losses = LossSums::default();
        let (mut value_scale, mut psi_scale, mut goals) = (0.0, None, 0.0);
        let mut reward_loss = None;
        for summary in &summaries {
            for (job, episode) in &summary.episodes {
                if *job {
                    self.stats.record(episode);
                    if let Some(room) = self
                        .room_stats
                        .get_mut(self.plan.house.room_of(episode.goal))
                    {
                        room.record(episode);
                    }
                } else {
                    self.auxiliary_stats.record(episode);
                }
            }
            losses.merge(&summary.losses);
            value_scale += summary.value_advantage_scale / n;
            if let Some(scale) = summary.psi_advantage_scale {
                *psi_scale.get_or_insert(0.0) += scale / n;
            }
            if let Some(loss) = summary.reward_loss {
                *reward_loss.get_or_insert(0.0) += loss / n;
            }
            goals += summary.rollout_goals as f64 / n;
        }
        let recorded = &mut self.last_losses;
        recorded.extend(losses.means());
        recorded.extend(PhaseTimes::metrics(
            &summaries.iter().map(|s| &s.times).collect::<Vec<_>>(),
        ));
        // Each is embedded, with gradients, in every minibatch of a learner: part of an
        // update's cost.
        recorded.insert("rollout_goals".into(), goals);
        recorded.insert("value_advantage_abs".into(), value_scale);
        if let Some(scale) = psi_scale {
            recorded.insert("psi_advantage_abs".into(), scale);
        }
        if let Some(loss) = reward_loss {
            recorded.insert("reward_loss".into(), loss);
        }
        Ok(())
    }

    /// Whether the job stops now: the lead's word (`stop`), heard by every learner.
    fn agree_to_stop(&mut self, stop: bool) -> Result<bool, Aborted> {
        if self.learner.group.is_none() {
            return Ok(stop);
        }
        let mut flag = [if stop { 1.0 } else { 0.0 }];
        self.learner.all_reduce(&mut flag)?;
        Ok(flag[0] > 0.0)
    }

    /// Steps this learner's agents `t_max` times with the current policy, recording into the
    /// buffers; returns the episodes that ended, marked whether they chased a job goal.
    fn rollout(&mut self) -> anyhow::Result<(Rollout, Vec<(bool, EpisodeEnd)>)> {
        let t_max = self.config.update.t_max;
        let agents = self.agents.len();
        let mut goals = RolloutGoals::default();
        let mut stack_now = vec![0i64; agents * STACK as usize];
        let mut goal_now = vec![0usize; agents];
        let mut actions = vec![0i64; agents];
        let mut ended: Vec<EpisodeEnd> = Vec::new();
        let (model, bank, device) = (&self.model, &self.bank, self.device);
        let embed_goals = |states: &Tensor| model.ac.embed(&bank.goal_stacks(states));
        let _no_grad = tch::no_grad_guard();
        let mut log_probs = Vec::with_capacity(t_max);
        let mut values = Vec::with_capacity(t_max);
        let mut psis = Vec::with_capacity(t_max);
        for t in 0..t_max {
            self.envs.write_stack_indices(&mut stack_now);
            self.envs.write_goals(&mut goal_now);
            let range = t * agents..(t + 1) * agents;
            goals.slots(&goal_now, &mut self.goal_slots[range.clone()], embed_goals);
            let goal_features = goals.gather(&self.goal_slots[range.clone()], device);
            let stacks = Tensor::from_slice(&stack_now).reshape([agents as i64, STACK]);
            let routes = &mut self.routes[range.clone()];
            for ((route, &goal), &independent) in
                routes.iter_mut().zip(&goal_now).zip(&self.independent)
            {
                *route = self.plan.house.route(goal, independent);
            }
            let output = model.ac.heads_routed(
                &model.ac.embed(&bank.states(&stacks)),
                &goal_features,
                routes,
            );
            let probabilities: Vec<f32> = Vec::try_from(
                output
                    .logits
                    .softmax(-1, Kind::Float)
                    .to_device(Device::Cpu)
                    .reshape([-1]),
            )?;
            for (action, p) in actions
                .iter_mut()
                .zip(probabilities.chunks_exact(ACTIONS as usize))
            {
                *action = sample(&mut self.policy_rng, p);
            }
            let chosen = output
                .logits
                .log_softmax(-1, Kind::Float)
                .gather(
                    1,
                    &Tensor::from_slice(&actions).to_device(device).unsqueeze(-1),
                    false,
                )
                .squeeze_dim(-1);
            let buffers = &mut self.buffers;
            let stack_range = range.start * 4..range.end * 4;
            buffers.stacks[stack_range.clone()].copy_from_slice(&stack_now);
            buffers.actions[range.clone()].copy_from_slice(&actions);
            buffers.goals[range.clone()].copy_from_slice(&goal_now);
            let ended_before = ended.len();
            self.envs.step(
                &actions,
                &mut buffers.rewards[range.clone()],
                &mut buffers.dones[range],
                &mut buffers.next_stacks[stack_range],
                &mut ended,
            );
            for episode in &ended[ended_before..] {
                let agent = self.agents[episode.env];
                if !self.plan.is_job_agent(agent) {
                    let goal = draw(&mut self.goal_rng, &self.plan.auxiliary_pool);
                    let env = self.plan.auxiliary_env(goal, self.env_config);
                    self.envs.replace(episode.env, env);
                } else if self.rehearsing[episode.env] || self.plan.goals_outnumber_agents() {
                    // A few agents rehearse every known goal (or chase every one of more goals
                    // than there are agents), one episode at a time.
                    let goals = if self.rehearsing[episode.env] {
                        &self.plan.rehearsal_goals
                    } else {
                        &self.plan.goals
                    };
                    let goal = draw(&mut self.goal_rng, goals);
                    let env =
                        self.plan
                            .job_env(goal, self.rehearsing[episode.env], self.env_config);
                    self.envs.replace(episode.env, env);
                }
            }
            log_probs.push(chosen);
            values.push(output.value);
            psis.push(output.psi);
        }
        self.envs.write_stack_indices(&mut stack_now);
        self.envs.write_goals(&mut goal_now);
        let mut last_slots = vec![0i64; agents];
        goals.slots(&goal_now, &mut last_slots, embed_goals);
        let stacks = Tensor::from_slice(&stack_now).reshape([agents as i64, STACK]);
        let last_routes: Vec<i64> = goal_now
            .iter()
            .zip(&self.independent)
            .map(|(&goal, &independent)| self.plan.house.route(goal, independent))
            .collect();
        let last = model.ac.heads_routed(
            &model.ac.embed(&bank.states(&stacks)),
            &goals.gather(&last_slots, device),
            &last_routes,
        );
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
        // Shaping enters the value path only: ω keeps predicting the task's reward.
        let shaped_rewards: Vec<f32>;
        let value_rewards = if config.aids.reward_shaping > 0.0 {
            let scene = &self.plan.scene;
            let shaping = rollout::distance_shaping(
                buffers,
                |from, to| scene.distance(from, to),
                config.aids.reward_shaping as f32,
                gamma as f32,
            );
            shaped_rewards = buffers
                .rewards
                .iter()
                .zip(&shaping)
                .map(|(r, f)| r + f)
                .collect();
            &shaped_rewards
        } else {
            &buffers.rewards
        };
        let returns_host =
            rollout::n_step_returns(value_rewards, &buffers.dones, &bootstrap, gamma as f32);
        let returns = Tensor::from_slice(&returns_host).to_device(device);
        let dones = Tensor::from_slice(&buffers.dones).to_device(device);
        let value_advantage = &returns - rollout.values.reshape([size]);
        let lambda = if self.plan.uses_psi() {
            config.lambda_at(self.updates)
        } else {
            0.0
        };
        let value_advantage_scale = value_advantage.abs().mean(Kind::Float).double_value(&[]);
        let mut psi_advantage_scale = None;
        let (advantages, psi_target, phi_next) = tch::no_grad(|| {
            if !self.plan.uses_psi() {
                return (value_advantage.shallow_clone(), None, None);
            }
            let d = config.net.feature_dim;
            // The head predicts ψ in the units `psi_scale` says; Âψ and the TD targets are
            // computed on ψ itself, and the target goes back into the head's units.
            let psi_scale = config.psi_scale();
            let psi = &rollout.psi * psi_scale;
            let bootstrap_psi = &rollout.bootstrap_psi * psi_scale;
            let (model, bank) = (&self.model, &self.bank);
            let phi_next = self.phi_cache.phi(&buffers.next_stacks, |stacks| {
                model.repr.phi(&bank.states(stacks))
            });
            let omega = model.reward.omega(&goal_frames).index_select(0, &slots);
            let target = rollout::psi_targets(
                &phi_next.reshape([t_max as i64, agents as i64, d]),
                &dones.reshape([t_max as i64, agents as i64]),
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
            psi_advantage_scale = Some(psi_advantage.abs().mean(Kind::Float).double_value(&[]));
            (
                psi_advantage * lambda + &value_advantage,
                Some(target / psi_scale),
                Some(phi_next),
            )
        });
        let advantages = if config.update.normalize_advantages {
            self.normalize(&advantages)?
        } else {
            advantages
        };
        let stacks = Tensor::from_slice(&buffers.stacks).reshape([size, STACK]);
        let teacher = self.teacher.as_ref().map(|teacher| {
            // Samples are laid out step by step, every local agent within a step.
            let rehearsed: Vec<bool> = (0..size as usize)
                .map(|i| self.rehearsing[i % agents])
                .collect();
            teacher.targets(
                &self.bank,
                &stacks,
                &goal_stacks,
                &slots,
                &self.routes,
                &rehearsed,
            )
        });
        Ok(Batch {
            teacher,
            size,
            stacks,
            actions: Tensor::from_slice(&buffers.actions).to_device(device),
            old_log_probs: rollout.old_log_probs.reshape([size]),
            advantages,
            returns,
            psi_target,
            phi_next,
            rewards: Tensor::from_slice(&buffers.rewards).to_device(device),
            goal_stacks,
            goal_frames,
            goal_states: goal_states.to_device(device),
            slots,
            agent_goal_states,
            lambda,
            value_advantage_scale,
            psi_advantage_scale,
            rollout_goals: rollout.goals.len(),
        })
    }

    /// `advantages` less their mean, over their standard deviation, both taken over every
    /// learner's samples: the update normalises as one batch would.
    fn normalize(&self, advantages: &Tensor) -> anyhow::Result<Tensor> {
        let mut moments = [
            advantages.sum(Kind::Float).double_value(&[]) as f32,
            advantages.square().sum(Kind::Float).double_value(&[]) as f32,
            advantages.numel() as f32,
        ];
        self.learner.all_reduce(&mut moments)?;
        let [sum, squares, n] = moments.map(f64::from);
        let mean = sum / n;
        let variance = ((squares - n * mean * mean) / (n - 1.0).max(1.0)).max(0.0);
        Ok((advantages - mean) / (variance.sqrt() + 1e-8))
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

    /// Minibatches per pass: one for the paper's single pass.
    fn minibatches(&self) -> usize {
        let update = &self.config.update;
        if update.epochs > 1 {
            update.minibatches.max(1)
        } else {
            1
        }
    }

    /// This learner's share of minibatch `k` of every learner's: its gradient's weight in
    /// the group's sum, so the sum is the gradient of the mean over the whole minibatch.
    fn minibatch_weight(&self, k: usize) -> f64 {
        let t_max = self.config.update.t_max;
        let minibatches = self.minibatches();
        let length = |rank| minibatch_len(self.plan.agent_count(rank) * t_max, minibatches, k);
        let total: usize = (0..self.plan.learners).map(length).sum();
        length(self.learner.rank) as f64 / total.max(1) as f64
    }

    /// One pass (the paper) or several clipped passes over minibatches of the batch.
    fn update(&mut self, batch: &Batch, learning_rate: f64) -> anyhow::Result<LossSums> {
        let passes = self.config.update.epochs.max(1);
        let minibatches = self.minibatches();
        let mut order: Vec<i64> = (0..batch.size).collect();
        let mut sums = LossSums::default();
        for _ in 0..passes {
            if minibatches > 1 {
                order.shuffle(&mut self.policy_rng);
            }
            let mut start = 0;
            for k in 0..minibatches {
                let length = minibatch_len(batch.size as usize, minibatches, k);
                let samples = &order[start..start + length];
                start += length;
                let weight = self.minibatch_weight(k);
                self.minibatch_step(batch, samples, passes > 1, learning_rate, weight, &mut sums)?;
            }
        }
        Ok(sums)
    }

    /// Forward, loss and backward on the samples at `samples`, then the group's summed
    /// gradient (this learner's weighted by `weight`) and the optimiser step.
    fn minibatch_step(
        &mut self,
        batch: &Batch,
        samples: &[i64],
        clipped: bool,
        learning_rate: f64,
        weight: f64,
        sums: &mut LossSums,
    ) -> anyhow::Result<()> {
        let config = self.config;
        let started = Instant::now();
        let index = Tensor::from_slice(samples);
        let index_device = index.to_device(self.device);
        let routes: Vec<i64> = samples.iter().map(|&i| self.routes[i as usize]).collect();
        let model = &self.model;
        let goal_features = model.ac.embed(&batch.goal_stacks);
        let minibatch_stacks = batch.stacks.index_select(0, &index);
        let state_features = model.ac.embed(&self.bank.states(&minibatch_stacks));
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
        let clip_ratio = config.update.clip_ratio;
        let policy_loss = if clipped && clip_ratio > 0.0 {
            let ratio = (&chosen - batch.old_log_probs.index_select(0, &index_device)).exp();
            let clipped = ratio.clamp(1.0 - clip_ratio, 1.0 + clip_ratio);
            -(&ratio * &advantage)
                .min_other(&(clipped * &advantage))
                .mean(Kind::Float)
        } else {
            -(&chosen * &advantage).mean(Kind::Float)
        };
        let value_loss = (&output.value - batch.returns.index_select(0, &index_device))
            .square()
            .mean(Kind::Float);
        let entropy = -(log_probs.exp() * &log_probs)
            .sum_dim_intlist([-1].as_slice(), false, Kind::Float)
            .mean(Kind::Float);
        let mut loss = &policy_loss + &value_loss * config.update.value_weight
            - &entropy * config.update.entropy_beta;
        let psi_loss = batch.psi_target.as_ref().map(|target| {
            // Averaged over ψ's dimensions, so its weight means the same at any width.
            (&output.psi - target.index_select(0, &index_device))
                .square()
                .mean(Kind::Float)
        });
        if let Some(psi_loss) = &psi_loss {
            loss += psi_loss * config.successor.psi_weight;
        }
        let aids = &config.aids;
        let pose_loss = self.pose_heads.as_ref().map(|heads| {
            // The newest frame of a stack is the state it stands for.
            let states = minibatch_stacks.select(1, STACK - 1).to_device(self.device);
            let mut pose = Tensor::zeros([], (Kind::Float, self.device));
            if aids.pose_weight > 0.0 {
                pose += (heads.absolute_loss(&state_features, &states)
                    + heads.absolute_loss(&goal_features, &batch.goal_states))
                    * aids.pose_weight;
            }
            if aids.relative_pose_weight > 0.0 {
                let goals = batch.agent_goal_states.index_select(0, &index_device);
                pose += heads.relative_loss(&output.shared, &states, &goals)
                    * aids.relative_pose_weight;
            }
            pose
        });
        if let Some(pose_loss) = &pose_loss {
            loss += pose_loss;
        }
        let distillation = batch
            .teacher
            .as_ref()
            .map(|teacher| teacher.loss(&index_device, &log_probs));
        if let Some(distillation) = &distillation {
            loss += distillation * config.rooms.rehearsal_distillation;
        }
        let times = &mut self.times;
        let computed = times.lap(Phase::Forward, started);
        let optimizers = &mut self.optimizers;
        optimizers.actor_critic.zero_grad();
        if let Some(optimizer) = optimizers.pose.as_mut() {
            optimizer.zero_grad();
        }
        let zeroed = times.lap(Phase::Optimizer, computed);
        // Weighted here, so that the group's sum of the gradients is the minibatch's mean.
        if weight != 1.0 {
            loss *= weight;
        }
        loss.backward();
        let backward = times.lap(Phase::Backward, zeroed);
        let mut exchanged = vec![&mut optimizers.actor_critic];
        exchanged.extend(optimizers.pose.as_mut());
        sum_gradients(&self.learner, &mut exchanged)?;
        let summed = times.lap(Phase::Exchange, backward);
        let grad_clip = config.update.grad_clip;
        let grad_norm = optimizers.actor_critic.clip_grad_norm(grad_clip);
        optimizers.actor_critic.step(learning_rate);
        if let Some(optimizer) = optimizers.pose.as_mut() {
            optimizer.clip_grad_norm(grad_clip);
            optimizer.step(learning_rate);
        }
        times.lap(Phase::Optimizer, summed);
        sums.add(&MinibatchLosses {
            policy: &policy_loss,
            value: &value_loss,
            psi: psi_loss.as_ref(),
            pose: pose_loss.as_ref(),
            distillation: distillation.as_ref(),
            entropy: &entropy,
            grad_norm,
        });
        Ok(())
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

    /// Episode windows (the job's goals, then the auxiliary ones) and the last update's losses.
    fn metrics(&self) -> BTreeMap<String, f64> {
        let mut metrics = self.stats.metrics();
        if self.plan.auxiliary_agents > 0 {
            for (key, value) in self.auxiliary_stats.metrics() {
                metrics.insert(format!("auxiliary_{key}"), value);
            }
        }
        // Each room's figures as `success_rate@KEY` and `spl@KEY`.
        for (placed, room) in self.plan.house.rooms.iter().zip(&self.room_stats) {
            for (name, value) in room.metrics() {
                if name == "success_rate" || name == "spl" {
                    metrics.insert(format!("{name}@{}", placed.room.key), value);
                }
            }
        }
        metrics.extend(self.last_losses.clone());
        metrics
    }

    fn report(&self, progress: &mut dyn Progress) {
        let total = self.config.run.steps;
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        let mut metrics = self.metrics();
        metrics.insert("updates".into(), self.updates as f64);
        metrics.insert("learners".into(), self.plan.learners as f64);
        progress.report(&ProgressReport {
            step: self.steps.min(total),
            total,
            frames_per_second: (self.steps - self.steps_at_start) as f64 / elapsed,
            metrics,
        });
    }

    /// Writes the checkpoint as of now into `out`, recording `steps` as done.
    fn checkpoint(
        &self,
        steps: u64,
        progress: &mut dyn Progress,
    ) -> anyhow::Result<CheckpointMeta> {
        let meta = self.plan.meta(steps, self.updates, self.metrics());
        let pose_weights = self
            .pose_heads
            .as_ref()
            .map(PoseHeads::parameters)
            .unwrap_or_default();
        checkpoint::save(
            &self.plan.out,
            &self.model,
            &self.optimizers.all(),
            &pose_weights,
            &meta,
        )?;
        progress.checkpoint_written(&self.plan.out, self.steps);
        Ok(meta)
    }
}

/// Replaces each optimizer's gradient by the group's sum of it (each learner's already
/// weighted by its share, through its loss).
fn sum_gradients(learner: &Learner, optimizers: &mut [&mut RmsProp]) -> Result<(), Aborted> {
    let Some(group) = learner.group else {
        return Ok(());
    };
    let grads: Vec<Tensor> = optimizers.iter_mut().filter_map(|o| o.gradient()).collect();
    let spans: Vec<(*mut f32, usize)> = grads
        .iter()
        .map(|grad| {
            assert!(
                grad.device() == Device::Cpu && grad.kind() == Kind::Float && grad.is_contiguous(),
                "a group exchanges contiguous f32 CPU tensors"
            );
            (grad.data_ptr() as *mut f32, grad.numel())
        })
        .collect();
    // SAFETY: each gradient is a distinct contiguous f32 buffer on the CPU, owned by this
    // learner's thread, which runs no libtorch op on it until the exchange returns.
    unsafe { group.all_reduce_spans(learner.rank, &spans) }
}

/// Length of minibatch `k` of `minibatches` over `size` samples; the last takes the rest.
fn minibatch_len(size: usize, minibatches: usize, k: usize) -> usize {
    let base = size / minibatches;
    if k + 1 == minibatches {
        size - base * k
    } else {
        base
    }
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
