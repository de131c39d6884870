//! Procedural textures and the per-seed palette.
//!
//! Every pattern is a pure function of world coordinates and the palette, never of the screen,
//! so a wall looks the same from every state and views differ only by what the camera sees:
//! the property a learned state representation should pick up. Per-tile and low-frequency
//! variation makes distant stretches of one wall different from each other, which is what lets
//! a view that fills the frame with wall still be told from its neighbour's.
//!
//! Colours are linear RGB in [0, 1]; [`srgb`] converts a designer's 0–255 value with a gamma of
//! 2 (a square), which the renderer undoes with a square root: cheaper than `powf(2.2)` per
//! pixel and indistinguishable at 8 bits for this purpose.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Linear RGB.
pub type Rgb = [f32; 3];

/// Linear colour from 0–255 sRGB-ish components.
pub fn srgb(r: u8, g: u8, b: u8) -> Rgb {
    let f = |c: u8| {
        let c = f32::from(c) / 255.0;
        c * c
    };
    [f(r), f(g), f(b)]
}

/// Linear colour from hue (turns), saturation and value, all in [0, 1].
pub fn hsv(h: f32, s: f32, v: f32) -> Rgb {
    let h = h.rem_euclid(1.0) * 6.0;
    let i = h.floor();
    let f = h - i;
    let p = v * (1.0 - s);
    let q = v * (1.0 - s * f);
    let t = v * (1.0 - s * (1.0 - f));
    let (r, g, b) = match i as u32 {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    [r * r, g * g, b * b]
}

#[inline]
pub fn scale(c: Rgb, k: f32) -> Rgb {
    [c[0] * k, c[1] * k, c[2] * k]
}

#[inline]
pub fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[inline]
pub fn mul(a: Rgb, b: Rgb) -> Rgb {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2]]
}

#[inline]
fn fmix(mut h: u32) -> u32 {
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^ (h >> 16)
}

/// Integer hash of a seed and three lattice coordinates; the basis of all texture noise.
#[inline]
pub fn hash(seed: u32, a: i32, b: i32, c: i32) -> u32 {
    let mut h = fmix(seed ^ 0x9e37_79b9);
    h = fmix(h ^ (a as u32).wrapping_mul(0x85eb_ca6b));
    h = fmix(h ^ (b as u32).wrapping_mul(0xc2b2_ae35));
    fmix(h ^ (c as u32).wrapping_mul(0x27d4_eb2f))
}

/// A hash mapped to [0, 1).
#[inline]
pub fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Hash of a point's lattice cell in [0, 1), for fine grain at `per_metre` texels a metre.
#[inline]
pub fn grain(seed: u32, u: f32, v: f32, per_metre: f32, salt: i32) -> f32 {
    unit(hash(
        seed,
        (u * per_metre).floor() as i32,
        (v * per_metre).floor() as i32,
        salt,
    ))
}

/// Smooth value noise in [0, 1], one lattice point a unit.
pub fn value_noise(seed: u32, x: f32, y: f32, salt: i32) -> f32 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i32, yf as i32);
    let (fx, fy) = (x - xf, y - yf);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let a = unit(hash(seed, xi, yi, salt));
    let b = unit(hash(seed, xi + 1, yi, salt));
    let c = unit(hash(seed, xi, yi + 1, salt));
    let d = unit(hash(seed, xi + 1, yi + 1, salt));
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// What the wall above the tiles (or the whole wall, when not tiled to the ceiling) shows.
#[derive(Debug, Clone, Copy)]
pub enum Upper {
    Paint(Rgb),
    /// Two colours in vertical stripes of the given width, in metres.
    Stripes(Rgb, Rgb, f32),
    /// A wallpaper of small diamonds on a ground.
    Diamonds(Rgb, Rgb, f32),
}

/// How one room looks. Rooms are told apart by their style, so a scene of several rooms gives
/// each its own.
#[derive(Debug, Clone)]
pub struct RoomStyle {
    pub tile: Rgb,
    pub tile_w: f32,
    pub tile_h: f32,
    /// Half the rows of tiles are offset by half a tile (brick bond).
    pub brick: bool,
    pub grout: Rgb,
    /// Height up to which the walls are tiled; above it, [`Upper`].
    pub tile_top: f32,
    pub upper: Upper,
    pub trim: Rgb,
    pub skirting: Rgb,
    pub floor_a: Rgb,
    pub floor_b: Rgb,
    pub floor_tile: f32,
    pub checker: bool,
    pub plank: Rgb,
    /// Planks run along x when true, along z otherwise.
    pub planks_along_x: bool,
    pub ceiling: Rgb,
}

