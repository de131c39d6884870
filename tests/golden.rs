//! The trainer's arithmetic is pinned: seeded runs with the default aids (on one core and on
//! two), with PPO's clipped passes, and a fine-tune into a new room that rehearses and distils,
//! end in weights and optimizer state whose hashes were recorded before the trainer was
//! restructured. A change that reorders a float operation or a random draw changes them.
//!
//! libtorch picks its kernels by the CPU it finds, and an AVX-512 kernel rounds differently
//! from an AVX2 one, so the test pins every dispatcher to AVX2 before libtorch's first call
//! ([`pin_kernels`]). `HAUSR_GOLDEN=print` prints the hashes for recording, and fails.
//!
//! In a test binary of its own: libtorch's generator and its kernel choice are process-wide.

mod common;

use std::path::Path;
use std::sync::Once;

use sha2::{Digest, Sha256};
use tch::{Kind, Tensor};

use hausr::domain::{JobConfig, Method, RoomsConfig, RunConfig, SuccessorConfig, UpdateConfig};
use hausr::train::{self, NoProgress};

/// The instruction set the hashes were recorded with, for each of libtorch's three kernel
/// dispatchers: oneDNN (convolutions), MKL (matrix products) and ATen's own vectorised
/// kernels. Each reads its variable once, at its first call, so this runs before any tensor
/// exists; it overrides whatever the caller's environment says.
const PINNED_KERNELS: [(&str, &str); 3] = [
    ("ONEDNN_MAX_CPU_ISA", "AVX2"),
    ("MKL_ENABLE_INSTRUCTIONS", "AVX2"),
    ("ATEN_CPU_CAPABILITY", "avx2"),
];

/// Pins libtorch's kernels to [`PINNED_KERNELS`], once per process, before its first call.
fn pin_kernels() {
    static PIN: Once = Once::new();
    PIN.call_once(|| {
        assert!(
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma"),
            "the recorded hashes are AVX2 kernels' and this CPU has no AVX2 and FMA"
        );
        for (name, value) in PINNED_KERNELS {
            std::env::set_var(name, value);
        }
    });
}

/// SHA-256 over a safetensors file's tensors in name order: name, kind, shape and data.
fn tensors_hash(path: &Path) -> String {
    let mut tensors = Tensor::read_safetensors(path).unwrap();
    tensors.sort_by(|a, b| a.0.cmp(&b.0));
    let mut hasher = Sha256::new();
    for (name, tensor) in tensors {
        hasher.update(name.as_bytes());
        hasher.update(format!("{:?}{:?}", tensor.kind(), tensor.size()).as_bytes());
        let flat = tensor.flatten(0, -1);
        match tensor.kind() {
            Kind::Float => {
                for v in Vec::<f32>::try_from(&flat).unwrap() {
                    hasher.update(v.to_le_bytes());
                }
            }
            Kind::Int64 => {
                for v in Vec::<i64>::try_from(&flat).unwrap() {
                    hasher.update(v.to_le_bytes());
                }
            }
            _ => {
                for v in Vec::<f64>::try_from(&flat.to_kind(Kind::Double)).unwrap() {
                    hasher.update(v.to_le_bytes());
                }
            }
        }
    }
    format!("{:x}", hasher.finalize())
}

/// Whether this run records (`HAUSR_GOLDEN=print`): it prints every case's hashes, then fails,
/// so that a recording run never passes for a check.
fn recording() -> bool {
    std::env::var("HAUSR_GOLDEN").as_deref() == Ok("print")
}

/// The checkpoint in `dir`'s weights and optimizer hashes, checked against `expected` (or
/// printed when [`recording`]).
fn check(case: &str, dir: &Path, expected: [&str; 2]) {
    let got = [
        tensors_hash(&dir.join("weights.safetensors")),
        tensors_hash(&dir.join("optimizer.safetensors")),
    ];
    if recording() {
        eprintln!("{case}: [\"{}\", \"{}\"]", got[0], got[1]);
        return;
    }
    assert_eq!(got[0], expected[0], "{case}: weights");
    assert_eq!(got[1], expected[1], "{case}: optimizer state");
}

fn default_aids(out: &Path, threads: usize) {
    let mut config = common::tiny_training(1_280);
    config.run.threads = Some(threads);
    let scene = common::tiny_scene();
    train::train(
        &scene,
        &[3, 10],
        Method::Hausr,
        &config,
        None,
        out,
        &mut NoProgress,
    )
    .unwrap();
}

