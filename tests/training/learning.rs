//! The learning core at CI size: on the tiny generated room at 36×36, pretraining then
//! training on two goals must reach them with the greedy policy (≥ 90 % success, ≤ 1.5× the
//! shortest path) where a random policy is far from both; fine-tuning to a third goal must
//! raise its SPL over the checkpoint it started from; an interrupted run resumes.

use crate::common;
use crate::one_at_a_time;

use std::sync::Arc;

use hausr::domain::NetConfig;
use hausr::domain::{
    EvaluationConfig, JobConfig, Method, ProgressReport, RunConfig, SuccessorConfig,
};
use hausr::scene::Scene;
use hausr::train::checkpoint::Checkpoint;
use hausr::train::{self, NoProgress, Progress};

const TRAINED: [usize; 2] = [3, 10];

const THIRD: usize = 25;

/// The most of a loss after one pretraining update that may be left after them all. Measured
/// (2026-12-25, this config): 0.65 of the autoencoder's, 0.68 of the forward model's, 0.63 of
/// the inverse model's and 0.26 of the reward's are left; a φ that does not learn keeps ~1.
const LOSS_DROP: f64 = 0.8;

fn scene() -> Arc<Scene> {
    common::tiny_scene()
}

/// The default configuration, shrunk: small networks, low resolution, short runs.
fn config() -> JobConfig {
    JobConfig {
        run: RunConfig {
            resolution: 36,
            agents: 16,
            steps: 150_000,
            seed: 0,
            device: hausr::domain::DeviceChoice::Cpu,
            // One core: these networks are too small to gain from two learners, and the CI
            // machine's second core runs the other test binaries.
            threads: Some(1),
            report_every: 20_000,
            checkpoint_every: 50_000,
            ..RunConfig::default()
        },
        successor: SuccessorConfig {
            lambda_warmup_iterations: 1_600,
            ..SuccessorConfig::default()
        },
        evaluation: EvaluationConfig {
            episodes: 50,
            ..EvaluationConfig::default()
        },
        net: NetConfig {
            channels: [16, 32, 32],
            feature_dim: 64,
            fusion_dim: 128,
            hidden_dim: 64,
            ..NetConfig::default()
        },
        ..JobConfig::default()
    }
}

fn greedy(config: &JobConfig) -> JobConfig {
    JobConfig {
        evaluation: hausr::domain::EvaluationConfig {
            greedy: true,
            ..config.evaluation.clone()
        },
        ..config.clone()
    }
}

/// Trains 150 k frames and fine-tunes 40 k: about the fewest that pass, and it fails when the
/// update is broken (docs/testing.md has both runs).
#[test]
fn hausr_learns_two_goals_and_fine_tunes_to_a_third() {
    let _serial = one_at_a_time();
    let scene = scene();
    let dir = tempfile::tempdir().unwrap();
    let config = config();
    let pretrained = pretrain_with_reconstructions(&scene, dir.path(), &config);
    let trained = dir.path().join("train");
    // The third goal stays unseen until fine-tuning: never drawn as an auxiliary goal.
    let config = JobConfig {
        goals: hausr::domain::GoalsConfig {
            held_out_goals: vec![THIRD],
            ..config.goals.clone()
        },
        ..config
    };
    train::train(
        &scene,
        &TRAINED,
        Method::Hausr,
        &config,
        Some(&pretrained),
        &trained,
        &mut Print("train"),
    )
    .unwrap();
    let report = train::evaluate(
        &scene,
        &TRAINED,
        &trained,
        &greedy(&config),
        &mut NoProgress,
    )
    .unwrap();
    eprintln!("{}", report.table());
    let policy = report.trained_mean.clone().unwrap();
    let random = report.random_trained_mean.clone().unwrap();
    assert!(
        policy.success_rate >= 0.9,
        "greedy success {:.2} on trained goals",
        policy.success_rate
    );
    // Mean length against mean shortest path, per goal: one extra step on a 4-step path is
    // already 1.25×, so a mean of per-episode ratios would mostly measure the shortest paths.
    for row in report.goals.iter() {
        let ratio = row.mean_length / row.mean_shortest;
        assert!(
            ratio <= 1.5,
            "goal {}: mean length {:.1} is {ratio:.2}× the mean shortest path",
            row.goal,
            row.mean_length
        );
    }
    let random_ratio = random.length_ratio.unwrap();
    assert!(
        random_ratio > 3.0 && random.spl < 0.5 * policy.spl,
        "random policy: ratio {random_ratio:.2}, SPL {:.3}",
        random.spl
    );

    fine_tuning_learns_the_third_goal(&scene, dir.path(), &trained, &config);
}

