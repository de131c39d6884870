//! The navigation MDP: rewards, termination, step limits, start sampling, frame stacking and
//! the vectorised form, on a hand-made corridor scene.

use std::collections::HashMap;
use std::sync::Arc;

use hausr::env::goal_match::GoalViews;
use hausr::env::{preprocess_view, EnvConfig, NavEnv, SceneFrames, VecNavEnv};
use hausr::scene::{Action, Pose, Scene};
use image::{Rgb, RgbImage};
use rand::SeedableRng;

/// A one-way corridor of `n` states facing +x: forward moves right, backward left; turns are
/// blocked (the agent stays). State `n` is an island nobody can reach.
fn corridor(n: usize) -> Arc<Scene> {
    let mut poses = Vec::new();
    let mut next = Vec::new();
    let mut views = Vec::new();
    for i in 0..n {
        poses.push(Pose {
            x: i as f32 * 0.5,
            z: 0.0,
            heading: 90,
        });
        let forward = (i + 1 < n).then_some(i as u32 + 1);
        let backward = (i > 0).then(|| i as u32 - 1);
        next.push([forward, backward, None, None]);
        views.push(RgbImage::from_pixel(8, 6, Rgb([(i * 20) as u8, 100, 200])));
    }
    poses.push(Pose {
        x: 0.0,
        z: 5.0,
        heading: 0,
    });
    next.push([None, None, None, None]);
    views.push(RgbImage::from_pixel(8, 6, Rgb([0, 0, 0])));
    Arc::new(Scene::new("corridor", "corridor", poses, next, views).unwrap())
}

#[test]
fn reaching_the_goal_pays_one_and_ends_the_episode() {
    let scene = corridor(5);
    let mut env = NavEnv::new(scene, 3, EnvConfig::training()).unwrap();
    env.reset_to(1);
    let first = env.step(Action::MoveForward);
    assert_eq!(
        (first.reward, first.done, first.reached_goal),
        (-0.01, false, false)
    );
    let second = env.step(Action::MoveForward);
    assert_eq!(
        (
            second.reward,
            second.done,
            second.reached_goal,
            second.steps
        ),
        (1.0, true, true, 2)
    );
}

#[test]
fn a_blocked_move_leaves_the_agent_in_place_and_costs_a_step() {
    let scene = corridor(5);
    let mut env = NavEnv::new(scene, 4, EnvConfig::training()).unwrap();
    env.reset_to(0);
    let outcome = env.step(Action::MoveBackward);
    assert_eq!(env.state(), 0);
    assert_eq!(outcome.reward, -0.01);
    env.step(Action::TurnLeft);
    assert_eq!(env.state(), 0);
}

#[test]
fn episodes_are_cut_at_the_step_limit() {
    let scene = corridor(5);
    let config = EnvConfig {
        max_steps: 3,
        ..EnvConfig::training()
    };
    let mut env = NavEnv::new(scene, 4, config).unwrap();
    env.reset_to(0);
    assert!(!env.step(Action::TurnLeft).done);
    assert!(!env.step(Action::TurnLeft).done);
    let last = env.step(Action::TurnLeft);
    assert!(last.done && !last.reached_goal);
    assert_eq!(EnvConfig::training().max_steps, 5_000);
    assert_eq!(EnvConfig::evaluation().max_steps, 500);
}

#[test]
fn starts_are_uniform_over_states_that_reach_the_goal_and_are_not_it() {
    let scene = corridor(5);
    let mut env = NavEnv::new(scene, 2, EnvConfig::training()).unwrap();
    assert_eq!(env.start_states(), &[0, 1, 3, 4]);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut counts: HashMap<usize, usize> = HashMap::new();
    for _ in 0..8_000 {
        *counts.entry(env.reset(&mut rng)).or_default() += 1;
    }
    assert_eq!(counts.len(), 4, "{counts:?}");
    for (&state, &count) in &counts {
        assert!(state != 2 && state != 5, "started at {state}");
        assert!(
            (1_700..2_300).contains(&count),
            "state {state} drawn {count} times of 8000"
        );
    }
}

