//! What surfaces look like: wall fixtures (windows, mirrors, pictures, doors) on wall faces,
//! and the materials of furniture primitives.

use super::cell::CellInfo;
use super::furniture::{Mat, Prim};
use super::geometry::{v3, Dir, Shape, V3};
use super::{World, CEILING, MAX_BOUNCES, S};
use crate::scene::render::plan::Cell;
use crate::scene::render::textures::{mix, scale, srgb, Palette, Rgb};

/// Where a ray meets a wall face, in the face's own coordinates.
struct WallSpot<'a> {
    /// The wall cell.
    info: &'a CellInfo,
    /// The room in front of the wall, whose style it takes.
    zone: u32,
    /// Whether the face runs along z (it faces ±x).
    along_z: bool,
    /// Across the face (x or z, metres) and up it.
    u: f32,
    v: f32,
    /// Which of the four faces: +x, −x, +z, −z.
    face: i32,
    /// Where the fixture's group starts and ends across the face.
    g0: f32,
    g1: f32,
}

impl<'a> WallSpot<'a> {
    fn new(world: &'a World, wall: usize, front: usize, p: V3, n: V3) -> WallSpot<'a> {
        let info = world.info(wall);
        let zone = world.info(front).zone;
        let along_z = n.x != 0.0;
        let (u, face) = if along_z {
            (p.z, if n.x > 0.0 { 0 } else { 1 })
        } else {
            (p.x, if n.z > 0.0 { 2 } else { 3 })
        };
        let (g0, g1) = if along_z {
            (info.group[1], info.group[3])
        } else {
            (info.group[0], info.group[2])
        };
        WallSpot {
            info,
            zone,
            along_z,
            u,
            v: p.y,
            face,
            g0,
            g1,
        }
    }

    /// The room's plain wall here.
    fn plain(&self, pal: &Palette) -> Rgb {
        pal.wall(self.zone, self.u, self.v, self.face)
    }

    /// Whether the spot is on the frame (`Some(true)`) or inside (`Some(false)`) of a framed
    /// rectangle `[u0, u1] × [v0, v1]` with a border `border` wide, or outside it (`None`).
    fn framed(&self, u0: f32, u1: f32, v0: f32, v1: f32, border: f32) -> Option<bool> {
        let (u, v) = (self.u, self.v);
        if u < u0 || u > u1 || v < v0 || v > v1 {
            None
        } else {
            Some(u < u0 + border || u > u1 - border || v < v0 + border || v > v1 - border)
        }
    }
}

/// What a wall fixture shows at a spot.
enum FixtureLook {
    /// A colour lit like the wall's.
    Lit(Rgb),
    /// A colour already lit: the view out of a window or in a mirror.
    Final(Rgb),
}

impl World {
    /// How wall `wall` looks where a ray from cell `front` meets it at `p` (face normal `n`,
    /// ray direction `d`): its fixture, or the room's wall, and the shadow gathered there.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn wall_surface(
        &self,
        wall: usize,
        front: usize,
        p: V3,
        n: V3,
        d: V3,
        bounce: u32,
        dist: f32,
    ) -> WallLook {
        let spot = WallSpot::new(self, wall, front, p, n);
        let ao = self.wall_occlusion(&spot, front);
        let look = match spot.info.kind {
            Cell::Window => self.window_look(&spot, d, dist),
            Cell::Mirror => self.mirror_look(&spot, p, n, d, bounce, dist),
            Cell::Picture => FixtureLook::Lit(self.picture_colour(&spot)),
            Cell::Door => FixtureLook::Lit(self.door_colour(&spot)),
            _ => FixtureLook::Lit(spot.plain(&self.palette)),
        };
        match look {
            FixtureLook::Lit(colour) => WallLook::Lit(colour, ao),
            FixtureLook::Final(colour) => WallLook::Final(colour),
        }
    }

