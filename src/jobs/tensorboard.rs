//! TensorBoard event files for training jobs: one run directory per job under a log
//! directory, `SCENE/CREATED-KIND-JOB`, so that TensorBoard lists the runs of one scene
//! together and in the order they were queued. A run holds the job's configuration as text
//! and every progress report's metrics as scalars at its step; an evaluate job adds its
//! per-goal figures to the run of the job that wrote its checkpoint.
//!
//! The events go through `tfrecord`, which carries TensorFlow's own protobuf messages (prost)
//! and the TFRecord framing with masked CRC32C. Event files grow while a job runs, as
//! TensorBoard expects to read them, so they are appended to rather than written and renamed.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use tfrecord::protobuf::summary::value::Value as SummaryValue;
use tfrecord::protobuf::summary::Value;
use tfrecord::protobuf::summary_metadata::PluginData;
use tfrecord::protobuf::{DataType, Summary, SummaryMetadata, TensorProto, TensorShapeProto};
use tfrecord::{EventMeta, EventWriter, EventWriterConfig};

use crate::domain::{JobKind, ProgressReport};
use crate::store::Id;
use crate::train::EvaluationReport;

/// A file or path component made of a name: letters, digits, `.`, `_` and `-` kept, anything
/// else `_`.
fn component(name: &str) -> String {
    let cleaned: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .collect();
    match cleaned.trim_matches('.') {
        "" => "scene".into(),
        kept => kept.to_string(),
    }
}

/// The run directory of a job, relative to the log directory: `SCENE/CREATED-KIND-JOB`, with
/// `created_at` (RFC 3339) as `YYYYMMDDTHHMMSS`.
pub fn run_path(scene_name: &str, created_at: &str, kind: JobKind, job: Id) -> PathBuf {
    let digits: String = created_at
        .chars()
        .filter(|c| c.is_ascii_digit())
        .take(14)
        .collect();
    let stamp = if digits.len() == 14 {
        format!("{}T{}", &digits[..8], &digits[8..])
    } else {
        digits
    };
    Path::new(&component(scene_name)).join(format!("{stamp}-{}-{job}", kind.name()))
}

/// The run directory of `job` under `logdir`, whatever scene name it was made with.
pub fn find_run(logdir: &Path, job: Id) -> Option<PathBuf> {
    let suffix = format!("-{job}");
    for scene in std::fs::read_dir(logdir).ok()?.flatten() {
        let Ok(runs) = std::fs::read_dir(scene.path()) else {
            continue;
        };
        for run in runs.flatten() {
            if run.file_name().to_string_lossy().ends_with(&suffix) && run.path().is_dir() {
                return Some(run.path());
            }
        }
    }
    None
}

/// A tar of a run directory, its entries named from the log directory down
/// (`SCENE/RUN/events.out.tfevents…`), so unpacking it in a log directory adds the run.
pub fn run_tar(logdir: &Path, run: &Path) -> std::io::Result<Vec<u8>> {
    let name = run.strip_prefix(logdir).unwrap_or(run);
    let mut builder = tar::Builder::new(Vec::new());
    builder.mode(tar::HeaderMode::Deterministic);
    builder.append_dir_all(name, run)?;
    builder.into_inner()
}

/// One event file of a run, appended to as the job goes.
pub struct RunWriter {
    writer: EventWriter<BufWriter<File>>,
    dir: PathBuf,
}