/// Number of room styles a palette draws; rooms beyond it reuse them cyclically.
pub const ROOM_STYLES: usize = 6;

/// Everything the seed chooses: room styles, furniture colours, lighting and noise seeds.
#[derive(Debug, Clone)]
pub struct Palette {
    pub noise: u32,
    pub rooms: Vec<RoomStyle>,
    /// Light, medium and dark woods for furniture.
    pub woods: [Rgb; 3],
    pub fabric: Rgb,
    pub cushion: Rgb,
    pub blanket: Rgb,
    pub blanket_stripe: Rgb,
    pub cabinet_paint: Rgb,
    pub stone: Rgb,
    pub chair: Rgb,
    pub enamel: Rgb,
    pub metal: Rgb,
    pub book_hues: [Rgb; 8],
    /// Direction towards the diffuse "sky" light (normalised), and its strength.
    pub sun_dir: [f32; 3],
    pub sun: f32,
    pub ambient: f32,
    pub fog: Rgb,
    pub fog_density: f32,
    pub lamp_colour: Rgb,
}

impl Palette {
    /// Draws a palette from the seed. The draws happen in a fixed order independent of the
    /// plan, so a seed means the same look for every layout.
    pub fn new(seed: u64) -> Palette {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let noise = rng.gen::<u32>();
        let rooms = (0..ROOM_STYLES).map(|_| room_style(&mut rng)).collect();
        let wood = |rng: &mut ChaCha8Rng, v: f32| {
            hsv(
                rng.gen_range(0.05..0.11),
                rng.gen_range(0.45..0.7),
                v * rng.gen_range(0.85..1.1),
            )
        };
        let woods = [
            wood(&mut rng, 0.78),
            wood(&mut rng, 0.55),
            wood(&mut rng, 0.36),
        ];
        let fabric = hsv(
            rng.gen(),
            rng.gen_range(0.3..0.7),
            rng.gen_range(0.35..0.65),
        );
        let cushion = hsv(rng.gen(), rng.gen_range(0.3..0.8), rng.gen_range(0.5..0.85));
        let blanket = hsv(
            rng.gen(),
            rng.gen_range(0.35..0.8),
            rng.gen_range(0.4..0.75),
        );
        let blanket_stripe = hsv(rng.gen(), rng.gen_range(0.2..0.6), rng.gen_range(0.7..0.95));
        let cabinet_paint = if rng.gen_bool(0.5) {
            hsv(
                rng.gen(),
                rng.gen_range(0.05..0.2),
                rng.gen_range(0.8..0.95),
            )
        } else {
            hsv(
                rng.gen(),
                rng.gen_range(0.25..0.55),
                rng.gen_range(0.4..0.7),
            )
        };
        let stone = hsv(rng.gen(), rng.gen_range(0.0..0.15), rng.gen_range(0.2..0.8));
        let chair = hsv(
            rng.gen(),
            rng.gen_range(0.4..0.9),
            rng.gen_range(0.45..0.85),
        );
        let enamel = hsv(
            rng.gen(),
            rng.gen_range(0.0..0.06),
            rng.gen_range(0.9..0.97),
        );
        let metal = hsv(
            rng.gen(),
            rng.gen_range(0.0..0.05),
            rng.gen_range(0.7..0.88),
        );
        let mut book_hues = [[0.0; 3]; 8];
        for hue in &mut book_hues {
            *hue = hsv(
                rng.gen(),
                rng.gen_range(0.3..0.85),
                rng.gen_range(0.3..0.85),
            );
        }
        let (azimuth, elevation): (f32, f32) = (
            rng.gen_range(0.0..std::f32::consts::TAU),
            rng.gen_range(0.5..1.1),
        );
        let sun_dir = [
            azimuth.sin() * elevation.cos(),
            elevation.sin(),
            azimuth.cos() * elevation.cos(),
        ];
        Palette {
            noise,
            rooms,
            woods,
            fabric,
            cushion,
            blanket,
            blanket_stripe,
            cabinet_paint,
            stone,
            chair,
            enamel,
            metal,
            book_hues,
            sun_dir,
            sun: rng.gen_range(0.25..0.4),
            ambient: rng.gen_range(0.32..0.42),
            fog: hsv(rng.gen_range(0.05..0.15), 0.2, rng.gen_range(0.12..0.2)),
            fog_density: rng.gen_range(0.08..0.13),
            lamp_colour: hsv(rng.gen_range(0.09..0.14), rng.gen_range(0.2..0.45), 1.0),
        }
    }

