//! Every integration test that can share a process, in one binary: one link against libtorch
//! instead of one per file, and tests of every area running side by side on the test threads.
//! Each module is one area (the file of the same name). Tests run in parallel, so each starts
//! its own server on port 0 (or spawns `hausr` on port 0) with a fresh temporary data dir, and
//! none sets process-wide state (environment variables, libtorch's generator or kernels).
//!
//! Kept apart, in binaries of their own: `tests/golden.rs`, which pins libtorch's kernels
//! through environment variables before libtorch's first call in its process, and
//! `tests/training/`, whose seeded runs need libtorch's process-wide generator to themselves.
//!
//! One area: `cargo test --release --test integration api::`. `tests/cluster.sh` runs
//! `store::` and `cluster::` against its real servers; `make readme` runs the README session
//! (`readme::`, ignored otherwise). A new area is a file here and a `mod` line below.

#[path = "../common/mod.rs"]
mod common;

mod act;
mod api;
mod bench_train;
mod capture;
mod capture_api;
mod capture_walk;
mod cluster;
mod crash;
mod env;
mod idempotency;
mod readme;
mod render;
mod rooms;
mod scene_formats;
mod store;
mod tensorboard;
mod web;