#[test]
fn unreachable_and_out_of_range_goals_are_refused() {
    let scene = corridor(5);
    assert!(
        NavEnv::new(scene.clone(), 5, EnvConfig::training()).is_err(),
        "the island is unreachable"
    );
    let err = NavEnv::new(scene, 9, EnvConfig::training()).unwrap_err();
    assert!(err.to_string().contains("out of range"), "{err}");
}

#[test]
fn the_state_stacks_the_last_four_states_filled_with_the_first_at_reset() {
    let scene = corridor(6);
    let mut env = NavEnv::new(scene, 5, EnvConfig::training()).unwrap();
    env.reset_to(0);
    assert_eq!(env.stack(), &[0, 0, 0, 0]);
    env.step(Action::MoveForward);
    assert_eq!(env.stack(), &[0, 0, 0, 1]);
    env.step(Action::MoveForward);
    env.step(Action::MoveForward);
    env.step(Action::MoveForward);
    assert_eq!(env.stack(), &[1, 2, 3, 4]);
}

#[test]
fn vectorised_envs_reset_themselves_and_write_batches() {
    let scene = corridor(4);
    let frames = SceneFrames::new(&scene, 16);
    let mut envs = VecNavEnv::new(scene.clone(), &[3, 3, 0], EnvConfig::training(), 1).unwrap();
    let m = envs.len();
    let (mut rewards, mut dones, mut next) = (vec![0.0; m], vec![0.0; m], vec![0i64; m * 4]);
    let mut ended = Vec::new();
    let mut episodes = 0;
    for _ in 0..200 {
        envs.step(&[0, 0, 1], &mut rewards, &mut dones, &mut next, &mut ended);
        for (i, done) in dones.iter().enumerate() {
            if *done == 1.0 {
                // The arrival stack ends at the goal, though the env has already reset.
                assert_eq!(next[i * 4 + 3] as usize, envs.envs()[i].goal());
                assert_eq!(rewards[i], 1.0);
            }
        }
        episodes += ended.len();
        for end in ended.drain(..) {
            assert!(end.success && end.length >= end.shortest && end.spl() > 0.0);
        }
    }
    assert!(episodes > 50, "only {episodes} episodes ended");
    let mut batch = vec![0u8; m * 4 * frames.frame_len()];
    envs.write_observations(&frames, &mut batch);
    let mut indices = vec![0i64; m * 4];
    envs.write_stack_indices(&mut indices);
    for (k, &state) in indices.iter().enumerate() {
        let chunk = &batch[k * frames.frame_len()..(k + 1) * frames.frame_len()];
        assert_eq!(chunk, frames.frame(state as usize));
    }
}

#[test]
fn preprocessing_gives_square_grayscale_and_goal_matching_finds_views() {
    let scene = corridor(4);
    let frames = SceneFrames::new(&scene, 16);
    assert_eq!(frames.frame_len(), 256);
    let view = scene.view(2);
    let frame = preprocess_view(view, 16);
    assert_eq!(frame, frames.frame(2));
    // Goal matching brings each frame to one brightness and contrast, so it needs views with
    // something in them: the corridor's are flat colours. A rendered room's are not.
    let room = hausr::scene::render::generate(
        "tiny",
        &hausr::scene::render::RenderOptions {
            width: 32,
            height: 24,
            ..Default::default()
        },
    )
    .unwrap();
    let goals = GoalViews::new(&room, 16);
    let best = goals.match_frame(&preprocess_view(room.view(2), 16)).best;
    assert_eq!((best.state, best.distance), (2, 0.0));
    // A larger rendition of the same view preprocesses to nearly the same frame.
    let big = image::imageops::resize(room.view(2), 128, 96, image::imageops::FilterType::Nearest);
    let best = goals.match_image(&big).best;
    assert_eq!(best.state, 2);
    assert!(best.distance < 1.5, "{}", best.distance);
}

