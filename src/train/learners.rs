//! The learners of one job, one per core: each runs the whole update on its share of the
//! agents, and they sum their gradients before every optimiser step ([`super::group`]). The
//! lead also gathers the followers' summaries, reports and writes checkpoints.

use std::sync::mpsc;

use tch::{Device, Kind, Tensor};

use super::group::{Aborted, Group};
use super::phases::PhaseTimes;
use super::rmsprop::RmsProp;
use super::stats::LossSums;
use crate::env::EpisodeEnd;

/// Which learner a [`Trainer`](super::trainer::Trainer) is, and how it reaches the others of its job.
pub(super) struct Learner<'g> {
    pub(super) rank: usize,
    pub(super) group: Option<&'g Group>,
    /// A follower's line to the lead, which reports and checkpoints for the job.
    pub(super) to_lead: Option<mpsc::Sender<Summary>>,
    pub(super) from_followers: Option<mpsc::Receiver<Summary>>,
}

impl<'g> Learner<'g> {
    pub(super) fn alone() -> Learner<'g> {
        Learner {
            rank: 0,
            group: None,
            to_lead: None,
            from_followers: None,
        }
    }

    pub(super) fn lead(group: &'g Group, from_followers: mpsc::Receiver<Summary>) -> Learner<'g> {
        Learner {
            rank: 0,
            group: Some(group),
            to_lead: None,
            from_followers: Some(from_followers),
        }
    }

    pub(super) fn follower(
        rank: usize,
        group: &'g Group,
        to_lead: mpsc::Sender<Summary>,
    ) -> Learner<'g> {
        Learner {
            rank,
            group: Some(group),
            to_lead: Some(to_lead),
            from_followers: None,
        }
    }

    /// Sums `data` over the learners (a no-op alone).
    pub(super) fn all_reduce(&self, data: &mut [f32]) -> Result<(), Aborted> {
        match self.group {
            Some(group) => group.all_reduce(self.rank, data),
            None => Ok(()),
        }
    }
}

/// What one learner's update saw, for the lead's report.
pub(super) struct Summary {
    /// Episodes that ended, each marked whether its agent chased one of the job's goals.
    pub(super) episodes: Vec<(bool, EpisodeEnd)>,
    pub(super) losses: LossSums,
    pub(super) reward_loss: Option<f64>,
    /// The update's learning rate and λ (every learner's are the same).
    pub(super) learning_rate: f64,
    pub(super) lambda: f64,
    pub(super) value_advantage_scale: f64,
    pub(super) psi_advantage_scale: Option<f64>,
    pub(super) rollout_goals: usize,
    /// The learner's time per phase since the run started.
    pub(super) times: PhaseTimes,
}

/// Replaces each optimizer's gradient by the group's sum of it (each learner's already
/// weighted by its share, through its loss).
pub(super) fn sum_gradients(
    learner: &Learner,
    optimizers: &mut [&mut RmsProp],
) -> Result<(), Aborted> {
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