    pub fn room(&self, zone: u32) -> &RoomStyle {
        &self.rooms[zone as usize % self.rooms.len()]
    }

    /// A wall face at `u` metres along the wall and `v` metres up. `face` tells the four
    /// orientations apart so the two sides of a wall differ.
    pub fn wall(&self, zone: u32, u: f32, v: f32, face: i32) -> Rgb {
        let style = self.room(zone);
        let seed = self.noise ^ 0x5a11;
        // Broad, soft variation (stains, uneven paint), 2 m across: the only thing telling apart
        // two stretches of plain wall seen from up close.
        let broad = 0.84 + 0.32 * value_noise(seed, u * 0.9, v * 0.9, face);
        let fine = 0.96 + 0.08 * grain(seed, u, v, 90.0, face);
        let skirting = 0.1;
        let colour = if v < skirting {
            style.skirting
        } else if v < style.tile_top {
            let vv = v - skirting;
            let row = (vv / style.tile_h).floor();
            let shift = if style.brick && (row as i32) & 1 == 1 {
                style.tile_w * 0.5
            } else {
                0.0
            };
            let uu = u + shift;
            let column = (uu / style.tile_w).floor();
            let fu = uu - column * style.tile_w;
            let fv = vv - row * style.tile_h;
            let g = 0.007;
            if fu < g || fv < g {
                style.grout
            } else {
                let h = hash(seed, column as i32, row as i32, face);
                // Each tile a little different, and a soft glaze gradient within it.
                let jitter = 0.86 + 0.28 * unit(h);
                let glaze = 0.96 + 0.08 * (fv / style.tile_h);
                scale(style.tile, jitter * glaze)
            }
        } else if v < style.tile_top + 0.05 {
            style.trim
        } else {
            match style.upper {
                Upper::Paint(c) => c,
                Upper::Stripes(a, b, w) => {
                    let s = (u / w).rem_euclid(2.0);
                    if s < 1.0 {
                        a
                    } else {
                        b
                    }
                }
                Upper::Diamonds(a, b, w) => {
                    let du = (u / w).rem_euclid(1.0) - 0.5;
                    let dv = (v / w).rem_euclid(1.0) - 0.5;
                    if du.abs() + dv.abs() < 0.22 {
                        b
                    } else {
                        a
                    }
                }
            }
        };
        scale(colour, broad * fine)
    }

    /// The floor at (x, z): tiles, or planks when `wood`.
    pub fn floor(&self, zone: u32, wood: bool, x: f32, z: f32) -> Rgb {
        let style = self.room(zone);
        let seed = self.noise ^ 0xf100;
        let broad = 0.88 + 0.24 * value_noise(seed, x * 0.7, z * 0.7, 1);
        if wood {
            let (along, across) = if style.planks_along_x { (x, z) } else { (z, x) };
            let width = 0.14;
            let length = 1.1;
            let lane = (across / width).floor();
            let offset = unit(hash(seed, lane as i32, 0, 7)) * length;
            let piece = ((along + offset) / length).floor();
            let fa = across - lane * width;
            let fl = along + offset - piece * length;
            if fa < 0.006 || fl < 0.008 {
                return scale(style.plank, 0.45 * broad);
            }
            let h = hash(seed, lane as i32, piece as i32, 3);
            let tone = 0.78 + 0.4 * unit(h);
            let grain_line = value_noise(seed, along * 3.0, across * 60.0, h as i32 & 0xff);
            scale(style.plank, tone * (0.85 + 0.3 * grain_line) * broad)
        } else {
            let s = style.floor_tile;
            let (i, j) = ((x / s).floor(), (z / s).floor());
            let (fi, fj) = (x - i * s, z - j * s);
            if fi < 0.008 || fj < 0.008 {
                return scale(style.floor_a, 0.55 * broad);
            }
            let base = if style.checker && ((i as i32 + j as i32) & 1) == 1 {
                style.floor_b
            } else {
                style.floor_a
            };
            let h = hash(seed, i as i32, j as i32, 5);
            let fine = 0.95 + 0.1 * grain(seed, x, z, 70.0, 9);
            scale(base, (0.88 + 0.24 * unit(h)) * fine * broad)
        }
    }

