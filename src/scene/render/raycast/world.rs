//! Building a [`World`] from a plan: rooms, groups of like cells and the way each object faces,
//! the primitives of every cell, and the lights.

use super::cell::CellInfo;
use super::furniture::{build, shadows_floor, Prim};
use super::geometry::{v3, Dir, V3};
use super::{World, CEILING, S};
use crate::scene::graph::breadth_first;
use crate::scene::render::plan::{Cell, Plan};
use crate::scene::render::textures::{scale, srgb, Palette, Rgb};

#[derive(Debug, Clone, Copy)]
pub(super) struct Light {
    pub(super) p: V3,
    pub(super) colour: Rgb,
    pub(super) falloff: f32,
    /// The room it lights. Nothing casts shadows, so without this a light would shine through
    /// walls into the next room.
    pub(super) zone: u32,
}

impl World {
    pub fn new(plan: &Plan, seed: u64) -> World {
        let grid = Grid::new(plan);
        let mut cells = grid.blank_cells();
        let rooms = grid.find_rooms(&cells);
        grid.assign_rooms(&mut cells, &rooms);
        let centroids = grid.room_centroids(&rooms);
        grid.group_like_cells(&mut cells, &centroids);
        let prims = grid.build_prims(&mut cells);
        let palette = Palette::new(seed);
        let (mut lights, fixtures) = ceiling_lights(&rooms, &centroids);
        grid.add_lamp_and_window_lights(&cells, &palette, &mut lights);
        World {
            cols: grid.cols,
            rows: grid.rows,
            cells,
            wall: CellInfo::outside_wall(),
            prims,
            lights,
            fixtures,
            palette,
        }
    }
}

/// The plan seen as the renderer's grid: rows counted from the other end, so the stages of
/// [`World::new`] share one way of indexing cells and finding their neighbours.
struct Grid<'a> {
    plan: &'a Plan,
    cols: usize,
    rows: usize,
}

/// A group of like cells found by [`Grid::group_like_cells`]: its member cells and bounding
/// box (x0, z0, x1, z1).
struct Group {
    kind: Cell,
    zone: u32,
    members: Vec<usize>,
    bounds: [f32; 4],
}

impl<'a> Grid<'a> {
    fn new(plan: &'a Plan) -> Grid<'a> {
        Grid {
            plan,
            cols: plan.width(),
            rows: plan.height(),
        }
    }

    fn kind_at(&self, c: i64, r: i64) -> Cell {
        self.plan.cell(c, self.rows as i64 - 1 - r)
    }

    /// The kind of the cell next to (c, r) in direction `d`; off the plan, a wall.
    fn kind_beside(&self, c: usize, r: usize, d: Dir) -> Cell {
        let (dx, dz) = d.delta();
        self.kind_at(c as i64 + dx, r as i64 + dz)
    }

    fn index(&self, c: usize, r: usize) -> usize {
        r * self.cols + c
    }

    /// Indices of the cells beside cell `i` that lie on the plan.
    fn neighbours(&self, i: usize) -> impl Iterator<Item = usize> + '_ {
        let (c, r) = ((i % self.cols) as i64, (i / self.cols) as i64);
        Dir::ALL.into_iter().filter_map(move |d| {
            let (dx, dz) = d.delta();
            let (nc, nr) = (c + dx, r + dz);
            (nc >= 0 && nr >= 0 && (nc as usize) < self.cols && (nr as usize) < self.rows)
                .then(|| self.index(nc as usize, nr as usize))
        })
    }

