//! Job results as files for spreadsheets and scripts: a job's metric series and a
//! checkpoint's per-goal evaluations as CSV, one row per report or per goal.

use std::collections::BTreeSet;

use serde_json::Value;

use crate::store::checkpoints::EvaluationRecord;
use crate::store::jobs::MetricPoint;
use crate::train::{EvaluationReport, GoalEvaluation};

/// The columns every metric row starts with; every metric any report had follows, by name.
pub const METRIC_COLUMNS: [&str; 4] = ["step", "total_steps", "frames_per_second", "recorded_at"];

/// The columns of [`evaluations_csv`].
pub const EVALUATION_COLUMNS: [&str; 14] = [
    "evaluation_job",
    "room",
    "room_known",
    "greedy",
    "max_steps",
    "policy",
    "goal",
    "trained",
    "episodes",
    "success_rate",
    "spl",
    "mean_length",
    "length_ratio",
    "mean_shortest",
];

/// One row per progress report, oldest first. A metric a report lacks, or that was not a
/// finite number (stored as null), is an empty cell.
pub fn metrics_csv(points: &[MetricPoint]) -> Result<Vec<u8>, csv::Error> {
    let mut names = BTreeSet::new();
    for point in points {
        if let Some(metrics) = point.metrics.as_object() {
            names.extend(metrics.keys().cloned());
        }
    }
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer.write_record(
        METRIC_COLUMNS
            .iter()
            .map(|c| c.to_string())
            .chain(names.iter().cloned()),
    )?;
    for point in points {
        let mut row = vec![
            point.step.to_string(),
            point.total_steps.to_string(),
            point.frames_per_second.to_string(),
            point.recorded_at.clone(),
        ];
        row.extend(names.iter().map(|name| match point.metrics.get(name) {
            Some(Value::Number(n)) => n.to_string(),
            Some(Value::Bool(b)) => b.to_string(),
            Some(Value::String(s)) => s.clone(),
            _ => String::new(),
        }));
        writer.write_record(&row)?;
    }
    into_bytes(writer)
}

/// Evaluations of a checkpoint, in the order given (the store lists them newest first): for each, the agent's row per goal and then
/// the random policy's on the same starts (`policy` says which). `room` is empty for the
/// checkpoint's own room.
pub fn evaluations_csv(records: &[EvaluationRecord]) -> Result<Vec<u8>, csv::Error> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    writer.write_record(EVALUATION_COLUMNS)?;
    for record in records {
        let report: EvaluationReport = serde_json::from_value(record.report.clone())
            .map_err(|e| csv::Error::from(std::io::Error::other(e)))?;
        let policies = [("agent", &report.goals), ("random", &report.random)];
        for (policy, rows) in policies {
            for goal in rows {
                writer.write_record(evaluation_row(record, &report, policy, goal))?;
            }
        }
    }
    into_bytes(writer)
}

fn evaluation_row(
    record: &EvaluationRecord,
    report: &EvaluationReport,
    policy: &str,
    goal: &GoalEvaluation,
) -> Vec<String> {
    let optional = |v: Option<String>| v.unwrap_or_default();
    vec![
        optional(record.job.map(|j| j.to_string())),
        optional(report.room.clone()),
        optional(report.room_known.map(|k| k.to_string())),
        report.greedy.to_string(),
        report.max_steps.to_string(),
        policy.to_string(),
        goal.goal.to_string(),
        goal.trained.to_string(),
        goal.episodes.to_string(),
        goal.success_rate.to_string(),
        goal.spl.to_string(),
        goal.mean_length.to_string(),
        optional(goal.length_ratio.map(|r| r.to_string())),
        goal.mean_shortest.to_string(),
    ]
}

fn into_bytes(writer: csv::Writer<Vec<u8>>) -> Result<Vec<u8>, csv::Error> {
    writer
        .into_inner()
        .map_err(|e| csv::Error::from(std::io::Error::other(e.to_string())))
}
