//! A servable checkpoint over real HTTP: a scene uploaded, a goal registered and a `train` job
//! run on a server whose runner writes a fresh model at once (`hausr::jobs::FreshModelRunner`).

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use hausr::scene::Scene;
use serde_json::{json, Value};

/// What [`provision`] registered.
#[derive(Debug, Clone)]
pub struct Provisioned {
    pub scene: String,
    pub goal: String,
    pub checkpoint: String,
}

/// Uploads `scene`, registers `goal_state` as a goal and runs a `train` job with `config`
/// (the job config's overrides) on a server whose runner is a `FreshModelRunner`; waits for
/// the checkpoint.
pub async fn provision(
    http: &reqwest::Client,
    url: &str,
    scene: &Scene,
    goal_state: usize,
    config: Value,
) -> anyhow::Result<Provisioned> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("scene.zip");
    scene.save(&path)?;
    let zip = std::fs::read(&path)?;
    let uploaded: Value =
        ok_json(http.post(format!("{url}/scenes")).body(zip).send().await?).await?;
    let scene_id = uploaded["id"]
        .as_str()
        .context("the upload answered no id")?
        .to_string();
    let goal: Value = ok_json(
        http.post(format!("{url}/scenes/{scene_id}/goals"))
            .json(&json!({ "state": goal_state }))
            .send()
            .await?,
    )
    .await?;
    let goal_id = goal["id"]
        .as_str()
        .context("the goal answered no id")?
        .to_string();
    let job: Value = ok_json(
        http.post(format!("{url}/jobs"))
            .json(&json!({"kind": "train", "scene": scene_id, "goals": [goal_state], "config": config}))
            .send()
            .await?,
    )
    .await?;
    let job_id = job["id"]
        .as_str()
        .context("the job answered no id")?
        .to_string();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let job: Value = ok_json(http.get(format!("{url}/jobs/{job_id}")).send().await?).await?;
        match job["status"].as_str() {
            Some("succeeded") => {
                let checkpoint = job["output_checkpoint"]
                    .as_str()
                    .context("no output checkpoint")?
                    .to_string();
                return Ok(Provisioned {
                    scene: scene_id,
                    goal: goal_id,
                    checkpoint,
                });
            }
            Some("failed" | "cancelled") => bail!(
                "the checkpoint job ended {}: {}",
                job["status"],
                job["error"]
            ),
            _ if Instant::now() > deadline => {
                bail!("the checkpoint job did not finish within 2 minutes")
            }
            _ => tokio::time::sleep(Duration::from_millis(20)).await,
        }
    }
}

async fn ok_json(response: reqwest::Response) -> anyhow::Result<Value> {
    let status = response.status();
    let body: Value = response.json().await?;
    if !status.is_success() {
        bail!("{status}: {}", body["detail"]);
    }
    Ok(body)
}