    pub fn ceiling(&self, zone: u32, x: f32, z: f32) -> Rgb {
        let style = self.room(zone);
        let k = 0.93 + 0.14 * value_noise(self.noise ^ 0xce11, x * 1.3, z * 1.3, 2);
        scale(style.ceiling, k)
    }

    /// Wood with grain running along `along`; `id` varies the figure between pieces.
    pub fn wood(&self, tone: usize, along: f32, across: f32, id: u32) -> Rgb {
        let base = self.woods[tone.min(2)];
        let seed = self.noise ^ 0x600d ^ id;
        let rings = value_noise(seed, along * 2.5, across * 45.0, 0);
        let streak = grain(seed, along, across, 240.0, 1);
        scale(base, 0.8 + 0.3 * rings + 0.06 * streak)
    }

    /// Woven fabric: fine cross-hatched noise on `base`.
    pub fn fabric(&self, base: Rgb, u: f32, v: f32) -> Rgb {
        let seed = self.noise ^ 0xfab;
        let weave = ((u * 180.0).floor() as i32 + (v * 180.0).floor() as i32) & 1;
        let k = 0.9 + 0.05 * weave as f32 + 0.1 * grain(seed, u, v, 60.0, 3);
        scale(base, k)
    }

    /// Speckled stone for counter tops.
    pub fn stone(&self, x: f32, z: f32) -> Rgb {
        let seed = self.noise ^ 0x570e;
        let speck = grain(seed, x, z, 120.0, 4);
        let cloud = value_noise(seed, x * 4.0, z * 4.0, 5);
        let k = 0.75 + 0.35 * cloud + if speck > 0.9 { 0.5 } else { 0.0 };
        scale(self.stone, k)
    }

    /// Books on shelf `slot` at `u` metres along it, `above_board` metres above the board.
    /// Returns `None` where there is no book (the back panel shows).
    pub fn book(&self, u: f32, above_board: f32, slot: i32) -> Option<Rgb> {
        let seed = self.noise ^ 0xb00c;
        let width = 0.045;
        let k = (u / width).floor() as i32;
        let h = hash(seed, k, slot, 0);
        if unit(h) < 0.12 {
            return None;
        }
        let height = 0.17 + 0.13 * unit(hash(seed, k, slot, 1));
        if above_board > height {
            return None;
        }
        let colour = self.book_hues[(h & 7) as usize];
        let fu = u / width - k as f32;
        let spine = if (0.1..=0.9).contains(&fu) { 1.0 } else { 0.6 };
        let band = if (height - above_board) < 0.03 && (height - above_board) > 0.015 {
            1.35
        } else {
            1.0
        };
        Some(scale(colour, spine * band))
    }

    /// An abstract painting, `id` choosing it; (s, t) in [0, 1]² with t up.
    pub fn art(&self, id: u32, s: f32, t: f32) -> Rgb {
        let seed = self.noise ^ 0xa47 ^ id.wrapping_mul(0x9e37_79b9);
        let r = |k: i32| unit(hash(seed, k, 0, 0));
        let mut colour = hsv(r(0), 0.3 + 0.4 * r(1), 0.5 + 0.4 * r(2));
        // A horizon splits most pictures into "sky" and "land", then a few shapes on top.
        let horizon = 0.3 + 0.4 * r(3);
        if t < horizon {
            colour = hsv(r(4), 0.4 + 0.5 * r(5), 0.25 + 0.5 * r(6));
        }
        for k in 0..4 {
            let base = 10 + k * 10;
            let (cx, cy) = (r(base), r(base + 1));
            let size = 0.1 + 0.25 * r(base + 2);
            let inside = if r(base + 3) < 0.5 {
                let (dx, dy) = (s - cx, (t - cy) * 0.8);
                dx * dx + dy * dy < size * size
            } else {
                (s - cx).abs() < size && (t - cy).abs() < size * 0.6
            };
            if inside {
                colour = hsv(
                    r(base + 4),
                    0.5 + 0.5 * r(base + 5),
                    0.4 + 0.6 * r(base + 6),
                );
            }
        }
        colour
    }

