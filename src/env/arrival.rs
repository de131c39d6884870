//! Fitting a checkpoint's "arrived" signal ([`crate::domain::arrival`]): on every state of its
//! rooms against every goal it was trained on, the distance between the state's frame and the
//! goal's; a logistic curve over that distance, and the distance threshold that keeps the
//! highest recall at a precision of at least [`TARGET_PRECISION`] (the target), moved
//! halfway to the next distance seen.

use crate::domain::{ArrivalCalibration, ARRIVAL_SIGNAL};

use super::SceneFrames;

/// Precision the threshold must keep on the fitted pairs.
pub const TARGET_PRECISION: f64 = 0.95;

/// The mean absolute difference of two frames, 0–255.
pub fn frame_distance(a: &[u8], b: &[u8]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let total: u64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| u64::from(x.abs_diff(*y)))
        .sum();
    total as f64 / a.len().max(1) as f64
}

/// The calibration of a policy trained towards `goals` (states of `frames`' scene), fitted on
/// every (view, goal) pair, the goal's best view against every view of every state: a view is
/// at the goal when it shows the goal state, so a state's other views are the positives that
/// differ from the goal image. `None` without goals.
pub fn calibrate(frames: &SceneFrames, goals: &[usize]) -> Option<ArrivalCalibration> {
    let goals: Vec<usize> = goals
        .iter()
        .copied()
        .filter(|&g| g < frames.state_count())
        .collect();
    if goals.is_empty() || frames.is_empty() {
        return None;
    }
    // (distance, at goal) for every pair.
    let mut pairs = Vec::with_capacity(frames.len() * goals.len());
    for &goal in &goals {
        let goal_frame = frames.frame(goal);
        for index in 0..frames.len() {
            pairs.push((
                frame_distance(frames.frame(index), goal_frame),
                frames.state_of(index) == goal,
            ));
        }
    }
    Some(fit(&mut pairs))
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