    /// Every cell with its kind and defaults; the later stages fill in rooms, groups and
    /// primitives.
    fn blank_cells(&self) -> Vec<CellInfo> {
        (0..self.rows)
            .flat_map(|r| (0..self.cols).map(move |c| (c, r)))
            .map(|(c, r)| {
                let kind = self.kind_at(c as i64, r as i64);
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
            .collect()
    }

    /// Rooms: connected free floor, doorways excluded so each side of a door is its own
    /// room with its own style and light. Each room lists its cells in the order found.
    fn find_rooms(&self, cells: &[CellInfo]) -> Vec<Vec<usize>> {
        let is_floor = |k: Cell| k == Cell::Floor || k == Cell::Wood;
        let mut zone: Vec<Option<u32>> = vec![None; cells.len()];
        let mut rooms: Vec<Vec<usize>> = Vec::new();
        for start in 0..cells.len() {
            if zone[start].is_some() || !is_floor(cells[start].kind) {
                continue;
            }
            let id = rooms.len() as u32;
            let mut members = vec![start];
            zone[start] = Some(id);
            breadth_first(
                &mut members,
                |i| self.neighbours(i),
                |_, n| {
                    let reached = zone[n].is_none() && is_floor(cells[n].kind);
                    if reached {
                        zone[n] = Some(id);
                    }
                    reached
                },
            );
            rooms.push(members);
        }
        rooms
    }

    /// Sets every cell's room. Doorways and furniture take the room (and floor) of the
    /// nearest room cell; walls, and anything no room reaches, are left in room 0.
    fn assign_rooms(&self, cells: &mut [CellInfo], rooms: &[Vec<usize>]) {
        let mut zone: Vec<Option<u32>> = vec![None; cells.len()];
        for (id, room) in rooms.iter().enumerate() {
            for &i in room {
                zone[i] = Some(id as u32);
            }
        }
        let mut queue: Vec<usize> = rooms.iter().flatten().copied().collect();
        queue.sort_unstable();
        breadth_first(
            &mut queue,
            |i| self.neighbours(i),
            |here, n| {
                let reached = zone[n].is_none() && !cells[n].kind.is_wall();
                if reached {
                    zone[n] = zone[here];
                    cells[n].wood = cells[here].wood;
                }
                reached
            },
        );
        for (cell, z) in cells.iter_mut().zip(&zone) {
            cell.zone = z.unwrap_or(0);
        }
    }

    /// The middle (x, z) of each room's floor, in world units: where its ceiling light hangs
    /// and what free-standing furniture faces.
    fn room_centroids(&self, rooms: &[Vec<usize>]) -> Vec<(f32, f32)> {
        let cols = self.cols;
        rooms
            .iter()
            .map(|room| {
                let n = room.len() as f32;
                let x = room.iter().map(|&i| (i % cols) as f32 + 0.5).sum::<f32>() / n * S;
                let z = room.iter().map(|&i| (i / cols) as f32 + 0.5).sum::<f32>() / n * S;
                (x, z)
            })
            .collect()
    }

    /// Groups of like cells (furniture and wall fixtures): each member learns its group's
    /// bounding box, id and the side its back is against, so the group is drawn as one piece.
    fn group_like_cells(&self, cells: &mut [CellInfo], centroids: &[(f32, f32)]) {
        let mut grouped = vec![false; cells.len()];
        let mut group_count = 0u32;
        for start in 0..cells.len() {
            let kind = cells[start].kind;
            if grouped[start] || kind.is_free() || kind == Cell::Wall {
                continue;
            }
            let group = self.flood_group(cells, start, &mut grouped);
            let back = self.back_of(&group, centroids);
            for &m in &group.members {
                cells[m].group = group.bounds;
                cells[m].group_id = group_count;
                cells[m].back = back;
            }
            group_count += 1;
        }
    }

    /// The connected cells of `start`'s kind not yet grouped, marked as grouped, with their
    /// bounding box.
    fn flood_group(&self, cells: &[CellInfo], start: usize, grouped: &mut [bool]) -> Group {
        let kind = cells[start].kind;
        let mut members = vec![start];
        grouped[start] = true;
        breadth_first(
            &mut members,
            |i| self.neighbours(i),
            |_, n| {
                let reached = !grouped[n] && cells[n].kind == kind;
                grouped[n] |= reached;
                reached
            },
        );
        let (mut x0, mut z0, mut x1, mut z1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
        for &m in &members {
            let (c, r) = ((m % self.cols) as f32, (m / self.cols) as f32);
            x0 = x0.min(c * S);
            z0 = z0.min(r * S);
            x1 = x1.max((c + 1.0) * S);
            z1 = z1.max((r + 1.0) * S);
        }
        Group {
            kind,
            zone: cells[start].zone,
            members,
            bounds: [x0, z0, x1, z1],
        }
    }

    /// The side a group's back is against. Chairs turn their back on the table. Everything
    /// else backs onto the wall it touches most, or, free-standing, faces the middle of its
    /// room; a long object backs onto one of its long sides (a shelf, a sofa), except a bed,
    /// whose head is at a short end.
    fn back_of(&self, group: &Group, centroids: &[(f32, f32)]) -> Dir {
        let Group {
            kind,
            zone,
            ref members,
            bounds: [x0, z0, x1, z1],
        } = *group;
        let at = |m: usize, d: Dir| self.kind_beside(m % self.cols, m / self.cols, d);
        let (long_x, long_z) = (x1 - x0 > z1 - z0 + 1e-3, z1 - z0 > x1 - x0 + 1e-3);
        let candidates: &[Dir] = match (long_x, long_z, kind == Cell::Bed) {
            (true, _, false) | (_, true, true) => &[Dir::S, Dir::N],
            (_, true, false) | (true, _, true) => &[Dir::W, Dir::E],
            _ => &Dir::ALL,
        };
        let table = Dir::ALL
            .into_iter()
            .find(|&d| kind == Cell::Chair && members.iter().any(|&m| at(m, d) == Cell::Table));
        if let Some(d) = table {
            return d.opposite();
        }
        let mut best = (0, None);
        for &d in candidates {
            let count = members.iter().filter(|&&m| at(m, d).is_wall()).count();
            if count > best.0 {
                best = (count, Some(d));
            }
        }
        best.1.unwrap_or_else(|| {
            let (cx, cz) = centroids.get(zone as usize).copied().unwrap_or((x0, z0));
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

    /// The primitives of every cell, in cell order; each cell records its range of them. A
    /// sink beside a counter is a kitchen sink, and shadows the floor like the counter does.
    fn build_prims(&self, cells: &mut [CellInfo]) -> Vec<Prim> {
        let mut prims = Vec::new();
        for (i, cell) in cells.iter_mut().enumerate() {
            let start = prims.len() as u32;
            let (c, r) = (i % self.cols, i / self.cols);
            let kitchen_sink = cell.kind == Cell::Sink
                && Dir::ALL
                    .into_iter()
                    .any(|d| self.kind_beside(c, r, d) == Cell::Counter);
            let walls: Vec<Dir> = Dir::ALL
                .into_iter()
                .filter(|&d| self.kind_beside(c, r, d).is_wall())
                .collect();
            build(cell, c, r, kitchen_sink, &walls, &mut prims);
            cell.prims = (start, prims.len() as u32);
            if kitchen_sink {
                cell.shadows_floor = true;
            }
        }
        prims
    }

    /// A warm light for each lamp, and a cool one for each window (one per group of window
    /// cells), put in the room the window looks into.
    fn add_lamp_and_window_lights(
        &self,
        cells: &[CellInfo],
        palette: &Palette,
        lights: &mut Vec<Light>,
    ) {
        let mut lit_groups = Vec::new();
        for (i, cell) in cells.iter().enumerate() {
            let (c, r) = (i % self.cols, i / self.cols);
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
                        .find(|&d| !self.kind_beside(c, r, d).is_wall())
                    else {
                        continue;
                    };
                    lit_groups.push(cell.group_id);
                    let (dx, dz) = inward.delta();
                    let inside = (r as i64 + dz) as usize * self.cols + (c as i64 + dx) as usize;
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
    }
}

/// One ceiling light per room, over its middle, and the fixtures (x, z, room) drawn for
/// them.
fn ceiling_lights(
    rooms: &[Vec<usize>],
    centroids: &[(f32, f32)],
) -> (Vec<Light>, Vec<(f32, f32, u32)>) {
    let mut lights = Vec::new();
    let mut fixtures = Vec::new();
    for (id, (room, &(x, z))) in rooms.iter().zip(centroids).enumerate() {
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
    (lights, fixtures)
}
