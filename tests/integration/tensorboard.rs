//! `--tensorboard-dir` on the command line: a pretrain run written by the `hausr` binary and
//! read back with TensorBoard's own reader (`tests/scripts/read_tensorboard.py`, the venv).

use std::path::Path;
use std::time::Duration;

use crate::common::process::Spawn;
use serde_json::Value;

#[test]
fn a_cli_job_writes_a_run_tensorboard_reads() {
    let work = tempfile::tempdir().unwrap();
    let logdir = work.path().join("runs");
    let out = work.path().join("pre");
    let (status, output) = Spawn::new(
        "hausr pretrain",
        &[
            "pretrain",
            "--layout",
            "tiny",
            "--goals",
            "3,10",
            "--preset",
            "quick",
            "--steps",
            "300",
            "--set",
            "batch_size=32",
            "--set",
            "report_every=100",
            "--set",
            "pretrain_updates=30",
            "--out",
            out.to_str().unwrap(),
            "--tensorboard-dir",
            logdir.to_str().unwrap(),
        ],
    )
    .run_to_exit(Duration::from_secs(300));
    assert!(status.success(), "{output}");

    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let read = std::process::Command::new(root.join(".venv/bin/python"))
        .arg(root.join("tests/scripts/read_tensorboard.py"))
        .arg(&logdir)
        .output()
        .expect("the venv's python runs (make venv)");
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let runs: Value = serde_json::from_slice(&read.stdout).unwrap();
    let runs = runs.as_object().unwrap();
    assert_eq!(runs.len(), 1, "{runs:?}");
    let (name, run) = runs.iter().next().unwrap();
    assert!(
        name.starts_with("tiny/") && name.contains("-pretrain-"),
        "{name}"
    );
    let config = run["text"]["config"][0].as_str().unwrap();
    let config: Value =
        serde_json::from_str(&config.lines().map(str::trim).collect::<String>()).unwrap();
    assert_eq!(config["preset"], "quick");
    assert_eq!(config["steps"], 300);
    // The progress reports' metrics, per step, as the metrics file would list them.
    let scalars = run["scalars"].as_object().unwrap();
    let curves: Vec<&String> = scalars
        .keys()
        .filter(|t| t.starts_with("pretrain/"))
        .collect();
    assert!(curves.len() >= 2, "{:?}", scalars.keys());
    for tag in curves {
        let points = scalars[tag].as_array().unwrap();
        assert!(!points.is_empty(), "{tag}");
        assert!(
            points
                .windows(2)
                .all(|w| w[0][0].as_u64() < w[1][0].as_u64()),
            "{tag}: {points:?}"
        );
    }
}