    /// Concave corners and the floor and ceiling edges gather shadow.
    fn wall_occlusion(&self, spot: &WallSpot, front: usize) -> f32 {
        let (u, v, along_z) = (spot.u, spot.v, spot.along_z);
        let (fc, fr) = ((front % self.cols) as i64, (front / self.cols) as i64);
        let mut ao =
            (1.0 - 0.38 * (-v / 0.12).exp()) * (1.0 - 0.25 * (-(CEILING - v) / 0.12).exp());
        let cell_u0 = if along_z {
            fr as f32 * S
        } else {
            fc as f32 * S
        };
        let (lo, hi) = if along_z {
            (self.kind(fc, fr - 1), self.kind(fc, fr + 1))
        } else {
            (self.kind(fc - 1, fr), self.kind(fc + 1, fr))
        };
        if lo.is_wall() {
            ao *= 1.0 - 0.35 * (-(u - cell_u0) / 0.1).exp();
        }
        if hi.is_wall() {
            ao *= 1.0 - 0.35 * (-(cell_u0 + S - u) / 0.1).exp();
        }
        ao
    }

    /// A window: frame, mullions and transom in the ceiling's colour, a sill below, and the
    /// outside through the glass.
    fn window_look(&self, spot: &WallSpot, d: V3, dist: f32) -> FixtureLook {
        let pal = &self.palette;
        let (zone, u, v, g0, g1) = (spot.zone, spot.u, spot.v, spot.g0, spot.g1);
        let (u0, u1) = (g0 + 0.07, g1 - 0.07);
        FixtureLook::Lit(match spot.framed(u0, u1, 0.9, 2.15, 0.05) {
            Some(true) => pal.room(zone).ceiling,
            Some(false) => {
                let rel = u - g0;
                let mullion =
                    (rel - S * (rel / S).round()).abs() < 0.015 && rel > 0.1 && rel < g1 - g0 - 0.1;
                if mullion || (v - 1.75).abs() < 0.015 {
                    pal.room(zone).ceiling
                } else {
                    let dl = d.len();
                    let view = [d.x / dl, d.y / dl, d.z / dl];
                    let sky = pal.outside(view);
                    return FixtureLook::Final(self.fog(scale(sky, 0.95), dist));
                }
            }
            None if v > 0.84 && v < 0.9 && u > u0 - 0.04 && u < u1 + 0.04 => {
                scale(pal.room(zone).trim, 1.3)
            }
            None => spot.plain(pal),
        })
    }

    /// A mirror in a wooden frame: the ray traced on, reflected, until the bounces run out.
    fn mirror_look(
        &self,
        spot: &WallSpot,
        p: V3,
        n: V3,
        d: V3,
        bounce: u32,
        dist: f32,
    ) -> FixtureLook {
        let pal = &self.palette;
        let (g0, g1) = (spot.g0, spot.g1);
        FixtureLook::Lit(match spot.framed(g0 + 0.06, g1 - 0.06, 0.95, 1.95, 0.035) {
            Some(true) => scale(pal.woods[2], 0.8),
            Some(false) => {
                if bounce >= MAX_BOUNCES {
                    scale(pal.metal, 0.5)
                } else {
                    let reflected = d.sub(n.mul(2.0 * d.dot(n)));
                    let origin = p.add(n.mul(1e-3));
                    let seen = self.trace(origin, reflected, bounce + 1, dist);
                    return FixtureLook::Final(mix(
                        scale(seen, 0.88),
                        self.fog(pal.metal, dist),
                        0.08,
                    ));
                }
            }
            None => spot.plain(pal),
        })
    }

    /// A framed picture, its art drawn from the group's id.
    fn picture_colour(&self, spot: &WallSpot) -> Rgb {
        let pal = &self.palette;
        let (u, v, face, g0, g1) = (spot.u, spot.v, spot.face, spot.g0, spot.g1);
        let group_id = spot.info.group_id;
        match spot.framed(g0 + 0.09, g1 - 0.09, 1.15, 1.72, 0.03) {
            Some(true) => scale(pal.woods[(group_id % 3) as usize], 0.7),
            Some(false) => {
                let s = (u - g0 - 0.12) / (g1 - g0 - 0.24);
                let t = (v - 1.18) / 0.51;
                let id = group_id.wrapping_mul(2 + face as u32);
                // Flip on the faces where u runs right to left for someone facing the
                // wall, so pictures are never mirrored.
                pal.art(id, if face == 1 || face == 2 { 1.0 - s } else { s }, t)
            }
            None => spot.plain(pal),
        }
    }

