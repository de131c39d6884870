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

use image::RgbImage;

use super::plan::{Cell, Plan};
use super::textures::{mix, mul, scale, srgb, Palette, Rgb};

/// Cell side, metres (the scene grid).
const S: f32 = crate::scene::GRID_SIZE;
/// Room height, metres.
pub const CEILING: f32 = 2.5;
/// Camera height above the floor, metres: a small robot's camera, low enough that counters and
/// tables are seen from above and stay in view.
pub const EYE: f32 = 1.1;
/// Downward tilt of the camera, degrees: shows more floor and furniture, less blank ceiling.
const PITCH_DEGREES: f32 = 6.0;
/// Mirror-in-mirror depth.
const MAX_BOUNCES: u32 = 2;
const EPS: f32 = 1e-4;

#[derive(Debug, Clone, Copy, PartialEq)]
struct V3 {
    x: f32,
    y: f32,
    z: f32,
}

const fn v3(x: f32, y: f32, z: f32) -> V3 {
    V3 { x, y, z }
}

impl V3 {
    fn dot(self, o: V3) -> f32 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    fn add(self, o: V3) -> V3 {
        v3(self.x + o.x, self.y + o.y, self.z + o.z)
    }
    fn sub(self, o: V3) -> V3 {
        v3(self.x - o.x, self.y - o.y, self.z - o.z)
    }
    fn mul(self, k: f32) -> V3 {
        v3(self.x * k, self.y * k, self.z * k)
    }
    fn len(self) -> f32 {
        self.dot(self).sqrt()
    }
}

/// Grid directions; N is +z (up the map), E is +x.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dir {
    N,
    E,
    S,
    W,
}

impl Dir {
    const ALL: [Dir; 4] = [Dir::S, Dir::N, Dir::W, Dir::E];

    /// (dx, dz) in cells.
    fn delta(self) -> (i64, i64) {
        match self {
            Dir::N => (0, 1),
            Dir::E => (1, 0),
            Dir::S => (0, -1),
            Dir::W => (-1, 0),
        }
    }