/// The pretrain of [`hausr_learns_two_goals_and_fine_tunes_to_a_third`]'s config, stopped
/// after `updates` (all of them when `None`).
fn pretrain_config(config: &JobConfig, updates: Option<u64>) -> JobConfig {
    JobConfig {
        run: hausr::domain::RunConfig {
            steps: 8_000,
            ..config.run.clone()
        },
        pretrain: hausr::domain::PretrainConfig {
            batch_size: 32,
            pretrain_updates: updates,
            ..config.pretrain.clone()
        },
        ..config.clone()
    }
}

/// Pretrains on the trained goals into `dir/pretrain`, with its reconstructions; the
/// checkpoint.
fn pretrain_with_reconstructions(
    scene: &Arc<Scene>,
    dir: &std::path::Path,
    config: &JobConfig,
) -> std::path::PathBuf {
    let pretrained = dir.join("pretrain");
    train::pretrain(
        scene,
        &TRAINED,
        &pretrain_config(config, None),
        &pretrained,
        &mut Print("pretrain"),
    )
    .unwrap();
    assert!(
        pretrained
            .join("reconstructions")
            .read_dir()
            .unwrap()
            .count()
            >= 2
    );
    pretrained
}

/// Pretraining teaches φ and ω what the same seed's network after a single update does not
/// know: each of the four losses ends well below where that network has it, and φ still tells
/// every sampled state from every other about as well (a φ that collapsed to one point would
/// not). `phi_min_distance > 0` alone holds for an untrained network too.
#[test]
fn pretraining_lowers_every_loss_from_where_one_update_leaves_it() {
    let _serial = one_at_a_time();
    let scene = scene();
    let dir = tempfile::tempdir().unwrap();
    let config = config();
    let pretrain = |updates, out: &str| {
        train::pretrain(
            &scene,
            &TRAINED,
            &pretrain_config(&config, updates),
            &dir.path().join(out),
            &mut NoProgress,
        )
        .unwrap()
        .metrics
    };
    let (start, trained) = (pretrain(Some(1), "start"), pretrain(None, "trained"));
    eprintln!("after one update: {start:?}\nafter all: {trained:?}");
    for loss in [
        "autoencoder_loss",
        "forward_loss",
        "inverse_loss",
        "reward_loss",
    ] {
        assert!(
            trained[loss] < LOSS_DROP * start[loss],
            "{loss}: {} after one update, {} after all",
            start[loss],
            trained[loss]
        );
    }
    let closest = |m: &std::collections::BTreeMap<String, f64>| m["phi_min_distance"];
    assert!(
        closest(&trained) > 0.5 * closest(&start),
        "φ's closest pair of states: {} after one update, {} after all",
        closest(&start),
        closest(&trained)
    );
}

