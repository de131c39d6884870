//! The ray caster: a plan turned into a [`World`] of wall cells and small furniture
//! primitives, and one ray per pixel walked through the grid (2-D DDA, as in Wolfenstein 3D,
//! but with the vertical component kept so floors, ceilings and furniture of any height come
//! out right).
//!
//! Internal coordinates are metres with cell (column c, z-index R) covering
//! `[c·0.5, (c+1)·0.5) × [R·0.5, (R+1)·0.5)`, R counted from the bottom row of the plan; pose
//! coordinates are these minus a quarter metre, so a pose sits at its cell's centre.
//!
//! Every primitive lies inside its own cell. That is what makes the walk exact and cheap: the
//! first cell along the ray holding a hit holds the nearest one, so no cell is revisited and
//! no acceleration structure is needed.

mod cell;
mod furniture;
mod geometry;
mod lighting;
mod surfaces;
mod world;

use image::RgbImage;

use super::plan::Cell;
use super::textures::{mul, scale, Palette, Rgb};
use super::CameraPose;
use cell::CellInfo;
use furniture::Prim;
use geometry::{hit_shape, v3, V3};
use surfaces::WallLook;
use world::Light;

/// Cell side, metres (the scene grid).
const S: f32 = crate::scene::GRID_SIZE;
/// Room height, metres.
pub const CEILING: f32 = 2.5;
/// Camera height above the floor, metres: a small robot's camera, low enough that counters and
/// tables are seen from above and stay in view.
pub const EYE: f32 = 1.1;
/// Downward tilt of the camera, degrees: shows more floor and furniture, less blank ceiling.
pub const PITCH_DEGREES: f32 = 6.0;
/// Mirror-in-mirror depth.
const MAX_BOUNCES: u32 = 2;

#[derive(Debug, Clone, Copy)]
enum Surface {
    Floor,
    Ceiling,
    /// A wall face of the given cell index.
    Wall(usize),
    Prim(u32),
}

#[derive(Debug, Clone, Copy)]
struct Hit {
    t: f32,
    n: V3,
    surface: Surface,
    /// The cell the ray was in: for walls the cell in front of the face.
    cell: usize,
}

/// A plan ready to be rendered from any pose.
#[derive(Debug, Clone)]
pub struct World {
    cols: usize,
    rows: usize,
    cells: Vec<CellInfo>,
    wall: CellInfo,
    prims: Vec<Prim>,
    lights: Vec<Light>,
    /// Ceiling lights (x, z, room), drawn as glowing discs.
    fixtures: Vec<(f32, f32, u32)>,
    palette: Palette,
}

impl World {
    /// Renders the view from a free cell (plan column and row) with a heading in degrees.
    pub fn view(
        &self,
        column: usize,
        row: usize,
        heading: u16,
        width: u32,
        height: u32,
        fov_degrees: f32,
    ) -> RgbImage {
        let r_index = self.rows - 1 - row;
        let eye = v3((column as f32 + 0.5) * S, EYE, (r_index as f32 + 0.5) * S);
        let h = f32::from(heading).to_radians();
        let (sin_h, cos_h) = h.sin_cos();
        let (sin_p, cos_p) = PITCH_DEGREES.to_radians().sin_cos();
        let forward = v3(sin_h * cos_p, -sin_p, cos_h * cos_p);
        let right = v3(cos_h, 0.0, -sin_h);
        let up = v3(sin_h * sin_p, cos_p, cos_h * sin_p);
        let tan_x = (fov_degrees.to_radians() * 0.5).tan();
        let tan_y = tan_x * height as f32 / width as f32;
        let mut image = RgbImage::new(width, height);
        for (j, line) in image.rows_mut().enumerate() {
            let sy = (1.0 - 2.0 * (j as f32 + 0.5) / height as f32) * tan_y;
            let row_dir = forward.add(up.mul(sy));
            for (i, pixel) in line.enumerate() {
                let sx = (2.0 * (i as f32 + 0.5) / width as f32 - 1.0) * tan_x;
                let dir = row_dir.add(right.mul(sx));
                let c = self.trace(eye, dir, 0, 0.0);
                pixel.0 = [encode(c[0]), encode(c[1]), encode(c[2])];
            }
        }
        image
    }

