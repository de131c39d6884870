//! A training run around the update: the learners set up one per core, the lead's loop of
//! update → report → checkpoint until the budget is spent, and what it gathers from the
//! followers for the report.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{mpsc, Arc};
use std::time::Instant;

use anyhow::Context;

use super::checkpoint;
use super::group::{Aborted, Group};
use super::learners::{Learner, Summary};
use super::phases::PhaseTimes;
use super::plan::Plan;
use super::progress::Progress;
use super::rooms::Room;
use super::stats::{LossSums, TrainingStats};
use super::trainer::Trainer;
use super::Stopped;
use crate::domain::{CheckpointMeta, JobConfig, Method, ProgressReport};
use crate::scene::Scene;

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

/// What the lead keeps of the run for its reports and checkpoints: the episodes' windows, the
/// last update's figures, and when the next report and checkpoint are due. The run owns it;
/// the update ([`Trainer::step`]) never writes it.
struct RunState {
    stats: TrainingStats,
    auxiliary_stats: TrainingStats,
    /// The job's episodes room by room, when there are several rooms.
    room_stats: Vec<TrainingStats>,
    /// The last update's losses, rates and times, as reported.
    last: BTreeMap<String, f64>,
    started: Instant,
    steps_at_start: u64,
    next_report: u64,
    next_checkpoint: u64,
}

impl RunState {
    fn new(trainer: &Trainer) -> RunState {
        let (steps, run) = (trainer.steps, &trainer.config.run);
        let rooms = trainer.plan.house.rooms.len();
        RunState {
            stats: TrainingStats::default(),
            auxiliary_stats: TrainingStats::default(),
            room_stats: if rooms > 1 {
                (0..rooms).map(|_| TrainingStats::default()).collect()
            } else {
                Vec::new()
            },
            last: BTreeMap::new(),
            started: Instant::now(),
            steps_at_start: steps,
            next_report: steps + run.report_every,
            next_checkpoint: steps + run.checkpoint_every,
        }
    }

    /// Records one learner's episodes.
    fn record(&mut self, plan: &Plan, summary: &Summary) {
        for (job, episode) in &summary.episodes {
            if *job {
                self.stats.record(episode);
                if let Some(room) = self.room_stats.get_mut(plan.house.room_of(episode.goal)) {
                    room.record(episode);
                }
            } else {
                self.auxiliary_stats.record(episode);
            }
        }
    }
}

impl Trainer<'_> {
    /// resume → rollout → targets → update → report → checkpoint, until the budget is spent.
    pub(super) fn lead(mut self, progress: &mut dyn Progress) -> anyhow::Result<CheckpointMeta> {
        let leaving = self.learner.group.map(Group::guard);
        self.plan.use_threads();
        let total = self.config.run.steps;
        let mut state = RunState::new(&self);
        while self.steps < total {
            let summary = self.step()?;
            self.gather(&mut state, summary)?;
            if self.steps >= state.next_report || self.steps >= total {
                state.next_report = self.steps + self.config.run.report_every;
                self.report(&state, progress);
            }
            if self.agree_to_stop(progress.should_stop())? {
                self.checkpoint(&state, self.steps.min(total), progress)?;
                return Err(Stopped { steps: self.steps }.into());
            }
            if self.steps >= state.next_checkpoint && self.steps < total {
                state.next_checkpoint = self.steps + self.config.run.checkpoint_every;
                self.checkpoint(&state, self.steps, progress)?;
            }
        }
        // The adapted networks served the start only; the finished checkpoint holds them.
        let adapted = super::adapt::adapted_dir(&self.plan.out);
        if adapted.exists() {
            std::fs::remove_dir_all(&adapted)
                .with_context(|| format!("removing {}", adapted.display()))?;
        }
        let meta = self.checkpoint(&state, self.steps, progress)?;
        if let Some(guard) = leaving {
            guard.disarm();
        }
        Ok(meta)
    }

    /// A follower's loop: the lead's without reports and checkpoints.
    pub(super) fn follow(mut self) -> anyhow::Result<()> {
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

    /// The lead's view of the update: its own summary and every follower's, merged.
    fn gather(&self, state: &mut RunState, own: Summary) -> anyhow::Result<()> {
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
            state.record(self.plan, summary);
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
        state.last = BTreeMap::from([
            ("learning_rate".to_string(), summaries[0].learning_rate),
            ("lambda".to_string(), summaries[0].lambda),
        ]);
        let recorded = &mut state.last;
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

    /// Episode windows (the job's goals, then the auxiliary ones) and the last update's losses.
    fn metrics(&self, state: &RunState) -> BTreeMap<String, f64> {
        let mut metrics = state.stats.metrics();
        if self.plan.auxiliary_agents > 0 {
            for (key, value) in state.auxiliary_stats.metrics() {
                metrics.insert(format!("auxiliary_{key}"), value);
            }
        }
        // Each room's figures as `success_rate@KEY` and `spl@KEY`.
        for (placed, room) in self.plan.house.rooms.iter().zip(&state.room_stats) {
            for (name, value) in room.metrics() {
                if name == "success_rate" || name == "spl" {
                    metrics.insert(format!("{name}@{}", placed.room.key), value);
                }
            }
        }
        metrics.extend(state.last.clone());
        metrics
    }

    fn report(&self, state: &RunState, progress: &mut dyn Progress) {
        let total = self.config.run.steps;
        let elapsed = state.started.elapsed().as_secs_f64().max(1e-9);
        let mut metrics = self.metrics(state);
        metrics.insert("updates".into(), self.updates as f64);
        metrics.insert("learners".into(), self.plan.learners as f64);
        progress.report(&ProgressReport {
            step: self.steps.min(total),
            total,
            frames_per_second: (self.steps - state.steps_at_start) as f64 / elapsed,
            metrics,
        });
    }

    /// Writes the checkpoint as of now into `out`, recording `steps` as done.
    fn checkpoint(
        &self,
        state: &RunState,
        steps: u64,
        progress: &mut dyn Progress,
    ) -> anyhow::Result<CheckpointMeta> {
        let meta = self.plan.meta(steps, self.updates, self.metrics(state));
        checkpoint::save(
            &self.plan.out,
            &self.model,
            &self.optimizers.all(),
            &self.aids.parameters(),
            &meta,
        )?;
        progress.checkpoint_written(&self.plan.out, self.steps);
        Ok(meta)
    }
}
