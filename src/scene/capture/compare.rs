//! A scene built from a capture against the exact grid of the same room: which captured
//! state is which exact one, whether their moves agree, and how near each view is.
//!
//! The two grids may differ by a quarter turn and a whole number of cells (a COLMAP model's
//! axes are arbitrary), so the match is the rotation and shift that pair the most states by
//! cell and heading.

use std::collections::HashMap;

use serde::Serialize;

use crate::scene::{Action, Scene};

#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Quarter turns and shift (cells) that carry captured cells onto exact ones.
    pub quarter_turns: u8,
    pub shift: [i64; 2],
    pub exact_states: usize,
    pub captured_states: usize,
    /// Captured states with an exact counterpart.
    pub matched: usize,
    /// For each captured state, its exact state (None: no counterpart).
    #[serde(skip)]
    pub to_exact: Vec<Option<usize>>,
    /// (state, action) pairs whose outcome agrees (the exact successor's counterpart, or
    /// blocked where the exact successor has none), and all pairs.
    pub transitions_equal: usize,
    pub transitions: usize,
    /// Moves the capture has that the exact grid blocks, and moves between captured states
    /// the exact grid has but the capture blocks.
    pub extra_moves: usize,
    pub missing_moves: usize,
    /// Mean absolute difference (0..255) of each matched view from its exact view: median,
    /// 95th percentile and largest.
    pub view_difference: [f64; 3],
    /// Share of matched views whose nearest exact view (of all the exact room's) is their own.
    pub views_nearest_own: f64,
}

fn key(grid: f32, x: f32, z: f32) -> (i64, i64) {
    ((x / grid).round() as i64, (z / grid).round() as i64)
}

/// Rotates a cell by quarter turns (clockwise seen from above: +z to +x) about the origin.
fn turn((i, j): (i64, i64), quarters: u8) -> (i64, i64) {
    match quarters % 4 {
        0 => (i, j),
        1 => (j, -i),
        2 => (-i, -j),
        _ => (-j, i),
    }
}

/// Mean absolute difference of two same-sized images, 0..255.
pub fn mean_difference(a: &image::RgbImage, b: &image::RgbImage) -> f64 {
    let total: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, y)| u64::from(x.abs_diff(*y)))
        .sum();
    total as f64 / a.as_raw().len().max(1) as f64
}

pub fn compare(captured: &Scene, exact: &Scene) -> Comparison {
    let (gc, ge) = (captured.grid_size(), exact.grid_size());
    let exact_index: HashMap<CellKey, usize> = exact
        .poses()
        .iter()
        .enumerate()
        .map(|(s, p)| ((key(ge, p.x, p.z), p.heading), s))
        .collect();
    let captured_cells: Vec<CellKey> = captured
        .poses()
        .iter()
        .map(|p| (key(gc, p.x, p.z), p.heading))
        .collect();
    let (matched, quarters, shift) = best_alignment(&captured_cells, exact, &exact_index);
    let to_exact: Vec<Option<usize>> = captured_cells
        .iter()
        .map(|(cell, heading)| {
            let t = turn(*cell, quarters);
            let h = (heading + 90 * u16::from(quarters)) % 360;
            exact_index
                .get(&((t.0 + shift.0, t.1 + shift.1), h))
                .copied()
        })
        .collect();
    let (equal, total, extra, missing) = transition_agreement(captured, exact, &to_exact);
    let (mut differences, nearest_own) = view_differences(captured, exact, &to_exact);
    differences.sort_by(f64::total_cmp);
    let at = |q: f64| {
        if differences.is_empty() {
            f64::NAN
        } else {
            differences
                [((q * differences.len() as f64).ceil() as usize).clamp(1, differences.len()) - 1]
        }
    };
    Comparison {
        quarter_turns: quarters,
        shift: [shift.0, shift.1],
        exact_states: exact.len(),
        captured_states: captured.len(),
        matched,
        to_exact,
        transitions_equal: equal,
        transitions: total,
        extra_moves: extra,
        missing_moves: missing,
        view_difference: [
            at(0.5),
            at(0.95),
            differences.last().copied().unwrap_or(f64::NAN),
        ],
        views_nearest_own: nearest_own as f64 / differences.len().max(1) as f64,
    }
}

type CellKey = ((i64, i64), u16);

