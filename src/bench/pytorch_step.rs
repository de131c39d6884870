//! The training step of `hausr bench train` in PyTorch: `src/bench/python/train_step.py` run
//! with the job's sizes (needs the project's `.venv`).

use crate::domain::JobConfig;

/// Runs `src/bench/python/train_step.py` on `threads` threads with the job's sizes; its frames/s.
pub fn frames_per_second(config: &JobConfig, threads: usize, goals: usize) -> anyhow::Result<f64> {
    let (run, update, net) = (&config.run, &config.update, &config.net);
    let channels = net.channels.map(|c| c.to_string()).join(",");
    let output = std::process::Command::new(".venv/bin/python")
        .arg("src/bench/python/train_step.py")
        .args(["--resolution", &run.resolution.to_string()])
        .args(["--agents", &run.agents.to_string()])
        .args(["--t-max", &update.t_max.to_string()])
        .args(["--epochs", &update.epochs.to_string()])
        .args(["--minibatches", &update.minibatches.to_string()])
        .args(["--threads", &threads.to_string()])
        .args(["--goals", &goals.max(1).to_string()])
        .args(["--channels", &channels])
        .args(["--feature-dim", &net.feature_dim.to_string()])
        .args(["--fusion-dim", &net.fusion_dim.to_string()])
        .args(["--hidden-dim", &net.hidden_dim.to_string()])
        .args(["--updates", "8"])
        .output()
        .map_err(|e| {
            anyhow::anyhow!("running .venv/bin/python src/bench/python/train_step.py: {e}")
        })?;
    let text = String::from_utf8_lossy(&output.stdout);
    text.lines()
        .find_map(|line| line.strip_prefix("pytorch training step:"))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .ok_or_else(|| {
            anyhow::anyhow!(
                "src/bench/python/train_step.py printed no frames/s: {}",
                String::from_utf8_lossy(&output.stderr)
            )
        })
}