    /// Renders the view from any camera pose (see [`CameraPose`]), with its z-depth: metres
    /// along the viewing axis per pixel, row by row, 0 where the ray hit nothing. With the
    /// parameters of [`World::view`] (a cell centre, a whole heading, [`EYE`],
    /// [`PITCH_DEGREES`], roll 0) the pixels are the same bit for bit: the same vectors reach
    /// the same per-pixel arithmetic.
    pub fn view_at(
        &self,
        pose: &CameraPose,
        width: u32,
        height: u32,
        fov_degrees: f32,
    ) -> (RgbImage, Vec<f32>) {
        let quarter = f64::from(S) * 0.5;
        let eye = v3(
            (pose.x + quarter) as f32,
            pose.height as f32,
            (pose.z + quarter) as f32,
        );
        let h = (pose.yaw_degrees as f32).to_radians();
        let (sin_h, cos_h) = h.sin_cos();
        let (sin_p, cos_p) = (pose.pitch_degrees as f32).to_radians().sin_cos();
        let forward = v3(sin_h * cos_p, -sin_p, cos_h * cos_p);
        let mut right = v3(cos_h, 0.0, -sin_h);
        let mut up = v3(sin_h * sin_p, cos_p, cos_h * sin_p);
        if pose.roll_degrees != 0.0 {
            // Positive roll turns the camera clockwise as seen from behind it: its right side
            // drops, so the picture turns counter-clockwise.
            let (sin_r, cos_r) = (pose.roll_degrees as f32).to_radians().sin_cos();
            (right, up) = (
                right.mul(cos_r).sub(up.mul(sin_r)),
                right.mul(sin_r).add(up.mul(cos_r)),
            );
        }
        let tan_x = (fov_degrees.to_radians() * 0.5).tan();
        let tan_y = tan_x * height as f32 / width as f32;
        let mut image = RgbImage::new(width, height);
        let mut depth = vec![0.0f32; width as usize * height as usize];
        for ((j, line), depths) in image
            .rows_mut()
            .enumerate()
            .zip(depth.chunks_mut(width as usize))
        {
            let sy = (1.0 - 2.0 * (j as f32 + 0.5) / height as f32) * tan_y;
            let row_dir = forward.add(up.mul(sy));
            for ((i, pixel), z) in line.enumerate().zip(depths) {
                let sx = (2.0 * (i as f32 + 0.5) / width as f32 - 1.0) * tan_x;
                let dir = row_dir.add(right.mul(sx));
                let hit = self.intersect(eye, dir);
                // `dir` has a unit component along `forward`, so `t` is the z-depth.
                *z = hit.map_or(0.0, |hit| hit.t);
                let c = self.shade(eye, dir, hit, 0, 0.0);
                pixel.0 = [encode(c[0]), encode(c[1]), encode(c[2])];
            }
        }
        (image, depth)
    }

    fn cell(&self, c: i64, r: i64) -> (&CellInfo, usize) {
        if c < 0 || r < 0 || c as usize >= self.cols || r as usize >= self.rows {
            (&self.wall, usize::MAX)
        } else {
            let i = r as usize * self.cols + c as usize;
            (&self.cells[i], i)
        }
    }

    fn info(&self, i: usize) -> &CellInfo {
        self.cells.get(i).unwrap_or(&self.wall)
    }

    fn kind(&self, c: i64, r: i64) -> Cell {
        self.cell(c, r).0.kind
    }