impl RunWriter {
    /// A new event file in `dir` (made if missing), named as TensorFlow names them
    /// (`events.out.tfevents.TIME.HOST`).
    pub fn open(dir: &Path) -> Result<RunWriter, tfrecord::Error> {
        let prefix = format!("{}/events", dir.display());
        let writer = EventWriter::from_prefix(prefix, "", EventWriterConfig { auto_flush: true })?;
        Ok(RunWriter {
            writer,
            dir: dir.to_path_buf(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `text` under `tag`, as TensorBoard's text plugin reads it (markdown).
    pub fn text(&mut self, tag: &str, step: u64, text: &str) -> Result<(), tfrecord::Error> {
        let tensor = TensorProto {
            dtype: DataType::DtString as i32,
            tensor_shape: Some(TensorShapeProto::default()),
            string_val: vec![text.as_bytes().to_vec()],
            ..Default::default()
        };
        let summary = Summary {
            value: vec![Value {
                tag: tag.to_string(),
                metadata: Some(SummaryMetadata {
                    plugin_data: Some(PluginData {
                        plugin_name: "text".into(),
                        content: Vec::new(),
                    }),
                    ..Default::default()
                }),
                value: Some(SummaryValue::Tensor(tensor)),
                ..Default::default()
            }],
        };
        self.writer
            .write_event(EventMeta::with_step(step as i64).build_with_summary(summary))
    }

    /// The job's resolved configuration (the JSON `GET /jobs/{id}/config` serves), as text.
    pub fn config(&mut self, config: &serde_json::Value) -> Result<(), tfrecord::Error> {
        let pretty = serde_json::to_string_pretty(config).unwrap_or_default();
        // Indented four spaces: a markdown code block, shown as written.
        let block: String = pretty.lines().map(|l| format!("    {l}\n")).collect();
        self.text("config", 0, &block)
    }

    /// One progress report: every finite metric as `KIND/NAME`, and `KIND/frames_per_second`,
    /// at the report's step (the names the job's page and `/jobs/{id}/metrics` use).
    pub fn report(
        &mut self,
        kind: JobKind,
        report: &ProgressReport,
    ) -> Result<(), tfrecord::Error> {
        let step = report.step as i64;
        let prefix = kind.name();
        for (name, &value) in &report.metrics {
            if value.is_finite() {
                self.writer
                    .write_scalar(format!("{prefix}/{name}"), step, value as f32)?;
            }
        }
        if report.frames_per_second.is_finite() {
            self.writer.write_scalar(
                format!("{prefix}/frames_per_second"),
                step,
                report.frames_per_second as f32,
            )?;
        }
        Ok(())
    }

    /// An evaluation of the run's checkpoint at `step` (the checkpoint's): each goal's success
    /// rate, SPL and mean length as `evaluation[/ROOM]/POLICY/goal_G/…`, POLICY `agent` or
    /// `random`, and the means over trained and unseen goals.
    pub fn evaluation(
        &mut self,
        step: u64,
        room: Option<&str>,
        report: &EvaluationReport,
    ) -> Result<(), tfrecord::Error> {
        let step = step as i64;
        let base = match room {
            Some(room) => format!("evaluation/{}", component(room)),
            None => "evaluation".to_string(),
        };
        for (policy, rows) in [("agent", &report.goals), ("random", &report.random)] {
            for goal in rows {
                let tag = format!("{base}/{policy}/goal_{}", goal.goal);
                for (name, value) in [
                    ("success_rate", goal.success_rate),
                    ("spl", goal.spl),
                    ("mean_length", goal.mean_length),
                ] {
                    self.writer
                        .write_scalar(format!("{tag}/{name}"), step, value as f32)?;
                }
            }
        }
        let means = [
            ("agent/trained", &report.trained_mean),
            ("agent/unseen", &report.unseen_mean),
            ("random/trained", &report.random_trained_mean),
            ("random/unseen", &report.random_unseen_mean),
        ];
        for (name, mean) in means {
            if let Some(mean) = mean {
                let tag = format!("{base}/{name}");
                self.writer.write_scalar(
                    format!("{tag}/success_rate"),
                    step,
                    mean.success_rate as f32,
                )?;
                self.writer
                    .write_scalar(format!("{tag}/spl"), step, mean.spl as f32)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_of_a_scene_sort_together_and_in_queue_order() {
        let a = Id::new();
        let b = Id::new();
        let first = run_path("my room", "2026-12-18T00:25:11.123Z", JobKind::Pretrain, a);
        let second = run_path("my room", "2026-12-18T00:31:02.000Z", JobKind::Train, b);
        assert_eq!(first.parent(), second.parent());
        assert_eq!(first.parent().unwrap(), Path::new("my_room"));
        assert!(first < second);
        assert_eq!(
            first.file_name().unwrap().to_string_lossy(),
            format!("20261218T002511-pretrain-{a}")
        );
        assert_eq!(component("../x"), "_x");
    }
}
