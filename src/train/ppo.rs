//! PPO's aids to the paper's single pass (Schulman et al.): several passes over shuffled
//! minibatches with a clipped probability ratio, and advantages normalised over the batch. Off
//! by default (`epochs` 1, `normalize_advantages` false), so the update is Algorithm 2's.
//!
//! PPO is a mode of the update rather than an [`Aid`](super::aid::Aid): it changes which
//! samples each optimiser step trains on and the policy term itself, so the update calls it
//! once per phase: [`advantages`] (targets), [`schedule`] (the passes), [`policy_loss`] (the
//! loss).

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use super::group::Aborted;
use super::learners::Learner;
use super::plan::Plan;
use crate::domain::UpdateConfig;

/// One optimiser step of the update: the samples it trains on (indices into the batch), this
/// learner's weight in the group's sum of gradients, and PPO's clip ratio on a clipped pass.
pub(super) struct Samples {
    pub(super) samples: Vec<i64>,
    pub(super) weight: f64,
    pub(super) clip: Option<f64>,
}

/// The update's optimiser steps in order over a batch of `size` samples: the paper's one pass
/// over the whole batch, or PPO's `epochs` passes, each over the batch shuffled again (from
/// `rng`) and cut into `minibatches`.
pub(super) fn schedule(plan: &Plan, rank: usize, size: i64, rng: &mut ChaCha8Rng) -> Vec<Samples> {
    let update = &plan.config.update;
    let passes = update.epochs.max(1);
    let minibatches = minibatches(update);
    let clip = (passes > 1 && update.clip_ratio > 0.0).then_some(update.clip_ratio);
    if minibatches == 1 {
        let weight = learner_share(plan, rank);
        let whole: Vec<i64> = (0..size).collect();
        let samples = |_| Samples {
            samples: whole.clone(),
            weight,
            clip,
        };
        return (0..passes).map(samples).collect();
    }
    let mut order: Vec<i64> = (0..size).collect();
    let mut schedule = Vec::with_capacity(passes * minibatches);
    for _ in 0..passes {
        order.shuffle(rng);
        let mut start = 0;
        for k in 0..minibatches {
            let length = minibatch_len(size as usize, minibatches, k);
            schedule.push(Samples {
                samples: order[start..start + length].to_vec(),
                weight: minibatch_weight(plan, rank, k),
                clip,
            });
            start += length;
        }
    }
    schedule
}

/// Learner `rank`'s share of the job's agents, and so of every pass's samples: its gradient's
/// weight in the group's sum (1 alone).
fn learner_share(plan: &Plan, rank: usize) -> f64 {
    let total: usize = (0..plan.learners).map(|rank| plan.agent_count(rank)).sum();
    plan.agent_count(rank) as f64 / total.max(1) as f64
}

/// Minibatches per pass: one for the paper's single pass.
fn minibatches(update: &UpdateConfig) -> usize {
    if update.epochs > 1 {
        update.minibatches.max(1)
    } else {
        1
    }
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

/// Learner `rank`'s share of minibatch `k` of every learner's: its gradient's weight in the
/// group's sum, so the sum is the gradient of the mean over the whole minibatch.
fn minibatch_weight(plan: &Plan, rank: usize, k: usize) -> f64 {
    let t_max = plan.config.update.t_max;
    let minibatches = minibatches(&plan.config.update);
    let length = |rank| minibatch_len(plan.agent_count(rank) * t_max, minibatches, k);
    let total: usize = (0..plan.learners).map(length).sum();
    length(rank) as f64 / total.max(1) as f64
}

/// The policy-gradient loss: the paper's `-log π · Â`, or on a clipped pass PPO's clipped
/// surrogate against the rollout's `old_log_probs`.
pub(super) fn policy_loss(
    chosen: &Tensor,
    advantage: &Tensor,
    old_log_probs: impl FnOnce() -> Tensor,
    clip_ratio: Option<f64>,
) -> Tensor {
    match clip_ratio {
        Some(clip_ratio) => {
            let ratio = (chosen - old_log_probs()).exp();
            let clipped = ratio.clamp(1.0 - clip_ratio, 1.0 + clip_ratio);
            -(&ratio * advantage)
                .min_other(&(clipped * advantage))
                .mean(Kind::Float)
        }
        None => -(chosen * advantage).mean(Kind::Float),
    }
}

/// The advantages the policy term weighs: `advantages` as they are (the paper's), or normalised
/// when the job asks (`normalize_advantages`).
pub(super) fn advantages(
    update: &UpdateConfig,
    learner: &Learner,
    advantages: Tensor,
) -> Result<Tensor, Aborted> {
    if update.normalize_advantages {
        normalize(learner, &advantages)
    } else {
        Ok(advantages)
    }
}

/// `advantages` less their mean, over their standard deviation, both taken over every
/// learner's samples: the update normalises as one batch would.
fn normalize(learner: &Learner, advantages: &Tensor) -> Result<Tensor, Aborted> {
    let mut moments = [
        advantages.sum(Kind::Float).double_value(&[]) as f32,
        advantages.square().sum(Kind::Float).double_value(&[]) as f32,
        advantages.numel() as f32,
    ];
    learner.all_reduce(&mut moments)?;
    let [sum, squares, n] = moments.map(f64::from);
    let mean = sum / n;
    let variance = ((squares - n * mean * mean) / (n - 1.0).max(1.0)).max(0.0);
    Ok((advantages - mean) / (variance.sqrt() + 1e-8))
}