/// The quarter turns and shift that put the most captured states on exact ones of the same
/// heading: (how many, quarter turns, shift). The anchor is the first captured cell, tried on
/// every exact cell.
fn best_alignment(
    captured_cells: &[CellKey],
    exact: &Scene,
    exact_index: &HashMap<CellKey, usize>,
) -> (usize, u8, (i64, i64)) {
    let ge = exact.grid_size();
    let mut best = (0usize, 0u8, (0i64, 0i64));
    let exact_cells: Vec<(i64, i64)> = exact.poses().iter().map(|p| key(ge, p.x, p.z)).collect();
    let anchor = captured_cells[0].0;
    for quarters in 0..4u8 {
        let turned = turn(anchor, quarters);
        let mut shifts: Vec<(i64, i64)> = exact_cells
            .iter()
            .map(|c| (c.0 - turned.0, c.1 - turned.1))
            .collect();
        shifts.sort_unstable();
        shifts.dedup();
        for shift in shifts {
            let matched = captured_cells
                .iter()
                .filter(|(cell, heading)| {
                    let t = turn(*cell, quarters);
                    let h = (heading + 90 * u16::from(quarters)) % 360;
                    exact_index.contains_key(&((t.0 + shift.0, t.1 + shift.1), h))
                })
                .count();
            if matched > best.0 {
                best = (matched, quarters, shift);
            }
        }
    }
    best
}

/// Of the matched states' moves: (the same in both, all, only the captured scene's, only the
/// exact scene's).
fn transition_agreement(
    captured: &Scene,
    exact: &Scene,
    to_exact: &[Option<usize>],
) -> (usize, usize, usize, usize) {
    let mut from_exact = vec![None; exact.len()];
    for (c, e) in to_exact.iter().enumerate() {
        if let Some(e) = e {
            from_exact[*e] = Some(c);
        }
    }
    let (mut equal, mut total, mut extra, mut missing) = (0, 0, 0, 0);
    for (c, e) in to_exact.iter().enumerate() {
        let Some(e) = *e else { continue };
        for action in Action::ALL {
            total += 1;
            let ours = captured.transitions()[c][action.index()].map(|s| s as usize);
            let theirs =
                exact.transitions()[e][action.index()].and_then(|s| from_exact[s as usize]);
            if ours == theirs {
                equal += 1;
            } else if ours.is_some() && exact.transitions()[e][action.index()].is_none() {
                extra += 1;
            } else if ours.is_none() && theirs.is_some() {
                missing += 1;
            }
        }
    }
    (equal, total, extra, missing)
}

/// The mean difference of each matched view from its exact one, and how many matched views
/// are nearer their own exact view than any other.
fn view_differences(
    captured: &Scene,
    exact: &Scene,
    to_exact: &[Option<usize>],
) -> (Vec<f64>, usize) {
    let mut differences = Vec::new();
    let mut nearest_own = 0usize;
    // Which exact view is nearest is judged on 40×30 thumbnails: every pair is compared.
    let thumb = |v: &image::RgbImage| image::imageops::thumbnail(v, 40, 30);
    let exact_thumbs: Vec<image::RgbImage> = exact.views().map(thumb).collect();
    for (c, e) in to_exact.iter().enumerate() {
        let Some(e) = *e else { continue };
        let view = captured.view(c);
        if view.dimensions() != exact.view(e).dimensions() {
            continue;
        }
        differences.push(mean_difference(view, exact.view(e)));
        let small = thumb(view);
        let own = mean_difference(&small, &exact_thumbs[e]);
        let beaten = (0..exact.len())
            .filter(|&o| o != e)
            .any(|o| mean_difference(&small, &exact_thumbs[o]) < own);
        if !beaten {
            nearest_own += 1;
        }
    }
    (differences, nearest_own)
}

impl std::fmt::Display for Comparison {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "states {} of the exact {} ({} matched, turned {}×90°, shifted {:?}); transitions equal {}/{} ({} extra, {} missing); view difference median {:.1}, p95 {:.1}, max {:.1} grey levels; nearest exact view is its own for {:.0}%",
            self.captured_states,
            self.exact_states,
            self.matched,
            self.quarter_turns,
            self.shift,
            self.transitions_equal,
            self.transitions,
            self.extra_moves,
            self.missing_moves,
            self.view_difference[0],
            self.view_difference[1],
            self.view_difference[2],
            self.views_nearest_own * 100.0
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::render::{generate, RenderOptions};
    use crate::scene::Pose;

