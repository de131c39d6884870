//! Evaluating the planner as every method is evaluated: the same starts, step limit, random
//! walk and figures, with the robot's protocol (stop at the first `arrived`) beside them.
//! The planner localises in its map; the episodes walk `walked`, its own scene or the exact
//! grid of the room the map was captured in, whose views it sees.

use std::sync::Arc;

use super::{draw_episodes, run_random, summarize, ArrivalCounts, EvaluationReport, Outcome};
use crate::domain::{ArrivalCalibration, JobConfig, ProgressReport};
use crate::env::{EnvConfig, SceneFrames};
use crate::planner::Map;
use crate::scene::Scene;
use crate::train::progress::Progress;
use crate::train::Stopped;

/// Where the planner's episodes run, and its goals there and in the map.
pub struct PlannerWalk<'a> {
    pub walked: &'a Arc<Scene>,
    /// Goals as states of `walked`, and the same goals as states of the map.
    pub goals: &'a [usize],
    pub map_goals: &'a [usize],
    pub trained: &'a [usize],
}

/// The planner's and a random walk's episodes from the same starts, per goal.
pub fn evaluate_planner(
    map: &Map,
    arrival: &ArrivalCalibration,
    walk: &PlannerWalk,
    config: &JobConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<EvaluationReport> {
    anyhow::ensure!(
        walk.goals.len() == walk.map_goals.len(),
        "{} goals in the room walked, {} in the map",
        walk.goals.len(),
        walk.map_goals.len()
    );
    let max_steps = config
        .run
        .max_steps
        .unwrap_or(EnvConfig::EVALUATION_MAX_STEPS);
    let per_goal = config.evaluation.episodes;
    let episodes = draw_episodes(walk.walked, walk.goals, per_goal, config.run.seed)?;
    let frames = SceneFrames::new(walk.walked, map.resolution());
    let mut outcomes = vec![Outcome::default(); episodes.len()];
    let mut counts: Vec<ArrivalCounts> = vec![(0, 0, 0); walk.goals.len()];
    let chunk = 64;
    for (c, (episodes, outcomes)) in episodes
        .chunks(chunk)
        .zip(outcomes.chunks_mut(chunk))
        .enumerate()
    {
        let workers = crate::device::available_cores().clamp(1, 8);
        let per = episodes.len().div_ceil(workers).max(1);
        let results: Vec<Vec<(usize, Outcome, ArrivalCounts)>> = std::thread::scope(|scope| {
            let handles: Vec<_> = episodes
                .chunks(per)
                .map(|part| {
                    let frames = &frames;
                    scope.spawn(move || {
                        part.iter()
                            .map(|e| {
                                let (outcome, arrivals) = run_episode(
                                    map,
                                    arrival,
                                    walk,
                                    frames,
                                    e.goal_index,
                                    e.start,
                                    max_steps,
                                );
                                (e.goal_index, outcome, arrivals)
                            })
                            .collect()
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("an episode thread panicked"))
                .collect()
        });
        for (i, (goal_index, outcome, arrivals)) in results.into_iter().flatten().enumerate() {
            outcomes[i] = outcome;
            let total = &mut counts[goal_index];
            total.0 += arrivals.0;
            total.1 += arrivals.1;
            total.2 += arrivals.2;
        }
        let done = (c * chunk + episodes.len()) as u64;
        progress.report(&ProgressReport {
            step: done,
            total: (per_goal * walk.goals.len()) as u64,
            frames_per_second: 0.0,
            metrics: Default::default(),
        });
        if progress.should_stop() {
            return Err(Stopped { steps: done }.into());
        }
    }
    let random = run_random(
        walk.walked,
        walk.goals,
        &episodes,
        max_steps,
        config.run.seed,
    );
    let trained = walk.trained;
    Ok(EvaluationReport::new(
        None,
        config,
        max_steps,
        summarize(
            walk.goals,
            trained,
            &episodes,
            &outcomes,
            per_goal,
            Some(&counts),
            None,
        ),
        summarize(
            walk.goals, trained, &episodes, &random, per_goal, None, None,
        ),
    ))
}

/// One episode: at every state, the planner sees its view and answers; the episode ends at
/// the goal (success) or the step limit. Returns the outcome and its arrival counts.
fn run_episode(
    map: &Map,
    arrival: &ArrivalCalibration,
    walk: &PlannerWalk,
    frames: &SceneFrames,
    goal_index: usize,
    start: usize,
    max_steps: u32,
) -> (Outcome, ArrivalCounts) {
    let goal = walk.goals[goal_index];
    let mut nav = map.start(walk.map_goals[goal_index]);
    let mut counts: ArrivalCounts = (0, 0, 0);
    let mut stopped: Option<bool> = None;
    let mut state = start;
    let mut length = 0;
    loop {
        let decision = map.step(&mut nav, frames.frame(state), None);
        let arrived = arrival.arrived(1.0 - f64::from(decision.goal_belief));
        if state == goal {
            if arrived {
                counts.0 += 1;
            } else {
                counts.2 += 1;
            }
            stopped.get_or_insert(arrived);
            break;
        }
        if arrived {
            counts.1 += 1;
            stopped.get_or_insert(false);
        }
        if length >= max_steps {
            break;
        }
        state = walk.walked.step(state, decision.action);
        length += 1;
    }
    let outcome = Outcome {
        success: state == goal,
        length,
        shortest: walk.walked.distance(start, goal).unwrap_or(0),
        stopped_at_goal: Some(stopped == Some(true)),
    };
    (outcome, counts)
}

/// Evaluates the checkpoint at `checkpoint` in room `key` ([`super::evaluate_in`]), or, for a
/// planner checkpoint, walks its own scene with its map.
pub fn evaluate_checkpoint(
    key: Option<&str>,
    scene: &Arc<Scene>,
    goals: &[usize],
    checkpoint: &std::path::Path,
    config: &JobConfig,
    progress: &mut dyn Progress,
) -> anyhow::Result<EvaluationReport> {
    let opened = crate::train::checkpoint::Checkpoint::open(checkpoint)?;
    if !opened.is_planner() {
        return super::evaluate_in(key, scene, goals, checkpoint, config, progress);
    }
    config.validate().map_err(anyhow::Error::msg)?;
    let file = crate::train::planner_job::read_planner(&opened.dir)?;
    if let Some(key) = key.filter(|k| *k != file.scene) {
        anyhow::bail!(
            "a planner walks the scene it maps ({}, '{}'), not {key}",
            file.scene,
            file.scene_name
        );
    }
    anyhow::ensure!(
        file.states == scene.len(),
        "the planner maps scene '{}' of {} states; this scene has {}",
        file.scene_name,
        file.states,
        scene.len()
    );
    let map = Map::new(scene, file.resolution, &file.settings);
    let trained: Vec<usize> = goals
        .iter()
        .copied()
        .filter(|g| opened.meta.goals.contains(g))
        .collect();
    let walk = PlannerWalk {
        walked: scene,
        goals,
        map_goals: goals,
        trained: &trained,
    };
    let mut report = evaluate_planner(&map, &file.arrival, &walk, config, progress)?;
    report.checkpoint = Some(opened.dir.display().to_string());
    report.room = key.map(str::to_string);
    report.room_known = Some(true);
    Ok(report)
}
