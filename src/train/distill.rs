//! Keeping the rooms a fine-tune rehearses: the checkpoint's own policy, frozen, is the teacher
//! of the rehearsal agents' samples, and a KL term holds the trained policy to it there (Li and
//! Hoiem's "learning without forgetting"). Rewards in rehearsed rooms are a noisy signal of what
//! the policy already did well; the teacher's probabilities are an exact one.

use std::path::Path;

use tch::{Device, Kind, Tensor};

use super::aid::{Aid, Minibatch, RolloutView, Setup, Term};
use crate::domain::NetConfig;
use crate::nets::FrameBank;
use crate::nets::HausrModel;

/// The checkpoint's actor-critic, frozen.
pub(crate) struct Teacher {
    model: HausrModel,
}

/// What the teacher says about one rollout: its action probabilities on every sample of a
/// rehearsal agent (zeros elsewhere) and which samples those are.
pub(crate) struct TeacherTargets {
    /// `[B, 4]`
    probabilities: Tensor,
    /// `[B]`, 1 on a rehearsal agent's sample.
    mask: Tensor,
}

impl Teacher {
    /// The actor-critic saved in `weights`, with the job's branches (a branch it lacks is
    /// never asked: rehearsal samples go through the rooms it knows).
    pub(crate) fn new(
        weights: &Path,
        net: &NetConfig,
        resolution: u32,
        branch_keys: &[String],
        device: Device,
    ) -> anyhow::Result<Teacher> {
        let mut model = HausrModel::with_rooms(net, resolution, device, branch_keys);
        model.load_adding_rooms(weights)?;
        for (_, variable) in model.vs.variables() {
            let _ = variable.set_requires_grad(false);
        }
        Ok(Teacher { model })
    }

    /// The teacher's probabilities on a rollout's samples of the agents `rehearsing` marks
    /// (samples laid out step by step, every agent within a step).
    pub(crate) fn rollout_targets(
        &self,
        bank: &FrameBank,
        stacks: &Tensor,
        goal_stacks: &Tensor,
        slots: &Tensor,
        routes: &[i64],
        rehearsing: &[bool],
    ) -> TeacherTargets {
        let agents = rehearsing.len();
        let rehearsed: Vec<bool> = (0..routes.len()).map(|i| rehearsing[i % agents]).collect();
        self.targets(bank, stacks, goal_stacks, slots, routes, &rehearsed)
    }

    /// The teacher's probabilities on the samples where `rehearsed` is true. `stacks` are the
    /// samples' frame-stack indices (host), `goal_stacks` the rollout's distinct goals and
    /// `slots` each sample's goal among them, `routes` each sample's branch.
    pub(crate) fn targets(
        &self,
        bank: &FrameBank,
        stacks: &Tensor,
        goal_stacks: &Tensor,
        slots: &Tensor,
        routes: &[i64],
        rehearsed: &[bool],
    ) -> TeacherTargets {
        let device = self.model.device();
        let size = rehearsed.len() as i64;
        let picked: Vec<i64> = (0..size).filter(|&i| rehearsed[i as usize]).collect();
        let mut probabilities = Tensor::zeros([size, crate::nets::ACTIONS], (Kind::Float, device));
        let mask: Vec<f32> = rehearsed.iter().map(|&r| f32::from(u8::from(r))).collect();
        if !picked.is_empty() {
            tch::no_grad(|| {
                let ac = &self.model.ac;
                let host = Tensor::from_slice(&picked);
                let index = host.to_device(device);
                let picked_routes: Vec<i64> = picked.iter().map(|&i| routes[i as usize]).collect();
                let goals = ac
                    .embed(goal_stacks)
                    .index_select(0, &slots.index_select(0, &index));
                let states = ac.embed(&bank.states(&stacks.index_select(0, &host)));
                let output = ac.heads_routed(&states, &goals, &picked_routes);
                let _ =
                    probabilities.index_copy_(0, &index, &output.logits.softmax(-1, Kind::Float));
            });
        }
        TeacherTargets {
            probabilities,
            mask: Tensor::from_slice(&mask).to_device(device),
        }
    }
}

/// The distillation aid: the teacher, which agents rehearse, and its targets on the rollout
/// the update trains on.
struct Distillation {
    teacher: Teacher,
    rehearsing: Vec<bool>,
    weight: f64,
    targets: Option<TeacherTargets>,
}

/// The distillation aid, when the job has a checkpoint's policy to distil
/// (`rehearsal_distillation`).
pub(super) fn aid(setup: &Setup) -> anyhow::Result<Option<Box<dyn Aid>>> {
    let plan = setup.plan;
    let Some(weights) = &plan.teacher_weights else {
        return Ok(None);
    };
    let config = &plan.config;
    let teacher = Teacher::new(
        weights,
        &config.net,
        config.run.resolution,
        &plan.branch_keys(),
        setup.device,
    )?;
    Ok(Some(Box::new(Distillation {
        teacher,
        rehearsing: setup.rehearsing.to_vec(),
        weight: config.rooms.rehearsal_distillation,
        targets: None,
    })))
}

impl Aid for Distillation {
    fn prepare(&mut self, rollout: &RolloutView) {
        self.targets = Some(self.teacher.rollout_targets(
            rollout.bank,
            rollout.stacks,
            rollout.goal_stacks,
            rollout.slots,
            rollout.routes,
            &self.rehearsing,
        ));
    }

    /// `distillation_loss`: the KL term, at `rehearsal_distillation`.
    fn terms(&self, minibatch: &Minibatch) -> Vec<Term> {
        let targets = self.targets.as_ref().expect("prepared on the rollout");
        vec![Term {
            name: "distillation_loss",
            value: targets.loss(minibatch.index, minibatch.log_probs),
            weight: self.weight,
        }]
    }
}

impl TeacherTargets {
    /// KL(teacher ‖ policy) averaged over the rehearsal samples among `index` (the
    /// minibatch's), given the policy's `log_probs` `[b, 4]` on them; zero when it has none.
    pub(crate) fn loss(&self, index: &Tensor, log_probs: &Tensor) -> Tensor {
        let teacher = self.probabilities.index_select(0, index);
        let mask = self.mask.index_select(0, index);
        // p·log p is 0 where p is; clamping keeps log 0 out of it.
        let own = &teacher * teacher.clamp_min(1e-8).log();
        let kl = (own - &teacher * log_probs).sum_dim_intlist([-1].as_slice(), false, Kind::Float);
        (kl * &mask).sum(Kind::Float) / mask.sum(Kind::Float).clamp_min(1.0)
    }
}
