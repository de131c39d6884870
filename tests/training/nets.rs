//! Shapes of every head, losses that decrease on a fixed batch, and checkpoints that reload to
//! identical outputs — on tiny versions of the paper's networks. Under [`one_at_a_time`]: the
//! tests seed libtorch's process-wide generator.

use crate::{common, one_at_a_time};

use hausr::domain::NetConfig;
use hausr::nets::{HausrModel, RewardNet};
use tch::nn::OptimizerConfig;
use tch::{Device, Kind, Tensor};

const RESOLUTION: u32 = 36;

fn tiny() -> NetConfig {
    common::tiny_net()
}

fn batch(n: i64) -> Tensor {
    Tensor::rand(
        [n, 4, RESOLUTION as i64, RESOLUTION as i64],
        (Kind::Float, Device::Cpu),
    )
}

#[test]
fn every_head_has_the_paper_shape() {
    let _serial = one_at_a_time();
    tch::manual_seed(0);
    let model = HausrModel::new(&tiny(), RESOLUTION, Device::Cpu);
    let states = batch(5);
    let goals = batch(5);
    let out = model.ac.forward(&states, &goals);
    assert_eq!(out.logits.size(), [5, 4]);
    assert_eq!(out.value.size(), [5]);
    assert_eq!(out.psi.size(), [5, 32]);
    let phi = model.repr.phi(&states);
    assert_eq!(phi.size(), [5, 32]);
    let norms = phi.norm_scalaropt_dim(2.0, [-1], false);
    assert!(
        (norms - 1.0).abs().max().double_value(&[]) < 1e-4,
        "φ is unit length"
    );
    assert_eq!(model.repr.reconstruct(&states).size(), [5, 4, 36, 36]);
    let omega = model.reward.omega(&goals.narrow(1, 0, 1));
    assert_eq!(omega.size(), [5, 32]);
    assert_eq!(RewardNet::predict(&phi, &omega).size(), [5]);
}

#[test]
fn paper_sized_networks_build_at_110_pixels() {
    let _serial = one_at_a_time();
    let model = HausrModel::new(&NetConfig::default(), 110, Device::Cpu);
    let out = tch::no_grad(|| {
        model.ac.forward(
            &Tensor::rand([2, 4, 110, 110], (Kind::Float, Device::Cpu)),
            &Tensor::rand([2, 4, 110, 110], (Kind::Float, Device::Cpu)),
        )
    });
    assert_eq!(out.psi.size(), [2, 512]);
    assert_eq!(
        model
            .repr
            .reconstruct(&Tensor::rand([1, 4, 110, 110], (Kind::Float, Device::Cpu)))
            .size(),
        [1, 4, 110, 110]
    );
    // The checkpoint schema: stable top-level groups.
    let names: Vec<String> = model.vs.variables().into_keys().collect();
    for prefix in [
        "repr.encoder.conv1.weight",
        "repr.decoder.fc.weight",
        "repr.forward_decoder.deconv3.weight",
        "repr.inverse_out.weight",
        "reward.tower.fc.weight",
        "ac.siamese.conv1.weight",
        "ac.fusion.weight",
        "ac.scene.weight",
        "ac.policy.weight",
        "ac.value.weight",
        "ac.psi.weight",
    ] {
        assert!(names.iter().any(|n| n == prefix), "missing {prefix}");
    }
}