    /// A wooden door in its frame: two sunk panels and a round handle.
    fn door_colour(&self, spot: &WallSpot) -> Rgb {
        let pal = &self.palette;
        let (zone, u, v, g0, g1) = (spot.zone, spot.u, spot.v, spot.g0, spot.g1);
        let (u0, u1) = (g0 + 0.05, g1 - 0.05);
        match spot.framed(u0, u1, -1.0, 2.08, 0.06) {
            Some(true) => pal.room(zone).skirting,
            Some(false) => {
                let leaf = pal.wood(1, v, u, spot.info.group_id);
                let (pu0, pu1) = (u0 + 0.14, u1 - 0.14);
                let in_panel = |v0: f32, v1: f32| u > pu0 && u < pu1 && v > v0 && v < v1;
                let edge = |v0: f32, v1: f32| {
                    in_panel(v0, v1)
                        && (u < pu0 + 0.02 || u > pu1 - 0.02 || v < v0 + 0.02 || v > v1 - 0.02)
                };
                let (ku, kv) = (u1 - 0.16, 1.0);
                if (u - ku) * (u - ku) + (v - kv) * (v - kv) < 0.03 * 0.03 {
                    pal.metal
                } else if edge(0.2, 0.95) || edge(1.15, 1.9) {
                    scale(leaf, 0.6)
                } else {
                    leaf
                }
            }
            None => spot.plain(pal),
        }
    }

    /// A primitive's colour at a point, and whether it glows.
    pub(super) fn prim_surface(&self, prim: &Prim, info: &CellInfo, p: V3, n: V3) -> (Rgb, bool) {
        let pal = &self.palette;
        let hit = PrimHit::new(prim, info, p, n);
        let PrimHit {
            top,
            vertical,
            along,
            ..
        } = hit;
        let colour = match prim.mat {
            Mat::Enamel => scale(pal.enamel, 0.97 + 0.06 * n.y.abs()),
            Mat::Tub => self.tub_colour(&hit),
            Mat::ToiletBowl => self.toilet_bowl_colour(&hit),
            Mat::Basin | Mat::KitchenSinkTop => self.sink_top_colour(&hit),
            Mat::Chrome => {
                let k = 0.55 + 0.45 * (n.x * 0.6 + n.z * 0.8).abs();
                scale(pal.metal, k)
            }
            Mat::Cabinet | Mat::Counter => self.cabinet_colour(&hit),
            Mat::CounterTop => pal.stone(
                if vertical { along } else { p.x },
                if vertical { p.y * 3.0 } else { p.z },
            ),
            Mat::Fridge => self.fridge_colour(&hit),
            Mat::Stove => self.stove_colour(&hit),
            Mat::Washer => self.washer_colour(&hit),
            Mat::Fabric => pal.fabric(
                pal.fabric,
                along + p.z * (top as i32 as f32),
                p.y + p.x * (top as i32 as f32),
            ),
            Mat::Cushion => self.cushion_colour(&hit),
            Mat::Mattress => self.mattress_colour(&hit),
            Mat::Pillow => pal.fabric(srgb(245, 245, 240), p.x, p.z + p.y),
            Mat::Wood(tone) => {
                if top {
                    pal.wood(usize::from(tone), p.x, p.z, info.group_id)
                } else {
                    pal.wood(usize::from(tone), p.y, along, info.group_id)
                }
            }
            Mat::Shelf => self.shelf_colour(&hit),
            Mat::ChairSeat => pal.fabric(pal.chair, along, p.y + p.x + p.z),
            Mat::Pot => {
                if top {
                    srgb(70, 50, 35)
                } else if p.y > 0.27 {
                    srgb(150, 75, 50)
                } else {
                    srgb(185, 95, 60)
                }
            }
            Mat::Trunk => srgb(95, 70, 45),
            Mat::Leaves => pal.leaves([p.x, p.y, p.z]),
            Mat::LampShade => {
                let k = if n.y < -0.5 {
                    1.3
                } else {
                    0.85 + 0.15 * (p.y - 1.32) / 0.3
                };
                return (scale(pal.lamp_colour, k), true);
            }
            Mat::DarkMetal => scale(pal.metal, 0.3),
            Mat::Screen => self.screen_colour(&hit),
            Mat::Trim => pal.room(info.zone).ceiling,
        };
        (colour, false)
    }

