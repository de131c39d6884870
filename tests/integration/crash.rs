//! A real crash: the `hausr` binary is killed with SIGKILL in the middle of a training job and
//! started again on the same data dir. Nothing in-process can stand in for this: a clean
//! shutdown (what `tests/integration/api.rs` restarts with) checkpoints and requeues the job itself,
//! while a killed process leaves a `running` row, an open WAL and possibly a half-written
//! checkpoint for the next start-up to deal with.
//!
//! The server is started with `--addr 127.0.0.1:0` and prints the address it got on stdout.
//! Cancelling a running job is covered in `tests/integration/api.rs`.

use crate::common;

use std::path::Path;
use std::time::Instant;

use crate::common::process::{ended, Process, Spawn};
use reqwest::StatusCode;
use serde_json::{json, Value};

/// A `hausr serve` process on `data_dir` (see [`common::process`]).
fn start_server(data_dir: &Path) -> Process {
    let server = Spawn::new(
        "hausr serve",
        &[
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--workers",
            "1",
            "--no-demo",
        ],
    )
    .arg("--data-dir")
    .arg(data_dir)
    // A directory that does not exist: no web page, wherever the test runs from.
    .arg("--static-dir")
    .arg(data_dir.join("no-static"))
    .start();
    assert!(server.healthy(), "{}", server.log());
    server
}

