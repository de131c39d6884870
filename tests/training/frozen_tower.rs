//! `freeze_siamese` keeps the actor-critic's siamese tower where it started while the rest of
//! the network learns. Under [`one_at_a_time`]: two runs from one seed must start from the
//! same weights, and libtorch's generator is process-wide.

use crate::{common, one_at_a_time};

use hausr::domain::{JobConfig, Method};
use hausr::train::{self, NoProgress};

#[test]
fn a_frozen_siamese_tower_keeps_its_weights_while_the_heads_learn() {
    let _serial = one_at_a_time();
    let scene = common::tiny_scene();
    let dir = tempfile::tempdir().unwrap();
    let config = |steps| JobConfig {
        aids: hausr::domain::AidsConfig {
            freeze_siamese: true,
            ..common::tiny_training(steps).aids.clone()
        },
        ..common::tiny_training(steps)
    };
    for (name, steps) in [("short", 640), ("long", 1_920)] {
        train::train(
            &scene,
            &[3, 10],
            Method::Hausr,
            &config(steps),
            None,
            &dir.path().join(name),
            &mut NoProgress,
        )
        .unwrap();
    }
    let weights = |name: &str| {
        tch::Tensor::read_safetensors(dir.path().join(name).join("weights.safetensors")).unwrap()
    };
    let (short, long) = (weights("short"), weights("long"));
    let find = |w: &[(String, tch::Tensor)], n: &str| {
        w.iter()
            .find(|(k, _)| k == n)
            .unwrap_or_else(|| panic!("{n} in the checkpoint"))
            .1
            .shallow_clone()
    };
    for frozen in ["ac.siamese.conv1.weight", "ac.siamese.fc.weight"] {
        assert!(
            find(&short, frozen).equal(&find(&long, frozen)),
            "{frozen} moved"
        );
    }
    assert!(
        !find(&short, "ac.policy.weight").equal(&find(&long, "ac.policy.weight")),
        "the policy head should have gone on learning"
    );
}
