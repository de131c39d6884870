//! A seed makes a CPU training run reproducible, on one core and on several. Under
//! [`one_at_a_time`]: libtorch's generator is process-wide, so tests training in parallel
//! threads would share it.

use crate::{common, one_at_a_time};

use std::path::Path;

use hausr::domain::Method;
use hausr::train::{self, NoProgress};

/// Trains the tiny scene for a few updates on `threads` cores into `out`; the policy weights.
fn train_policy(out: &Path, threads: usize) -> (Option<f64>, tch::Tensor) {
    let scene = common::tiny_scene();
    let mut config = common::tiny_training(1_280);
    config.run.threads = Some(threads);
    let meta = train::train(
        &scene,
        &[3, 10],
        Method::Hausr,
        &config,
        None,
        out,
        &mut NoProgress,
    )
    .unwrap();
    let weights = tch::Tensor::read_safetensors(out.join("weights.safetensors")).unwrap();
    let policy = weights
        .into_iter()
        .find(|(name, _)| name == "ac.policy.weight")
        .unwrap()
        .1;
    (meta.metrics.get("value_loss").copied(), policy)
}

/// One test, under [`one_at_a_time`], so that no other training thread draws from libtorch's
/// generator meanwhile.
#[test]
fn training_is_reproducible_with_a_seed_on_one_core_and_on_two() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    for threads in [1, 2] {
        let (loss_a, a) = train_policy(&dir.path().join(format!("{threads}a")), threads);
        let (loss_b, b) = train_policy(&dir.path().join(format!("{threads}b")), threads);
        assert_eq!(loss_a, loss_b, "{threads} core(s)");
        assert!(a.equal(&b), "{threads} core(s)");
    }
    // Two learners are not one: their agents draw other episodes (documented, not hidden).
    let (_, one) = train_policy(&dir.path().join("1a"), 1);
    let (_, two) = train_policy(&dir.path().join("2a"), 2);
    assert!(!one.equal(&two));
}
