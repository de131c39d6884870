//! Fitting a checkpoint's "arrived" signal ([`crate::domain::arrival`]): for every goal it was
//! trained on, the distance between a photo of the goal and every view of its rooms; a
//! logistic curve over that distance, and the distance threshold that keeps the highest recall
//! at a precision of at least [`TARGET_PRECISION`] (the target), moved halfway to the
//! next distance seen.
//!
//! A robot's camera at the goal never sees the goal's photo itself, so no pair compares a
//! photo with itself: the photos are each view of the goal's state, held out from the views it
//! is compared with, and each view's camera variants ([`variants`]).

use image::RgbImage;

use crate::domain::{ArrivalCalibration, ARRIVAL_SIGNAL};
use crate::scene::Scene;

use super::{preprocess_at, SceneFrames};

/// Precision the threshold must keep on the fitted pairs.
pub const TARGET_PRECISION: f64 = 0.95;

/// The mean absolute difference of two frames, 0–255.
pub fn frame_distance(a: &[u8], b: &[u8]) -> f64 {
    sum_abs_diff(a, b) as f64 / a.len().max(1) as f64
}

/// The sum of absolute differences of two frames of one length. Blocks of 16 pixels are summed
/// in 16-bit lanes (16 × 255 fits), which the compiler vectorises: 2 to 3 times the speed of
/// widening every pixel, and it runs once per view on every planner step and every
/// calibration pair.
pub fn sum_abs_diff(a: &[u8], b: &[u8]) -> u64 {
    assert_eq!(a.len(), b.len(), "frames of one length");
    let (blocks_a, blocks_b) = (a.chunks_exact(16), b.chunks_exact(16));
    let tail: u64 = (blocks_a.remainder().iter().zip(blocks_b.remainder()))
        .map(|(&p, &q)| u64::from(p.abs_diff(q)))
        .sum();
    let blocks: u64 = blocks_a
        .zip(blocks_b)
        .map(|(x, y)| {
            let mut block = 0u16;
            for i in 0..16 {
                block += (i16::from(x[i]) - i16::from(y[i])).unsigned_abs();
            }
            u64::from(block)
        })
        .sum();
    blocks + tail
}

/// The calibration of a policy trained towards `goals` (states of `scene`, whose views
/// `frames` holds at `preprocessing`). Each goal's photos are its state's views and their
/// [`variants`]; each photo is compared with every other view of the scene and every other
/// variant, and a pair is positive when both show the goal's state. `None` without goals.
pub fn calibrate(
    scene: &Scene,
    frames: &SceneFrames,
    preprocessing: u32,
    goals: &[usize],
) -> Option<ArrivalCalibration> {
    let goals: Vec<usize> = goals
        .iter()
        .copied()
        .filter(|&g| g < frames.state_count() && g < scene.len())
        .collect();
    if goals.is_empty() || frames.is_empty() {
        return None;
    }
    // (distance, at goal) for every pair.
    let mut pairs = Vec::new();
    for &goal in &goals {
        let varied: Vec<Vec<u8>> = scene
            .state_views(goal)
            .flat_map(variants)
            .map(|view| preprocess_at(&view, frames.resolution(), preprocessing))
            .collect();
        let views = (0..scene.state_views(goal).count()).map(|v| scene.view_index(goal, v));
        // A photo is a scene frame (its index) or a variant (past the scene's frames).
        let photos = views.chain((0..varied.len()).map(|k| frames.len() + k));
        let frame = |i: usize| match i.checked_sub(frames.len()) {
            None => frames.frame(i),
            Some(k) => varied[k].as_slice(),
        };
        for photo in photos {
            for other in (0..frames.len() + varied.len()).filter(|&i| i != photo) {
                let at_goal = other >= frames.len() || frames.state_of(other) == goal;
                pairs.push((frame_distance(frame(other), frame(photo)), at_goal));
            }
        }
    }
    Some(fit(&mut pairs))
}