#[test]
fn a_killed_server_resumes_its_training_job_from_the_checkpoint_and_loses_nothing() {
    let started = Instant::now();
    let data = tempfile::tempdir().unwrap();
    let server = start_server(data.path());

    let scene_id = server.upload_tiny_with_goals(&[3, 10]);

    let (pretrain_id, pretrained) = pretrain(&server, &scene_id);

    // Resolution and network sizes come from the pretrain checkpoint.
    let total_steps = 6400;
    let train = server.post_json(
        "/jobs",
        &json!({"kind": "train", "checkpoint": pretrained, "config": {
            "steps": total_steps, "agents": 4, "epochs": 1, "device": "cpu", "threads": 2,
            "report_every": 320, "checkpoint_every": 1280}}),
        StatusCode::ACCEPTED,
    );
    let train_id = train["id"].as_str().unwrap().to_owned();
    let output = train["output_checkpoint"].as_str().unwrap().to_owned();

    // What the server has acknowledged, to compare after the crash.
    let acknowledged = Acknowledged::read(&server, &scene_id, &pretrain_id, &pretrained);

    let running = server.wait_for_job(&train_id, |job| {
        job["checkpoint_step"].as_u64() > Some(0) || ended(job)
    });
    assert_eq!(running["status"], "running", "killed too late: {running}");
    let checkpointed = running["checkpoint_step"].as_u64().unwrap();
    assert!(checkpointed < total_steps, "{running}");
    assert_eq!(running["attempts"], 1);
    eprintln!(
        "killing the server {:?} in, at step {} with a checkpoint at {checkpointed}",
        started.elapsed(),
        running["step"]
    );
    server.kill();

    let server = start_server(data.path());
    assert!(
        server.log().contains("back in the queue"),
        "start-up requeues the job:\n{}",
        server.log()
    );
    // Queued or running again (or, on a fast machine, already done), never given up on.
    let requeued = server.get_json(&format!("/jobs/{train_id}"));
    assert!(
        matches!(
            requeued["status"].as_str(),
            Some("queued" | "running" | "succeeded")
        ),
        "{requeued}"
    );
    // Wound back to the newest checkpoint it recorded (a later one may have landed between
    // the poll and the kill), never to the start.
    let resume_step = requeued["checkpoint_step"].as_u64().unwrap();
    assert!(resume_step >= checkpointed, "{requeued}");

    let finished = server.wait_for_job(&train_id, ended);
    assert_eq!(
        finished["status"],
        "succeeded",
        "{finished}\n{}",
        server.log()
    );
    assert_eq!(finished["attempts"], 2, "it ran again after the restart");
    assert_eq!(finished["error"], Value::Null);
    assert_eq!(finished["output_checkpoint"], json!(output));
    let detail = server.get_json(&format!("/checkpoints/{output}"));
    assert_eq!(detail["finished"], true, "{detail}");
    assert!(detail["steps"].as_u64().unwrap() >= total_steps, "{detail}");
    assert_eq!(detail["parent"], json!(pretrained));

    // Resumed, not restarted: the second attempt's reports continue after the checkpoint (a
    // run from scratch would report steps the first attempt already reported).
    let series = server.get_json(&format!("/jobs/{train_id}/metrics"));
    let steps = common::series_steps(&series);
    assert!(
        steps.iter().any(|&s| s <= resume_step) && steps.iter().any(|&s| s > resume_step),
        "points from both attempts: {steps:?}"
    );

    // Nothing acknowledged before the crash is lost.
    acknowledged.is_kept_by(&server);
    let jobs = server.get_json("/jobs");
    let ids: Vec<&str> = jobs["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, vec![train_id.as_str(), pretrain_id.as_str()]);

    assert!(server.healthy());
    let metrics = server.get("/metrics");
    assert_eq!(metrics.status(), StatusCode::OK);
    assert!(metrics.text().unwrap().contains("hausr_jobs"));
    eprintln!("crash test took {:?}", started.elapsed());
}

/// A small pretrain job on `scene_id`, run to success: its id and checkpoint.
fn pretrain(server: &Process, scene_id: &str) -> (String, String) {
    let pretrain = server.post_json(
        "/jobs",
        &json!({"kind": "pretrain", "scene": scene_id, "config": {
            "steps": 400, "batch_size": 32, "agents": 4, "resolution": 36, "device": "cpu",
            "threads": 2, "report_every": 200, "net": common::tiny_net_json()}}),
        StatusCode::ACCEPTED,
    );
    let pretrain_id = pretrain["id"].as_str().unwrap().to_owned();
    let pretrained_job = server.wait_for_job(&pretrain_id, ended);
    assert_eq!(pretrained_job["status"], "succeeded", "{pretrained_job}");
    let pretrained = pretrained_job["output_checkpoint"]
        .as_str()
        .unwrap()
        .to_owned();
    (pretrain_id, pretrained)
}

/// What the server acknowledged before the crash: the scenes, the scene's goals, the pretrain
/// job, its checkpoint's record and weights.
struct Acknowledged {
    scene_id: String,
    pretrain_id: String,
    pretrained: String,
    scenes: Value,
    goals: Value,
    pretrain: Value,
    pretrained_detail: Value,
    weights: Vec<u8>,
}

impl Acknowledged {
    fn read(server: &Process, scene_id: &str, pretrain_id: &str, pretrained: &str) -> Self {
        Acknowledged {
            scene_id: scene_id.to_owned(),
            pretrain_id: pretrain_id.to_owned(),
            pretrained: pretrained.to_owned(),
            scenes: server.get_json("/scenes"),
            goals: server.get_json(&format!("/scenes/{scene_id}/goals")),
            pretrain: server.get_json(&format!("/jobs/{pretrain_id}")),
            pretrained_detail: server.get_json(&format!("/checkpoints/{pretrained}")),
            weights: Self::weights(server, pretrained),
        }
    }

    fn weights(server: &Process, checkpoint: &str) -> Vec<u8> {
        server
            .get(&format!("/checkpoints/{checkpoint}/weights"))
            .bytes()
            .unwrap()
            .to_vec()
    }

    /// Checks that `server` (started again on the same data dir) still holds all of it.
    fn is_kept_by(&self, server: &Process) {
        let Acknowledged {
            scene_id,
            pretrain_id,
            pretrained,
            ..
        } = self;
        assert_eq!(server.get_json("/scenes"), self.scenes);
        assert_eq!(
            server.get_json(&format!("/scenes/{scene_id}/goals")),
            self.goals
        );
        assert_eq!(
            server.get_json(&format!("/jobs/{pretrain_id}")),
            self.pretrain
        );
        assert_eq!(
            server.get_json(&format!("/checkpoints/{pretrained}"))["meta"],
            self.pretrained_detail["meta"]
        );
        assert!(
            Self::weights(server, pretrained) == self.weights,
            "the pretrain weights changed"
        );
    }
}
