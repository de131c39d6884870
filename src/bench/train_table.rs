//! `hausr bench train`'s report: per core count, the training's frames/s beside the compute
//! bound, the exchange-free ceiling and (with `--pytorch`) the same step in PyTorch, then a
//! table of them and one of where a learner's time per update goes ([`train_speed`] measures).

use std::sync::Arc;

use super::job_flags::JobFlags;
use super::{learn, pytorch_step, train_speed};
use crate::domain::JobKind;
use crate::scene::Scene;

/// What `hausr bench train` was asked.
pub struct TrainRun {
    pub scene: Arc<Scene>,
    /// Updates to time (after one untimed warm-up update).
    pub updates: u64,
    /// Core counts to measure (empty: `--set threads=N`'s N, or 1 and every core).
    pub cores: Vec<usize>,
    /// Whether `--set threads=N` was given.
    pub threads_set: bool,
    /// Also time the same step in PyTorch.
    pub pytorch: bool,
}

/// Runs `hausr bench train` and prints its lines and tables.
pub fn run(args: &TrainRun, flags: &JobFlags) -> anyhow::Result<()> {
    let scene = &args.scene;
    let goals = if flags.goals.is_empty() {
        learn::spread_goals(scene, 5, &[])
    } else {
        flags.goals.to_vec()
    };
    let config = flags.config(JobKind::Train)?;
    let mut cores = args.cores.clone();
    if cores.is_empty() {
        cores = match config.run.threads {
            Some(threads) if args.threads_set => vec![threads],
            _ => vec![1, crate::device::available_cores()],
        };
        cores.dedup();
    }
    let (update, run) = (&config.update, &config.run);
    println!(
        "config: resolution {}, {} agents, t_max {}, epochs {} × {} minibatches, net {:?}",
        run.resolution, run.agents, update.t_max, update.epochs, update.minibatches, config.net
    );
    let mut rows = Vec::new();
    let mut phase_rows = Vec::new();
    for &n in &cores {
        let mut config = config.clone();
        config.run.threads = Some(n);
        let speed = train_speed::measure(scene, &goals, &config, args.updates)?;
        let bound = speed.frames_per_second_bound(update.epochs);
        println!("--- {} core(s), {} learner(s)", n, speed.cores);
        println!(
            "actor-critic forward+backward  {:>9.0} samples/s ({} one-thread loops at a learner's minibatch)",
            speed.bound_samples_per_second, speed.cores
        );
        println!(
            "actor-critic forward (acting)  {:>9.0} samples/s (a learner's agents)",
            speed.acting_samples_per_second
        );
        println!("compute bound for training     {bound:>9.0} frames/s");
        println!(
            "hausr training                 {:>9.0} frames/s  ({:.0} % of the bound) on {n} core(s)",
            speed.training_frames_per_second,
            100.0 * speed.training_frames_per_second / bound
        );
        println!(
            "goals per update               {:>9} per learner (trained and auxiliary; the bound embeds as many per minibatch)",
            speed.goals_per_update
        );
        if let Some(ceiling) = speed.ceiling_frames_per_second {
            println!(
                "ceiling, exchange free          {ceiling:>9.0} frames/s  ({n} × the slowest of {n} one-core jobs of {} agents at once)",
                run.agents.div_ceil(speed.cores)
            );
        }
        let pytorch = if args.pytorch {
            let frames = pytorch_step::frames_per_second(&config, n, speed.goals_per_update)?;
            println!("pytorch training step          {frames:>9.0} frames/s on {n} thread(s)");
            Some(frames)
        } else {
            None
        };
        phase_rows.push((n, speed.phases.clone()));
        let ceiling = speed.ceiling_frames_per_second;
        rows.push((n, speed.training_frames_per_second, ceiling, bound, pytorch));
    }
    let one = rows.iter().find(|row| row.0 == 1).map(|row| row.1);
    println!("\n| cores | hausr frames/s | × 1 core | ceiling × 1 core | bound frames/s | share of bound | PyTorch frames/s | × PyTorch |");
    println!("|---|---|---|---|---|---|---|---|");
    for (n, frames, ceiling, bound, pytorch) in rows {
        let cell = |v: Option<f64>, digits: usize| {
            v.map_or("–".to_string(), |v| format!("{v:.digits$}"))
        };
        let per_one_core = |v: Option<f64>| cell(v.zip(one).map(|(v, one)| v / one), 2);
        println!(
            "| {n} | {frames:.0} | {} | {} | {bound:.0} | {:.0} % | {} | {} |",
            per_one_core(Some(frames)),
            per_one_core(ceiling),
            100.0 * frames / bound,
            cell(pytorch, 0),
            cell(pytorch.map(|p| frames / p), 2),
        );
    }
    print_phases(&phase_rows);
    Ok(())
}

/// Where a learner's time per update goes, per core count: what does not shrink with more
/// cores is what keeps them from scaling.
fn print_phases(rows: &[(usize, Vec<(String, f64)>)]) {
    let Some((_, first)) = rows.first() else {
        return;
    };
    let names: Vec<&str> = first
        .iter()
        .map(|(k, _)| k.trim_start_matches("ms_"))
        .collect();
    println!("\nms per update, each learner (the learners' mean):");
    println!("| cores | {} | total |", names.join(" | "));
    println!("|---|{}---|", "---|".repeat(names.len()));
    for (n, phases) in rows {
        let cells: Vec<String> = phases.iter().map(|(_, ms)| format!("{ms:.0}")).collect();
        let total: f64 = phases.iter().map(|(_, ms)| ms).sum();
        println!("| {n} | {} | {total:.0} |", cells.join(" | "));
    }
}