/// What a camera a little off the one that took `view` sees: moved a centimetre or so
/// sideways, a hundredth of the width each way (edges repeated). Exposure is left as it is:
/// preprocessing 3 normalises it away, and at version 2 an exposure change is as far from the
/// goal's photo as a neighbouring state's view, so fitting on one would call the neighbours
/// arrived.
pub fn variants(view: &RgbImage) -> [RgbImage; 2] {
    let shift = i64::from((view.width() / 100).max(1));
    [shifted(view, shift), shifted(view, -shift)]
}

/// `view` moved `dx` pixels sideways, edges repeated.
fn shifted(view: &RgbImage, dx: i64) -> RgbImage {
    let width = i64::from(view.width());
    RgbImage::from_fn(view.width(), view.height(), |x, y| {
        *view.get_pixel((i64::from(x) - dx).clamp(0, width - 1) as u32, y)
    })
}

/// The calibration of labelled distances (sorted in place).
pub fn fit(pairs: &mut [(f64, bool)]) -> ArrivalCalibration {
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let positives = pairs.iter().filter(|p| p.1).count();
    // The threshold: sweep the distances upwards; at each distinct distance, everything at or
    // below it is called arrived. Keep the largest recall whose precision holds the target,
    // and failing that the best precision (ties: the smaller distance).
    let (mut best_at, mut best_key) = (0.0, (false, 0.0, 0.0));
    let (mut tp, mut called) = (0usize, 0usize);
    let mut i = 0;
    while i < pairs.len() {
        let d = pairs[i].0;
        while i < pairs.len() && pairs[i].0 == d {
            called += 1;
            tp += usize::from(pairs[i].1);
            i += 1;
        }
        let precision = tp as f64 / called as f64;
        let recall = tp as f64 / positives.max(1) as f64;
        let key = if precision >= TARGET_PRECISION {
            (true, recall, precision)
        } else {
            (false, precision, recall)
        };
        if key.partial_cmp(&best_key).is_some_and(|o| o.is_gt()) {
            (best_at, best_key) = (d, key);
        }
    }
    // Halfway to the next distance seen: no fitted pair moves, and a camera's noise around the
    // goal's frame gets the margin the data allow.
    let max_distance = pairs
        .iter()
        .find(|p| p.0 > best_at)
        .map_or(best_at, |next| (best_at + next.0) / 2.0);
    let (tp, called) = pairs
        .iter()
        .filter(|p| p.0 <= max_distance)
        .fold((0, 0), |(tp, n), p| (tp + usize::from(p.1), n + 1));
    // The curve: logistic regression of "at goal" on the distance by Newton's method, weighted
    // so both classes count equally (positives are one in every state count).
    let (bias, slope) = logistic(pairs, positives);
    let mut calibration = ArrivalCalibration {
        signal: ARRIVAL_SIGNAL.to_owned(),
        bias,
        slope,
        threshold: 0.0,
        max_distance,
        precision: Some(tp as f64 / called.max(1) as f64),
        recall: Some(tp as f64 / positives.max(1) as f64),
        pairs: pairs.len() as u64,
        positives: positives as u64,
        reached_target_precision: Some(best_key.0),
    };
    calibration.threshold = calibration.probability(max_distance);
    calibration
}