/// Fine-tunes `trained` to [`THIRD`], a goal it never saw: its SPL there rises well above
/// where it started and the random walk's, and the lineage keeps every goal.
fn fine_tuning_learns_the_third_goal(
    scene: &Arc<Scene>,
    dir: &std::path::Path,
    trained: &std::path::Path,
    config: &JobConfig,
) {
    let before = train::evaluate(scene, &[THIRD], trained, config, &mut NoProgress)
        .unwrap()
        .goals[0]
        .spl;
    let tuned = dir.join("finetune");
    let meta = train::train(
        scene,
        &[THIRD],
        Method::Hausr,
        &JobConfig {
            run: hausr::domain::RunConfig {
                steps: 40_000,
                ..config.run.clone()
            },
            ..config.clone()
        },
        Some(trained),
        &tuned,
        &mut Print("finetune"),
    )
    .unwrap();
    assert_eq!(meta.kind, hausr::domain::JobKind::Finetune);
    assert!(
        meta.goals.contains(&THIRD) && meta.goals.contains(&TRAINED[0]),
        "lineage keeps all goals: {:?}",
        meta.goals
    );
    let tuned_report = train::evaluate(scene, &[THIRD], &tuned, config, &mut NoProgress).unwrap();
    let (after, random) = (tuned_report.goals[0].spl, tuned_report.random[0].spl);
    eprintln!(
        "fine-tuning to goal {THIRD}: SPL {before:.3} → {after:.3} (random walk {random:.3})"
    );
    // A fine-tune that learned nothing stays near `before`; the random walk on the same starts
    // is the floor.
    assert!(
        after >= 0.9 && after >= before + 0.1 && after >= 3.0 * random,
        "fine-tuning to goal {THIRD}: SPL {before:.3} → {after:.3}, random walk {random:.3}"
    );
}

