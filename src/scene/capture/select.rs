//! Choosing one frame per (cell, heading).
//!
//! A frame is a candidate for the cell whose centre is nearest and the grid heading nearest
//! to its own, when it is within the tolerances (offset from the centre, heading error) and
//! covers at least [`MIN_COVERAGE`] of the view once turned to that heading. Of a slot's
//! candidates, those whose brightness jumps against their neighbours in the capture (an
//! exposure change) or whose sharpness is under [`BLUR_SHARE`] of the slot's sharpest are
//! passed over while others remain; of the rest, the one nearest in pose wins.

use std::collections::BTreeMap;

use super::frames::Look;

/// Least share of a view a chosen frame must cover.
pub const MIN_COVERAGE: f64 = 0.85;
/// A candidate under this share of its slot's sharpest is blurred.
pub const BLUR_SHARE: f64 = 0.6;
/// Brightness ratio to the capture's neighbouring frames beyond which a frame's exposure
/// changed.
pub const EXPOSURE_JUMP: f64 = 1.15;

/// A frame placed on the grid.
#[derive(Debug, Clone, Copy)]
pub struct Placed {
    pub cell: (i64, i64),
    /// Distance from the cell's centre, cells.
    pub offset: f64,
    /// Index 0..4 of the nearest grid heading (0, 90, 180, 270).
    pub heading: usize,
    /// Degrees from that heading.
    pub heading_error: f64,
    /// Share of the view it covers at that heading.
    pub coverage: f64,
}

pub struct Limits {
    pub max_offset: f64,
    pub max_heading_error: f64,
    /// Views a slot keeps: its chosen frame and the nearest of its other candidates.
    pub max_views: usize,
}

/// Why a frame is not a candidate, if it is not.
pub fn refusal(placed: &Placed, limits: &Limits) -> Option<String> {
    if placed.offset > limits.max_offset {
        Some(format!(
            "off the grid: {:.2} cells from the nearest cell centre (limit {:.2})",
            placed.offset, limits.max_offset
        ))
    } else if placed.heading_error > limits.max_heading_error {
        Some(format!(
            "heading off: {:.1}° from the nearest grid heading (limit {:.1}°)",
            placed.heading_error, limits.max_heading_error
        ))
    } else if placed.coverage < MIN_COVERAGE {
        Some(format!(
            "does not cover the view: {:.0}% of it once levelled (at least {:.0}% needed), tilted or rolled",
            placed.coverage * 100.0,
            MIN_COVERAGE * 100.0
        ))
    } else {
        None
    }
}

/// Whether each frame's brightness jumped against the frames around it in capture order.
pub fn exposure_jumps(looks: &[Look]) -> Vec<bool> {
    (0..looks.len())
        .map(|i| {
            let mut around: Vec<f64> = (i.saturating_sub(3)..(i + 4).min(looks.len()))
                .filter(|&k| k != i)
                .map(|k| looks[k].brightness)
                .collect();
            if around.is_empty() {
                return false;
            }
            around.sort_by(f64::total_cmp);
            let typical = around[around.len() / 2].max(1.0);
            let ratio = looks[i].brightness.max(1.0) / typical;
            !(1.0 / EXPOSURE_JUMP..=EXPOSURE_JUMP).contains(&ratio)
        })
        .collect()
}

/// The outcome for one slot: the chosen frame, and each other candidate with its reason for
/// not being chosen.
pub struct SlotChoice {
    pub chosen: usize,
    pub passed_over: Vec<(usize, String)>,
}

/// How far a frame is from its slot's exact pose, each tolerance counting one.
pub fn cost(placed: &Placed, limits: &Limits) -> f64 {
    placed.offset / limits.max_offset.max(1e-9)
        + placed.heading_error / limits.max_heading_error.max(1e-9)
}

/// Chooses per slot among candidates (frame indices).
pub fn choose(
    slots: &BTreeMap<((i64, i64), usize), Vec<usize>>,
    placed: &[Placed],
    looks: &[Look],
    jumps: &[bool],
    labels: &[String],
    limits: &Limits,
) -> BTreeMap<((i64, i64), usize), SlotChoice> {
    let cost = |f: usize| cost(&placed[f], limits);
    slots
        .iter()
        .map(|(&slot, candidates)| {
            let sharpest = candidates
                .iter()
                .map(|&f| looks[f].sharpness)
                .fold(0.0, f64::max);
            let blurred = |f: usize| looks[f].sharpness < BLUR_SHARE * sharpest;
            let rank = |f: usize| (jumps[f], blurred(f));
            let chosen = *candidates
                .iter()
                .min_by(|&&a, &&b| rank(a).cmp(&rank(b)).then(cost(a).total_cmp(&cost(b))))
                .expect("a slot has a candidate");
            let passed_over = candidates
                .iter()
                .filter(|&&f| f != chosen)
                .map(|&f| {
                    let why = if jumps[f] && !jumps[chosen] {
                        "exposure jump: its brightness jumps against the frames around it"
                    } else if blurred(f) && !blurred(chosen) {
                        "blurred: under 60% of the sharpest frame of its cell and heading"
                    } else {
                        "not chosen: another frame of its cell and heading is nearer in pose"
                    };
                    (f, format!("{why} ({} was chosen)", labels[chosen]))
                })
                .collect();
            (
                slot,
                SlotChoice {
                    chosen,
                    passed_over,
                },
            )
        })
        .collect()
}