    /// A bath: enamel, with a bluish basin sunk into the top and a line around the side.
    fn tub_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            info,
            p,
            top,
            vertical,
            ..
        } = *hit;
        let g = info.group;
        let inset = 0.07;
        if top
            && p.x > g[0] + inset
            && p.x < g[2] - inset
            && p.z > g[1] + inset
            && p.z < g[3] - inset
        {
            let depth = (p.x - g[0]).min(g[2] - p.x).min(p.z - g[1]).min(g[3] - p.z);
            mix(
                pal.enamel,
                scale(srgb(170, 190, 200), 0.8),
                (depth * 4.0).min(1.0),
            )
        } else if vertical && (p.y - 0.5).abs() < 0.01 {
            scale(pal.enamel, 0.85)
        } else {
            pal.enamel
        }
    }

    /// A toilet bowl: enamel, with a rim ring and a seat-coloured disc seen from above.
    fn toilet_bowl_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit { prim, p, top, .. } = *hit;
        if top {
            let (cx, cz) = match prim.shape {
                Shape::Cylinder { cx, cz, .. } => (cx, cz),
                _ => (p.x, p.z),
            };
            let r = ((p.x - cx).powi(2) + (p.z - cz).powi(2)).sqrt();
            if r > 0.14 {
                pal.enamel
            } else if r > 0.125 {
                scale(pal.enamel, 0.7)
            } else {
                scale(pal.cushion, 0.9)
            }
        } else {
            pal.enamel
        }
    }

    /// A washbasin or a kitchen sink's worktop: a rim around a shaded bowl with a drain. The
    /// two share the shape and differ in rim width and materials.
    fn sink_top_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            prim,
            p,
            top,
            vertical,
            along,
            ..
        } = *hit;
        let (lo, hi) = match prim.shape {
            Shape::Cuboid { lo, hi } => (lo, hi),
            _ => (p, p),
        };
        let rim = if prim.mat == Mat::Basin { 0.05 } else { 0.07 };
        let inside = p.x > lo.x + rim && p.x < hi.x - rim && p.z > lo.z + rim && p.z < hi.z - rim;
        let body = if prim.mat == Mat::Basin {
            pal.enamel
        } else {
            pal.stone(p.x, p.z)
        };
        if top && inside {
            let edge = (p.x - lo.x - rim)
                .min(hi.x - rim - p.x)
                .min(p.z - lo.z - rim)
                .min(hi.z - rim - p.z);
            let bowl = if prim.mat == Mat::Basin {
                scale(srgb(185, 200, 210), 0.85)
            } else {
                scale(pal.metal, 0.75)
            };
            let drain = {
                let (mx, mz) = ((lo.x + hi.x) * 0.5, (lo.z + hi.z) * 0.5);
                (p.x - mx).powi(2) + (p.z - mz).powi(2) < 0.02 * 0.02
            };
            if drain {
                srgb(40, 40, 45)
            } else {
                scale(bowl, 0.8 + 0.2 * (edge * 10.0).min(1.0))
            }
        } else if prim.mat == Mat::KitchenSinkTop && vertical {
            pal.stone(along, p.y)
        } else {
            body
        }
    }

    /// A wooden cabinet or a painted counter: plain on top, drawers and doors on the front.
    fn cabinet_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            prim,
            info,
            p,
            top,
            along,
            facing_front,
            frac,
            seam,
            ..
        } = *hit;
        let wood = prim.mat == Mat::Cabinet;
        if top {
            if wood {
                pal.wood(0, p.x, p.z, info.group_id)
            } else {
                pal.cabinet_paint
            }
        } else {
            let body = if wood {
                pal.wood(1, p.y, along, info.group_id)
            } else {
                pal.cabinet_paint
            };
            if facing_front {
                cabinet_front(body, frac, p.y, seam, pal.metal)
            } else {
                body
            }
        }
    }

    /// A fridge: enamel darkening upwards, with the freezer seam and two handles on its front.
    fn fridge_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            info,
            p,
            n,
            along,
            facing_front,
            ..
        } = *hit;
        let body = scale(pal.enamel, 0.95 - 0.08 * (p.y / 1.85));
        if facing_front {
            let g = info.group;
            let end = if n.x.abs() > 0.5 { g[1] } else { g[0] };
            let rel = along - end;
            if (p.y - 1.2).abs() < 0.008 {
                scale(body, 0.35)
            } else if rel > 0.04
                && rel < 0.065
                && ((p.y > 1.3 && p.y < 1.6) || (p.y > 0.75 && p.y < 1.1))
            {
                pal.metal
            } else {
                body
            }
        } else {
            body
        }
    }

    /// A stove: four burner rings on a dark hob, an oven door and a row of knobs on the front.
    fn stove_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            p,
            top,
            facing_front,
            frac,
            ..
        } = *hit;
        if top {
            let (fx, fz) = (p.x.rem_euclid(S) - S * 0.5, p.z.rem_euclid(S) - S * 0.5);
            let (bx, bz) = (fx.abs() - 0.12, fz.abs() - 0.12);
            let r = (bx * bx + bz * bz).sqrt();
            if (r - 0.065).abs() < 0.012 || r < 0.02 {
                scale(pal.metal, 0.55)
            } else {
                srgb(28, 28, 30)
            }
        } else if facing_front {
            let f = frac - S * 0.5;
            if p.y > 0.15 && p.y < 0.62 && f.abs() < 0.17 {
                if p.y > 0.22 && p.y < 0.55 && f.abs() < 0.14 {
                    srgb(25, 22, 20)
                } else {
                    scale(pal.metal, 0.6)
                }
            } else if (p.y - 0.78).abs() < 0.025
                && ((f + 0.15).rem_euclid(0.1) - 0.05).abs() < 0.018
            {
                srgb(30, 30, 30)
            } else {
                pal.metal
            }
        } else {
            pal.metal
        }
    }

    /// A washing machine: enamel, with a round glass door and a control strip on the front.
    fn washer_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            p,
            facing_front,
            frac,
            ..
        } = *hit;
        let body = pal.enamel;
        if facing_front {
            let f = frac - S * 0.5;
            let r = (f * f + (p.y - 0.42).powi(2)).sqrt();
            if r < 0.13 {
                scale(srgb(60, 75, 95), 0.5 + 0.6 * r / 0.13)
            } else if r < 0.165 {
                pal.metal
            } else if p.y > 0.72 && p.y < 0.82 {
                scale(pal.metal, 0.7)
            } else {
                body
            }
        } else {
            body
        }
    }

    /// A sofa cushion: fabric, with dark seams between cells on its top.
    fn cushion_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            p,
            top,
            along,
            seam,
            ..
        } = *hit;
        let c = pal.fabric(pal.cushion, along, p.y + p.x + p.z);
        if top && (seam || (p.x.rem_euclid(S) < 0.01 || p.z.rem_euclid(S) < 0.01)) {
            scale(c, 0.6)
        } else {
            c
        }
    }

    /// A bed's mattress, made up.
    fn mattress_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            info, p, vertical, ..
        } = *hit;
        let g = info.group;
        // Sheets near the headboard, a striped blanket over the rest.
        let from_head = match info.back {
            Dir::N => g[3] - p.z,
            Dir::S => p.z - g[1],
            Dir::E => g[2] - p.x,
            Dir::W => p.x - g[0],
        };
        if from_head < 0.55 || (vertical && p.y < 0.38) {
            pal.fabric(srgb(238, 236, 230), p.x + p.y, p.z)
        } else {
            let stripe = ((from_head * 6.0).floor() as i32) & 1 == 0;
            pal.fabric(
                if stripe {
                    pal.blanket
                } else {
                    pal.blanket_stripe
                },
                p.x + p.y,
                p.z,
            )
        }
    }

    /// A bookshelf: a wooden frame whose front shows rows of books between the boards.
    fn shelf_colour(&self, hit: &PrimHit) -> Rgb {
        let pal = &self.palette;
        let PrimHit {
            info,
            p,
            n,
            along,
            facing_front,
            ..
        } = *hit;
        if facing_front {
            let g = info.group;
            let (e0, e1) = if n.x.abs() > 0.5 {
                (g[1], g[3])
            } else {
                (g[0], g[2])
            };
            let boards = 0.36;
            let slot = (p.y / boards).floor();
            let above = p.y - slot * boards;
            if along < e0 + 0.03 || along > e1 - 0.03 || above < 0.025 || p.y > 1.86 {
                pal.wood(1, p.y, along, info.group_id)
            } else {
                pal.book(along, above - 0.025, slot as i32)
                    .unwrap_or_else(|| scale(pal.woods[2], 0.45))
            }
        } else {
            pal.wood(1, p.y, along, info.group_id)
        }
    }

    /// A television: a dark case with a faintly sheened screen on its front.
    fn screen_colour(&self, hit: &PrimHit) -> Rgb {
        let PrimHit {
            info,
            p,
            n,
            along,
            facing_front,
            ..
        } = *hit;
        if facing_front {
            let g = info.group;
            let (e0, e1) = if n.x.abs() > 0.5 {
                (g[1], g[3])
            } else {
                (g[0], g[2])
            };
            if along < e0 + 0.06 || along > e1 - 0.06 || p.y < 0.58 || p.y > 1.17 {
                srgb(20, 20, 22)
            } else {
                let sheen = 0.04 + 0.05 * ((along - e0) / (e1 - e0) + (p.y - 0.58)).fract();
                [sheen * 0.6, sheen * 0.7, sheen]
            }
        } else {
            srgb(20, 20, 22)
        }
    }
}

