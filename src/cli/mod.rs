//! The `hausr` command line: scene tools, the learning jobs, benchmarks, the server and a robot.
//! Each subcommand is a thin shell over the library.

mod bench;
mod bench_capture;
mod bench_precision;
mod capture;
mod learn;
mod robot;
mod scene;
mod serve;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "hausr",
    version,
    about = "Target-driven visual navigation with HAUSR: train agents, serve them to robots"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
// Parsed once per run: boxing the large benchmark arguments would buy nothing.
#[allow(clippy::large_enum_variant)]
enum Command {
    /// Inspect, convert and generate scenes.
    #[command(subcommand)]
    Scene(scene::SceneCommand),
    /// Algorithm 1: pretrain the state representation and reward networks.
    Pretrain(learn::LearnArgs),
    /// Algorithm 2 (Async-USR): train the actor-critic with the hybrid advantage.
    Train(learn::LearnArgs),
    /// The same trainer with λ = 0 and no ψ: the siamese A3C of Zhu et al.
    Baseline(learn::LearnArgs),
    /// Continue a trained checkpoint on new goals.
    Finetune(learn::LearnArgs),
    /// Evaluate a checkpoint per goal, beside a random policy.
    Evaluate(learn::LearnArgs),
    /// Write a planner checkpoint: no network, it localises against the scene's views and
    /// follows the shortest path (in seconds).
    Planner(learn::LearnArgs),
    /// Run the service: REST API, job workers, `/act` for robots and the web page.
    Serve(serve::ServeArgs),
    /// Run jobs only, from the queue of a shared PostgreSQL database (`--database-url`).
    Worker(serve::WorkerArgs),
    /// Benchmarks that print their figures.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Play a robot: walk a scene asking a server's /act for every step.
    Robot(robot::RobotArgs),
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Scene(command) => scene::run(command),
        Command::Pretrain(args) => learn::run(hausr_kind("pretrain"), args),
        Command::Train(args) => learn::run(hausr_kind("train"), args),
        Command::Baseline(args) => learn::run(hausr_kind("baseline"), args),
        Command::Finetune(args) => learn::run(hausr_kind("finetune"), args),
        Command::Evaluate(args) => learn::run(hausr_kind("evaluate"), args),
        Command::Planner(args) => learn::run(hausr_kind("planner"), args),
        Command::Bench(command) => bench::run(command),
        Command::Serve(args) => serve::run(args),
        Command::Worker(args) => serve::run_worker(args),
        Command::Robot(args) => robot::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}

fn hausr_kind(name: &str) -> crate::domain::JobKind {
    crate::domain::JobKind::parse(name).expect("known job kind")
}

#[cfg(test)]
mod tests {
    use clap::{CommandFactory, Parser};

    /// clap checks a command's definition (duplicate flags, conflicting names) only in debug
    /// builds when it parses; this checks the whole CLI in any build the tests run in.
    #[test]
    fn the_whole_cli_is_well_formed() {
        super::Cli::command().debug_assert();
    }

    /// A job's resolved config, as `GET /jobs/{id}/config` serves it (the job row's `config`),
    /// read back by `--config FILE` gives the same settings; flags still override it.
    #[test]
    fn a_resolved_config_file_repeats_the_run() {
        use crate::domain::{JobConfig, JobKind, Preset};
        let mut resolved = Preset::Quick.config(JobKind::Train);
        resolved.run.seed = 7;
        resolved.update.entropy_beta = 0.02;
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("config.json");
        std::fs::write(&file, serde_json::to_vec_pretty(&resolved).unwrap()).unwrap();
        let parse = |extra: &[&str]| {
            let mut argv = vec!["hausr", "train", "--config", file.to_str().unwrap()];
            argv.extend_from_slice(extra);
            match super::Cli::try_parse_from(argv).unwrap().command {
                super::Command::Train(args) => args.job_config(JobKind::Train, None).unwrap(),
                _ => unreachable!("parsed as train"),
            }
        };
        let read: JobConfig = parse(&[]);
        assert_eq!(read, resolved);
        assert_eq!(parse(&["--seed", "8"]).run.seed, 8);
    }
}
