//! The planner's rows of `hausr bench capture`: the map built from the captured scene and
//! walked on the room's exact grid (the robot in the real room), beside the same map walked on
//! itself and a map of the exact grid walked there, each with a random walk on the same
//! starts. Every row is read under the robot's protocol: the episode's verdict is where the
//! first `arrived` came.

use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use super::capture::{CapturedRoom, MatchedGoals};
use crate::domain::JobConfig;
use crate::planner::{calibrate, Map};
use crate::scene::Scene;
use crate::train::{evaluate_planner, NoProgress, PlannerWalk};
use crate::train::{EvaluationSummary, GoalEvaluation};

#[derive(Debug, Clone, Serialize)]
pub struct PlannerRow {
    pub map: String,
    pub walked: String,
    pub states: usize,
    /// Building the map, fitting its arrival, and evaluating (seconds).
    pub map_seconds: f64,
    pub calibrate_seconds: f64,
    pub evaluate_seconds: f64,
    /// Mean milliseconds per planner step in the evaluation (on every core).
    pub step_ms: f64,
    pub success: f64,
    pub spl: f64,
    /// Success under the robot's protocol, and `arrived`'s precision and recall.
    pub stopped_success: f64,
    pub arrival_precision: Option<f64>,
    pub arrival_recall: Option<f64>,
    pub random_spl: f64,
    pub arrival_threshold: f64,
}

/// A scene by name, with its goals.
type Side<'a> = (&'a str, &'a Arc<Scene>, &'a [usize]);

/// The three rows: captured map on the exact grid, captured map on itself, exact map on itself.
pub fn planner_rows(
    room: &CapturedRoom,
    goals: &MatchedGoals,
    config: &JobConfig,
) -> anyhow::Result<Vec<PlannerRow>> {
    let exact_goals: Vec<usize> = [&goals.exact_trained[..], &goals.exact_unseen[..]].concat();
    let captured_goals: Vec<usize> =
        [&goals.captured_trained[..], &goals.captured_unseen[..]].concat();
    let captured: Side = ("captured", &room.captured, &captured_goals);
    let exact: Side = ("exact", &room.exact, &exact_goals);
    let cases: [(Side, Side); 3] = [(captured, exact), (captured, captured), (exact, exact)];
    cases
        .into_iter()
        .map(
            |((map_name, map_scene, map_goals), (walked_name, walked, walked_goals))| {
                let started = Instant::now();
                let map = Map::new(map_scene, config.run.resolution, &config.planner);
                let map_seconds = started.elapsed().as_secs_f64();
                let started = Instant::now();
                let arrival = calibrate::calibrate(&map, map_scene, map_goals, config.run.seed)
                    .ok_or_else(|| anyhow::anyhow!("no goals to calibrate the planner on"))?;
                let calibrate_seconds = started.elapsed().as_secs_f64();
                let started = Instant::now();
                let walk = PlannerWalk {
                    walked,
                    goals: walked_goals,
                    map_goals,
                    trained: walked_goals,
                };
                let report = evaluate_planner(&map, &arrival, &walk, config, &mut NoProgress)?;
                let evaluate_seconds = started.elapsed().as_secs_f64();
                let all = |rows: &[GoalEvaluation]| {
                    EvaluationSummary::of(&rows.iter().collect::<Vec<_>>())
                        .ok_or_else(|| anyhow::anyhow!("no goals evaluated"))
                };
                let (planner, random) = (all(&report.goals)?, all(&report.random)?);
                let steps: f64 = report
                    .goals
                    .iter()
                    .map(|g| g.mean_length * g.episodes as f64)
                    .sum();
                Ok(PlannerRow {
                    map: map_name.into(),
                    walked: walked_name.into(),
                    states: map.states(),
                    map_seconds,
                    calibrate_seconds,
                    evaluate_seconds,
                    step_ms: 1000.0 * evaluate_seconds / steps.max(1.0),
                    success: planner.success_rate,
                    spl: planner.spl,
                    stopped_success: planner.stopped_success_rate.unwrap_or(0.0),
                    arrival_precision: planner.arrival_precision,
                    arrival_recall: planner.arrival_recall,
                    random_spl: random.spl,
                    arrival_threshold: 1.0 - arrival.max_distance,
                })
            },
        )
        .collect()
}

pub fn header() -> String {
    "planner map → walked   states | success   SPL | stopped success  arrived precision  recall  (belief ≥) | random SPL | map s  arrival s  eval s  ms/step".into()
}

pub fn format_row(r: &PlannerRow) -> String {
    let maybe = |v: Option<f64>| v.map_or("   –".to_string(), |v| format!("{v:.3}"));
    format!(
        "{:>8} → {:<8}  {:>6} |   {:.3} {:.3} |           {:.3}              {}   {}     ({:.3}) |      {:.3} | {:>5.2}     {:>5.2}  {:>6.1}    {:.3}",
        r.map,
        r.walked,
        r.states,
        r.success,
        r.spl,
        r.stopped_success,
        maybe(r.arrival_precision),
        maybe(r.arrival_recall),
        r.arrival_threshold,
        r.random_spl,
        r.map_seconds,
        r.calibrate_seconds,
        r.evaluate_seconds,
        r.step_ms
    )
}
