//! Async-USR (Siriwardhana et al., Algorithm 2): an advantage actor-critic whose policy
//! gradient uses the hybrid advantage λ·Âψ + ÂV, with a successor-feature head ψ trained by TD
//! on the pretrained φ, and ω trained alongside on the observed rewards.
//!
//! The M agents are stepped together and their rollouts applied as one batched synchronous
//! update (A2C) rather than as M asynchronous per-thread updates (A3C): on two cores one batched
//! forward/backward over M·t_max samples is several times faster than M threads each running
//! batch-1 passes (measured in `docs/training.md`).
//!
//! With [`Method::Baseline`] the same loop trains the siamese A3C of Zhu et al.: λ = 0 and no
//! ψ loss.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use super::checkpoint::{self, Checkpoint, CheckpointMeta};
use super::config::{JobConfig, JobKind, Method};
use super::goals::{lineage_held_out, RolloutGoals};
use super::phi_cache::PhiCache;
use super::pose::PoseHeads;
use super::progress::{Progress, ProgressReport, Window};
use super::rmsprop::RmsProp;
use super::rollout::{self, RolloutBuffers};
use super::Stopped;
use crate::env::{EnvConfig, EpisodeEnd, NavEnv, SceneFrames, VecNavEnv};
use crate::nets::model::FrameBank;
use crate::nets::{HausrModel, RewardNet};
use crate::scene::Scene;

/// Episodes the moving-window metrics average over.
const METRIC_WINDOW: usize = 200;

/// Mixed into the seed of the auxiliary-goal draws, so they do not repeat the start states'.
const AUXILIARY_GOAL_STREAM: u64 = 0x9e37_79b9_7f4a_7c15;

