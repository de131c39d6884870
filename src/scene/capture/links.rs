//! Which neighbouring cells are linked: those the walk crossed between, and those the capture
//! shows nothing between.
//!
//! Evidence lives on a fine lattice of fifth-cells over the floor. A 3-D point (a depth pixel,
//! a `points3D` entry) between knee and head height marks its fifth-cell occupied; the ray from
//! the camera that saw it to the point marks every fifth-cell it passes over in that height
//! band seen free. Between two neighbouring cells the corridor is the band of fifth-cells from
//! 0.1 to 0.9 of the way, 0.3 cells to either side of the line between the centres: three
//! points in it block the move (see below); without them, the move is "seen clear" when three quarters of
//! the corridor was seen free twice, and rests on "no evidence" otherwise. Points count as an
//! obstacle only when they are at least a twentieth of the rays that passed the corridor:
//! a pose a few millimetres off scatters a few stray points where thousands of rays pass.

use std::collections::{HashMap, HashSet};

use super::report::Evidence;

/// A pair of 4-neighbouring cells, the smaller first.
pub type Edge = ((i64, i64), (i64, i64));

pub fn edge(a: (i64, i64), b: (i64, i64)) -> Edge {
    if a <= b {
        (a, b)
    } else {
        (b, a)
    }
}

/// Fifth-cells per cell.
const FINE: f64 = 5.0;

/// The edges crossed by a walk through continuous cell coordinates (cell (i, j) covers
/// [i − ½, i + ½) × [j − ½, j + ½)). A step of more than two cells between two frames is a
/// tracking jump, not a walk, and links nothing.
pub fn walked(path: &[[f64; 2]]) -> HashSet<Edge> {
    let mut edges = HashSet::new();
    for pair in path.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        if ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt() > 2.0 {
            continue;
        }
        traverse(a, b, 1.0, |from, to| {
            edges.insert(edge(from, to));
        });
    }
    edges
}

/// Walks the lattice of squares of side `side` (square k covers [k·side − ½, (k+1)·side − ½))
/// from `a` to `b` in cell coordinates, calling `step(from, to)` at every crossing.
fn traverse(a: [f64; 2], b: [f64; 2], side: f64, mut step: impl FnMut((i64, i64), (i64, i64))) {
    let index = |v: f64| ((v + 0.5) / side).floor() as i64;
    let (mut cx, mut cz) = (index(a[0]), index(a[1]));
    let (ex, ez) = (index(b[0]), index(b[1]));
    let (dx, dz) = (b[0] - a[0], b[1] - a[1]);
    let axis = |start: f64, d: f64, cell: i64| -> (i64, f64, f64) {
        if d > 0.0 {
            (1, (((cell + 1) as f64) * side - 0.5 - start) / d, side / d)
        } else if d < 0.0 {
            (-1, ((cell as f64) * side - 0.5 - start) / d, -side / d)
        } else {
            (0, f64::INFINITY, f64::INFINITY)
        }
    };
    let (sx, mut tx, dtx) = axis(a[0], dx, cx);
    let (sz, mut tz, dtz) = axis(a[1], dz, cz);
    let limit = (ex - cx).abs() + (ez - cz).abs();
    for _ in 0..limit {
        let from = (cx, cz);
        if tx < tz {
            cx += sx;
            tx += dtx;
        } else {
            cz += sz;
            tz += dtz;
        }
        step(from, (cx, cz));
    }
}

/// Occupied and seen-free counts per fifth-cell.
#[derive(Debug, Default)]
pub struct Evidence2d {
    occupied: HashMap<(i64, i64), u32>,
    free: HashMap<(i64, i64), u32>,
}

/// A point seen from a camera, in cell coordinates on the floor and metres above it.
#[derive(Debug, Clone, Copy)]
pub struct Sighting {
    pub camera: [f64; 2],
    pub camera_height: f64,
    pub point: [f64; 2],
    pub point_height: f64,
}

