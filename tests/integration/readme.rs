//! The README's curl session runs as written: its `sh` blocks under "A session with curl",
//! in order and in one shell, against `hausr serve` (the binary this test build made, so CI
//! builds nothing more) with an API token, from a folder where `./target/release/hausr` is
//! that binary. Every job the blocks queue must succeed.

use std::collections::BTreeMap;
use std::process::Command;
use std::time::Duration;

use crate::common::process::Spawn;
use serde_json::Value;

const SECTION: &str = "## A session with curl";
const TOKEN: &str = "readme-token";

/// The `sh` blocks from the section's heading to the next `## ` heading.
fn session_blocks(readme: &str) -> Vec<String> {
    let start = readme
        .find(SECTION)
        .expect("the README has its curl session");
    let rest = &readme[start + SECTION.len()..];
    let section = &rest[..rest.find("\n## ").unwrap_or(rest.len())];
    let mut blocks = Vec::new();
    let mut current: Option<String> = None;
    for line in section.lines() {
        match (&mut current, line.trim_end()) {
            (None, "```sh") => current = Some(String::new()),
            (Some(_), "```") => blocks.push(current.take().unwrap()),
            (Some(block), _) => {
                block.push_str(line);
                block.push('\n');
            }
            (None, _) => {}
        }
    }
    assert!(current.is_none(), "an unclosed block in {SECTION}");
    blocks
}

// Every job of the session trains for real, so it takes minutes; `make test` runs it on its own
// line (`make readme`) rather than in every `cargo test`.
#[test]
#[ignore = "trains every job of the README's session: make readme"]
fn the_readme_session_runs_as_written() {
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let blocks = session_blocks(&readme);
    assert!(blocks.len() >= 3, "found {} blocks", blocks.len());

    let work = tempfile::tempdir().unwrap();
    let bin = work.path().join("target/release");
    std::fs::create_dir_all(&bin).unwrap();
    std::os::unix::fs::symlink(env!("CARGO_BIN_EXE_hausr"), bin.join("hausr")).unwrap();
    let data = work.path().join("data");
    let data = data.to_str().unwrap();
    let server = Spawn::new(
        "readme server",
        &[
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--data-dir",
            data,
            "--no-demo",
        ],
    )
    .env("HAUSR_API_TOKEN", TOKEN)
    .start();

    let script = work.path().join("session.sh");
    std::fs::write(&script, blocks.join("\n")).unwrap();
    let output = Command::new("bash")
        .args(["-euo", "pipefail"])
        .arg(&script)
        .current_dir(work.path())
        .env("H", &server.url)
        .env("HAUSR_API_TOKEN", TOKEN)
        .output()
        .expect("bash runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let tail = |text: &str| {
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(60)..].join("\n")
    };
    assert!(
        output.status.success(),
        "the README's session failed ({}):\n--- stdout (tail)\n{}\n--- stderr (tail)\n{}\n--- server log (tail)\n{}",
        output.status,
        tail(&stdout),
        tail(&stderr),
        tail(&server.log()),
    );

    // Every job it queued succeeded, and each kind the README shows ran.
    let jobs: Value = server
        .http
        .get(format!("{}/jobs", server.url))
        .bearer_auth(TOKEN)
        .timeout(Duration::from_secs(30))
        .send()
        .unwrap()
        .json()
        .unwrap();
    eprintln!("{}", job_times(&jobs));
    let mut kinds = BTreeMap::new();
    for job in jobs["jobs"].as_array().unwrap() {
        assert_eq!(job["status"], "succeeded", "{job}");
        *kinds
            .entry(job["kind"].as_str().unwrap().to_owned())
            .or_insert(0) += 1;
    }
    let expected: BTreeMap<String, i32> = [
        ("capture", 1),
        ("evaluate", 4),
        ("finetune", 1),
        ("planner", 1),
        ("pretrain", 3),
        ("train", 3),
    ]
    .into_iter()
    .map(|(k, n)| (k.to_owned(), n))
    .collect();
    assert_eq!(kinds, expected);
    // The downloads the first block saved.
    let path = |name: &str| work.path().join(name);
    let config: Value =
        serde_json::from_slice(&std::fs::read(path("job-config.json")).unwrap()).unwrap();
    assert_eq!(config["preset"], "quick", "{config}");
    let metrics = std::fs::read_to_string(path("metrics.csv")).unwrap();
    assert!(metrics.starts_with("step,total_steps,"), "{metrics}");
    assert!(metrics.lines().count() > 2, "{metrics}");
    let evaluations = std::fs::read_to_string(path("evaluations.csv")).unwrap();
    assert!(evaluations.lines().count() > 2, "{evaluations}");
    let runs: Vec<_> = std::fs::read_dir(path("runs")).unwrap().collect();
    assert_eq!(runs.len(), 1, "one scene's directory");
    // The robot walked the room against /act and reported.
    assert!(stdout.contains("episodes, success"), "{}", tail(&stdout));
}

/// One line a job, oldest first: its kind and how long it ran, to see where the session's
/// minutes go (`make test` runs this suite with `--nocapture`, so its log keeps them).
fn job_times(jobs: &Value) -> String {
    let time = |job: &Value, key: &str| {
        chrono::DateTime::parse_from_rfc3339(job[key].as_str().unwrap_or_default()).ok()
    };
    let mut lines = vec!["the session's jobs (kind, seconds running):".to_owned()];
    let mut jobs: Vec<&Value> = jobs["jobs"].as_array().unwrap().iter().collect();
    jobs.sort_by_key(|job| job["created_at"].as_str().unwrap_or_default().to_owned());
    for job in jobs {
        let seconds = match (time(job, "started_at"), time(job, "finished_at")) {
            (Some(start), Some(end)) => format!("{:.1}", (end - start).as_seconds_f64()),
            _ => "-".to_owned(),
        };
        lines.push(format!(
            "  {:<9} {seconds:>7}",
            job["kind"].as_str().unwrap_or("?")
        ));
    }
    lines.join("\n")
}
