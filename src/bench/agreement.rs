//! How far two policies are apart on every (state, goal) pair of a scene: π in a reduced
//! precision against f32 (`hausr bench precision`, and `hausr bench act`'s served precision).

use serde::Serialize;

use crate::infer::{self, ModelFrames, Precision};
use crate::nets::HausrModel;

/// The served precision's π against f32's on every (state, goal) pair of the scene.
#[derive(Debug, Clone, Serialize)]
pub struct Agreement {
    pub pairs: usize,
    pub max_abs_difference: f64,
    pub mean_abs_difference: f64,
    /// Pairs whose most likely action is the same in both precisions.
    pub greedy_agreement: f64,
}

/// π for every state (`frames[s..s+4]`, wrapping, as the four frames) and every goal (the
/// goal frames, each embedded alone), goal-major: `goals × states × 4`.
pub fn policies(
    model: &HausrModel,
    precision: Precision,
    frames: &[Vec<u8>],
    goal_frames: &[Vec<u8>],
) -> anyhow::Result<Vec<f32>> {
    let resolution = model.resolution as u32;
    let n = frames.len();
    let _no_grad = tch::no_grad_guard();
    let goals =
        infer::embed_goals(model, precision, &goal_frames.concat()).map_err(anyhow::Error::msg)?;
    let features = goals.len() / goal_frames.len().max(1);
    let states: Vec<ModelFrames> = (0..n)
        .map(|s| {
            ModelFrames::prepare(
                &(0..4)
                    .flat_map(|k| frames[(s + k) % n].clone())
                    .collect::<Vec<u8>>(),
                resolution,
                precision,
            )
        })
        .collect();
    let mut out = Vec::with_capacity(goal_frames.len() * n * 4);
    for goal in 0..goal_frames.len() {
        for chunk in states.chunks(64) {
            let rows: Vec<&ModelFrames> = chunk.iter().collect();
            let goal_rows = goals[goal * features..(goal + 1) * features].repeat(rows.len());
            let (p, _) = infer::policy(model, &rows, &goal_rows).map_err(anyhow::Error::msg)?;
            out.extend(p);
        }
    }
    Ok(out)
}

/// How far two sets of π (as [`policies`] writes them) are apart.
pub fn agreement(exact: &[f32], other: &[f32]) -> Agreement {
    let differences: Vec<f64> = exact
        .iter()
        .zip(other)
        .map(|(a, b)| f64::from((a - b).abs()))
        .collect();
    let greedy = |p: &[f32]| (0..4).max_by(|&a, &b| p[a].total_cmp(&p[b])).unwrap_or(0);
    let same = exact
        .chunks_exact(4)
        .zip(other.chunks_exact(4))
        .filter(|(a, b)| greedy(a) == greedy(b))
        .count();
    let pairs = exact.len() / 4;
    Agreement {
        pairs,
        max_abs_difference: differences.iter().copied().fold(0.0, f64::max),
        mean_abs_difference: differences.iter().sum::<f64>() / differences.len().max(1) as f64,
        greedy_agreement: same as f64 / pairs.max(1) as f64,
    }
}