/// Trains (or fine-tunes) the actor-critic on `goals` and writes checkpoints into `out`.
///
/// `init` is where the networks start: a pretrain checkpoint (its encoder also seeds the
/// siamese tower), or for fine-tuning a trained checkpoint (with its optimizer state when the
/// shapes match). If `out` already holds an unfinished checkpoint of the same kind, training
/// resumes from it instead: weights, optimizer state and step count.
pub fn train(
    scene: &Arc<Scene>,
    goals: &[usize],
    method: Method,
    config: &JobConfig,
    init: Option<&Path>,
    out: &Path,
    progress: &mut dyn Progress,
) -> anyhow::Result<CheckpointMeta> {
    config.validate().map_err(anyhow::Error::msg)?;
    if goals.is_empty() {
        bail!("training needs at least one goal");
    }
    let kind = match (method, init.map(Checkpoint::open).transpose()?) {
        (Method::Baseline, _) => JobKind::Baseline,
        (Method::Hausr, Some(c)) if c.meta.kind != JobKind::Pretrain => JobKind::Finetune,
        (Method::Hausr, _) => JobKind::Train,
    };
    crate::device::set_torch_threads(
        config
            .threads
            .unwrap_or_else(crate::device::available_cores),
    );
    let device = config.device.resolve()?;
    tch::manual_seed(config.seed as i64);

    let frames = SceneFrames::new(scene, config.resolution);
    let bank = FrameBank::new(&frames, device);
    let mut model = HausrModel::new(&config.net, config.resolution, device);

    let resume =
        Checkpoint::open_if_present(out)?.filter(|c| c.meta.kind == kind && !c.meta.is_finished());
    let mut parent = None;
    let mut lineage_goals = Vec::new();
    let mut inherited_held_out = None;
    if let Some(start) = resume.as_ref() {
        check_compatible(&start.meta, config, scene)?;
        model.load(&start.weights_path())?;
        parent = start.meta.parent.clone();
        lineage_goals = start.meta.goals.clone();
        inherited_held_out = start.meta.held_out_goals.clone();
    } else if let Some(init) = init {
        let start = Checkpoint::open(init)?;
        if start.meta.kind == JobKind::Pretrain {
            check_representation_compatible(&start.meta, config, scene)?;
            model.load_groups(
                &start.weights_path(),
                &[crate::nets::model::REPR, crate::nets::model::REWARD],
            )?;
            model.init_siamese_from_encoder();
        } else {
            check_compatible(&start.meta, config, scene)?;
            model.load(&start.weights_path())?;
            lineage_goals = start.meta.goals.clone();
            inherited_held_out = start.meta.held_out_goals.clone();
        }
        parent = Some(init.display().to_string());
    }
    for &goal in goals {
        if !lineage_goals.contains(&goal) {
            lineage_goals.push(goal);
        }
    }
    if let Some(&bad) = config.held_out_goals.iter().find(|&&g| g >= scene.len()) {
        bail!(
            "config key 'held_out_goals' names state {bad}, but the scene has {} states",
            scene.len()
        );
    }
    let auxiliary_agents = config.auxiliary_agents(goals.len());
    let auxiliary_pool: Vec<usize> = (0..scene.len())
        .filter(|g| !config.held_out_goals.contains(g) && !scene.start_states(*g).is_empty())
        .collect();
    if auxiliary_agents > 0 && auxiliary_pool.is_empty() {
        bail!("every reachable state is held out: no auxiliary goals are left to draw");
    }
    let held_out_goals = lineage_held_out(
        inherited_held_out,
        (auxiliary_agents > 0).then_some(config.held_out_goals.as_slice()),
        &lineage_goals,
    );

    let uses_psi = method == Method::Hausr;
    let mut phi_cache = PhiCache::new(config.net.feature_dim, device);
    let mut ac_parameters = model.group(crate::nets::model::ACTOR_CRITIC);
    if config.freeze_siamese {
        let siamese = format!("{}.siamese.", crate::nets::model::ACTOR_CRITIC);
        ac_parameters.retain_mut(|(name, variable)| {
            let frozen = name.starts_with(&siamese);
            if frozen {
                // No gradient flows into the tower, which also saves its backward pass.
                let _ = variable.set_requires_grad(false);
            }
            !frozen
        });
    }
    let mut ac_optimizer =
        RmsProp::new(ac_parameters, config.rmsprop_decay, config.rmsprop_epsilon);
    let mut reward_optimizer = RmsProp::new(
        model.group(crate::nets::model::REWARD),
        config.rmsprop_decay,
        config.rmsprop_epsilon,
    );
    let uses_pose = config.pose_weight > 0.0 || config.relative_pose_weight > 0.0;
    let pose_heads = uses_pose
        .then(|| PoseHeads::new(scene, config.net.feature_dim, config.net.hidden_dim, device));
    let mut pose_optimizer = pose_heads.as_ref().map(|heads| {
        RmsProp::new(
            heads.parameters(),
            config.rmsprop_decay,
            config.rmsprop_epsilon,
        )
    });
    let optimizer_source = resume.as_ref().map(|c| c.optimizer_path()).or_else(|| {
        init.map(|p| p.join(checkpoint::OPTIMIZER_FILE))
            .filter(|p| p.is_file())
    });
    if let Some(path) = optimizer_source {
        if let Ok(saved) = Tensor::read_safetensors(&path) {
            ac_optimizer.load_state(&saved);
            reward_optimizer.load_state(&saved);
            if let (Some(heads), Some(optimizer)) = (&pose_heads, pose_optimizer.as_mut()) {
                heads.load(&saved);
                optimizer.load_state(&saved);
            }
        }
    }

    let agents = config.agents;
    let job_agents = agents - auxiliary_agents;
    let (mut steps, mut updates) = resume
        .as_ref()
        .map_or((0, 0), |c| (c.meta.steps, c.meta.updates));
    let mut goal_rng = ChaCha8Rng::seed_from_u64(config.seed ^ steps ^ AUXILIARY_GOAL_STREAM);
    let mut draw_auxiliary = || auxiliary_pool[goal_rng.gen_range(0..auxiliary_pool.len())];
    let agent_goals: Vec<usize> = (0..agents)
        .map(|i| {
            if i < job_agents {
                goals[i % goals.len()]
            } else {
                draw_auxiliary()
            }
        })
        .collect();
    let env_config = EnvConfig {
        max_steps: config.max_steps.unwrap_or(EnvConfig::TRAINING_MAX_STEPS),
        ..EnvConfig::training()
    };
    // A resumed run draws fresh episodes from a seed moved on by its progress.
    let mut envs = VecNavEnv::new(scene.clone(), &agent_goals, env_config, config.seed ^ steps)
        .context("setting up the training environments")?;
    let auxiliary_env = |goal: usize| {
        let radius = config.auxiliary_start_radius;
        NavEnv::with_starts(
            scene.clone(),
            goal,
            EnvConfig {
                max_steps: config.auxiliary_max_steps,
                ..env_config
            },
            |start| radius == 0 || scene.distance(start, goal).is_some_and(|d| d <= radius),
        )
        .expect("auxiliary goals are reachable states")
    };
    for (index, &goal) in agent_goals.iter().enumerate().skip(job_agents) {
        envs.replace(index, auxiliary_env(goal));
    }

    let t_max = config.t_max;
    let mut buffers = RolloutBuffers::new(t_max, agents);
    let mut goal_slots = vec![0i64; t_max * agents];
    let mut stack_now = vec![0i64; agents * crate::env::nav::STACK];
    let mut goal_now = vec![0usize; agents];
    let mut ended: Vec<EpisodeEnd> = Vec::new();
    let mut stats = TrainingStats::new(goals);
    let mut auxiliary_stats = TrainingStats::new(&[]);
    let episode_metrics = |stats: &TrainingStats, auxiliary_stats: &TrainingStats| {
        let mut metrics = stats.metrics();
        if auxiliary_agents > 0 {
            for (key, value) in auxiliary_stats.metrics() {
                metrics.insert(format!("auxiliary_{key}"), value);
            }
        }
        metrics
    };
    let total = config.steps;
    let started = Instant::now();
    let steps_at_start = steps;
    let mut next_report = steps + config.report_every;
    let mut next_checkpoint = steps + config.checkpoint_every;
    let mut last_losses = BTreeMap::new();

    let save = |model: &HausrModel,
                optimizers: &[&RmsProp],
                steps: u64,
                updates: u64,
                metrics: &BTreeMap<String, f64>|
     -> anyhow::Result<CheckpointMeta> {
        let meta = CheckpointMeta {
            version: CheckpointMeta::VERSION,
            kind,
            method: Some(method),
            net: config.net.clone(),
            resolution: config.resolution,
            scene_name: scene.name().to_string(),
            scene_states: scene.len(),
            goals: lineage_goals.clone(),
            steps,
            updates,
            total_steps: total,
            metrics: metrics.clone(),
            parent: parent.clone(),
            config: config.clone(),
            created_at: checkpoint::now_rfc3339(),
            held_out_goals: held_out_goals.clone(),
        };
        let pose_weights = pose_heads
            .as_ref()
            .map(PoseHeads::parameters)
            .unwrap_or_default();
        save_checkpoint(out, model, optimizers, &pose_weights, &meta)?;
        Ok(meta)
    };

    while steps < total {
        // --- rollout (no gradients; weights fixed until the update) ---
        let mut rollout_goals = RolloutGoals::default();
        let (old_log_probs, values, psi, bootstrap_value, bootstrap_psi) = tch::no_grad(|| {
            let embed_goals = |states: &Tensor| model.ac.embed(&bank.goal_stacks(states));
            let mut log_probs = Vec::with_capacity(t_max);
            let mut values = Vec::with_capacity(t_max);
            let mut psis = Vec::with_capacity(t_max);
            for t in 0..t_max {
                envs.write_stack_indices(&mut stack_now);
                envs.write_goals(&mut goal_now);
                let range = t * agents..(t + 1) * agents;
                rollout_goals.slots(&goal_now, &mut goal_slots[range.clone()], embed_goals);
                let agent_goal_features = rollout_goals.gather(&goal_slots[range.clone()], device);
                let stacks = Tensor::from_slice(&stack_now).reshape([agents as i64, 4]);
                let output = model
                    .ac
                    .heads(&model.ac.embed(&bank.states(&stacks)), &agent_goal_features);
                let actions = output
                    .logits
                    .softmax(-1, Kind::Float)
                    .multinomial(1, true)
                    .squeeze_dim(-1);
                let chosen = output
                    .logits
                    .log_softmax(-1, Kind::Float)
                    .gather(1, &actions.unsqueeze(-1), false)
                    .squeeze_dim(-1);
                let actions: Vec<i64> =
                    Vec::try_from(actions.to_device(tch::Device::Cpu)).expect("actions");
                let stack_range = range.start * 4..range.end * 4;
                buffers.stacks[stack_range.clone()].copy_from_slice(&stack_now);
                buffers.actions[range.clone()].copy_from_slice(&actions);
                buffers.goals[range.clone()].copy_from_slice(&goal_now);
                let ended_before = ended.len();
                envs.step(
                    &actions,
                    &mut buffers.rewards[range.clone()],
                    &mut buffers.dones[range],
                    &mut buffers.next_stacks[stack_range],
                    &mut ended,
                );
                for episode in &ended[ended_before..] {
                    if episode.env >= job_agents {
                        envs.replace(episode.env, auxiliary_env(draw_auxiliary()));
                    }
                }
                log_probs.push(chosen);
                values.push(output.value);
                psis.push(output.psi);
            }
            envs.write_stack_indices(&mut stack_now);
            envs.write_goals(&mut goal_now);
            let mut last_slots = vec![0i64; agents];
            rollout_goals.slots(&goal_now, &mut last_slots, embed_goals);
            let stacks = Tensor::from_slice(&stack_now).reshape([agents as i64, 4]);
            let last = model.ac.heads(
                &model.ac.embed(&bank.states(&stacks)),
                &rollout_goals.gather(&last_slots, device),
            );
            (
                Tensor::stack(&log_probs, 0),
                Tensor::stack(&values, 0),
                Tensor::stack(&psis, 0),
                last.value,
                last.psi,
            )
        });
        steps += (agents * t_max) as u64;
        for episode in ended.drain(..) {
            if episode.env < job_agents {
                stats.record(&episode);
            } else {
                auxiliary_stats.record(&episode);
            }
        }
        // Each distinct goal of the rollout is embedded once per minibatch, with gradients.
        let goal_states = rollout_goals.states_tensor();
        let goal_stacks = bank.goal_stacks(&goal_states);
        let goal_frames = bank.goal_frames(&goal_states);
        let batch_slots = Tensor::from_slice(&goal_slots).to_device(device);
        let goal_states_device = goal_states.to_device(device);
        let agent_goal_states =
            Tensor::from_slice(&buffers.goals.iter().map(|&g| g as i64).collect::<Vec<_>>())
                .to_device(device);
        // --- targets and advantages ---
        let batch = (agents * t_max) as i64;
        let bootstrap: Vec<f32> = Vec::try_from(bootstrap_value.to_device(tch::Device::Cpu))?;
        // Shaping enters the value path only: ω keeps predicting the task's reward.
        let shaped_rewards: Vec<f32>;
        let value_rewards = if config.reward_shaping > 0.0 {
            let shaping = rollout::distance_shaping(
                &buffers,
                |from, to| scene.distance(from, to),
                config.reward_shaping as f32,
                config.gamma as f32,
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
        let returns_host = rollout::n_step_returns(
            value_rewards,
            &buffers.dones,
            &bootstrap,
            config.gamma as f32,
        );
        let returns = Tensor::from_slice(&returns_host).to_device(device);
        let dones = Tensor::from_slice(&buffers.dones).to_device(device);
        let rewards = Tensor::from_slice(&buffers.rewards).to_device(device);
        let actions = Tensor::from_slice(&buffers.actions).to_device(device);
        let stacks = Tensor::from_slice(&buffers.stacks).reshape([batch, 4]);
        let values = values.reshape([batch]);
        let value_advantage = &returns - &values;
        let lambda = if uses_psi {
            config.lambda_at(updates)
        } else {
            0.0
        };

        let value_advantage_scale = value_advantage.abs().mean(Kind::Float).double_value(&[]);
        let mut psi_advantage_scale = None;
        let (advantages, psi_target, phi_next) = tch::no_grad(|| {
            if !uses_psi {
                return (value_advantage.shallow_clone(), None, None);
            }
            let d = config.net.feature_dim;
            // The head predicts ψ in the units `psi_scale` says; Âψ and the TD targets are
            // computed on ψ itself, and the target goes back into the head's units.
            let psi_scale = config.psi_scale();
            let psi = &psi * psi_scale;
            let bootstrap_psi = &bootstrap_psi * psi_scale;
            let phi_next = phi_cache.phi(&buffers.next_stacks, |stacks| {
                model.repr.phi(&bank.states(stacks))
            });
            let omega = model
                .reward
                .omega(&goal_frames)
                .index_select(0, &batch_slots);
            let target = rollout::psi_targets(
                &phi_next.reshape([t_max as i64, agents as i64, d]),
                &dones.reshape([t_max as i64, agents as i64]),
                &bootstrap_psi,
                config.gamma,
            )
            .reshape([batch, d]);
            let psi_advantage = if config.psi_advantage_n_step {
                rollout::psi_advantage_n_step(&target, &psi.reshape([batch, d]), &omega)
            } else {
                rollout::psi_advantage(
                    &phi_next,
                    &psi.reshape([batch, d]),
                    &rollout::shift_next(&psi, &bootstrap_psi).reshape([batch, d]),
                    &dones,
                    &omega,
                    config.gamma,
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
        let advantages = if config.normalize_advantages {
            (&advantages - advantages.mean(Kind::Float)) / (advantages.std(true) + 1e-8)
        } else {
            advantages
        };

        // --- update: one pass (the paper) or several clipped passes over minibatches ---
        let learning_rate = if config.anneal_learning_rate {
            config.learning_rate
                * (1.0 - (steps - (agents * t_max) as u64) as f64 / total as f64).max(0.0)
        } else {
            config.learning_rate
        };
        let passes = config.epochs.max(1);
        let minibatches = if passes > 1 {
            config.minibatches.max(1)
        } else {
            1
        };
        let mut sums = LossSums::default();
        for _ in 0..passes {
            let order = if minibatches > 1 {
                Tensor::randperm(batch, (Kind::Int64, tch::Device::Cpu))
            } else {
                Tensor::arange(batch, (Kind::Int64, tch::Device::Cpu))
            };
            let size = batch / minibatches as i64;
            for k in 0..minibatches as i64 {
                let index = order.narrow(
                    0,
                    k * size,
                    if k + 1 == minibatches as i64 {
                        batch - k * size
                    } else {
                        size
                    },
                );
                let index_device = index.to_device(device);
                let goal_features = model.ac.embed(&goal_stacks);
                let minibatch_stacks = stacks.index_select(0, &index);
                let state_features = model.ac.embed(&bank.states(&minibatch_stacks));
                let output = model.ac.heads(
                    &state_features,
                    &goal_features.index_select(0, &batch_slots.index_select(0, &index_device)),
                );
                let log_probs = output.logits.log_softmax(-1, Kind::Float);
                let chosen = log_probs
                    .gather(
                        1,
                        &actions.index_select(0, &index_device).unsqueeze(-1),
                        false,
                    )
                    .squeeze_dim(-1);
                let advantage = advantages.index_select(0, &index_device);
                let policy_loss = if passes > 1 && config.clip_ratio > 0.0 {
                    let ratio = (&chosen
                        - old_log_probs
                            .reshape([batch])
                            .index_select(0, &index_device))
                    .exp();
                    let clipped = ratio.clamp(1.0 - config.clip_ratio, 1.0 + config.clip_ratio);
                    -(&ratio * &advantage)
                        .min_other(&(clipped * &advantage))
                        .mean(Kind::Float)
                } else {
                    -(&chosen * &advantage).mean(Kind::Float)
                };
                let value_loss = (&output.value - returns.index_select(0, &index_device))
                    .square()
                    .mean(Kind::Float);
                let entropy = -(log_probs.exp() * &log_probs)
                    .sum_dim_intlist([-1].as_slice(), false, Kind::Float)
                    .mean(Kind::Float);
                let mut loss = &policy_loss + &value_loss * config.value_weight
                    - &entropy * config.entropy_beta;
                let psi_loss = psi_target.as_ref().map(|target| {
                    // Averaged over ψ's dimensions, so its weight means the same at any width.
                    (&output.psi - target.index_select(0, &index_device))
                        .square()
                        .mean(Kind::Float)
                });
                if let Some(psi_loss) = &psi_loss {
                    loss += psi_loss * config.psi_weight;
                }
                let pose_loss = pose_heads.as_ref().map(|heads| {
                    // The newest frame of a stack is the state it stands for.
                    let states = minibatch_stacks.select(1, 3).to_device(device);
                    let mut pose = Tensor::zeros([], (Kind::Float, device));
                    if config.pose_weight > 0.0 {
                        pose += (heads.absolute_loss(&state_features, &states)
                            + heads.absolute_loss(&goal_features, &goal_states_device))
                            * config.pose_weight;
                    }
                    if config.relative_pose_weight > 0.0 {
                        let goals = agent_goal_states.index_select(0, &index_device);
                        pose += heads.relative_loss(&output.shared, &states, &goals)
                            * config.relative_pose_weight;
                    }
                    pose
                });
                if let Some(pose_loss) = &pose_loss {
                    loss += pose_loss;
                }
                ac_optimizer.zero_grad();
                if let Some(optimizer) = pose_optimizer.as_mut() {
                    optimizer.zero_grad();
                }
                loss.backward();
                let grad_norm = ac_optimizer.clip_grad_norm(config.grad_clip);
                ac_optimizer.step(learning_rate);
                if let Some(optimizer) = pose_optimizer.as_mut() {
                    optimizer.clip_grad_norm(config.grad_clip);
                    optimizer.step(learning_rate);
                }
                sums.add(&MinibatchLosses {
                    policy: &policy_loss,
                    value: &value_loss,
                    psi: psi_loss.as_ref(),
                    pose: pose_loss.as_ref(),
                    entropy: &entropy,
                    grad_norm,
                });
            }
        }

        // ω keeps training on the rewards seen, against the frozen φ (Algorithm 1's loss).
        let reward_loss = phi_next.as_ref().map(|phi_next| {
            let omega = model
                .reward
                .omega(&goal_frames)
                .index_select(0, &batch_slots);
            let loss = (&rewards - RewardNet::predict(phi_next, &omega))
                .square()
                .mean(Kind::Float);
            reward_optimizer.zero_grad();
            loss.backward();
            reward_optimizer.clip_grad_norm(config.grad_clip);
            reward_optimizer.step(learning_rate);
            loss.double_value(&[])
        });
        updates += 1;

        last_losses = sums.means();
        last_losses.insert("learning_rate".into(), learning_rate);
        last_losses.insert("lambda".into(), lambda);
        // Each is embedded, with gradients, in every minibatch: part of an update's cost.
        last_losses.insert("rollout_goals".into(), rollout_goals.len() as f64);
        last_losses.insert("value_advantage_abs".into(), value_advantage_scale);
        if let Some(scale) = psi_advantage_scale {
            last_losses.insert("psi_advantage_abs".into(), scale);
        }
        if let Some(loss) = reward_loss {
            last_losses.insert("reward_loss".into(), loss);
        }

        if steps >= next_report || steps >= total {
            next_report = steps + config.report_every;
            let elapsed = started.elapsed().as_secs_f64().max(1e-9);
            let mut metrics = episode_metrics(&stats, &auxiliary_stats);
            metrics.extend(last_losses.clone());
            metrics.insert("updates".into(), updates as f64);
            progress.report(&ProgressReport {
                step: steps.min(total),
                total,
                frames_per_second: (steps - steps_at_start) as f64 / elapsed,
                metrics,
            });
        }
        if progress.should_stop() {
            let mut metrics = episode_metrics(&stats, &auxiliary_stats);
            metrics.extend(last_losses.clone());
            save(
                &model,
                &optimizers(&ac_optimizer, &reward_optimizer, &pose_optimizer),
                steps.min(total),
                updates,
                &metrics,
            )?;
            progress.checkpoint_written(out, steps);
            return Err(Stopped { steps }.into());
        }
        if steps >= next_checkpoint && steps < total {
            next_checkpoint = steps + config.checkpoint_every;
            let mut metrics = episode_metrics(&stats, &auxiliary_stats);
            metrics.extend(last_losses.clone());
            save(
                &model,
                &optimizers(&ac_optimizer, &reward_optimizer, &pose_optimizer),
                steps,
                updates,
                &metrics,
            )?;
            progress.checkpoint_written(out, steps);
        }
    }
    let mut metrics = episode_metrics(&stats, &auxiliary_stats);
    metrics.extend(last_losses);
    let meta = save(
        &model,
        &optimizers(&ac_optimizer, &reward_optimizer, &pose_optimizer),
        steps,
        updates,
        &metrics,
    )?;
    progress.checkpoint_written(out, steps);
    Ok(meta)
}

/// A checkpoint can seed this run only if its networks have the same shapes and it was made
/// on a scene of the same size.
pub(crate) fn check_compatible(
    meta: &CheckpointMeta,
    config: &JobConfig,
    scene: &Scene,
) -> anyhow::Result<()> {
    if meta.net != config.net || meta.resolution != config.resolution {
        bail!(
            "checkpoint networks (resolution {}, {:?}) differ from this job's (resolution {}, {:?})",
            meta.resolution,
            meta.net,
            config.resolution,
            config.net
        );
    }
    if meta.scene_states != scene.len() {
        bail!(
            "checkpoint was made on scene '{}' with {} states; this scene has {}",
            meta.scene_name,
            meta.scene_states,
            scene.len()
        );
    }
    Ok(())
}

/// A pretrain checkpoint seeds this run if its representation and reward networks have this
/// run's shapes (its untrained actor-critic is not used).
fn check_representation_compatible(
    meta: &CheckpointMeta,
    config: &JobConfig,
    scene: &Scene,
) -> anyhow::Result<()> {
    let same = meta.resolution == config.resolution
        && meta.net.channels == config.net.channels
        && meta.net.feature_dim == config.net.feature_dim
        && meta.net.hidden_dim == config.net.hidden_dim;
    if !same {
        bail!(
            "pretrained networks (resolution {}, {:?}) differ from this job's (resolution {}, {:?})",
            meta.resolution,
            meta.net,
            config.resolution,
            config.net
        );
    }
    check_compatible(
        &CheckpointMeta {
            net: config.net.clone(),
            ..meta.clone()
        },
        config,
        scene,
    )
}

/// Writes weights and optimizer state, then the metadata that marks the checkpoint complete.
/// The optimizers whose state a checkpoint keeps.
fn optimizers<'a>(
    ac: &'a RmsProp,
    reward: &'a RmsProp,
    pose: &'a Option<RmsProp>,
) -> Vec<&'a RmsProp> {
    let mut all = vec![ac, reward];
    all.extend(pose.as_ref());
    all
}

/// Writes weights and optimizer state (with `extra` training-only tensors beside it, such as
/// the pose heads), then the metadata that marks the checkpoint complete.
pub(crate) fn save_checkpoint(
    dir: &Path,
    model: &HausrModel,
    optimizers: &[&RmsProp],
    extra: &[(String, Tensor)],
    meta: &CheckpointMeta,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    checkpoint::write_atomic(&dir.join(checkpoint::WEIGHTS_FILE), |temp| model.save(temp))?;
    let mut state: Vec<(String, Tensor)> = optimizers.iter().flat_map(|o| o.state()).collect();
    state.extend(extra.iter().map(|(n, t)| (n.clone(), t.shallow_clone())));
    if !state.is_empty() {
        checkpoint::write_atomic(&dir.join(checkpoint::OPTIMIZER_FILE), |temp| {
            Tensor::write_safetensors(&state, temp).map_err(Into::into)
        })?;
    }
    checkpoint::write_meta(dir, meta)
}

#[derive(Default)]
struct LossSums {
    count: f64,
    policy: f64,
    value: f64,
    psi: Option<f64>,
    pose: Option<f64>,
    entropy: f64,
    grad_norm: f64,
}

/// One minibatch's losses; ψ and pose are absent when the run has no such head.
struct MinibatchLosses<'a> {
    policy: &'a Tensor,
    value: &'a Tensor,
    psi: Option<&'a Tensor>,
    pose: Option<&'a Tensor>,
    entropy: &'a Tensor,
    grad_norm: f64,
}

impl LossSums {
    fn add(&mut self, losses: &MinibatchLosses) {
        self.count += 1.0;
        self.policy += losses.policy.double_value(&[]);
        self.value += losses.value.double_value(&[]);
        if let Some(psi) = losses.psi {
            *self.psi.get_or_insert(0.0) += psi.double_value(&[]);
        }
        if let Some(pose) = losses.pose {
            *self.pose.get_or_insert(0.0) += pose.double_value(&[]);
        }
        self.entropy += losses.entropy.double_value(&[]);
        self.grad_norm += losses.grad_norm;
    }

    fn means(&self) -> BTreeMap<String, f64> {
        let n = self.count.max(1.0);
        let mut m = BTreeMap::new();
        m.insert("policy_loss".into(), self.policy / n);
        m.insert("value_loss".into(), self.value / n);
        if let Some(psi) = self.psi {
            m.insert("psi_loss".into(), psi / n);
        }
        if let Some(pose) = self.pose {
            m.insert("pose_loss".into(), pose / n);
        }
        m.insert("entropy".into(), self.entropy / n);
        m.insert("grad_norm".into(), self.grad_norm / n);
        m
    }
}

/// Moving windows of episode outcomes, overall and per goal.
pub(crate) struct TrainingStats {
    returns: Window,
    lengths: Window,
    successes: Window,
    spl: Window,
    episodes: u64,
}

impl TrainingStats {
    pub(crate) fn new(_goals: &[usize]) -> TrainingStats {
        TrainingStats {
            returns: Window::new(METRIC_WINDOW),
            lengths: Window::new(METRIC_WINDOW),
            successes: Window::new(METRIC_WINDOW),
            spl: Window::new(METRIC_WINDOW),
            episodes: 0,
        }
    }

    pub(crate) fn record(&mut self, episode: &EpisodeEnd) {
        self.episodes += 1;
        self.returns.push(f64::from(episode.episode_return));
        self.lengths.push(f64::from(episode.length));
        self.successes.push(if episode.success { 1.0 } else { 0.0 });
        self.spl.push(episode.spl());
    }

    pub(crate) fn metrics(&self) -> BTreeMap<String, f64> {
        let mut m = BTreeMap::new();
        m.insert("episodes".into(), self.episodes as f64);
        for (name, window) in [
            ("episode_return", &self.returns),
            ("episode_length", &self.lengths),
            ("success_rate", &self.successes),
            ("spl", &self.spl),
        ] {
            if let Some(mean) = window.mean() {
                m.insert(name.into(), mean);
            }
        }
        m
    }
}
