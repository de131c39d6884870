//! A servable checkpoint over real HTTP, for a [`TestServer`] whose runner writes a fresh model
//! at once (`hausr::jobs::FreshModelRunner`): the tiny scene uploaded, a goal registered and a
//! `train` job run to its checkpoint.

use std::time::{Duration, Instant};

use reqwest::StatusCode;
use serde_json::{json, Value};

use super::server::TestServer;

/// What [`TestServer::provision_checkpoint`] registered.
#[derive(Debug, Clone)]
pub struct Provisioned {
    pub scene: String,
    pub goal: String,
    pub checkpoint: String,
}

impl TestServer {
    /// Uploads the tiny scene, registers `goal_state` and runs a `train` job with `config` (the
    /// job config's overrides) for it; panics unless each step succeeds within two minutes.
    pub async fn provision_checkpoint(&self, goal_state: usize, config: Value) -> Provisioned {
        let scene = self
            .created("/scenes", |r| r.body(super::tiny_zip().to_vec()))
            .await;
        let scene = scene["id"].as_str().unwrap().to_owned();
        let goal = self
            .created(&format!("/scenes/{scene}/goals"), |r| {
                r.json(&json!({ "state": goal_state }))
            })
            .await;
        let body =
            json!({"kind": "train", "scene": scene, "goals": [goal_state], "config": config});
        let job = self.created("/jobs", |r| r.json(&body)).await;
        let done = wait_for_job(self, job["id"].as_str().unwrap()).await;
        assert_eq!(done["status"], "succeeded", "the checkpoint job: {done}");
        Provisioned {
            scene,
            goal: goal["id"].as_str().unwrap().to_owned(),
            checkpoint: done["output_checkpoint"].as_str().unwrap().to_owned(),
        }
    }

    /// POSTs to `path` with what `body` adds and expects 201 or 202; the reply.
    pub async fn created(
        &self,
        path: &str,
        body: impl FnOnce(reqwest::RequestBuilder) -> reqwest::RequestBuilder,
    ) -> Value {
        let response = body(self.request(reqwest::Method::POST, path))
            .send()
            .await
            .unwrap();
        let status = response.status();
        let reply: Value = response.json().await.unwrap();
        assert!(
            status == StatusCode::CREATED || status == StatusCode::ACCEPTED,
            "POST {path}: {status} {reply}"
        );
        reply
    }
}

/// The row of job `job` once it has ended; panics if it runs over two minutes.
pub async fn wait_for_job(server: &TestServer, job: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let row: Value = server
            .get(&format!("/jobs/{job}"))
            .await
            .json()
            .await
            .unwrap();
        if matches!(
            row["status"].as_str(),
            Some("succeeded" | "failed" | "cancelled")
        ) {
            return row;
        }
        assert!(Instant::now() < deadline, "job {job} is still {row}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}