    /// The world outside a window along a normalised direction: ground, a line of trees and
    /// a cloudy sky, so windows look different from every angle.
    pub fn outside(&self, dir: [f32; 3]) -> Rgb {
        let seed = self.noise ^ 0x0c7;
        let azimuth = dir[0].atan2(dir[2]);
        let horizontal = (dir[0] * dir[0] + dir[2] * dir[2]).sqrt().max(1e-4);
        let elevation = dir[1] / horizontal;
        let trees = -0.05
            + 0.25 * value_noise(seed, azimuth * 4.0, 0.0, 1)
            + 0.1 * value_noise(seed, azimuth * 13.0, 0.0, 2);
        if elevation < -0.08 {
            let k = 0.7 + 0.3 * value_noise(seed, azimuth * 20.0, elevation * 20.0, 3);
            scale(srgb(110, 150, 80), k)
        } else if elevation < trees {
            let k = 0.6 + 0.5 * value_noise(seed, azimuth * 40.0, elevation * 40.0, 4);
            scale(srgb(50, 95, 55), k)
        } else {
            let sky = mix(
                srgb(215, 230, 245),
                srgb(110, 160, 225),
                (elevation * 1.5).clamp(0.0, 1.0),
            );
            let cloud = value_noise(seed, azimuth * 3.0, elevation * 6.0, 5);
            if cloud > 0.62 {
                mix(sky, srgb(250, 250, 250), ((cloud - 0.62) * 4.0).min(0.9))
            } else {
                sky
            }
        }
    }

    /// Foliage: clumps of lighter and darker leaves at a 3-D point.
    pub fn leaves(&self, p: [f32; 3]) -> Rgb {
        let seed = self.noise ^ 0x1eaf;
        let h = hash(
            seed,
            (p[0] * 28.0).floor() as i32,
            (p[1] * 28.0).floor() as i32,
            (p[2] * 28.0).floor() as i32,
        );
        let k = 0.55 + 0.7 * unit(h);
        let tint = if h & 3 == 0 {
            srgb(95, 140, 50)
        } else {
            srgb(45, 110, 45)
        };
        scale(tint, k)
    }
}

fn room_style(rng: &mut ChaCha8Rng) -> RoomStyle {
    let tile_hue: f32 = rng.gen();
    let tile = hsv(
        tile_hue,
        rng.gen_range(0.05..0.4),
        rng.gen_range(0.72..0.95),
    );
    let tile_w = [0.1, 0.15, 0.2, 0.25][rng.gen_range(0..4)];
    let tile_h = if rng.gen_bool(0.5) {
        tile_w
    } else {
        tile_w * 0.5
    };
    let brick = rng.gen_bool(0.5);
    let grout = scale(tile, rng.gen_range(0.45..0.7));
    let tile_top = [1.0, 1.25, 1.5, 2.5][rng.gen_range(0..4)];
    let paint_hue: f32 = rng.gen();
    let paint = hsv(
        paint_hue,
        rng.gen_range(0.05..0.45),
        rng.gen_range(0.6..0.9),
    );
    let second = hsv(
        paint_hue + rng.gen_range(-0.1..0.1),
        rng.gen_range(0.1..0.5),
        rng.gen_range(0.45..0.75),
    );
    let upper = match rng.gen_range(0..3) {
        0 => Upper::Paint(paint),
        1 => Upper::Stripes(paint, second, rng.gen_range(0.06..0.2)),
        _ => Upper::Diamonds(paint, second, rng.gen_range(0.12..0.25)),
    };
    let trim = hsv(rng.gen(), rng.gen_range(0.2..0.7), rng.gen_range(0.3..0.7));
    let skirting = hsv(rng.gen(), rng.gen_range(0.0..0.3), rng.gen_range(0.3..0.85));
    let floor_a = hsv(
        rng.gen(),
        rng.gen_range(0.05..0.35),
        rng.gen_range(0.45..0.85),
    );
    let floor_b = hsv(
        rng.gen(),
        rng.gen_range(0.05..0.35),
        rng.gen_range(0.2..0.6),
    );
    let floor_tile = [0.3, 0.4, 0.5][rng.gen_range(0..3)];
    let checker = rng.gen_bool(0.5);
    let plank = hsv(
        rng.gen_range(0.05..0.11),
        rng.gen_range(0.4..0.7),
        rng.gen_range(0.45..0.8),
    );
    let planks_along_x = rng.gen_bool(0.5);
    let ceiling = hsv(
        rng.gen(),
        rng.gen_range(0.0..0.08),
        rng.gen_range(0.85..0.95),
    );
    RoomStyle {
        tile,
        tile_w,
        tile_h,
        brick,
        grout,
        tile_top,
        upper,
        trim,
        skirting,
        floor_a,
        floor_b,
        floor_tile,
        checker,
        plank,
        planks_along_x,
        ceiling,
    }
}