impl Evidence2d {
    /// Counts sightings whose points lie in the band of heights `band` (metres above the floor).
    pub fn from_sightings(sightings: &[Sighting], band: (f64, f64)) -> Evidence2d {
        let mut evidence = Evidence2d::default();
        let fine = |v: f64| ((v + 0.5) * FINE).floor() as i64;
        for s in sightings {
            let in_band = |h: f64| h >= band.0 && h <= band.1;
            if in_band(s.point_height) {
                *evidence
                    .occupied
                    .entry((fine(s.point[0]), fine(s.point[1])))
                    .or_default() += 1;
            }
            // The part of the ray within the band, as fractions of the way to the point.
            let (h0, h1) = (s.camera_height, s.point_height);
            let (mut t0, mut t1) = (0.0f64, 1.0f64);
            if (h1 - h0).abs() > 1e-9 {
                let ta = (band.0 - h0) / (h1 - h0);
                let tb = (band.1 - h0) / (h1 - h0);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            } else if !in_band(h0) {
                continue;
            }
            if t1 <= t0 {
                continue;
            }
            let at = |t: f64| {
                [
                    s.camera[0] + (s.point[0] - s.camera[0]) * t,
                    s.camera[1] + (s.point[1] - s.camera[1]) * t,
                ]
            };
            let end = (fine(s.point[0]), fine(s.point[1]));
            let free = &mut evidence.free;
            let (a, b) = (at(t0), at(t1));
            let first = (fine(a[0]), fine(a[1]));
            if first != end {
                *free.entry(first).or_default() += 1;
            }
            traverse(a, b, 1.0 / FINE, |_, to| {
                if to != end {
                    *free.entry(to).or_default() += 1;
                }
            });
        }
        evidence
    }

    /// What the capture shows between two neighbouring cells.
    pub fn between(&self, (a, b): Edge) -> Evidence {
        // Along the edge's axis from 0.1 to 0.9 of the way, ±0.3 cells across it.
        let along_x = a.1 == b.1;
        let (lo, across) = if along_x { (a.0, a.1) } else { (a.1, a.0) };
        let base = |c: i64| c * FINE as i64;
        let mut occupied = 0;
        let (mut seen, mut total, mut passed) = (0, 0, 0);
        for along in base(lo) + 3..=base(lo) + 6 {
            for side in base(across) + 1..=base(across) + 3 {
                let key = if along_x {
                    (along, side)
                } else {
                    (side, along)
                };
                occupied += self.occupied.get(&key).copied().unwrap_or(0);
                total += 1;
                let free = self.free.get(&key).copied().unwrap_or(0);
                passed += free;
                if free >= 2 {
                    seen += 1;
                }
            }
        }
        // Noise (a pose a little off) leaves stray points where many rays passed: an obstacle
        // is where points are a real share of the sightings, not a few among thousands.
        if occupied >= 3 && occupied * 20 >= passed {
            Evidence::Blocked
        } else if seen * 4 >= total * 3 {
            Evidence::SeenClear
        } else {
            Evidence::NoEvidence
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_walk_links_the_cells_it_crosses() {
        let edges = walked(&[[0.1, 0.0], [1.1, 0.1], [1.0, 1.9], [5.0, 5.0]]);
        let expected: HashSet<Edge> = [
            edge((0, 0), (1, 0)),
            edge((1, 0), (1, 1)),
            edge((1, 1), (1, 2)),
        ]
        .into_iter()
        .collect();
        assert_eq!(edges, expected);
    }

    #[test]
    fn a_wall_between_cells_blocks_and_a_clear_view_links() {
        let mut sightings = Vec::new();
        // A wall half-way between (0, 0) and (1, 0), seen from (-2, 0).
        for k in 0..10 {
            let z = -0.3 + 0.06 * k as f64;
            sightings.push(Sighting {
                camera: [-2.0, 0.0],
                camera_height: 1.1,
                point: [0.5, z],
                point_height: 0.5,
            });
        }
        // Floor points far along +z, seen from (0, -2) over the cells (0, 0) and (0, 1).
        for k in 0..10 {
            let x = -0.25 + 0.05 * k as f64;
            for _ in 0..2 {
                sightings.push(Sighting {
                    camera: [x, -2.0],
                    camera_height: 1.1,
                    point: [x, 4.0],
                    point_height: 0.0,
                });
            }
        }
        let evidence = Evidence2d::from_sightings(&sightings, (0.08, 1.4));
        assert_eq!(evidence.between(edge((0, 0), (1, 0))), Evidence::Blocked);
        assert_eq!(evidence.between(edge((0, 0), (0, 1))), Evidence::SeenClear);
        assert_eq!(evidence.between(edge((3, 3), (3, 4))), Evidence::NoEvidence);
    }
}