/// `(bias, slope)` of a class-balanced logistic regression; a separable set (the usual case in
/// a simulator, where the goal state's frame is the goal's exactly) has no finite optimum, so
/// the weights are held back by a small ridge penalty.
fn logistic(pairs: &[(f64, bool)], positives: usize) -> (f64, f64) {
    let negatives = pairs.len() - positives;
    if positives == 0 || negatives == 0 {
        return (if positives == 0 { -10.0 } else { 10.0 }, 0.0);
    }
    let (wp, wn) = (0.5 / positives as f64, 0.5 / negatives as f64);
    let ridge = 1e-3;
    let (mut b, mut s) = (0.0f64, 0.0f64);
    for _ in 0..50 {
        let (mut gb, mut gs, mut hbb, mut hbs, mut hss) = (0.0, 0.0, ridge, 0.0, ridge);
        for &(d, y) in pairs {
            let w = if y { wp } else { wn };
            let p = 1.0 / (1.0 + (-(b + s * d)).exp());
            let e = p - f64::from(u8::from(y));
            gb += w * e;
            gs += w * e * d;
            let h = w * p * (1.0 - p);
            hbb += h;
            hbs += h * d;
            hss += h * d * d;
        }
        gb += ridge * b;
        gs += ridge * s;
        let det = hbb * hss - hbs * hbs;
        if !(det.is_finite() && det > 0.0) {
            break;
        }
        let (db, ds) = ((hss * gb - hbs * gs) / det, (hbb * gs - hbs * gb) / det);
        b -= db;
        s -= ds;
        if db.abs() + ds.abs() < 1e-9 {
            break;
        }
    }
    (b, s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the plain sum, over lengths around the 16-pixel blocks and the extremes.
    #[test]
    fn the_blocked_sum_is_the_plain_sum() {
        for len in [0, 1, 15, 16, 17, 33, 2304, 2309] {
            let a: Vec<u8> = (0..len).map(|i| (i * 37 % 256) as u8).collect();
            let b: Vec<u8> = (0..len)
                .map(|i| if i % 3 == 0 { 255 } else { (i * 11 % 7) as u8 })
                .collect();
            let plain: u64 = a
                .iter()
                .zip(&b)
                .map(|(&p, &q)| u64::from(p.abs_diff(q)))
                .sum();
            assert_eq!(sum_abs_diff(&a, &b), plain, "length {len}");
        }
        assert_eq!(sum_abs_diff(&[0; 16], &[255; 16]), 16 * 255);
    }

    fn tiny() -> Scene {
        crate::scene::render::generate(
            "tiny",
            &crate::scene::render::RenderOptions {
                width: 48,
                height: 36,
                ..Default::default()
            },
        )
        .unwrap()
    }

    /// One view a state: each goal's photos are its view and the view's two variants, each
    /// compared with everything but itself, so the positives are the 3 × 2 pairs among them
    /// and none is a photo against itself.
    #[test]
    fn no_photo_is_compared_with_itself() {
        let scene = tiny();
        let frames = SceneFrames::new(&scene, 24);
        let goals = [0, 5];
        let calibration = calibrate(&scene, &frames, 2, &goals).unwrap();
        assert_eq!(calibration.positives, 6 * goals.len() as u64);
        let candidates = frames.len() + 2;
        assert_eq!(
            calibration.pairs,
            (3 * (candidates - 1) * goals.len()) as u64
        );
        // The positives are a camera's variants, never at distance 0, so the threshold
        // leaves them room.
        assert!(calibration.max_distance > 0.0, "{calibration:?}");
    }

    /// A variant of the goal's view is arrived, and every other state's view is not, at
    /// preprocessing 2 and 3: the tiny room's views are far apart at 24 px.
    #[test]
    fn a_variant_of_the_goal_is_arrived_and_other_states_are_not() {
        let scene = tiny();
        let goal = 3;
        for preprocessing in [2, 3] {
            let frames = SceneFrames::at_version(&scene, 24, preprocessing);
            let calibration = calibrate(&scene, &frames, preprocessing, &[goal]).unwrap();
            assert_eq!(calibration.reached_target_precision, Some(true));
            let photo = frames.frame(goal);
            for variant in variants(scene.view(goal)) {
                let d = frame_distance(&preprocess_at(&variant, 24, preprocessing), photo);
                assert!(
                    d > 0.0 && d <= calibration.max_distance,
                    "{d} {calibration:?}"
                );
            }
            for state in (0..scene.len()).filter(|&s| s != goal) {
                let d = frame_distance(frames.frame(state), photo);
                assert!(
                    d > calibration.max_distance,
                    "state {state}: {d} {calibration:?}"
                );
            }
        }
    }
}
