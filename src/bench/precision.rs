//! `hausr bench precision`: how far a checkpoint's policy in a reduced precision (bf16) is
//! from its f32 policy, on every (state, goal) pair of a scene. `hausr bench act` reports the
//! same on its fresh, near-uniform model; this one reads any checkpoint, trained ones above
//! all, whose π is sharp and so moves more under rounding.

use serde::Serialize;

use super::agreement::{agreement, policies, Agreement};
use crate::domain::DeviceChoice;
use crate::env::preprocess_view;
use crate::infer::Precision;
use crate::scene::Scene;
use crate::train::checkpoint::Checkpoint;

#[derive(Debug, Clone, Serialize)]
pub struct PrecisionReport {
    pub precision: String,
    pub states: usize,
    /// Over every goal state of the scene.
    pub all_goals: Agreement,
    /// Over the goals the checkpoint was trained on (those present in the scene).
    pub trained_goals: Agreement,
    /// The f32 policy's mean largest action probability on the trained goals: 0.25 is uniform,
    /// 1 is certain, so it says how sharp the policy compared is.
    pub trained_goals_mean_max_probability: f64,
}

impl PrecisionReport {
    pub fn table(&self) -> String {
        let row = |name: &str, a: &Agreement| {
            format!(
                "{name:<15} {:>7}  {:>10.2e}  {:>10.2e}  {:>8.1} %\n",
                a.pairs,
                a.max_abs_difference,
                a.mean_abs_difference,
                100.0 * a.greedy_agreement
            )
        };
        let mut out = format!(
            "{} against f32 over the scene's {} states (four frames each), per goal set:\ngoals             pairs  max |Δπ|    mean |Δπ|   same greedy action\n",
            self.precision, self.states
        );
        out += &row("all", &self.all_goals);
        out += &row("trained", &self.trained_goals);
        out += &format!(
            "f32 policy's mean largest probability on the trained goals: {:.3} (uniform: 0.250)\n",
            self.trained_goals_mean_max_probability
        );
        out
    }
}

/// `hausr bench precision`: the checkpoint in `checkpoint` read in bf16 against f32 on the
/// scene file `scene`, its table printed and its report written as JSON to `json`.
pub fn print_run(
    checkpoint: &std::path::Path,
    scene: &std::path::Path,
    device: DeviceChoice,
    json: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let scene = Scene::load(scene)?;
    let report = run(checkpoint, &scene, Precision::Bf16, device.resolve()?)?;
    super::report::print(&report.table(), &report, json)
}

/// π of the checkpoint at `dir` in f32 and in `precision` on every (state, goal) pair of
/// `scene`, with the checkpoint's trained goals apart.
pub fn run(
    dir: &std::path::Path,
    scene: &Scene,
    precision: Precision,
    device: tch::Device,
) -> anyhow::Result<PrecisionReport> {
    let checkpoint = Checkpoint::open(dir)?;
    let resolution = checkpoint.meta.resolution;
    let views: Vec<Vec<u8>> = (0..scene.len())
        .map(|s| preprocess_view(scene.view(s), resolution))
        .collect();
    let exact = policies(
        &checkpoint.load_model(device, Precision::F32.kind())?,
        Precision::F32,
        &views,
        &views,
    )?;
    let reduced = policies(
        &checkpoint.load_model(device, precision.kind())?,
        precision,
        &views,
        &views,
    )?;
    let per_goal = scene.len() * 4;
    let trained: Vec<usize> = checkpoint
        .meta
        .goals
        .iter()
        .copied()
        .filter(|&g| g < scene.len())
        .collect();
    anyhow::ensure!(
        !trained.is_empty(),
        "none of the checkpoint's goals {:?} is a state of this scene ({} states)",
        checkpoint.meta.goals,
        scene.len()
    );
    let pick = |pi: &[f32]| -> Vec<f32> {
        trained
            .iter()
            .flat_map(|&g| pi[g * per_goal..(g + 1) * per_goal].to_vec())
            .collect()
    };
    let (exact_trained, reduced_trained) = (pick(&exact), pick(&reduced));
    let max_probability = exact_trained
        .chunks_exact(4)
        .map(|p| f64::from(p.iter().copied().fold(0.0, f32::max)))
        .sum::<f64>()
        / (exact_trained.len() / 4).max(1) as f64;
    Ok(PrecisionReport {
        precision: precision.name().to_string(),
        states: scene.len(),
        all_goals: agreement(&exact, &reduced),
        trained_goals: agreement(&exact_trained, &reduced_trained),
        trained_goals_mean_max_probability: max_probability,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::{JobKind, Preset};
    use crate::scene::render::{self, RenderOptions};
    use crate::train::checkpoint;

    fn tiny_scene() -> Scene {
        let options = RenderOptions {
            width: 64,
            height: 48,
            ..RenderOptions::default()
        };
        render::generate("tiny", &options).unwrap()
    }

    fn tiny_checkpoint(goals: &[usize]) -> (tempfile::TempDir, Scene) {
        let scene = tiny_scene();
        let dir = tempfile::tempdir().unwrap();
        let config = Preset::Quick.config(JobKind::Train);
        checkpoint::write_fresh(dir.path(), JobKind::Train, &config, &scene, goals, |_| {
            Ok(())
        })
        .unwrap();
        (dir, scene)
    }

    #[test]
    fn f32_against_itself_agrees_exactly_and_counts_every_pair() {
        let (dir, scene) = tiny_checkpoint(&[0, 5]);
        let report = run(dir.path(), &scene, Precision::F32, tch::Device::Cpu).unwrap();
        let n = scene.len();
        assert_eq!(report.all_goals.pairs, n * n);
        assert_eq!(report.trained_goals.pairs, 2 * n);
        assert_eq!(report.all_goals.max_abs_difference, 0.0);
        assert_eq!(report.trained_goals.greedy_agreement, 1.0);
        assert!((0.25..=1.0).contains(&report.trained_goals_mean_max_probability));
    }

    #[test]
    fn bf16_moves_pi_a_little() {
        let (dir, scene) = tiny_checkpoint(&[3]);
        let report = run(dir.path(), &scene, Precision::Bf16, tch::Device::Cpu).unwrap();
        let a = &report.all_goals;
        assert!(a.max_abs_difference > 0.0, "bf16 rounded nothing: {a:?}");
        assert!(a.mean_abs_difference < 0.02, "{a:?}");
    }

    #[test]
    fn goals_outside_the_scene_are_refused() {
        let (dir, _) = tiny_checkpoint(&[1]);
        let other = tiny_scene();
        let mut meta_path = dir.path().to_path_buf();
        meta_path.push("meta.json");
        let text = std::fs::read_to_string(&meta_path).unwrap();
        let mut meta: serde_json::Value = serde_json::from_str(&text).unwrap();
        meta["goals"] = serde_json::json!([other.len() + 7]);
        std::fs::write(&meta_path, meta.to_string()).unwrap();
        let err = run(dir.path(), &other, Precision::F32, tch::Device::Cpu).unwrap_err();
        assert!(
            err.to_string().contains("is a state of this scene"),
            "{err}"
        );
    }
}
