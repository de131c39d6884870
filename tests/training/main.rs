//! The tests that train seeded runs and check what came of them: what the learning core learns
//! (`learning`), that a seed reproduces a run (`reproducible`), that a frozen tower stays put
//! (`frozen_tower`), and the networks' own losses and reloads (`nets`).
//!
//! In a binary of their own, one test at a time: libtorch's random generator is process-wide,
//! and each of these seeds it (`tch::manual_seed`) and then draws from it; another test drawing
//! meanwhile would change what a seeded run draws. Every test here holds [`one_at_a_time`] for
//! its whole body. Two trainings at once would also put four OpenMP threads on two cores, where
//! their spinning barriers slow both several-fold. `make test` runs this binary beside the
//! other suites (tests/suites.sh), so the second core is not idle.

#[path = "../common/mod.rs"]
mod common;

mod frozen_tower;
mod learning;
mod nets;
mod reproducible;

/// Holds the binary's one training slot; a test that panicked leaves it to the next.
pub fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static TRAINING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TRAINING
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}