#[test]
fn representation_and_reward_losses_decrease_on_a_fixed_batch() {
    let _serial = one_at_a_time();
    tch::manual_seed(1);
    let model = HausrModel::new(&tiny(), RESOLUTION, Device::Cpu);
    // Structured frames (a brightness per frame), which an autoencoder can learn; uniform
    // noise cannot be compressed below its variance.
    let structured = || {
        Tensor::rand([16, 4, 1, 1], (Kind::Float, Device::Cpu))
            .expand([16, 4, 36, 36], false)
            .contiguous()
    };
    let states = structured();
    let next_states = structured();
    let actions = Tensor::from_slice(&[0i64, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3, 0, 1, 2, 3]);
    let goals = batch(16).narrow(1, 0, 1);
    let rewards = Tensor::from_slice(&[
        1.0f32, -0.01, -0.01, -0.01, 1.0, -0.01, -0.01, -0.01, 1.0, -0.01, -0.01, -0.01, 1.0,
        -0.01, -0.01, -0.01,
    ]);
    let mut opt = tch::nn::Adam::default().build(&model.vs, 1e-3).unwrap();
    let measure = || {
        let l = model.repr.losses(&states, &actions, &next_states);
        let phi = model.repr.phi(&next_states).detach();
        let r = (&rewards - RewardNet::predict(&phi, &model.reward.omega(&goals)))
            .square()
            .mean(Kind::Float);
        (l.autoencoder, l.forward, l.inverse, r)
    };
    let before: Vec<f64> = {
        let m = measure();
        vec![
            m.0.double_value(&[]),
            m.1.double_value(&[]),
            m.2.double_value(&[]),
            m.3.double_value(&[]),
        ]
    };
    for _ in 0..60 {
        let (a, f, i, r) = measure();
        opt.backward_step(&(a + f + i + r));
    }
    let m = measure();
    let after = [
        m.0.double_value(&[]),
        m.1.double_value(&[]),
        m.2.double_value(&[]),
        m.3.double_value(&[]),
    ];
    for (name, (b, a)) in ["autoencoder", "forward", "inverse", "reward"]
        .iter()
        .zip(before.iter().zip(after))
    {
        assert!(a < b * 0.9, "{name} loss went from {b} to {a}");
    }
}

#[test]
fn actor_critic_losses_decrease_on_a_fixed_batch() {
    let _serial = one_at_a_time();
    tch::manual_seed(2);
    let model = HausrModel::new(&tiny(), RESOLUTION, Device::Cpu);
    let states = batch(16);
    let goals = batch(16);
    let returns = Tensor::rand([16], (Kind::Float, Device::Cpu));
    let psi_target = Tensor::rand([16, 32], (Kind::Float, Device::Cpu));
    let actions = Tensor::from_slice(&[1i64; 16]);
    let mut opt = tch::nn::Adam::default().build(&model.vs, 1e-3).unwrap();
    let measure = || {
        let out = model.ac.forward(&states, &goals);
        let value = (&out.value - &returns).square().mean(Kind::Float);
        let psi = (&out.psi - &psi_target).square().mean(Kind::Float);
        // A positive advantage for action 1 everywhere: its probability must rise.
        let policy = -out
            .logits
            .log_softmax(-1, Kind::Float)
            .gather(1, &actions.unsqueeze(-1), false)
            .mean(Kind::Float);
        (value, psi, policy)
    };
    let (v0, p0, pi0) = measure();
    let before = [
        v0.double_value(&[]),
        p0.double_value(&[]),
        pi0.double_value(&[]),
    ];
    for _ in 0..60 {
        let (v, p, pi) = measure();
        opt.backward_step(&(v + p + pi));
    }
    let (v1, p1, pi1) = measure();
    let after = [
        v1.double_value(&[]),
        p1.double_value(&[]),
        pi1.double_value(&[]),
    ];
    for (name, (b, a)) in ["value", "psi", "policy"]
        .iter()
        .zip(before.iter().zip(after))
    {
        assert!(a < b * 0.9, "{name} loss went from {b} to {a}");
    }
}

#[test]
fn weights_saved_and_loaded_give_identical_outputs() {
    let _serial = one_at_a_time();
    tch::manual_seed(3);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("weights.safetensors");
    let model = HausrModel::new(&tiny(), RESOLUTION, Device::Cpu);
    model.save(&path).unwrap();
    tch::manual_seed(4);
    let mut other = HausrModel::new(&tiny(), RESOLUTION, Device::Cpu);
    let states = batch(3);
    let goals = batch(3);
    let a = tch::no_grad(|| model.ac.forward(&states, &goals));
    let b_before = tch::no_grad(|| other.ac.forward(&states, &goals));
    assert!(
        !a.logits.allclose(&b_before.logits, 1e-5, 1e-5, false),
        "differently seeded models differ"
    );
    other.load(&path).unwrap();
    let b = tch::no_grad(|| other.ac.forward(&states, &goals));
    assert!(a.logits.equal(&b.logits) && a.value.equal(&b.value) && a.psi.equal(&b.psi));
    assert!(model.repr.phi(&states).equal(&other.repr.phi(&states)));
}