/// Where a ray met a furniture primitive, and the quantities many materials' patterns read.
/// `prim_surface` works them out once per hit and hands them to each material's method.
#[derive(Clone, Copy)]
struct PrimHit<'a> {
    prim: &'a Prim,
    info: &'a CellInfo,
    p: V3,
    n: V3,
    /// The face points up.
    top: bool,
    /// The face is a side, neither top nor bottom.
    vertical: bool,
    /// Coordinate along a vertical face, continuous across a group.
    along: f32,
    /// A side facing into the room, away from the group's back.
    facing_front: bool,
    /// `along` within its cell, in `0..S`.
    frac: f32,
    /// The point lies on the line between two cells of a group.
    seam: bool,
}

impl<'a> PrimHit<'a> {
    fn new(prim: &'a Prim, info: &'a CellInfo, p: V3, n: V3) -> PrimHit<'a> {
        let top = n.y > 0.5;
        let vertical = n.y.abs() < 0.5;
        let along = if n.x.abs() > 0.5 { p.z } else { p.x };
        let front = front_normal(info.back);
        let facing_front = vertical && n.dot(front) > 0.5;
        let frac = along.rem_euclid(S);
        let seam = !(0.008..=S - 0.008).contains(&frac);
        PrimHit {
            prim,
            info,
            p,
            n,
            top,
            vertical,
            along,
            facing_front,
            frac,
            seam,
        }
    }
}

pub(super) enum WallLook {
    Lit(Rgb, f32),
    Final(Rgb),
}

/// A painted or wooden cabinet front: a drawer above a door per cell, with handles.
fn cabinet_front(body: Rgb, frac: f32, y: f32, seam: bool, metal: Rgb) -> Rgb {
    let f = frac - S * 0.5;
    if seam || (y - 0.7).abs() < 0.006 || y < 0.08 {
        scale(body, if y < 0.08 { 0.35 } else { 0.55 })
    } else if (f.abs() < 0.05 && (y - 0.79).abs() < 0.012)
        || (f.abs() - 0.17).abs() < 0.01 && (y - 0.55).abs() < 0.06
    {
        metal
    } else {
        body
    }
}

fn front_normal(back: Dir) -> V3 {
    let (dx, dz) = back.opposite().delta();
    v3(dx as f32, 0.0, dz as f32)
}
