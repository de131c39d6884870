//! What the HTTP benchmarks ask a server before they measure it: a scene uploaded and a job
//! run to its checkpoint, through the routes a user calls.

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use serde_json::Value;

use crate::scene::Scene;

/// A response's JSON body, or its problem's detail as the error.
pub(crate) async fn ok_json(response: reqwest::Response) -> anyhow::Result<Value> {
    let status = response.status();
    let body: Value = response.json().await?;
    if !status.is_success() {
        bail!("{status}: {}", body["detail"]);
    }
    Ok(body)
}

/// Uploads `scene` as a zip (`POST /scenes`); the new scene's id.
pub(crate) async fn upload_scene(
    http: &reqwest::Client,
    url: &str,
    scene: &Scene,
) -> anyhow::Result<String> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("scene.zip");
    scene.save(&path)?;
    let uploaded = ok_json(
        http.post(format!("{url}/scenes"))
            .body(std::fs::read(&path)?)
            .send()
            .await?,
    )
    .await?;
    Ok(uploaded["id"]
        .as_str()
        .context("the upload answered no id")?
        .to_owned())
}

/// Submits the job `request` (`POST /jobs`) and waits up to two minutes for it to succeed;
/// its output checkpoint's id.
pub(crate) async fn run_job(
    http: &reqwest::Client,
    url: &str,
    request: &Value,
) -> anyhow::Result<String> {
    let job = ok_json(
        http.post(format!("{url}/jobs"))
            .json(request)
            .send()
            .await?,
    )
    .await?;
    let job_id = job["id"].as_str().context("the job answered no id")?;
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let row = ok_json(http.get(format!("{url}/jobs/{job_id}")).send().await?).await?;
        match row["status"].as_str() {
            Some("succeeded") => {
                return Ok(row["output_checkpoint"]
                    .as_str()
                    .context("the job succeeded with no output checkpoint")?
                    .to_owned())
            }
            Some("failed" | "cancelled") => {
                bail!(
                    "the {} job ended {}: {}",
                    row["kind"],
                    row["status"],
                    row["error"]
                )
            }
            _ if Instant::now() > deadline => {
                bail!("the {} job did not finish within 2 minutes", row["kind"])
            }
            _ => tokio::time::sleep(Duration::from_millis(20)).await,
        }
    }
}