    fn opposite(self) -> Dir {
        match self {
            Dir::N => Dir::S,
            Dir::E => Dir::W,
            Dir::S => Dir::N,
            Dir::W => Dir::E,
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Shape {
    Cuboid {
        lo: V3,
        hi: V3,
    },
    /// Vertical cylinder.
    Cylinder {
        cx: f32,
        cz: f32,
        r: f32,
        y0: f32,
        y1: f32,
    },
    Sphere {
        c: V3,
        r: f32,
    },
}

/// Surface appearance of a primitive; faces of one primitive are told apart by their normal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mat {
    Enamel,
    Tub,
    ToiletBowl,
    Basin,
    KitchenSinkTop,
    Chrome,
    Cabinet,
    Counter,
    CounterTop,
    Fridge,
    Stove,
    Washer,
    Fabric,
    Cushion,
    Mattress,
    Pillow,
    Wood(u8),
    Shelf,
    ChairSeat,
    Pot,
    Trunk,
    Leaves,
    LampShade,
    DarkMetal,
    Screen,
    Trim,
}

#[derive(Debug, Clone, Copy)]
struct Prim {
    shape: Shape,
    mat: Mat,
}

/// What the renderer knows of one cell.
#[derive(Debug, Clone)]
struct CellInfo {
    kind: Cell,
    /// Room index; for walls unused (a wall takes the room it faces). Picks the room's style
    /// and the lights that reach it.
    zone: u32,
    wood: bool,
    prims: (u32, u32),
    /// Bounding box (x0, z0, x1, z1) of the group of like cells this cell belongs to, so a
    /// run of counter or a two-cell window is drawn as one piece.
    group: [f32; 4],
    group_id: u32,
    /// Side the object's back is against.
    back: Dir,
    /// Darkens the floor next to it (contact shadow).
    shadows_floor: bool,
}

#[derive(Debug, Clone, Copy)]
struct Light {
    p: V3,
    colour: Rgb,
    falloff: f32,
    /// The room it lights. Nothing casts shadows, so without this a light would shine through
    /// walls into the next room.
    zone: u32,
}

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
    pub fn new(plan: &Plan, seed: u64) -> World {
        let cols = plan.width();
        let rows = plan.height();
        let kind_at = |c: i64, r: i64| plan.cell(c, rows as i64 - 1 - r);
        let index = |c: usize, r: usize| r * cols + c;
        let mut cells: Vec<CellInfo> = (0..rows)
            .flat_map(|r| (0..cols).map(move |c| (c, r)))
            .map(|(c, r)| {
                let kind = kind_at(c as i64, r as i64);
                CellInfo {
                    kind,
                    zone: 0,
                    wood: kind == Cell::Wood,
                    prims: (0, 0),
                    group: [0.0; 4],
                    group_id: 0,
                    back: Dir::S,
                    shadows_floor: kind.is_wall() || shadows_floor(kind),
                }
            })
            .collect();

        // Rooms: connected free floor, doorways excluded so each side of a door is its own
        // room with its own style and light.
        let neighbours = |i: usize| {
            let (c, r) = ((i % cols) as i64, (i / cols) as i64);
            Dir::ALL.into_iter().filter_map(move |d| {
                let (dx, dz) = d.delta();
                let (nc, nr) = (c + dx, r + dz);
                (nc >= 0 && nr >= 0 && (nc as usize) < cols && (nr as usize) < rows)
                    .then(|| index(nc as usize, nr as usize))
            })
        };
        let mut zone: Vec<Option<u32>> = vec![None; cells.len()];
        let mut rooms: Vec<Vec<usize>> = Vec::new();
        for start in 0..cells.len() {
            let k = cells[start].kind;
            if zone[start].is_some() || !(k == Cell::Floor || k == Cell::Wood) {
                continue;
            }
            let id = rooms.len() as u32;
            let mut members = vec![start];
            zone[start] = Some(id);
            let mut head = 0;
            while head < members.len() {
                let here = members[head];
                head += 1;
                for n in neighbours(here) {
                    let nk = cells[n].kind;
                    if zone[n].is_none() && (nk == Cell::Floor || nk == Cell::Wood) {
                        zone[n] = Some(id);
                        members.push(n);
                    }
                }
            }
            rooms.push(members);
        }
        // Doorways and furniture take the room (and floor) of the nearest room cell.
        let mut queue: Vec<usize> = rooms.iter().flatten().copied().collect();
        queue.sort_unstable();
        let mut head = 0;
        while head < queue.len() {
            let here = queue[head];
            head += 1;
            for n in neighbours(here) {
                if zone[n].is_none() && !cells[n].kind.is_wall() {
                    zone[n] = zone[here];
                    cells[n].wood = cells[here].wood;
                    queue.push(n);
                }
            }
        }
        for (cell, z) in cells.iter_mut().zip(&zone) {
            cell.zone = z.unwrap_or(0);
        }

        // Groups of like cells (furniture and wall fixtures).
        let centroids: Vec<(f32, f32)> = rooms
            .iter()
            .map(|room| {
                let n = room.len() as f32;
                let x = room.iter().map(|&i| (i % cols) as f32 + 0.5).sum::<f32>() / n * S;
                let z = room.iter().map(|&i| (i / cols) as f32 + 0.5).sum::<f32>() / n * S;
                (x, z)
            })
            .collect();
        let mut grouped = vec![false; cells.len()];
        let mut group_count = 0u32;
        for start in 0..cells.len() {
            let kind = cells[start].kind;
            if grouped[start] || kind.is_free() || kind == Cell::Wall {
                continue;
            }
            let mut members = vec![start];
            grouped[start] = true;
            let mut head = 0;
            while head < members.len() {
                let here = members[head];
                head += 1;
                for n in neighbours(here) {
                    if !grouped[n] && cells[n].kind == kind {
                        grouped[n] = true;
                        members.push(n);
                    }
                }
            }
            let (mut x0, mut z0, mut x1, mut z1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
            for &m in &members {
                let (c, r) = ((m % cols) as f32, (m / cols) as f32);
                x0 = x0.min(c * S);
                z0 = z0.min(r * S);
                x1 = x1.max((c + 1.0) * S);
                z1 = z1.max((r + 1.0) * S);
            }
            let at = |m: usize, d: Dir| {
                let (dx, dz) = d.delta();
                kind_at((m % cols) as i64 + dx, (m / cols) as i64 + dz)
            };
            // Chairs turn their back on the table. Everything else backs onto the wall it
            // touches most, or, free-standing, faces the middle of its room; a long object
            // backs onto one of its long sides (a shelf, a sofa), except a bed, whose head is
            // at a short end.
            let (long_x, long_z) = (x1 - x0 > z1 - z0 + 1e-3, z1 - z0 > x1 - x0 + 1e-3);
            let candidates: &[Dir] = match (long_x, long_z, kind == Cell::Bed) {
                (true, _, false) | (_, true, true) => &[Dir::S, Dir::N],
                (_, true, false) | (true, _, true) => &[Dir::W, Dir::E],
                _ => &Dir::ALL,
            };
            let table = Dir::ALL
                .into_iter()
                .find(|&d| kind == Cell::Chair && members.iter().any(|&m| at(m, d) == Cell::Table));
            let back = match table {
                Some(d) => d.opposite(),
                None => {
                    let mut best = (0, None);
                    for &d in candidates {
                        let count = members.iter().filter(|&&m| at(m, d).is_wall()).count();
                        if count > best.0 {
                            best = (count, Some(d));
                        }
                    }
                    best.1.unwrap_or_else(|| {
                        let (cx, cz) = centroids
                            .get(cells[start].zone as usize)
                            .copied()
                            .unwrap_or((x0, z0));
                        let (dx, dz) = (cx - (x0 + x1) * 0.5, cz - (z0 + z1) * 0.5);
                        let along_x = if candidates.len() == 2 {
                            candidates[0] == Dir::W
                        } else {
                            dx.abs() > dz.abs()
                        };
                        match (along_x, dx > 0.0, dz > 0.0) {
                            (true, true, _) => Dir::W,
                            (true, false, _) => Dir::E,
                            (false, _, true) => Dir::S,
                            (false, _, false) => Dir::N,
                        }
                    })
                }
            };
            for &m in &members {
                cells[m].group = [x0, z0, x1, z1];
                cells[m].group_id = group_count;
                cells[m].back = back;
            }
            group_count += 1;
        }

        let mut prims = Vec::new();
        for (i, cell) in cells.iter_mut().enumerate() {
            let start = prims.len() as u32;
            let (c, r) = (i % cols, i / cols);
            let kitchen_sink = cell.kind == Cell::Sink
                && Dir::ALL
                    .into_iter()
                    .any(|d| at_kind(&kind_at, c, r, d) == Cell::Counter);
            let walls: Vec<Dir> = Dir::ALL
                .into_iter()
                .filter(|&d| at_kind(&kind_at, c, r, d).is_wall())
                .collect();
            build(cell, c, r, kitchen_sink, &walls, &mut prims);
            cell.prims = (start, prims.len() as u32);
            if kitchen_sink {
                cell.shadows_floor = true;
            }
        }

        let palette = Palette::new(seed);
        let mut lights = Vec::new();
        let mut fixtures = Vec::new();
        for (id, (room, &(x, z))) in rooms.iter().zip(&centroids).enumerate() {
            let n = room.len() as f32;
            fixtures.push((x, z, id as u32));
            // Bigger rooms get brighter lights, so corners far from the middle stay visible.
            let power = 0.55 + 0.02 * n.min(40.0);
            lights.push(Light {
                p: v3(x, CEILING - 0.12, z),
                colour: scale(srgb(255, 244, 225), power),
                falloff: 0.3,
                zone: id as u32,
            });
        }
        let mut lit_groups = Vec::new();
        for (i, cell) in cells.iter().enumerate() {
            let (c, r) = (i % cols, i / cols);
            match cell.kind {
                Cell::Lamp => lights.push(Light {
                    p: v3((c as f32 + 0.5) * S, 1.45, (r as f32 + 0.5) * S),
                    colour: scale(palette.lamp_colour, 0.35),
                    falloff: 1.2,
                    zone: cell.zone,
                }),
                Cell::Window if !lit_groups.contains(&cell.group_id) => {
                    let Some(inward) = Dir::ALL
                        .into_iter()
                        .find(|&d| !at_kind(&kind_at, c, r, d).is_wall())
                    else {
                        continue;
                    };
                    lit_groups.push(cell.group_id);
                    let (dx, dz) = inward.delta();
                    let inside = (r as i64 + dz) as usize * cols + (c as i64 + dx) as usize;
                    let g = cell.group;
                    lights.push(Light {
                        p: v3(
                            (g[0] + g[2]) * 0.5 + dx as f32 * 0.9,
                            1.6,
                            (g[1] + g[3]) * 0.5 + dz as f32 * 0.9,
                        ),
                        colour: scale(srgb(225, 235, 255), 0.4),
                        falloff: 0.5,
                        zone: cells[inside].zone,
                    });
                }
                _ => {}
            }
        }
        let wall = CellInfo {
            kind: Cell::Wall,
            zone: 0,
            wood: false,
            prims: (0, 0),
            group: [0.0; 4],
            group_id: 0,
            back: Dir::S,
            shadows_floor: true,
        };
        World {
            cols,
            rows,
            cells,
            wall,
            prims,
            lights,
            fixtures,
            palette,
        }
    }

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
        let pal = &self.palette;
        let Some(hit) = self.intersect(o, d) else {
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

    fn fog(&self, colour: Rgb, dist: f32) -> Rgb {
        let f = (-dist * self.palette.fog_density).exp();
        mix(self.palette.fog, colour, f)
    }

    fn light(&self, p: V3, n: V3, zone: u32) -> Rgb {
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
    fn floor_occlusion(&self, index: usize, p: V3, info: &CellInfo) -> f32 {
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

    fn ceiling_occlusion(&self, index: usize, p: V3) -> f32 {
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

    #[allow(clippy::too_many_arguments)]
    fn wall_surface(
        &self,
        wall: usize,
        front: usize,
        p: V3,
        n: V3,
        d: V3,
        bounce: u32,
        dist: f32,
    ) -> WallLook {
        let pal = &self.palette;
        let info = self.info(wall);
        let zone = self.info(front).zone;
        let along_z = n.x != 0.0;
        let (u, face) = if along_z {
            (p.z, if n.x > 0.0 { 0 } else { 1 })
        } else {
            (p.x, if n.z > 0.0 { 2 } else { 3 })
        };
        let v = p.y;
        // Concave corners and the floor and ceiling edges gather shadow.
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
        let (g0, g1) = if along_z {
            (info.group[1], info.group[3])
        } else {
            (info.group[0], info.group[2])
        };
        let plain = || pal.wall(zone, u, v, face);
        let framed = |u0: f32, u1: f32, v0: f32, v1: f32, border: f32| -> Option<bool> {
            if u < u0 || u > u1 || v < v0 || v > v1 {
                None
            } else {
                Some(u < u0 + border || u > u1 - border || v < v0 + border || v > v1 - border)
            }
        };
        let colour = match info.kind {
            Cell::Window => {
                let (u0, u1) = (g0 + 0.07, g1 - 0.07);
                match framed(u0, u1, 0.9, 2.15, 0.05) {
                    Some(true) => pal.room(zone).ceiling,
                    Some(false) => {
                        let rel = u - g0;
                        let mullion = (rel - S * (rel / S).round()).abs() < 0.015
                            && rel > 0.1
                            && rel < g1 - g0 - 0.1;
                        if mullion || (v - 1.75).abs() < 0.015 {
                            pal.room(zone).ceiling
                        } else {
                            let dl = d.len();
                            let view = [d.x / dl, d.y / dl, d.z / dl];
                            let sky = pal.outside(view);
                            return WallLook::Final(self.fog(scale(sky, 0.95), dist));
                        }
                    }
                    None if v > 0.84 && v < 0.9 && u > u0 - 0.04 && u < u1 + 0.04 => {
                        scale(pal.room(zone).trim, 1.3)
                    }
                    None => plain(),
                }
            }
            Cell::Mirror => match framed(g0 + 0.06, g1 - 0.06, 0.95, 1.95, 0.035) {
                Some(true) => scale(pal.woods[2], 0.8),
                Some(false) => {
                    if bounce >= MAX_BOUNCES {
                        scale(pal.metal, 0.5)
                    } else {
                        let reflected = d.sub(n.mul(2.0 * d.dot(n)));
                        let origin = p.add(n.mul(1e-3));
                        let seen = self.trace(origin, reflected, bounce + 1, dist);
                        return WallLook::Final(mix(
                            scale(seen, 0.88),
                            self.fog(pal.metal, dist),
                            0.08,
                        ));
                    }
                }
                None => plain(),
            },
            Cell::Picture => match framed(g0 + 0.09, g1 - 0.09, 1.15, 1.72, 0.03) {
                Some(true) => scale(pal.woods[(info.group_id % 3) as usize], 0.7),
                Some(false) => {
                    let s = (u - g0 - 0.12) / (g1 - g0 - 0.24);
                    let t = (v - 1.18) / 0.51;
                    let id = info.group_id.wrapping_mul(2 + face as u32);
                    // Flip on the faces where u runs right to left for someone facing the
                    // wall, so pictures are never mirrored.
                    pal.art(id, if face == 1 || face == 2 { 1.0 - s } else { s }, t)
                }
                None => plain(),
            },
            Cell::Door => {
                let (u0, u1) = (g0 + 0.05, g1 - 0.05);
                match framed(u0, u1, -1.0, 2.08, 0.06) {
                    Some(true) => pal.room(zone).skirting,
                    Some(false) => {
                        let leaf = pal.wood(1, v, u, info.group_id);
                        let (pu0, pu1) = (u0 + 0.14, u1 - 0.14);
                        let in_panel = |v0: f32, v1: f32| u > pu0 && u < pu1 && v > v0 && v < v1;
                        let edge = |v0: f32, v1: f32| {
                            in_panel(v0, v1)
                                && (u < pu0 + 0.02
                                    || u > pu1 - 0.02
                                    || v < v0 + 0.02
                                    || v > v1 - 0.02)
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
                    None => plain(),
                }
            }
            _ => plain(),
        };
        WallLook::Lit(colour, ao)
    }

    /// A primitive's colour at a point, and whether it glows.
    fn prim_surface(&self, prim: &Prim, info: &CellInfo, p: V3, n: V3) -> (Rgb, bool) {
        let pal = &self.palette;
        let top = n.y > 0.5;
        let vertical = n.y.abs() < 0.5;
        // Coordinate along a vertical face, continuous across a group.
        let along = if n.x.abs() > 0.5 { p.z } else { p.x };
        let front = front_normal(info.back);
        let facing_front = vertical && n.dot(front) > 0.5;
        let frac = along.rem_euclid(S);
        let seam = !(0.008..=S - 0.008).contains(&frac);
        let colour = match prim.mat {
            Mat::Enamel => scale(pal.enamel, 0.97 + 0.06 * n.y.abs()),
            Mat::Tub => {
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
            Mat::ToiletBowl => {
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
            Mat::Basin | Mat::KitchenSinkTop => {
                let (lo, hi) = match prim.shape {
                    Shape::Cuboid { lo, hi } => (lo, hi),
                    _ => (p, p),
                };
                let rim = if prim.mat == Mat::Basin { 0.05 } else { 0.07 };
                let inside =
                    p.x > lo.x + rim && p.x < hi.x - rim && p.z > lo.z + rim && p.z < hi.z - rim;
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
            Mat::Chrome => {
                let k = 0.55 + 0.45 * (n.x * 0.6 + n.z * 0.8).abs();
                scale(pal.metal, k)
            }
            Mat::Cabinet | Mat::Counter => {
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
            Mat::CounterTop => pal.stone(
                if vertical { along } else { p.x },
                if vertical { p.y * 3.0 } else { p.z },
            ),
            Mat::Fridge => {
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
            Mat::Stove => {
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
            Mat::Washer => {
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
            Mat::Fabric => pal.fabric(
                pal.fabric,
                along + p.z * (top as i32 as f32),
                p.y + p.x * (top as i32 as f32),
            ),
            Mat::Cushion => {
                let c = pal.fabric(pal.cushion, along, p.y + p.x + p.z);
                if top && (seam || (p.x.rem_euclid(S) < 0.01 || p.z.rem_euclid(S) < 0.01)) {
                    scale(c, 0.6)
                } else {
                    c
                }
            }
            Mat::Mattress => {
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
            Mat::Pillow => pal.fabric(srgb(245, 245, 240), p.x, p.z + p.y),
            Mat::Wood(tone) => {
                if top {
                    pal.wood(usize::from(tone), p.x, p.z, info.group_id)
                } else {
                    pal.wood(usize::from(tone), p.y, along, info.group_id)
                }
            }
            Mat::Shelf => {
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
            Mat::Screen => {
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
            Mat::Trim => pal.room(info.zone).ceiling,
        };
        (colour, false)
    }
}

enum WallLook {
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

fn encode(c: f32) -> u8 {
    (c.clamp(0.0, 1.0).sqrt() * 255.0 + 0.5) as u8
}

fn at_kind(kind_at: &impl Fn(i64, i64) -> Cell, c: usize, r: usize, d: Dir) -> Cell {
    let (dx, dz) = d.delta();
    kind_at(c as i64 + dx, r as i64 + dz)
}

fn shadows_floor(kind: Cell) -> bool {
    matches!(
        kind,
        Cell::Bathtub
            | Cell::Cabinet
            | Cell::Counter
            | Cell::Fridge
            | Cell::Stove
            | Cell::Washer
            | Cell::Sofa
            | Cell::Bed
            | Cell::Shelf
            | Cell::Television
    )
}

/// Where a cell sits in its object: a frame with `a` across the object (along its back wall)
/// and `d` the depth from the back, both in [0, S] within the cell.
struct Frame {
    x0: f32,
    z0: f32,
    back: Dir,
    /// Whether the cell is at the group's back edge, front edge, and either end across.
    at_back: bool,
    at_front: bool,
    at_start: bool,
    at_end: bool,
}

impl Frame {
    fn new(info: &CellInfo, c: usize, r: usize) -> Frame {
        let (x0, z0) = (c as f32 * S, r as f32 * S);
        let g = info.group;
        let near = |a: f32, b: f32| (a - b).abs() < 1e-3;
        let (left, right, bottom, top) = (
            near(x0, g[0]),
            near(x0 + S, g[2]),
            near(z0, g[1]),
            near(z0 + S, g[3]),
        );
        let (at_back, at_front, at_start, at_end) = match info.back {
            Dir::N => (top, bottom, left, right),
            Dir::S => (bottom, top, right, left),
            Dir::E => (right, left, bottom, top),
            Dir::W => (left, right, top, bottom),
        };
        Frame {
            x0,
            z0,
            back: info.back,
            at_back,
            at_front,
            at_start,
            at_end,
        }
    }

    fn point(&self, a: f32, d: f32) -> (f32, f32) {
        match self.back {
            Dir::N => (self.x0 + a, self.z0 + S - d),
            Dir::S => (self.x0 + S - a, self.z0 + d),
            Dir::E => (self.x0 + S - d, self.z0 + a),
            Dir::W => (self.x0 + d, self.z0 + S - a),
        }
    }

    fn cuboid(&self, a0: f32, a1: f32, d0: f32, d1: f32, y0: f32, y1: f32) -> Shape {
        let (xa, za) = self.point(a0, d0);
        let (xb, zb) = self.point(a1, d1);
        Shape::Cuboid {
            lo: v3(xa.min(xb), y0, za.min(zb)),
            hi: v3(xa.max(xb), y1, za.max(zb)),
        }
    }

    fn cylinder(&self, a: f32, d: f32, r: f32, y0: f32, y1: f32) -> Shape {
        let (cx, cz) = self.point(a, d);
        Shape::Cylinder { cx, cz, r, y0, y1 }
    }

    /// The across range with an inset only at the group's ends, so runs of cells join up.
    fn across(&self, inset: f32) -> (f32, f32) {
        (
            if self.at_start { inset } else { 0.0 },
            if self.at_end { S - inset } else { S },
        )
    }

    fn depth(&self, back_inset: f32, front_inset: f32) -> (f32, f32) {
        (
            if self.at_back { back_inset } else { 0.0 },
            if self.at_front { S - front_inset } else { S },
        )
    }
}

/// Primitives of one cell.
fn build(
    info: &CellInfo,
    c: usize,
    r: usize,
    kitchen_sink: bool,
    walls: &[Dir],
    out: &mut Vec<Prim>,
) {
    let f = Frame::new(info, c, r);
    let mut add = |shape: Shape, mat: Mat| out.push(Prim { shape, mat });
    let h = S * 0.5;
    match info.kind {
        Cell::Bathtub => add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.55), Mat::Tub),
        Cell::Toilet => {
            add(f.cylinder(h, 0.3, 0.16, 0.0, 0.42), Mat::ToiletBowl);
            add(f.cuboid(0.07, S - 0.07, 0.02, 0.18, 0.3, 0.8), Mat::Enamel);
        }
        Cell::Sink if kitchen_sink => {
            add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.9), Mat::Counter);
            add(f.cuboid(0.0, S, 0.0, S, 0.9, 0.95), Mat::KitchenSinkTop);
            add(f.cylinder(h, 0.05, 0.018, 0.95, 1.22), Mat::Chrome);
            add(
                f.cuboid(h - 0.015, h + 0.015, 0.05, 0.2, 1.19, 1.22),
                Mat::Chrome,
            );
        }
        Cell::Sink => {
            add(f.cylinder(h, 0.17, 0.07, 0.0, 0.72), Mat::Enamel);
            add(f.cuboid(0.03, S - 0.03, 0.02, 0.42, 0.72, 0.87), Mat::Basin);
            add(f.cylinder(h, 0.05, 0.018, 0.87, 1.0), Mat::Chrome);
        }
        Cell::Cabinet => add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.9), Mat::Cabinet),
        Cell::Counter => {
            add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.9), Mat::Counter);
            add(f.cuboid(0.0, S, 0.0, S, 0.9, 0.95), Mat::CounterTop);
        }
        Cell::Fridge => {
            let (a0, a1) = f.across(0.015);
            let (d0, d1) = f.depth(0.02, 0.03);
            add(f.cuboid(a0, a1, d0, d1, 0.0, 1.85), Mat::Fridge);
        }
        Cell::Stove => add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.92), Mat::Stove),
        Cell::Washer => {
            let (a0, a1) = f.across(0.015);
            let (d0, d1) = f.depth(0.02, 0.04);
            add(f.cuboid(a0, a1, d0, d1, 0.0, 0.86), Mat::Washer);
        }
        Cell::Sofa => {
            let (a0, a1) = f.across(0.02);
            let (d0, d1) = f.depth(0.0, 0.03);
            add(f.cuboid(a0, a1, d0, d1, 0.08, 0.42), Mat::Cushion);
            add(f.cuboid(a0, a1, d0, d1, 0.0, 0.08), Mat::Wood(2));
            if f.at_back {
                add(f.cuboid(a0, a1, 0.0, 0.16, 0.42, 0.85), Mat::Fabric);
            }
            if f.at_start {
                add(f.cuboid(a0, 0.14, d0, d1, 0.42, 0.62), Mat::Fabric);
            }
            if f.at_end {
                add(f.cuboid(S - 0.14, a1, d0, d1, 0.42, 0.62), Mat::Fabric);
            }
        }
        Cell::Table => {
            let (a0, a1) = f.across(0.02);
            let (d0, d1) = f.depth(0.02, 0.02);
            add(f.cuboid(a0, a1, d0, d1, 0.71, 0.76), Mat::Wood(1));
            let legs = [
                (f.at_start && f.at_back, 0.04, 0.04),
                (f.at_end && f.at_back, S - 0.09, 0.04),
                (f.at_start && f.at_front, 0.04, S - 0.09),
                (f.at_end && f.at_front, S - 0.09, S - 0.09),
            ];
            for (present, a, d) in legs {
                if present {
                    add(f.cuboid(a, a + 0.05, d, d + 0.05, 0.0, 0.71), Mat::Wood(2));
                }
            }
        }
        Cell::Chair => {
            add(f.cuboid(0.08, 0.42, 0.08, 0.42, 0.42, 0.47), Mat::ChairSeat);
            for (a, d) in [(0.08, 0.08), (0.385, 0.08), (0.08, 0.385), (0.385, 0.385)] {
                add(
                    f.cuboid(a, a + 0.035, d, d + 0.035, 0.0, 0.42),
                    Mat::Wood(2),
                );
            }
            add(
                f.cuboid(0.08, 0.42, 0.08, 0.115, 0.47, 0.92),
                Mat::ChairSeat,
            );
        }
        Cell::Bed => {
            let (a0, a1) = f.across(0.01);
            let (d0, d1) = f.depth(0.0, 0.01);
            add(f.cuboid(a0, a1, d0, d1, 0.0, 0.3), Mat::Wood(2));
            add(
                f.cuboid(
                    a0 + 0.01 * f.at_start as i32 as f32,
                    a1 - 0.01 * f.at_end as i32 as f32,
                    d0,
                    d1,
                    0.3,
                    0.55,
                ),
                Mat::Mattress,
            );
            if f.at_back {
                add(f.cuboid(a0, a1, 0.0, 0.06, 0.55, 1.05), Mat::Wood(1));
                add(
                    f.cuboid(0.05, S - 0.05, 0.08, 0.36, 0.55, 0.66),
                    Mat::Pillow,
                );
            }
        }
        Cell::Shelf => {
            let (a0, a1) = f.across(0.01);
            add(f.cuboid(a0, a1, 0.0, 0.32, 0.0, 1.9), Mat::Shelf);
        }
        Cell::Television => {
            let (a0, a1) = f.across(0.02);
            add(f.cuboid(a0, a1, 0.0, 0.42, 0.0, 0.45), Mat::Wood(2));
            add(
                f.cuboid(a0 + 0.02, a1 - 0.02, 0.14, 0.19, 0.55, 1.2),
                Mat::Screen,
            );
            if f.at_start {
                add(
                    f.cuboid(S - 0.04, S, 0.15, 0.18, 0.45, 0.55),
                    Mat::DarkMetal,
                );
            }
        }
        Cell::Plant => {
            add(f.cylinder(h, h, 0.13, 0.0, 0.32), Mat::Pot);
            add(f.cylinder(h, h, 0.02, 0.32, 0.58), Mat::Trunk);
            let (x, z) = f.point(h, h);
            add(
                Shape::Sphere {
                    c: v3(x, 0.78, z),
                    r: 0.22,
                },
                Mat::Leaves,
            );
            let (x2, z2) = f.point(h + 0.06, h - 0.04);
            add(
                Shape::Sphere {
                    c: v3(x2, 1.0, z2),
                    r: 0.14,
                },
                Mat::Leaves,
            );
        }
        Cell::Lamp => {
            add(f.cylinder(h, h, 0.14, 0.0, 0.03), Mat::DarkMetal);
            add(f.cylinder(h, h, 0.015, 0.03, 1.32), Mat::DarkMetal);
            add(f.cylinder(h, h, 0.2, 1.32, 1.62), Mat::LampShade);
        }
        Cell::Doorway => {
            let (x0, z0) = (c as f32 * S, r as f32 * S);
            add(
                Shape::Cuboid {
                    lo: v3(x0, 2.05, z0),
                    hi: v3(x0 + S, CEILING, z0 + S),
                },
                Mat::Trim,
            );
            for &d in walls {
                let t = 0.05;
                let (lo, hi) = match d {
                    Dir::N => (v3(x0, 0.0, z0 + S - t), v3(x0 + S, 2.05, z0 + S)),
                    Dir::S => (v3(x0, 0.0, z0), v3(x0 + S, 2.05, z0 + t)),
                    Dir::E => (v3(x0 + S - t, 0.0, z0), v3(x0 + S, 2.05, z0 + S)),
                    Dir::W => (v3(x0, 0.0, z0), v3(x0 + t, 2.05, z0 + S)),
                };
                add(Shape::Cuboid { lo, hi }, Mat::Trim);
            }
        }
        _ => {}
    }
}

/// Nearest intersection with `t` in (EPS, t_max), and the outward normal there.
fn hit_shape(shape: &Shape, o: V3, d: V3, t_max: f32) -> Option<(f32, V3)> {
    match *shape {
        Shape::Cuboid { lo, hi } => {
            let mut t_near = f32::NEG_INFINITY;
            let mut t_far = f32::INFINITY;
            let mut normal = v3(0.0, 0.0, 0.0);
            for axis in 0..3 {
                let (oa, da, la, ha) = match axis {
                    0 => (o.x, d.x, lo.x, hi.x),
                    1 => (o.y, d.y, lo.y, hi.y),
                    _ => (o.z, d.z, lo.z, hi.z),
                };
                if da == 0.0 {
                    if oa < la || oa > ha {
                        return None;
                    }
                    continue;
                }
                let inv = 1.0 / da;
                let (mut t0, mut t1) = ((la - oa) * inv, (ha - oa) * inv);
                if t0 > t1 {
                    std::mem::swap(&mut t0, &mut t1);
                }
                if t0 > t_near {
                    t_near = t0;
                    let s = -da.signum();
                    normal = match axis {
                        0 => v3(s, 0.0, 0.0),
                        1 => v3(0.0, s, 0.0),
                        _ => v3(0.0, 0.0, s),
                    };
                }
                t_far = t_far.min(t1);
            }
            (t_near <= t_far && t_near > EPS && t_near < t_max).then_some((t_near, normal))
        }
        Shape::Cylinder { cx, cz, r, y0, y1 } => {
            let mut best: Option<(f32, V3)> = None;
            let (ox, oz) = (o.x - cx, o.z - cz);
            let a = d.x * d.x + d.z * d.z;
            if a > 0.0 {
                let b = ox * d.x + oz * d.z;
                let c = ox * ox + oz * oz - r * r;
                let disc = b * b - a * c;
                if disc >= 0.0 {
                    let t = (-b - disc.sqrt()) / a;
                    if t > EPS && t < t_max {
                        let y = o.y + t * d.y;
                        if y >= y0 && y <= y1 {
                            let (px, pz) = (ox + t * d.x, oz + t * d.z);
                            best = Some((t, v3(px / r, 0.0, pz / r)));
                        }
                    }
                }
            }
            let cap = |plane: f32, up: f32| -> Option<(f32, V3)> {
                let t = (plane - o.y) / d.y;
                let (px, pz) = (ox + t * d.x, oz + t * d.z);
                (t > EPS && t < t_max && px * px + pz * pz <= r * r)
                    .then_some((t, v3(0.0, up, 0.0)))
            };
            let capped = if d.y < 0.0 && o.y > y1 {
                cap(y1, 1.0)
            } else if d.y > 0.0 && o.y < y0 {
                cap(y0, -1.0)
            } else {
                None
            };
            match (best, capped) {
                (Some(s), Some(c)) => Some(if c.0 < s.0 { c } else { s }),
                (s, c) => s.or(c),
            }
        }
        Shape::Sphere { c, r } => {
            let oc = o.sub(c);
            let a = d.dot(d);
            let b = oc.dot(d);
            let cc = oc.dot(oc) - r * r;
            let disc = b * b - a * cc;
            if disc < 0.0 {
                return None;
            }
            let t = (-b - disc.sqrt()) / a;
            (t > EPS && t < t_max).then(|| {
                let p = oc.add(d.mul(t));
                (t, p.mul(1.0 / r))
            })
        }
    }
}
