//! The grid laid on the floor: its axes (a yaw about up) and origin, fitted so that the frames
//! sit near cell centres and headings.
//!
//! A person who turns in place at points about a cell apart leaves frames clustered on a
//! lattice; a robot driving along the room's axes leaves headings near multiples of 90°. The
//! fit maximises, over the yaw (the lattice repeats every 90°), how tightly the frames'
//! positions gather modulo a cell on both axes and their headings modulo 90° (the lengths of
//! the circular means), then places the origin at the positions' circular mean.

use std::f64::consts::TAU;

use super::floor::V3;

/// The floor's frame: metres, up, and the grid's axes and origin.
#[derive(Debug, Clone, Copy)]
pub struct Grid {
    pub up: V3,
    /// Horizontal reference axes before the yaw: `ref_z` is the first of the world's +Y, −Z,
    /// +X that is not near vertical, `ref_x = ref_z × up`.
    pub ref_x: V3,
    pub ref_z: V3,
    /// Heading 0 of the grid, clockwise from `ref_z` towards `ref_x`, radians.
    pub yaw: f64,
    /// Where cell (0, 0)'s centre is, in grid-axis coordinates (metres).
    pub origin: [f64; 2],
    pub cell: f64,
    /// Height of the floor along `up`, metres, when known.
    pub floor: Option<f64>,
}

/// Horizontal reference axes for `up`.
pub fn reference_axes(up: &V3) -> (V3, V3) {
    let candidates = [V3::y(), -V3::z(), V3::x()];
    let ref_z = candidates
        .iter()
        .map(|c| c - up * c.dot(up))
        .find(|h| h.norm() > 0.7)
        .unwrap_or_else(|| {
            let c = V3::x();
            c - up * c.dot(up)
        })
        .normalize();
    (ref_z.cross(up), ref_z)
}

impl Grid {
    /// Unit vectors of the grid's +x and +z (heading 90 and 0).
    pub fn axes(&self) -> (V3, V3) {
        let (s, c) = self.yaw.sin_cos();
        let z = self.ref_z * c + self.ref_x * s;
        let x = self.ref_x * c - self.ref_z * s;
        (x, z)
    }

    /// Grid-axis coordinates (metres) of a world point in metres.
    pub fn planar(&self, p: &V3) -> [f64; 2] {
        let (x, z) = self.axes();
        [p.dot(&x), p.dot(&z)]
    }

    /// Heading of a direction, degrees clockwise from the grid's +z, in [0, 360).
    pub fn heading_degrees(&self, d: &V3) -> f64 {
        let (x, z) = self.axes();
        d.dot(&x).atan2(d.dot(&z)).to_degrees().rem_euclid(360.0)
    }

    /// Continuous cell coordinates of planar ones.
    pub fn cell_coordinates(&self, planar: [f64; 2]) -> [f64; 2] {
        [
            (planar[0] - self.origin[0]) / self.cell,
            (planar[1] - self.origin[1]) / self.cell,
        ]
    }

    /// A heading's direction in the world.
    pub fn direction(&self, heading_degrees: f64) -> V3 {
        let (x, z) = self.axes();
        let (s, c) = heading_degrees.to_radians().sin_cos();
        z * c + x * s
    }
}

/// Mean of unit phasors: (length 0..1, angle).
fn circular_mean(angles: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut s, mut c, mut n) = (0.0, 0.0, 0usize);
    for a in angles {
        s += a.sin();
        c += a.cos();
        n += 1;
    }
    if n == 0 {
        return (0.0, 0.0);
    }
    let (s, c) = (s / n as f64, c / n as f64);
    ((s * s + c * c).sqrt(), s.atan2(c))
}

/// How well a yaw lines the frames up, and the origin it implies.
fn score(
    positions: &[[f64; 2]],
    headings: &[f64],
    yaw: f64,
    cell: f64,
    use_headings: bool,
) -> (f64, [f64; 2]) {
    let (s, c) = yaw.sin_cos();
    // Grid axes in reference coordinates: z = (sin, cos), x = (cos, −sin).
    let gx = |p: &[f64; 2]| p[0] * c - p[1] * s;
    let gz = |p: &[f64; 2]| p[0] * s + p[1] * c;
    let (rx, ax) = circular_mean(positions.iter().map(|p| TAU * gx(p) / cell));
    let (rz, az) = circular_mean(positions.iter().map(|p| TAU * gz(p) / cell));
    let rh = if use_headings {
        circular_mean(headings.iter().map(|h| 4.0 * (h - yaw))).0
    } else {
        0.0
    };
    (rx + rz + rh, [ax / TAU * cell, az / TAU * cell])
}

/// Fits the yaw (unless given) and origin (unless given) to the frames' positions (reference
/// coordinates, metres) and headings (radians clockwise from `ref_z`).
pub fn fit(
    positions: &[[f64; 2]],
    headings: &[f64],
    cell: f64,
    yaw: Option<f64>,
    origin: Option<[f64; 2]>,
) -> (f64, [f64; 2]) {
    let yaw = yaw.unwrap_or_else(|| {
        let try_at = |y: f64| score(positions, headings, y, cell, true).0;
        let quarter = std::f64::consts::FRAC_PI_2;
        let coarse = (0..360)
            .map(|i| -quarter / 2.0 + quarter * i as f64 / 360.0)
            .max_by(|a, b| try_at(*a).total_cmp(&try_at(*b)))
            .unwrap_or(0.0);
        let step = quarter / 360.0;
        (-20..=20)
            .map(|i| coarse + step * i as f64 / 20.0)
            .max_by(|a, b| try_at(*a).total_cmp(&try_at(*b)))
            .unwrap_or(coarse)
    });
    let origin = origin.unwrap_or_else(|| score(positions, headings, yaw, cell, false).1);
    (yaw, origin)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rotated_shifted_lattice_is_found_again() {
        let (yaw, shift) = (17f64.to_radians(), [0.13, -0.07]);
        let (s, c) = yaw.sin_cos();
        let mut positions = Vec::new();
        for i in -3..4 {
            for j in -2..3 {
                // Grid coordinates → reference coordinates (the inverse of `score`'s map).
                let (gx, gz) = (i as f64 * 0.5 + shift[0], j as f64 * 0.5 + shift[1]);
                let jitter = ((i * 7 + j * 3) % 5) as f64 * 0.01 - 0.02;
                positions.push([gx * c + gz * s + jitter, -gx * s + gz * c - jitter]);
            }
        }
        let headings = vec![0.0; 0];
        let (found, origin) = fit(&positions, &headings, 0.5, None, None);
        let diff = (found - yaw).to_degrees();
        assert!(diff.abs() < 1.0, "yaw off by {diff} degrees");
        assert!(
            (origin[0] - shift[0]).abs() < 0.03 && (origin[1] - shift[1]).abs() < 0.03,
            "{origin:?}"
        );
    }

    #[test]
    fn reference_axes_follow_the_world() {
        let (x, z) = reference_axes(&V3::z());
        assert!((z - V3::y()).norm() < 1e-9 && (x - V3::x()).norm() < 1e-9);
        let (x, z) = reference_axes(&V3::y());
        assert!((z + V3::z()).norm() < 1e-9 && (x - V3::x()).norm() < 1e-9);
    }
}
