//! Lighting: the sky, sun and room lights, distance fog, and the contact shadows near walls
//! and furniture.

use super::cell::CellInfo;
use super::geometry::V3;
use super::{World, S};
use crate::scene::render::plan::Cell;
use crate::scene::render::textures::{mix, Rgb};

impl World {
    pub(super) fn fog(&self, colour: Rgb, dist: f32) -> Rgb {
        let f = (-dist * self.palette.fog_density).exp();
        mix(self.palette.fog, colour, f)
    }

    pub(super) fn light(&self, p: V3, n: V3, zone: u32) -> Rgb {
        let pal = &self.palette;
        let s = pal.sun_dir;
        // Light bounced off the floor is what mostly lights a real ceiling; without it the
        // ceiling would be a dark band over every view.
        let bounce = if n.y < -0.5 { 0.3 } else { 0.0 };
        let sky = pal.ambient + pal.sun * (n.x * s[0] + n.y * s[1] + n.z * s[2]).max(0.0) + bounce;
        let mut total = [sky; 3];
        for light in self.lights.iter().filter(|l| l.zone == zone) {
            let v = light.p.sub(p);
            let d2 = v.dot(v);
            let ndl = n.dot(v);
            if ndl > 0.0 {
                let k = ndl / (d2.sqrt() * (1.0 + d2 * light.falloff));
                total[0] += light.colour[0] * k;
                total[1] += light.colour[1] * k;
                total[2] += light.colour[2] * k;
            }
        }
        total
    }

    /// Contact shadows on the floor: darker close to walls and heavy furniture, and beneath
    /// tables, chairs, pots and lamps.
    pub(super) fn floor_occlusion(&self, index: usize, p: V3, info: &CellInfo) -> f32 {
        let (c, r) = ((index % self.cols) as i64, (index / self.cols) as i64);
        let fx = p.x - c as f32 * S;
        let fz = p.z - r as f32 * S;
        let mut ao = 1.0;
        let mut near = |blocked: bool, d: f32| {
            if blocked {
                ao *= 1.0 - 0.45 * (-d / 0.07).exp();
            }
        };
        near(self.cell(c - 1, r).0.shadows_floor, fx);
        near(self.cell(c + 1, r).0.shadows_floor, S - fx);
        near(self.cell(c, r - 1).0.shadows_floor, fz);
        near(self.cell(c, r + 1).0.shadows_floor, S - fz);
        let corner = |dx: f32, dz: f32| (dx * dx + dz * dz).sqrt();
        near(self.cell(c - 1, r - 1).0.shadows_floor, corner(fx, fz));
        near(self.cell(c + 1, r - 1).0.shadows_floor, corner(S - fx, fz));
        near(self.cell(c - 1, r + 1).0.shadows_floor, corner(fx, S - fz));
        near(
            self.cell(c + 1, r + 1).0.shadows_floor,
            corner(S - fx, S - fz),
        );
        let (ux, uz) = (fx - S * 0.5, fz - S * 0.5);
        let centre = (ux * ux + uz * uz).sqrt();
        match info.kind {
            Cell::Table => ao *= 0.72,
            Cell::Chair => ao *= 0.8,
            Cell::Plant | Cell::Lamp | Cell::Toilet | Cell::Sink => {
                ao *= 1.0 - 0.5 * (-(centre - 0.1).max(0.0) / 0.06).exp()
            }
            _ => {}
        }
        ao
    }

    pub(super) fn ceiling_occlusion(&self, index: usize, p: V3) -> f32 {
        let (c, r) = ((index % self.cols) as i64, (index / self.cols) as i64);
        let fx = p.x - c as f32 * S;
        let fz = p.z - r as f32 * S;
        let mut ao = 1.0;
        let mut near = |wall: bool, d: f32| {
            if wall {
                ao *= 1.0 - 0.3 * (-d / 0.1).exp();
            }
        };
        near(self.kind(c - 1, r).is_wall(), fx);
        near(self.kind(c + 1, r).is_wall(), S - fx);
        near(self.kind(c, r - 1).is_wall(), fz);
        near(self.kind(c, r + 1).is_wall(), S - fz);
        ao
    }
}
