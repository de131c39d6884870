//! The planner's "arrived": the belief in the goal's state, past a threshold fitted as the
//! learned checkpoints' is ([`crate::env::arrival::fit`]), but on episodes the planner walks in
//! its own map while it sees views it does not localise against: a state's other views where
//! the scene has them, else its best view moved a little each way
//! ([`crate::env::arrival::variants`]), as a robot's camera a few centimetres off sees it.
//!
//! The fitted "distance" is `1 − belief in the goal's state`, so `arrived` is that belief at
//! or above `1 − max_distance`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::Map;
use crate::domain::ArrivalCalibration;
use crate::env::preprocess_view;
use crate::scene::Scene;

/// The [`ArrivalCalibration::signal`] of a planner checkpoint.
pub const SIGNAL: &str = "goal-belief";

/// Episodes walked per goal, and steps recorded past the first arrival at the goal (the
/// belief may need a frame or two there before it is sure).
const EPISODES_PER_GOAL: usize = 12;
const STEPS_AT_GOAL: usize = 4;

/// The arrival calibration of a planner over `map` (built from `scene`) towards `goals`.
/// `None` without goals.
pub fn calibrate(
    map: &Map,
    scene: &Scene,
    goals: &[usize],
    seed: u64,
) -> Option<ArrivalCalibration> {
    let goals: Vec<usize> = goals.iter().copied().filter(|&g| g < scene.len()).collect();
    if goals.is_empty() {
        return None;
    }
    let held_out = held_out_frames(scene, map.resolution());
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xa441_7ed0);
    let mut pairs = Vec::new();
    for &goal in &goals {
        let starts = scene.start_states(goal);
        if starts.is_empty() {
            continue;
        }
        for _ in 0..EPISODES_PER_GOAL {
            let start = starts[rng.gen_range(0..starts.len())];
            walk(map, scene, &held_out, start, goal, &mut rng, &mut pairs);
        }
    }
    let mut calibration = crate::env::arrival::fit(&mut pairs);
    calibration.signal = SIGNAL.to_owned();
    Some(calibration)
}

/// One episode from `start`, recording `(1 − goal belief, at the goal)` at every step.
fn walk(
    map: &Map,
    scene: &Scene,
    held_out: &[Vec<Vec<u8>>],
    start: usize,
    goal: usize,
    rng: &mut ChaCha8Rng,
    pairs: &mut Vec<(f64, bool)>,
) {
    let limit = 2 * scene.distance(start, goal).unwrap_or(0) as usize + 20;
    let mut nav = map.start(goal);
    let mut state = start;
    let mut at_goal = 0;
    for _ in 0..limit {
        let frames = &held_out[state];
        let frame = &frames[rng.gen_range(0..frames.len())];
        let decision = map.step(&mut nav, frame, None);
        pairs.push((1.0 - f64::from(decision.goal_belief), state == goal));
        if state == goal {
            at_goal += 1;
            if at_goal >= STEPS_AT_GOAL {
                break;
            }
        }
        state = scene.step(state, decision.action);
    }
}

/// Per state, frames (version 2 at `resolution`) of views the map does not hold as they are:
/// its other views, or, for a state of one view, that view shifted each way.
fn held_out_frames(scene: &Scene, resolution: u32) -> Vec<Vec<Vec<u8>>> {
    (0..scene.len())
        .map(|state| {
            let others: Vec<Vec<u8>> = scene
                .state_views(state)
                .skip(1)
                .map(|view| preprocess_view(view, resolution))
                .collect();
            if !others.is_empty() {
                return others;
            }
            crate::env::arrival::variants(scene.view(state))
                .iter()
                .map(|view| preprocess_view(view, resolution))
                .collect()
        })
        .collect()
}