/// Prints progress, so a slow CI run shows where it is.
struct Print(&'static str);

impl Progress for Print {
    fn report(&mut self, r: &ProgressReport) {
        let m = |k: &str| r.metrics.get(k).copied().unwrap_or(f64::NAN);
        eprintln!(
            "{}: {}/{} at {:.0}/s, success {:.2}, length {:.1}, entropy {:.3}",
            self.0,
            r.step,
            r.total,
            r.frames_per_second,
            m("success_rate"),
            m("episode_length"),
            m("entropy")
        );
    }
}

/// Asks the job to stop after the first progress report.
struct StopEarly(bool);

impl Progress for StopEarly {
    fn report(&mut self, _report: &ProgressReport) {
        self.0 = true;
    }
    fn should_stop(&mut self) -> bool {
        self.0
    }
}

#[test]
fn a_stopped_run_keeps_its_checkpoint_and_resumes_from_it() {
    let _serial = one_at_a_time();
    let scene = scene();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let config = JobConfig {
        run: hausr::domain::RunConfig {
            steps: 6_400,
            report_every: 1_000,
            ..config().run.clone()
        },
        ..config()
    };
    let err = train::train(
        &scene,
        &TRAINED,
        Method::Baseline,
        &config,
        None,
        &out,
        &mut StopEarly(false),
    )
    .unwrap_err();
    assert!(err.downcast_ref::<train::Stopped>().is_some(), "{err:#}");
    let stopped = Checkpoint::open(&out).unwrap().meta;
    assert!(stopped.steps < config.run.steps && !stopped.is_finished());
    assert!(out.join("optimizer.safetensors").is_file());
    // The pose heads (on by default) are training-only, so they ride with the optimizer state.
    let saved = tch::Tensor::read_safetensors(out.join("optimizer.safetensors")).unwrap();
    assert!(
        saved.iter().any(|(name, _)| name == "pose.relative.weight"),
        "pose heads missing from the optimizer file"
    );
    let mut resumed = Steps(Vec::new());
    let finished = train::train(
        &scene,
        &TRAINED,
        Method::Baseline,
        &config,
        None,
        &out,
        &mut resumed,
    )
    .unwrap();
    assert!(finished.steps >= config.run.steps && finished.updates > stopped.updates);
    // The second run began where the first stopped: its first report comes one report's
    // frames after the stopped step, where a run restarted from zero would report the first
    // run's steps again.
    let frames_per_update = (config.run.agents * config.update.t_max) as u64;
    let first = *resumed.0.first().expect("the resumed run reports");
    assert!(
        first > stopped.steps
            && first <= stopped.steps + config.run.report_every + frames_per_update,
        "resumed from step {}: reports at {:?}",
        stopped.steps,
        resumed.0
    );
}

/// Records the step of every progress report.
struct Steps(Vec<u64>);

impl Progress for Steps {
    fn report(&mut self, r: &ProgressReport) {
        self.0.push(r.step);
    }
}

/// Held-out goals with auxiliary agents: the checkpoint records which states stayed unseen,
/// evaluation reports exactly those as unseen, and a held-out state the scene lacks is refused.
/// That no auxiliary agent ever draws one is observed where the draw is made, by the unit test
/// `auxiliary_agents_never_draw_a_held_out_goal` in `src/train/`.
#[test]
fn held_out_goals_are_recorded_and_evaluated_as_unseen() {
    let _serial = one_at_a_time();
    let scene = scene();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let held_out = vec![THIRD, 30];
    let config = JobConfig {
        run: hausr::domain::RunConfig {
            steps: 6_400,
            ..config().run.clone()
        },
        goals: hausr::domain::GoalsConfig {
            auxiliary_goals: 0.5,
            held_out_goals: held_out.clone(),
            ..config().goals.clone()
        },
        ..config()
    };
    assert_eq!(config.auxiliary_agents(TRAINED.len()), 8);
    let meta = train::train(
        &scene,
        &TRAINED,
        Method::Hausr,
        &config,
        None,
        &out,
        &mut NoProgress,
    )
    .unwrap();
    assert_eq!(meta.held_out_goals, Some(held_out.clone()));
    assert!(
        meta.metrics.contains_key("auxiliary_success_rate"),
        "{:?}",
        meta.metrics
    );
    assert!(meta.trained_on(TRAINED[0]) && meta.trained_on(7));
    assert!(!meta.trained_on(THIRD) && !meta.trained_on(30));

    let report = train::evaluate(
        &scene,
        &[TRAINED[0], 7, THIRD],
        &out,
        &JobConfig {
            evaluation: hausr::domain::EvaluationConfig {
                episodes: 2,
                ..config.evaluation.clone()
            },
            ..config.clone()
        },
        &mut NoProgress,
    )
    .unwrap();
    let trained: Vec<bool> = report.goals.iter().map(|g| g.trained).collect();
    assert_eq!(trained, vec![true, true, false]);

    let err = train::train(
        &scene,
        &TRAINED,
        Method::Hausr,
        &JobConfig {
            goals: hausr::domain::GoalsConfig {
                held_out_goals: vec![scene.len()],
                ..config.goals.clone()
            },
            ..config
        },
        None,
        &dir.path().join("bad"),
        &mut NoProgress,
    )
    .unwrap_err();
    assert!(format!("{err:#}").contains("held_out_goals"), "{err:#}");
}

/// Two rooms in one job: each room's goals are learned through the room's branch, the
/// checkpoint records both rooms, and a fine-tune into a third room adapts to it, adds its
/// branch and keeps the first two (their records, goals and branches), while an unknown room is
/// evaluated zero-shot through the scene-independent branch.
#[test]
fn two_rooms_train_a_branch_each_and_a_fine_tune_into_a_third_keeps_them() {
    let _serial = one_at_a_time();
    let room = common::tiny_room;
    let (a, b) = (room("a", 0, vec![3, 10]), room("b", 7, vec![25]));
    let c = room("c", 9, vec![12]);
    let dir = tempfile::tempdir().unwrap();
    let base = config();
    let pretrain = JobConfig {
        run: RunConfig {
            steps: 4_000,
            ..base.run.clone()
        },
        ..base.clone()
    };
    let pretrained = dir.path().join("pretrain");
    train::pretrain_rooms(
        &[a.clone(), b.clone()],
        &pretrain,
        &pretrained,
        &mut NoProgress,
    )
    .unwrap();
    let config = JobConfig {
        run: RunConfig {
            steps: 120_000,
            checkpoint_every: 1_000_000,
            ..base.run.clone()
        },
        ..base.clone()
    };
    let house = dir.path().join("house");
    let meta = train::train_rooms(
        &[a.clone(), b.clone()],
        &[],
        Method::Hausr,
        &config,
        Some(&pretrained),
        &house,
        &mut NoProgress,
    )
    .unwrap();
    let keys: Vec<&str> = meta.scenes.iter().map(|r| r.key.as_str()).collect();
    assert_eq!(keys, ["a", "b"]);
    assert_eq!(meta.scenes[1].goals, [25]);
    assert_eq!(
        meta.goals,
        [3, 10, a.scene.len() + 25],
        "goals count over both rooms"
    );
    assert_eq!(meta.scene_states, a.scene.len() + b.scene.len());
    let eval = greedy(&config);
    for r in [&a, &b] {
        let report = train::evaluate_in(
            Some(&r.key),
            &r.scene,
            &r.goals,
            &house,
            &eval,
            &mut NoProgress,
        )
        .unwrap();
        let (policy, random) = (
            report.trained_mean.clone().unwrap(),
            report.random_trained_mean.clone().unwrap(),
        );
        eprintln!(
            "room {}: SPL {:.3} (random {:.3})",
            r.key, policy.spl, random.spl
        );
        assert_eq!(report.room_known, Some(true));
        assert!(
            policy.spl > 2.0 * random.spl && policy.success_rate >= 0.8,
            "room {}: SPL {:.3} against random {:.3}, success {:.2}",
            r.key,
            policy.spl,
            random.spl,
            policy.success_rate
        );
    }
    let zero_shot = train::evaluate_in(
        Some("c"),
        &c.scene,
        &c.goals,
        &house,
        &eval,
        &mut NoProgress,
    )
    .unwrap();
    assert_eq!(zero_shot.room_known, Some(false));
    assert!(
        zero_shot.trained_mean.is_none(),
        "a room never seen has no trained goals"
    );

    let finetune = grow_the_house_into_a_third_room(&dir, &house, &config, [&a, &b, &c]);
    frozen_rooms_keep_their_weights(&dir, &house, &finetune, [&a, &b, &c]);
}

/// A fine-tune of `house` (rooms `a` and `b`) into room `c` that rehearses and distils: it adds
/// c's branch and keeps a's and b's (records, goals, branches), reports adaptation and
/// distillation, and is refused without all of its rooms. Its config.
fn grow_the_house_into_a_third_room(
    dir: &tempfile::TempDir,
    house: &std::path::Path,
    config: &JobConfig,
    [a, b, c]: [&train::Room; 3],
) -> JobConfig {
    let eval = greedy(config);
    let finetune = JobConfig {
        run: RunConfig {
            steps: 6_400,
            ..config.run.clone()
        },
        rooms: hausr::domain::RoomsConfig {
            rehearsal_distillation: 1.0,
            ..config.rooms.clone()
        },
        ..config.clone()
    };
    let out = dir.path().join("finetune");
    let grown = train::train_rooms(
        std::slice::from_ref(c),
        &[b.clone(), a.clone()],
        Method::Hausr,
        &finetune,
        Some(house),
        &out,
        &mut NoProgress,
    )
    .unwrap();
    let keys: Vec<&str> = grown.scenes.iter().map(|r| r.key.as_str()).collect();
    assert_eq!(keys, ["a", "b", "c"]);
    assert_eq!(grown.scenes[0].goals, [3, 10]);
    assert_eq!(grown.scenes[2].goals, [12]);
    assert!(
        grown.metrics.contains_key("adaptation_reward_loss"),
        "{:?}",
        grown.metrics.keys()
    );
    // Few agents rehearse, but over the run they visit every known room.
    for key in ["success_rate@a", "success_rate@b", "success_rate@c"] {
        assert!(
            grown.metrics.contains_key(key),
            "{key} missing: {:?}",
            grown.metrics.keys()
        );
    }
    let distillation = grown.metrics["distillation_loss"];
    assert!(
        distillation.is_finite() && distillation >= 0.0,
        "a KL divergence: {distillation}"
    );
    assert!(
        !out.join("adapted").exists(),
        "the adapted networks are not left behind"
    );
    let weights: Vec<String> = tch::Tensor::read_safetensors(out.join("weights.safetensors"))
        .unwrap()
        .into_iter()
        .map(|(name, _)| name)
        .collect();
    for name in [
        "ac.rooms.a.weight",
        "ac.rooms.b.weight",
        "ac.rooms.c.weight",
        "ac.scene.weight",
    ] {
        assert!(weights.iter().any(|w| w == name), "{name} missing");
    }
    let report =
        train::evaluate_in(Some("a"), &a.scene, &a.goals, &out, &eval, &mut NoProgress).unwrap();
    assert_eq!(report.trained_mean.unwrap().goals, 2);
    // Without all of its rooms, a fine-tune cannot keep them.
    let error = train::train_rooms(
        std::slice::from_ref(c),
        std::slice::from_ref(a),
        Method::Hausr,
        &finetune,
        Some(house),
        &dir.path().join("refused"),
        &mut NoProgress,
    )
    .unwrap_err();
    assert!(error.to_string().contains("room 'b'"), "{error:#}");

    finetune
}

/// The fine-tune `finetune` of `house` into `c` with the known rooms' layers frozen.
fn frozen_rooms_keep_their_weights(
    dir: &tempfile::TempDir,
    house: &std::path::Path,
    finetune: &JobConfig,
    [a, b, c]: [&train::Room; 3],
) {
    // With the known rooms' layers frozen, only the new branch (and the scene-independent one)
    // learns: every other actor-critic weight, and its optimizer state, is the house's.
    let frozen = JobConfig {
        rooms: hausr::domain::RoomsConfig {
            shared_layers_rate: 0.0,
            ..finetune.rooms.clone()
        },
        ..finetune.clone()
    };
    let out = dir.path().join("frozen");
    train::train_rooms(
        std::slice::from_ref(c),
        &[a.clone(), b.clone()],
        Method::Hausr,
        &frozen,
        Some(house),
        &out,
        &mut NoProgress,
    )
    .unwrap();
    let read = |path: std::path::PathBuf| -> std::collections::HashMap<String, tch::Tensor> {
        tch::Tensor::read_safetensors(path)
            .unwrap()
            .into_iter()
            .collect()
    };
    let (before, after) = (
        read(house.join("weights.safetensors")),
        read(out.join("weights.safetensors")),
    );
    let (state_before, state_after) = (
        read(house.join("optimizer.safetensors")),
        read(out.join("optimizer.safetensors")),
    );
    let mut kept = 0;
    for (name, weight) in &after {
        let learns = name.starts_with("ac.rooms.c.") || name.starts_with("ac.scene.");
        if !name.starts_with("ac.") || learns {
            continue;
        }
        assert!(weight.equal(&before[name]), "{name} changed");
        let state = format!("rmsprop.{name}");
        assert!(
            state_after[&state].equal(&state_before[&state]),
            "{state} is not the house's"
        );
        kept += 1;
    }
    assert!(kept > 10, "only {kept} frozen tensors compared");
    let branch = &after["ac.rooms.c.weight"];
    assert!(
        !branch.equal(&before["ac.scene.weight"]),
        "the new room's branch did not learn"
    );
}

#[test]
fn every_goal_is_chased_when_the_goals_outnumber_the_agents() {
    let _serial = one_at_a_time();
    let room = common::tiny_room;
    // Four agents for five goals: the last goal, room b's only one, has no agent of its own.
    let (a, b) = (room("a", 0, vec![3, 10, 20, 30]), room("b", 7, vec![25]));
    let base = config();
    let config = JobConfig {
        run: RunConfig {
            agents: 4,
            steps: 8_000,
            checkpoint_every: 1_000_000,
            ..base.run.clone()
        },
        ..base.clone()
    };
    let dir = tempfile::tempdir().unwrap();
    let meta = train::train_rooms(
        &[a, b],
        &[],
        Method::Baseline,
        &config,
        None,
        &dir.path().join("out"),
        &mut NoProgress,
    )
    .unwrap();
    assert!(
        meta.metrics.contains_key("success_rate@b"),
        "no episode chased room b's goal: {:?}",
        meta.metrics.keys()
    );
}

/// A scene whose states have several views trains with every aid that reads states from the
/// frames it saw (the distance shaping, the pose aids), turned frames and normalised
/// preprocessing; its checkpoint records the version and calibrates arrival.
#[test]
fn a_scene_of_several_views_a_state_trains_with_the_aids_that_read_states() {
    let _serial = one_at_a_time();
    let room = common::tiny_scene();
    // Every state's other view is its own view, darker, as a capture exposes another frame.
    let more = (0..room.len())
        .map(|s| {
            let mut darker = room.view(s).clone();
            darker
                .pixels_mut()
                .for_each(|p| p.0 = p.0.map(|v| (f32::from(v) * 0.8) as u8));
            vec![darker]
        })
        .collect();
    let scene = Arc::new(
        room.as_ref()
            .clone()
            .with_more_views("tiny", more, None)
            .unwrap(),
    );
    assert_eq!(scene.total_views(), 2 * scene.len());
    let mut config = common::tiny_training(2_560);
    config.run.preprocessing = 3;
    config.aids.reward_shaping = 0.1;
    config.aids.pose_weight = 0.1;
    config.aids.relative_pose_weight = 0.1;
    config.aids.augment_rotation = 3.0;
    let dir = tempfile::tempdir().unwrap();
    let meta = train::train(
        &scene,
        &[3, 10],
        Method::Hausr,
        &config,
        None,
        dir.path(),
        &mut NoProgress,
    )
    .unwrap();
    assert_eq!(meta.provenance.preprocessing, 3);
    assert!(meta.steps >= 2_560, "{}", meta.steps);
    assert!(meta.arrival.is_some());
    assert!(
        meta.metrics
            .get("value_loss")
            .is_some_and(|l| l.is_finite()),
        "{:?}",
        meta.metrics
    );
}

/// The imitation aid (`imitation_weight`) in a house of two rooms, on two learners, for both
/// methods: the job trains, reports the term, and the policy comes nearer the shortest path's
/// actions as it does.
#[test]
fn the_imitation_aid_trains_in_a_house_on_two_learners_and_reports_its_loss() {
    let _serial = one_at_a_time();
    let room = common::tiny_room;
    let rooms = [room("a", 0, vec![3, 10]), room("b", 7, vec![25])];
    let base = config();
    for (method, steps) in [(Method::Baseline, 12_800), (Method::Hausr, 1_280)] {
        let mut config = JobConfig {
            run: RunConfig {
                steps,
                threads: Some(2),
                report_every: 640,
                checkpoint_every: 1_000_000,
                ..base.run.clone()
            },
            ..base.clone()
        };
        config.aids.imitation_weight = 1.0;
        let dir = tempfile::tempdir().unwrap();
        let mut losses = ImitationLosses(Vec::new());
        let meta = train::train_rooms(
            &rooms,
            &[],
            method,
            &config,
            None,
            &dir.path().join("out"),
            &mut losses,
        )
        .unwrap();
        assert!(meta.steps >= steps, "{method:?}: {}", meta.steps);
        let last = meta.metrics.get("imitation_loss").copied();
        assert!(
            last.is_some_and(|l| l.is_finite() && l > 0.0),
            "{method:?}: {:?}",
            meta.metrics
        );
        if method == Method::Baseline {
            // The cross-entropy starts near ln 4 (an untrained policy is near uniform) and falls.
            let (first, last) = (losses.0[0], *losses.0.last().unwrap());
            assert!(
                last < first - 0.1,
                "imitation loss {first} → {last}: {:?}",
                losses.0
            );
        }
    }
}

/// Records the imitation loss of every progress report.
struct ImitationLosses(Vec<f64>);

impl Progress for ImitationLosses {
    fn report(&mut self, r: &ProgressReport) {
        if let Some(&loss) = r.metrics.get("imitation_loss") {
            self.0.push(loss);
        }
    }
}