    /// Walks the grid from `o` along `d` (any length) to the first surface.
    fn intersect(&self, o: V3, d: V3) -> Option<Hit> {
        let inv_s = 1.0 / S;
        let (gx, gz) = (o.x * inv_s, o.z * inv_s);
        let mut cx = gx.floor() as i64;
        let mut cz = gz.floor() as i64;
        let axis = |g: f32, cell: i64, dg: f32| -> (i64, f32, f32) {
            if dg > 0.0 {
                (1, ((cell + 1) as f32 - g) / dg, 1.0 / dg)
            } else if dg < 0.0 {
                (-1, (cell as f32 - g) / dg, -1.0 / dg)
            } else {
                (0, f32::INFINITY, f32::INFINITY)
            }
        };
        let (step_x, mut next_x, delta_x) = axis(gx, cx, d.x * inv_s);
        let (step_z, mut next_z, delta_z) = axis(gz, cz, d.z * inv_s);
        let t_floor = if d.y < 0.0 { -o.y / d.y } else { f32::INFINITY };
        let t_ceiling = if d.y > 0.0 {
            (CEILING - o.y) / d.y
        } else {
            f32::INFINITY
        };
        let t_plane = t_floor.min(t_ceiling);
        let mut t0 = 0.0f32;
        let mut prev = usize::MAX;
        let mut normal = v3(0.0, 0.0, 0.0);
        for _ in 0..(self.cols + self.rows + 4) * 2 {
            let (info, index) = self.cell(cx, cz);
            if info.kind.is_wall() {
                if prev == usize::MAX {
                    // Started inside a wall: nothing sensible to see.
                    return None;
                }
                return Some(Hit {
                    t: t0,
                    n: normal,
                    surface: Surface::Wall(index),
                    cell: prev,
                });
            }
            let t1 = next_x.min(next_z);
            let mut best_t = if t_plane <= t1 {
                t_plane
            } else {
                f32::INFINITY
            };
            let mut best: Option<(u32, V3)> = None;
            for p in info.prims.0..info.prims.1 {
                if let Some((t, n)) = hit_shape(&self.prims[p as usize].shape, o, d, best_t) {
                    best_t = t;
                    best = Some((p, n));
                }
            }
            if let Some((p, n)) = best {
                return Some(Hit {
                    t: best_t,
                    n,
                    surface: Surface::Prim(p),
                    cell: index,
                });
            }
            if best_t.is_finite() {
                let floor = t_floor <= t_ceiling;
                return Some(Hit {
                    t: best_t,
                    n: if floor {
                        v3(0.0, 1.0, 0.0)
                    } else {
                        v3(0.0, -1.0, 0.0)
                    },
                    surface: if floor {
                        Surface::Floor
                    } else {
                        Surface::Ceiling
                    },
                    cell: index,
                });
            }
            prev = index;
            if next_x < next_z {
                cx += step_x;
                t0 = next_x;
                next_x += delta_x;
                normal = v3(-step_x as f32, 0.0, 0.0);
            } else {
                cz += step_z;
                t0 = next_z;
                next_z += delta_z;
                normal = v3(0.0, 0.0, -step_z as f32);
            }
        }
        None
    }

    /// Colour seen along a ray, fogged by the distance travelled so far (`dist0`) plus this leg.
    fn trace(&self, o: V3, d: V3, bounce: u32, dist0: f32) -> Rgb {
        self.shade(o, d, self.intersect(o, d), bounce, dist0)
    }

    /// The colour of a ray's first hit (fog for none); [`World::trace`] without the walk.
    fn shade(&self, o: V3, d: V3, hit: Option<Hit>, bounce: u32, dist0: f32) -> Rgb {
        let pal = &self.palette;
        let Some(hit) = hit else {
            return pal.fog;
        };
        let p = o.add(d.mul(hit.t));
        let dist = dist0 + hit.t * d.len();
        let n = hit.n;
        let (albedo, emissive, ao) = match hit.surface {
            Surface::Floor => {
                let info = self.info(hit.cell);
                (
                    pal.floor(info.zone, info.wood, p.x, p.z),
                    false,
                    self.floor_occlusion(hit.cell, p, info),
                )
            }
            Surface::Ceiling => {
                let info = self.info(hit.cell);
                let mut emissive = false;
                let mut colour = pal.ceiling(info.zone, p.x, p.z);
                for &(fx, fz, _) in self.fixtures.iter().filter(|f| f.2 == info.zone) {
                    let r2 = (p.x - fx) * (p.x - fx) + (p.z - fz) * (p.z - fz);
                    if r2 < 0.17 * 0.17 {
                        colour = scale(pal.lamp_colour, 1.2);
                        emissive = true;
                    } else if r2 < 0.2 * 0.2 {
                        colour = scale(pal.metal, 0.6);
                    }
                }
                (colour, emissive, self.ceiling_occlusion(hit.cell, p))
            }
            Surface::Wall(wall) => match self.wall_surface(wall, hit.cell, p, n, d, bounce, dist) {
                WallLook::Lit(colour, ao) => (colour, false, ao),
                WallLook::Final(colour) => return colour,
            },
            Surface::Prim(index) => {
                let prim = &self.prims[index as usize];
                let info = self.info(hit.cell);
                let (colour, emissive) = self.prim_surface(prim, info, p, n);
                (colour, emissive, 1.0)
            }
        };
        let lit = if emissive {
            albedo
        } else {
            scale(mul(albedo, self.light(p, n, self.info(hit.cell).zone)), ao)
        };
        self.fog(lit, dist)
    }
}

fn encode(c: f32) -> u8 {
    (c.clamp(0.0, 1.0).sqrt() * 255.0 + 0.5) as u8
}