#[test]
fn each_sample_goes_through_the_branch_its_route_names() {
    let _serial = one_at_a_time();
    tch::manual_seed(0);
    let rooms = ["kitchen".to_string(), "study".to_string()];
    let model = HausrModel::with_rooms(&tiny(), RESOLUTION, Device::Cpu, &rooms);
    assert_eq!(model.ac.room_count(), 2);
    let names: Vec<String> = model.vs.variables().into_keys().collect();
    for name in [
        "ac.scene.weight",
        "ac.rooms.kitchen.weight",
        "ac.rooms.study.bias",
    ] {
        assert!(names.iter().any(|n| n == name), "{name} in {names:?}");
    }
    let (states, goals) = (batch(6), batch(6));
    let (s, g) = (model.ac.embed(&states), model.ac.embed(&goals));
    let route = [0, 1, 2, 2, 1, 0];
    let mixed = tch::no_grad(|| model.ac.heads_routed(&s, &g, &route));
    for branch in 0..3 {
        let alone = tch::no_grad(|| model.ac.heads_routed(&s, &g, &[branch]));
        for (row, _) in route.iter().enumerate().filter(|(_, &r)| r == branch) {
            let row = row as i64;
            let gap = (mixed.logits.get(row) - alone.logits.get(row))
                .abs()
                .max()
                .double_value(&[]);
            assert!(gap < 1e-6, "row {row} through branch {branch}: {gap}");
        }
    }
    // The branches differ, so a wrong route would show.
    let scene = tch::no_grad(|| model.ac.heads_routed(&s, &g, &[0]));
    let kitchen = tch::no_grad(|| model.ac.heads_routed(&s, &g, &[1]));
    assert!((scene.value - kitchen.value).abs().max().double_value(&[]) > 1e-4);
    // Gradients reach each branch only through its own samples.
    let out = model.ac.heads_routed(&s, &g, &[1, 1, 1, 1, 1, 1]);
    out.value.sum(Kind::Float).backward();
    let grad = |name: &str| {
        let grad = model.vs.variables()[name].grad();
        // A branch no sample went through has no gradient at all.
        if grad.defined() {
            grad.abs().sum(Kind::Float).double_value(&[])
        } else {
            0.0
        }
    };
    assert!(grad("ac.rooms.kitchen.weight") > 0.0);
    assert_eq!(grad("ac.rooms.study.weight"), 0.0);
}

#[test]
fn a_room_new_to_the_weights_starts_as_the_scene_independent_branch() {
    let _serial = one_at_a_time();
    tch::manual_seed(0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("weights.safetensors");
    let one = HausrModel::with_rooms(&tiny(), RESOLUTION, Device::Cpu, &["a".to_string()]);
    one.save(&path).unwrap();
    let mut two = HausrModel::with_rooms(
        &tiny(),
        RESOLUTION,
        Device::Cpu,
        &["a".to_string(), "b".to_string()],
    );
    let added = two.load_adding_rooms(&path).unwrap();
    assert_eq!(added, ["ac.rooms.b.bias", "ac.rooms.b.weight"]);
    let vars = two.vs.variables();
    let same = |x: &str, y: &str| (&vars[x] - &vars[y]).abs().max().double_value(&[]) == 0.0;
    assert!(same("ac.rooms.b.weight", "ac.scene.weight"));
    assert!(same("ac.rooms.a.weight", "ac.rooms.a.weight"));
    assert!(
        !same("ac.rooms.a.weight", "ac.scene.weight"),
        "a keeps its own weights"
    );
}