    /// The bathroom: no quarter turn maps its free cells onto themselves, so the turn that
    /// pairs a turned copy with it is one.
    fn room() -> Scene {
        let options = RenderOptions {
            width: 32,
            height: 24,
            ..RenderOptions::default()
        };
        generate("bathroom", &options).unwrap()
    }

    /// `scene` with its poses, moves and views replaced as given.
    fn rebuilt(
        scene: &Scene,
        poses: Vec<Pose>,
        next: Vec<[Option<u32>; 4]>,
        views: Vec<image::RgbImage>,
    ) -> Scene {
        Scene::on_grid("test", "test", poses, next, views, scene.grid_size()).unwrap()
    }

    fn views(scene: &Scene) -> Vec<image::RgbImage> {
        scene.views().cloned().collect()
    }

    #[test]
    fn a_scene_against_itself_agrees_everywhere() {
        let exact = room();
        let c = compare(&exact, &exact);
        assert_eq!((c.quarter_turns, c.shift), (0, [0, 0]));
        assert_eq!(c.matched, exact.len());
        assert_eq!(c.to_exact, (0..exact.len()).map(Some).collect::<Vec<_>>());
        assert_eq!(
            (c.transitions_equal, c.transitions),
            (exact.len() * 4, exact.len() * 4)
        );
        assert_eq!((c.extra_moves, c.missing_moves), (0, 0));
        assert_eq!(c.view_difference, [0.0, 0.0, 0.0]);
        assert_eq!(c.views_nearest_own, 1.0);
    }

    #[test]
    fn a_turned_shifted_copy_is_found_and_paired_state_for_state() {
        let exact = room();
        let g = exact.grid_size();
        // A quarter turn clockwise (+z to +x) and a shift of (3, -2) cells.
        let poses = exact
            .poses()
            .iter()
            .map(|p| {
                let (i, j) = key(g, p.x, p.z);
                let (ti, tj) = turn((i, j), 1);
                Pose {
                    x: (ti + 3) as f32 * g,
                    z: (tj - 2) as f32 * g,
                    heading: (p.heading + 90) % 360,
                }
            })
            .collect();
        let moved = rebuilt(&exact, poses, exact.transitions().to_vec(), views(&exact));
        let c = compare(&moved, &exact);
        assert_eq!(c.quarter_turns, 3, "{c:?}");
        assert_eq!(c.to_exact, (0..exact.len()).map(Some).collect::<Vec<_>>());
        assert_eq!(c.transitions_equal, c.transitions);
    }

    #[test]
    fn a_move_removed_is_missing_and_a_move_through_a_wall_is_extra() {
        let exact = room();
        let forward = Action::MoveForward.index();
        let open = (0..exact.len())
            .find(|&s| exact.transitions()[s][forward].is_some())
            .unwrap();
        let blocked = (0..exact.len())
            .find(|&s| exact.transitions()[s][forward].is_none())
            .unwrap();
        let mut next = exact.transitions().to_vec();
        next[open][forward] = None;
        next[blocked][forward] = Some(open as u32);
        let edited = rebuilt(&exact, exact.poses().to_vec(), next, views(&exact));
        let c = compare(&edited, &exact);
        assert_eq!((c.extra_moves, c.missing_moves), (1, 1), "{c:?}");
        assert_eq!(c.transitions_equal, c.transitions - 2);
    }

    #[test]
    fn a_view_of_another_state_is_far_and_not_nearest_its_own() {
        let exact = room();
        let mut swapped = views(&exact);
        swapped.swap(0, 21);
        let edited = rebuilt(
            &exact,
            exact.poses().to_vec(),
            exact.transitions().to_vec(),
            swapped,
        );
        let c = compare(&edited, &exact);
        let expected = mean_difference(exact.view(0), exact.view(21));
        assert!(expected > 5.0, "{expected}");
        assert_eq!(c.view_difference[2], expected);
        let own = 1.0 - 2.0 / exact.len() as f64;
        assert!(
            (c.views_nearest_own - own).abs() < 1e-9,
            "{}",
            c.views_nearest_own
        );
    }
}