/// The baseline with PPO's clipped passes over shuffled minibatches, normalised advantages,
/// an annealed rate and a frozen siamese tower.
fn ppo_baseline(out: &Path) {
    let base = common::tiny_training(1_280);
    let config = JobConfig {
        update: UpdateConfig {
            epochs: 2,
            minibatches: 2,
            clip_ratio: 0.2,
            normalize_advantages: true,
            anneal_learning_rate: true,
            ..base.update.clone()
        },
        aids: hausr::domain::AidsConfig {
            freeze_siamese: true,
            ..base.aids.clone()
        },
        ..base
    };
    let scene = common::tiny_scene();
    train::train(
        &scene,
        &[3, 10],
        Method::Baseline,
        &config,
        None,
        out,
        &mut NoProgress,
    )
    .unwrap();
}

/// Two rooms pretrained and trained, then a fine-tune into a third that adapts, rehearses the
/// first two and distils their policy, with ψ's n-step advantage.
fn finetune_rehearsal(dir: &Path) -> std::path::PathBuf {
    let (a, b, c) = (
        common::tiny_room("a", 0, vec![3, 10]),
        common::tiny_room("b", 7, vec![25]),
        common::tiny_room("c", 9, vec![12]),
    );
    let base = common::tiny_training(1_280);
    let pretrained = dir.join("pretrain");
    let pretrain = JobConfig {
        run: RunConfig {
            steps: 800,
            ..base.run.clone()
        },
        ..base.clone()
    };
    train::pretrain_rooms(
        &[a.clone(), b.clone()],
        &pretrain,
        &pretrained,
        &mut NoProgress,
    )
    .unwrap();
    let house = dir.join("house");
    train::train_rooms(
        &[a.clone(), b.clone()],
        &[],
        Method::Hausr,
        &base,
        Some(&pretrained),
        &house,
        &mut NoProgress,
    )
    .unwrap();
    let finetune = JobConfig {
        rooms: RoomsConfig {
            rehearsal_distillation: 1.0,
            adaptation_transitions: 400,
            adaptation_updates: 20,
            ..base.rooms.clone()
        },
        successor: SuccessorConfig {
            psi_advantage_n_step: true,
            ..base.successor.clone()
        },
        ..base.clone()
    };
    let out = dir.join("finetune");
    train::train_rooms(
        std::slice::from_ref(&c),
        &[b, a],
        Method::Hausr,
        &finetune,
        Some(&house),
        &out,
        &mut NoProgress,
    )
    .unwrap();
    out
}

/// One test, so that no other training thread draws from libtorch's generator meanwhile.
#[test]
fn seeded_runs_end_in_the_recorded_weights_and_optimizer_state() {
    pin_kernels();
    let dir = tempfile::tempdir().unwrap();
    let one = dir.path().join("one");
    default_aids(&one, 1);
    check("default aids, one core", &one, ONE_CORE);
    let two = dir.path().join("two");
    default_aids(&two, 2);
    check("default aids, two cores", &two, TWO_CORES);
    let ppo = dir.path().join("ppo");
    ppo_baseline(&ppo);
    check("PPO baseline", &ppo, PPO_BASELINE);
    let finetune = finetune_rehearsal(dir.path());
    check("fine-tune with rehearsal", &finetune, FINETUNE);
    assert!(
        !recording(),
        "HAUSR_GOLDEN=print: the hashes above were printed, not checked"
    );
}

const ONE_CORE: [&str; 2] = [
    "00c862c5276a88917e523ce79ede46947c87c2a10830d201621e35a29d2f01c1",
    "d11aaa10df599d4654f6b156b65dd6b296bfddb481d35a037938273a9f509b5b",
];
const TWO_CORES: [&str; 2] = [
    "fc80b979bab39d4fbbbd93ca6945461c541a96cf103b8ebb9e37fa3a5f1a75f5",
    "381120535fc0a5ca954857526ff4e31f9fc88bf78f9c80aeddd70b8cdcee7fd8",
];
const PPO_BASELINE: [&str; 2] = [
    "83b6588e6e55b1928acf03e185d7fab973a27d22c8a7229275068222b6f921a1",
    "8e43c3c8398f5232bd2656c2f4c9bb664464d18d190a736be649b83f36c18330",
];
const FINETUNE: [&str; 2] = [
    "78934700a229e541a786d2167f9a853aa2481f1171d25d9535b8e00603c52e02",
    "8b89e0139791ddd8bbf0c9fc767264b15b7a01895b8aa29b7a0c4eaa1fcd1f24",
];