/// A rendered room whose state 2 has, beside its best view, the views of states 5 and 9 as
/// its other views (as a capture keeps a state's other frames).
fn room_with_more_views() -> (Scene, Scene) {
    let room = hausr::scene::render::generate(
        "tiny",
        &hausr::scene::render::RenderOptions {
            width: 32,
            height: 24,
            ..Default::default()
        },
    )
    .unwrap();
    let mut more = vec![Vec::new(); room.len()];
    more[2] = vec![room.view(5).clone(), room.view(9).clone()];
    let many = room.clone().with_more_views("tiny", more, None).unwrap();
    (room, many)
}

#[test]
fn drawn_views_are_the_states_own_and_every_one_is_drawn() {
    let (room, many) = room_with_more_views();
    let frames = SceneFrames::new(&many, 16);
    assert_eq!(
        (frames.len(), frames.state_count()),
        (room.len() + 2, room.len())
    );
    let (first, second) = (many.view_index(2, 1), many.view_index(2, 2));
    assert_eq!(
        (
            frames.state_of(first),
            frames.state_of(second),
            frames.state_of(2)
        ),
        (2, 2, 2)
    );
    assert_eq!(
        frames.frame(first),
        preprocess_view(room.view(5), 16).as_slice()
    );
    // Without draws a visit sees the best view: the stack holds the states' own numbers.
    let many = Arc::new(many);
    let goal = 0;
    let mut plain = NavEnv::new(many.clone(), goal, EnvConfig::training()).unwrap();
    plain.reset_to(2);
    assert_eq!(plain.stack(), &[2; 4]);
    // With draws, each visit to state 2 sees one of its three views, each about a third of the
    // time; other states have one view and see it.
    let mut drawn = plain.clone();
    drawn.draw_views(7);
    let mut seen: HashMap<u32, usize> = HashMap::new();
    for _ in 0..3000 {
        drawn.reset_to(2);
        assert_eq!(drawn.state(), 2);
        let frame = drawn.stack()[3];
        assert_eq!(frames.state_of(frame as usize), 2);
        *seen.entry(frame).or_default() += 1;
    }
    assert_eq!(seen.len(), 3, "{seen:?}");
    assert!(seen.values().all(|&n| (850..1150).contains(&n)), "{seen:?}");
    drawn.reset_to(4);
    assert_eq!(drawn.stack(), &[4; 4]);
    // A vectorised env draws on scenes with more views, and nothing changes on one without.
    let goals = [goal; 8];
    let one = VecNavEnv::new(Arc::new(room), &goals, EnvConfig::training(), 3).unwrap();
    let mut stacks = vec![0i64; 32];
    one.write_stack_indices(&mut stacks);
    assert!(stacks.iter().all(|&f| (f as usize) < frames.state_count()));
}

#[test]
fn goal_matching_finds_a_state_by_any_of_its_views() {
    let (room, many) = room_with_more_views();
    let one = GoalViews::new(&room, 16);
    let both = GoalViews::new(&many, 16);
    // State 5's view is also one of state 2's: with one view a state it is state 5's alone;
    // with state 2's other views, it matches both at 0, the best and the runner-up.
    let photo = preprocess_view(room.view(5), 16);
    let alone = one.match_frame(&photo);
    assert_eq!(alone.best.state, 5);
    assert!(alone.runner_up.unwrap().distance > 0.0);
    let found = both.match_frame(&photo);
    let states = [found.best.state, found.runner_up.unwrap().state];
    assert!(states.contains(&2) && states.contains(&5), "{states:?}");
    assert_eq!(
        (found.best.distance, found.runner_up.unwrap().distance),
        (0.0, 0.0)
    );
    assert!(found.ambiguous());
    // State 2's best view still matches state 2.
    let best = both.match_frame(&preprocess_view(room.view(2), 16)).best;
    assert_eq!((best.state, best.distance), (2, 0.0));
}
