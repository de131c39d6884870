//! Every benchmark lives in this folder. They print their figures rather than assert them:
//! speed targets live here, not in timed tests. The `hausr bench …` subcommands' flags are
//! parsed in `cli/bench.rs`, `cli/bench_capture.rs` and `cli/bench_precision.rs`, which hand them
//! here: each bench's run from its flags to its printed table is here too (`learn_run.rs`,
//! `train_table.rs`, `transfer_run.rs` with `transfer_rooms.rs`, `capture_run.rs`, and the `run`
//! of the others), with what the command line sets for their jobs (`job_flags.rs`) and their
//! tables printed and written as JSON (`report.rs`).
//!
//! | Benchmark | What it measures | Compared with |
//! |---|---|---|
//! | `hausr bench learn` ([`learn`]) | success and SPL on trained and unseen goals at marks in CPU-minutes | the λ = 0 baseline and a random walk on the same starts; SB3's PPO on the same budget with `python/sb3_ppo.py` |
//! | `hausr bench train` ([`train_speed`]) | training frames/s on 1 and N cores | the compute bound of the same networks, the exchange-free ceiling of N one-core jobs, and (`--pytorch`) the same step in PyTorch, `python/train_step.py` |
//! | `hausr bench act` ([`act`]) | `/act` latency and requests/s at 1, 8 and 64 clients over real HTTP, decoding costs | the raw batched forward of the same model in the same run |
//! | `hausr bench act-planner` ([`act_planner`]) | `/act` latency and requests/s of a planner checkpoint, clients walking episodes over real HTTP | the planner's step in the same process, same run |
//! | `hausr bench precision` ([`precision`]) | a checkpoint's π in bf16 on every (state, goal) pair of a scene, its trained goals apart | the same checkpoint in f32 |
//! | `hausr bench transfer` ([`transfer`]) | a new room after K trained ones: zero-shot, fine-tuned, old rooms before and after | training the new room from scratch, and a random walk |
//! | `hausr bench capture` ([`capture`]) | a room captured with a simulated phone, built, learned and walked on its exact grid | the same runs trained on the exact grid itself |
//! | `cargo bench --bench env` (`env_steps.rs`, Criterion) | environment steps/s on one thread, with and without writing observations | its target, 5 M steps/s for step + stack |
//!
//! `env_steps.rs` is a Cargo bench target of its own (see `Cargo.toml`), not a module of the
//! library; the Python scripts run with the project's venv (`.venv/bin/python`).

pub mod act;
pub mod act_encoder;
pub mod act_planner;
pub mod agreement;
pub mod capture;
pub mod capture_run;
pub mod job_flags;
pub mod learn;
pub mod learn_run;
mod over_http;
pub mod planner;
pub mod precision;
pub mod pytorch_step;
pub mod report;
pub mod train_speed;
pub mod train_table;
pub mod transfer;
pub mod transfer_rooms;
pub mod transfer_run;
