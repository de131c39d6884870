//! Random rooms: floor plans drawn from a seed, so a user can train on a family of rooms
//! without drawing each plan.
//!
//! A plan is drawn in steps, all from one seeded generator: a target number of free cells in
//! the requested range; a shape (one rectangular room, an L-shaped room, or two rooms joined by
//! a doorway) sized for that target plus room for furniture; a purpose per room (bathroom,
//! kitchen, living room, bedroom), which picks its floor and its furniture; wall fixtures
//! (windows, a door, pictures, mirrors) on the outer walls; then furniture, piece by piece,
//! until the free cells come down to the target. A piece that would cut the free cells in two
//! or take them below the range is not placed, and a drawing that misses the range is thrown
//! away and drawn again, so every plan returned is connected and within the range. The
//! textures, palette and lighting come from the same seed through the renderer's palette.

use std::ops::RangeInclusive;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::plan::{Cell, Plan};
use super::RenderError;
use crate::scene::graph::breadth_first;

/// The layout name that asks for a random room.
pub const RANDOM_LAYOUT: &str = "random";
/// Free cells of a random room unless asked otherwise: four states each, so 120 to 240 states,
/// around the size of the paper's bathroom (180 states).
pub const DEFAULT_FREE_CELLS: RangeInclusive<usize> = 30..=60;
/// Smallest and largest free-cell counts a random room may be asked for; below the smallest
/// there is no space for furniture, and above the largest a single room stops looking like one.
pub const MIN_FREE_CELLS: usize = 12;
pub const MAX_FREE_CELLS: usize = 1000;
/// Drawings tried before giving up; a drawing within the range almost always comes within the
/// first few, so this only bounds the time taken by a range that cannot be met.
const ATTEMPTS: usize = 400;
/// The generator stream for plans, so that they are drawn independently of the palette, which
/// is seeded with the same seed.
const PLAN_STREAM: u64 = 0x726f_6f6d;

/// Parses a free-cell range as the CLI takes it: `MIN..MAX` (inclusive), `MIN..=MAX`, or a
/// single number for exactly that many free cells.
pub fn parse_free_cells(text: &str) -> Result<RangeInclusive<usize>, String> {
    let number = |s: &str| {
        s.trim()
            .parse::<usize>()
            .map_err(|_| format!("{s:?} is not a number of cells"))
    };
    let range = match text.split_once("..") {
        Some((lo, hi)) => number(lo)?..=number(hi.strip_prefix('=').unwrap_or(hi))?,
        None => {
            let n = number(text)?;
            n..=n
        }
    };
    check_free_cells(&range)?;
    Ok(range)
}

fn check_free_cells(range: &RangeInclusive<usize>) -> Result<(), String> {
    let (lo, hi) = (*range.start(), *range.end());
    if lo > hi {
        return Err(format!(
            "free cells {lo}..{hi}: the minimum is above the maximum"
        ));
    }
    if lo < MIN_FREE_CELLS || hi > MAX_FREE_CELLS {
        return Err(format!(
            "free cells {lo}..{hi}: a random room has {MIN_FREE_CELLS} to {MAX_FREE_CELLS} free cells"
        ));
    }
    Ok(())
}

/// Draws the floor plan of a random room with a free-cell count in `free_cells`. The same seed
/// and range always give the same plan.
pub fn random_plan(seed: u64, free_cells: RangeInclusive<usize>) -> Result<Plan, RenderError> {
    check_free_cells(&free_cells).map_err(RenderError::Options)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(PLAN_STREAM);
    for _ in 0..ATTEMPTS {
        if let Some(grid) = draw(&mut rng, &free_cells) {
            return Ok(Plan::parse(&grid.to_text())?);
        }
    }
    Err(RenderError::Options(format!(
        "no random room with {}..{} free cells came out of {ATTEMPTS} drawings for seed {seed}; try a wider range",
        free_cells.start(),
        free_cells.end()
    )))
}

/// What a room is for: picks its floor and its furniture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Purpose {
    Bathroom,
    Kitchen,
    Living,
    Bedroom,
}

const PURPOSES: [Purpose; 4] = [
    Purpose::Bathroom,
    Purpose::Kitchen,
    Purpose::Living,
    Purpose::Bedroom,
];

/// Grid directions as (column, row) steps, row growing down the map.
const STEPS: [(i64, i64); 4] = [(0, -1), (1, 0), (0, 1), (-1, 0)];

/// A plan being drawn: cells, and which room (1, 2) each interior cell belongs to; 0 for
/// walls and doorways, where no furniture goes.
struct Grid {
    width: usize,
    height: usize,
    cells: Vec<Cell>,
    room: Vec<u8>,
    /// The least free cells the plan may end with.
    min_free: usize,
}

impl Grid {
    fn index(&self, c: i64, r: i64) -> Option<usize> {
        (c >= 0 && r >= 0 && (c as usize) < self.width && (r as usize) < self.height)
            .then(|| r as usize * self.width + c as usize)
    }

    fn get(&self, c: i64, r: i64) -> Cell {
        self.index(c, r).map_or(Cell::Wall, |i| self.cells[i])
    }

    fn room_of(&self, c: i64, r: i64) -> u8 {
        self.index(c, r).map_or(0, |i| self.room[i])
    }

    fn set(&mut self, c: i64, r: i64, cell: Cell) {
        if let Some(i) = self.index(c, r) {
            self.cells[i] = cell;
        }
    }

    fn free_count(&self) -> usize {
        self.cells.iter().filter(|c| c.is_free()).count()
    }

    /// Whether every free cell can be reached from every other by moves between neighbours.
    fn connected(&self) -> bool {
        let Some(start) = self.cells.iter().position(|c| c.is_free()) else {
            return false;
        };
        let mut seen = vec![false; self.cells.len()];
        seen[start] = true;
        let mut queue = vec![start];
        breadth_first(
            &mut queue,
            |i| {
                let (c, r) = ((i % self.width) as i64, (i / self.width) as i64);
                STEPS
                    .into_iter()
                    .filter_map(move |(dc, dr)| self.index(c + dc, r + dr))
            },
            |_, n| {
                let reached = !seen[n] && self.cells[n].is_free();
                seen[n] |= reached;
                reached
            },
        );
        queue.len() == self.free_count()
    }

    /// Floor of a room that nothing stands on yet.
    fn open_floor(&self, c: i64, r: i64, room: u8) -> bool {
        matches!(self.get(c, r), Cell::Floor | Cell::Wood) && self.room_of(c, r) == room
    }

    fn neighbours(&self, c: i64, r: i64) -> impl Iterator<Item = Cell> + '_ {
        STEPS
            .into_iter()
            .map(move |(dc, dr)| self.get(c + dc, r + dr))
    }

    fn to_text(&self) -> String {
        let mut text = String::with_capacity((self.width + 1) * self.height);
        for row in self.cells.chunks(self.width) {
            text.extend(row.iter().map(|c| c.symbol()));
            text.push('\n');
        }
        text
    }
}

/// One drawing; `None` when it misses the range or comes out too bare, to be drawn again.
/// The stages draw from `rng` in this order, so the same seed gives the same plan.
fn draw(rng: &mut ChaCha8Rng, free_cells: &RangeInclusive<usize>) -> Option<Grid> {
    let shape = draw_shape(rng, free_cells);
    let mut grid = Grid::walled_rectangle(shape.inner_w, shape.inner_h, *free_cells.start());
    if shape.l_shaped && shape.inner_w >= 4 && shape.inner_h >= 4 {
        cut_corner(&mut grid, rng, &shape);
    }
    let mut purposes = vec![*PURPOSES.choose(rng).expect("purposes")];
    if shape.two_rooms {
        divide_rooms(&mut grid, rng, &shape);
        purposes.push(other_purpose(rng, purposes[0]));
    }
    lay_floors(&mut grid, rng, &purposes);
    add_fixtures(&mut grid, rng, &purposes);
    let furnished = furnish(&mut grid, rng, &purposes, shape.target);
    let filled = add_fillers(&mut grid, rng, &purposes, shape.target);
    let placed = furnished + filled;

    let free = grid.free_count();
    (free_cells.contains(&free) && placed >= 3 && grid.connected()).then_some(grid)
}

/// The size and kind of a drawing, chosen before any cell is set.
struct Shape {
    /// The free cells that furnishing brings the plan down to.
    target: usize,
    /// Interior columns and rows, inside the outer walls.
    inner_w: usize,
    inner_h: usize,
    /// One room with a corner cut away.
    l_shaped: bool,
    /// Two rooms joined by a doorway.
    two_rooms: bool,
}

/// Draws the target free cells, the kind of room and its interior size.
fn draw_shape(rng: &mut ChaCha8Rng, free_cells: &RangeInclusive<usize>) -> Shape {
    let (lo, hi) = (*free_cells.start(), *free_cells.end());
    let target = rng.gen_range(lo..=hi);
    let furniture_share = rng.gen_range(0.18..0.36);
    let area = ((target as f64 / (1.0 - furniture_share)).round() as usize).max(target + 2);
    let shape = rng.gen_range(0..100);
    let mut two_rooms = shape < 30 && area >= 28;
    let l_shaped = !two_rooms && shape < 60 && area >= 20;

    // Interior size: the L's cut and the dividing wall take cells, so the rectangle grows to
    // make up for them.
    let cut_share = if l_shaped {
        rng.gen_range(0.15..0.3)
    } else {
        0.0
    };
    let rect_area = area as f64 / (1.0 - cut_share);
    let aspect = rng.gen_range(0.6..1.7);
    let mut inner_w = ((rect_area * aspect).sqrt().round() as usize).max(3);
    let mut inner_h = ((rect_area / inner_w as f64).round() as usize).max(3);
    // Each of two rooms needs two cells of depth beside the dividing wall.
    two_rooms &= inner_w.max(inner_h) >= 5;
    if two_rooms {
        if inner_w >= inner_h {
            inner_w += 1;
        } else {
            inner_h += 1;
        }
    }
    Shape {
        target,
        inner_w,
        inner_h,
        l_shaped,
        two_rooms,
    }
}

impl Grid {
    /// A rectangle of floor, all of it room 1, inside a ring of wall.
    fn walled_rectangle(inner_w: usize, inner_h: usize, min_free: usize) -> Grid {
        let (width, height) = (inner_w + 2, inner_h + 2);
        let mut grid = Grid {
            width,
            height,
            cells: vec![Cell::Wall; width * height],
            room: vec![0; width * height],
            min_free,
        };
        for r in 1..=inner_h as i64 {
            for c in 1..=inner_w as i64 {
                let i = grid.index(c, r).expect("interior cell");
                grid.cells[i] = Cell::Floor;
                grid.room[i] = 1;
            }
        }
        grid
    }
}

/// Walls off one corner of the interior to make an L, leaving each arm at least two cells
/// wide.
fn cut_corner(grid: &mut Grid, rng: &mut ChaCha8Rng, shape: &Shape) {
    let (inner_w, inner_h) = (shape.inner_w, shape.inner_h);
    let cut_w = ((inner_w as f64 * rng.gen_range(0.3..0.6)).round() as usize).clamp(2, inner_w - 2);
    let cut_h = ((inner_h as f64 * rng.gen_range(0.3..0.6)).round() as usize).clamp(2, inner_h - 2);
    let (left, top) = (rng.gen_bool(0.5), rng.gen_bool(0.5));
    let columns = if left {
        1..=cut_w
    } else {
        inner_w - cut_w + 1..=inner_w
    };
    let rows = if top {
        1..=cut_h
    } else {
        inner_h - cut_h + 1..=inner_h
    };
    for r in rows {
        for c in columns.clone() {
            let i = grid.index(c as i64, r as i64).expect("interior cell");
            grid.cells[i] = Cell::Wall;
            grid.room[i] = 0;
        }
    }
}

/// A dividing wall across the longer side, each room at least two cells deep, with a doorway
/// one or two cells wide; the cells beyond the wall become room 2.
fn divide_rooms(grid: &mut Grid, rng: &mut ChaCha8Rng, shape: &Shape) {
    let (inner_w, inner_h) = (shape.inner_w, shape.inner_h);
    let across_columns = inner_w >= inner_h;
    let long = if across_columns { inner_w } else { inner_h };
    let short = if across_columns { inner_h } else { inner_w };
    let at = rng.gen_range(3..=long - 2) as i64;
    let door_width = if short >= 5 && rng.gen_bool(0.4) {
        2
    } else {
        1
    };
    let door_at = rng.gen_range(1..=short + 1 - door_width) as i64;
    for k in 1..=short as i64 {
        let (c, r) = if across_columns { (at, k) } else { (k, at) };
        let doorway = (door_at..door_at + door_width as i64).contains(&k);
        grid.set(c, r, if doorway { Cell::Doorway } else { Cell::Wall });
        let i = grid.index(c, r).expect("interior cell");
        grid.room[i] = 0;
    }
    for r in 1..=inner_h as i64 {
        for c in 1..=inner_w as i64 {
            let beyond = if across_columns { c > at } else { r > at };
            let i = grid.index(c, r).expect("interior cell");
            if beyond && grid.room[i] == 1 {
                grid.room[i] = 2;
            }
        }
    }
}

/// A purpose for the second room, drawn until it differs from the first's.
fn other_purpose(rng: &mut ChaCha8Rng, first: Purpose) -> Purpose {
    loop {
        let p = *PURPOSES.choose(rng).expect("purposes");
        if p != first {
            break p;
        }
    }
}

/// Wood for living rooms and bedrooms and plain floor for the rest, each flipped now and then
/// so that not every room of a purpose looks alike.
fn lay_floors(grid: &mut Grid, rng: &mut ChaCha8Rng, purposes: &[Purpose]) {
    for (k, &purpose) in purposes.iter().enumerate() {
        let wooden = matches!(purpose, Purpose::Living | Purpose::Bedroom) != rng.gen_bool(0.15);
        let room = k as u8 + 1;
        for (cell, _) in grid
            .cells
            .iter_mut()
            .zip(&grid.room)
            .filter(|(_, &r)| r == room)
        {
            *cell = if wooden { Cell::Wood } else { Cell::Floor };
        }
    }
}

/// Places each room's furnishing, piece by piece, until the free cells come down to `target`
/// or the lists run out; returns how many pieces were placed. Two rooms take turns, so that
/// the first does not use up the furniture share alone.
fn furnish(grid: &mut Grid, rng: &mut ChaCha8Rng, purposes: &[Purpose], target: usize) -> usize {
    let mut lists: Vec<std::vec::IntoIter<Piece>> = purposes
        .iter()
        .map(|&purpose| furnishing(purpose, rng).into_iter())
        .collect();
    let mut placed = 0;
    'furnish: loop {
        let mut any = false;
        for (k, list) in lists.iter_mut().enumerate() {
            let Some(piece) = list.next() else {
                continue;
            };
            any = true;
            if grid.free_count() <= target {
                break 'furnish;
            }
            if place(grid, rng, k as u8 + 1, piece) {
                placed += 1;
            }
        }
        if !any {
            break;
        }
    }
    placed
}

/// Rooms drawn larger than the target get more of what they already hold, until the free
/// cells come down to `target` or 24 pieces have failed to fit; returns how many were placed.
fn add_fillers(
    grid: &mut Grid,
    rng: &mut ChaCha8Rng,
    purposes: &[Purpose],
    target: usize,
) -> usize {
    let mut placed = 0;
    let mut misses = 0;
    while grid.free_count() > target && misses < 24 {
        let room = rng.gen_range(1..=purposes.len() as u8);
        let piece = filler(purposes[room as usize - 1], rng);
        if place(grid, rng, room, piece) {
            placed += 1;
        } else {
            misses += 1;
        }
    }
    placed
}

/// Windows, a door, pictures and mirrors on the walls around the rooms, each a run of one to
/// three wall cells facing into one room. Runs never touch, so each is drawn as its own piece.
fn add_fixtures(grid: &mut Grid, rng: &mut ChaCha8Rng, purposes: &[Purpose]) {
    for (k, &purpose) in purposes.iter().enumerate() {
        let room = k as u8 + 1;
        let windows = rng.gen_range(0..=2);
        let pictures = rng.gen_range(0..=2);
        let mirrors = match purpose {
            Purpose::Bathroom => 1,
            _ => rng.gen_bool(0.2) as usize,
        };
        let doors = usize::from((k == 0 && rng.gen_bool(0.7)) || (k == 1 && rng.gen_bool(0.3)));
        let mut wanted: Vec<(Cell, usize)> = Vec::new();
        wanted.extend((0..windows).map(|_| (Cell::Window, rng.gen_range(1..=3))));
        wanted.extend((0..doors).map(|_| (Cell::Door, rng.gen_range(1..=2))));
        wanted.extend((0..pictures).map(|_| (Cell::Picture, rng.gen_range(1..=2))));
        wanted.extend((0..mirrors).map(|_| (Cell::Mirror, rng.gen_range(1..=2))));
        for (kind, length) in wanted {
            add_fixture(grid, rng, room, kind, length);
        }
    }
}

/// The direction from a wall cell into the room it faces, when it faces exactly one open floor
/// cell of `room` and nothing else free (not a corner, not a dividing wall).
fn facing(grid: &Grid, c: i64, r: i64, room: u8) -> Option<(i64, i64)> {
    if grid.get(c, r) != Cell::Wall {
        return None;
    }
    let mut found = None;
    for (dc, dr) in STEPS {
        let n = grid.get(c + dc, r + dr);
        if n.is_free() || n.is_furniture() {
            if found.is_some() || !grid.open_floor(c + dc, r + dr, room) {
                return None;
            }
            found = Some((dc, dr));
        }
    }
    found
}

fn add_fixture(grid: &mut Grid, rng: &mut ChaCha8Rng, room: u8, kind: Cell, length: usize) {
    let near_fixture = |grid: &Grid, c: i64, r: i64| {
        (-1..=1).any(|dr| {
            (-1..=1).any(|dc| {
                grid.get(c + dc, r + dr).is_wall() && grid.get(c + dc, r + dr) != Cell::Wall
            })
        })
    };
    let mut runs = Vec::new();
    for r in 0..grid.height as i64 {
        for c in 0..grid.width as i64 {
            let Some(inward) = facing(grid, c, r, room) else {
                continue;
            };
            // Runs go along the wall, to the right of the inward direction.
            let along = (-inward.1, inward.0);
            let run: Vec<(i64, i64)> = (0..length as i64)
                .map(|k| (c + along.0 * k, r + along.1 * k))
                .collect();
            let fits = run.iter().all(|&(rc, rr)| {
                facing(grid, rc, rr, room) == Some(inward) && !near_fixture(grid, rc, rr)
            });
            // A door leads somewhere: keep it clear of a doorway's frame.
            let by_doorway = kind == Cell::Door
                && run.iter().any(|&(rc, rr)| {
                    (-1..=1).any(|d| {
                        grid.get(rc + inward.0 + along.0 * d, rr + inward.1 + along.1 * d)
                            == Cell::Doorway
                    })
                });
            if fits && !by_doorway {
                runs.push(run);
            }
        }
    }
    if let Some(run) = runs.choose(rng) {
        for &(c, r) in run {
            grid.set(c, r, kind);
        }
    }
}

/// A piece of furniture to place in a room.
#[derive(Debug, Clone)]
enum Piece {
    /// Backed against a wall: `rows[0]` touches the wall and runs along it, later rows come
    /// out into the room. `None` is floor that must be open and stays free (the space before a
    /// desk's chair).
    AgainstWall(Vec<Vec<Option<Cell>>>),
    /// A table standing free with up to `chairs` chairs at its sides.
    Table {
        across: usize,
        deep: usize,
        chairs: usize,
    },
}

fn row(kind: Cell, length: usize) -> Piece {
    Piece::AgainstWall(vec![vec![Some(kind); length]])
}

/// The furniture of a room for `purpose`, the pieces that make the room what it is first.
fn furnishing(purpose: Purpose, rng: &mut ChaCha8Rng) -> Vec<Piece> {
    let mut pieces = Vec::new();
    let mut maybe = |rng: &mut ChaCha8Rng, p: f64, piece: Piece| {
        if rng.gen_bool(p) {
            pieces.push(piece);
        }
    };
    match purpose {
        Purpose::Bathroom => {
            let tub = rng.gen_range(3..=4);
            maybe(
                rng,
                0.85,
                Piece::AgainstWall(vec![vec![Some(Cell::Bathtub); tub]; 2]),
            );
            maybe(rng, 1.0, row(Cell::Toilet, 1));
            let basins = rng.gen_range(1..=2);
            maybe(rng, 1.0, row(Cell::Sink, basins));
            maybe(rng, 0.5, row(Cell::Washer, 1));
            let cabinets = rng.gen_range(1..=2);
            maybe(rng, 0.5, row(Cell::Cabinet, cabinets));
            maybe(rng, 0.3, row(Cell::Shelf, 2));
            maybe(rng, 0.5, row(Cell::Plant, 1));
        }
        Purpose::Kitchen => {
            let counter = counter_run(rng);
            maybe(rng, 1.0, counter);
            let (across, deep) = *[(2, 2), (3, 2), (2, 3), (2, 1)]
                .choose(rng)
                .expect("tables");
            let chairs = rng.gen_range(2..=4);
            maybe(
                rng,
                0.85,
                Piece::Table {
                    across,
                    deep,
                    chairs,
                },
            );
            maybe(rng, 0.4, row(Cell::Cabinet, 2));
            maybe(rng, 0.3, row(Cell::Fridge, 1));
            maybe(rng, 0.5, row(Cell::Plant, 1));
            maybe(rng, 0.3, row(Cell::Lamp, 1));
        }
        Purpose::Living => {
            let sofa = rng.gen_range(3..=4);
            maybe(rng, 1.0, row(Cell::Sofa, sofa));
            maybe(rng, 0.8, row(Cell::Television, 2));
            let (across, deep) = *[(2, 1), (2, 2), (1, 1)].choose(rng).expect("tables");
            let chairs = if rng.gen_bool(0.3) { 2 } else { 0 };
            maybe(
                rng,
                0.6,
                Piece::Table {
                    across,
                    deep,
                    chairs,
                },
            );
            let shelf = rng.gen_range(2..=3);
            maybe(rng, 0.7, row(Cell::Shelf, shelf));
            maybe(rng, 0.7, row(Cell::Plant, 1));
            maybe(rng, 0.7, row(Cell::Lamp, 1));
        }
        Purpose::Bedroom => {
            maybe(
                rng,
                1.0,
                Piece::AgainstWall(vec![vec![Some(Cell::Bed); 2]; 3]),
            );
            let cabinets = rng.gen_range(1..=2);
            maybe(rng, 0.7, row(Cell::Cabinet, cabinets));
            let shelf = rng.gen_range(2..=3);
            maybe(rng, 0.5, row(Cell::Shelf, shelf));
            maybe(rng, 0.6, row(Cell::Lamp, 1));
            maybe(rng, 0.5, row(Cell::Plant, 1));
            // A desk with its chair in front and room to pull the chair out.
            maybe(
                rng,
                0.4,
                Piece::AgainstWall(vec![
                    vec![Some(Cell::Table)],
                    vec![Some(Cell::Chair)],
                    vec![None],
                ]),
            );
        }
    }
    pieces
}

/// A kitchen counter along a wall with a sink and a stove in it, and sometimes a fridge at one
/// end.
fn counter_run(rng: &mut ChaCha8Rng) -> Piece {
    let length = rng.gen_range(3..=6);
    let mut cells = vec![Some(Cell::Counter); length];
    let stove = rng.gen_range(0..length);
    let sink = loop {
        let at = rng.gen_range(0..length);
        if at.abs_diff(stove) > 1 || length == 3 && at != stove {
            break at;
        }
    };
    cells[stove] = Some(Cell::Stove);
    cells[sink] = Some(Cell::Sink);
    if rng.gen_bool(0.6) {
        if rng.gen_bool(0.5) {
            cells.insert(0, Some(Cell::Fridge));
        } else {
            cells.push(Some(Cell::Fridge));
        }
    }
    Piece::AgainstWall(vec![cells])
}

/// One more piece of what a room of `purpose` holds, for rooms drawn larger than needed: a
/// table standing in the room now and then, so large rooms are not only lined with small
/// pieces along the walls.
fn filler(purpose: Purpose, rng: &mut ChaCha8Rng) -> Piece {
    if matches!(purpose, Purpose::Kitchen | Purpose::Living) && rng.gen_bool(0.3) {
        let (across, deep) = *[(2, 1), (2, 2), (1, 1)].choose(rng).expect("tables");
        let chairs = rng.gen_range(0..=2);
        return Piece::Table {
            across,
            deep,
            chairs,
        };
    }
    // (kind, shortest, longest) along the wall.
    let kinds: &[(Cell, usize, usize)] = match purpose {
        Purpose::Bathroom => &[
            (Cell::Cabinet, 1, 2),
            (Cell::Plant, 1, 1),
            (Cell::Shelf, 2, 2),
            (Cell::Washer, 1, 1),
        ],
        Purpose::Kitchen => &[
            (Cell::Cabinet, 1, 2),
            (Cell::Plant, 1, 1),
            (Cell::Shelf, 2, 2),
            (Cell::Counter, 2, 3),
        ],
        Purpose::Living => &[
            (Cell::Plant, 1, 1),
            (Cell::Shelf, 2, 3),
            (Cell::Lamp, 1, 1),
            (Cell::Cabinet, 1, 2),
        ],
        Purpose::Bedroom => &[
            (Cell::Plant, 1, 1),
            (Cell::Shelf, 2, 2),
            (Cell::Cabinet, 1, 2),
            (Cell::Lamp, 1, 1),
        ],
    };
    let &(kind, shortest, longest) = kinds.choose(rng).expect("fillers");
    row(kind, rng.gen_range(shortest..=longest))
}

/// Whether putting `kind` at (c, r) would join it to a different piece of the same kind,
/// which the renderer would draw as one object.
fn touches_like(grid: &Grid, c: i64, r: i64, kind: Cell, own: &[(i64, i64, Cell)]) -> bool {
    STEPS.into_iter().any(|(dc, dr)| {
        grid.get(c + dc, r + dr) == kind
            && !own.iter().any(|&(oc, or, _)| (oc, or) == (c + dc, r + dr))
    })
}

/// Whether (c, r) is next to a doorway or a door, which furniture must leave clear.
fn by_door(grid: &Grid, c: i64, r: i64) -> bool {
    grid.neighbours(c, r)
        .any(|n| matches!(n, Cell::Doorway | Cell::Door))
}

/// Tries the places where `piece` fits in `room`, in random order, and keeps the first that
/// leaves the free cells connected and within the range. Returns whether it was placed.
fn place(grid: &mut Grid, rng: &mut ChaCha8Rng, room: u8, piece: Piece) -> bool {
    let mut places = candidates(grid, room, &piece, rng);
    places.shuffle(rng);
    for cells in places.into_iter().take(12) {
        let placed: Vec<_> = cells
            .iter()
            .filter(|(_, _, k)| k.is_furniture())
            .copied()
            .collect();
        let before: Vec<Cell> = placed.iter().map(|&(c, r, _)| grid.get(c, r)).collect();
        for &(c, r, kind) in &placed {
            grid.set(c, r, kind);
        }
        if grid.free_count() >= grid.min_free && grid.connected() {
            return true;
        }
        for (&(c, r, _), &was) in placed.iter().zip(&before) {
            grid.set(c, r, was);
        }
    }
    false
}

/// Every placement of `piece` in `room`: the cells it would cover, with what goes in each
/// (free floor that must stay open is listed as the floor it is).
fn candidates(
    grid: &Grid,
    room: u8,
    piece: &Piece,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<(i64, i64, Cell)>> {
    let mut out = Vec::new();
    let ok = |c: i64, r: i64, kind: Cell, own: &[(i64, i64, Cell)]| {
        grid.open_floor(c, r, room)
            && !by_door(grid, c, r)
            && (kind.is_free() || !touches_like(grid, c, r, kind, own))
    };
    match piece {
        Piece::AgainstWall(rows) => {
            for r in 0..grid.height as i64 {
                for c in 0..grid.width as i64 {
                    for (k, &(dc, dr)) in STEPS.iter().enumerate() {
                        // The wall is at (dc, dr) from the piece's first row; the row runs
                        // along the wall and later rows go the other way, into the room.
                        let along = STEPS[(k + 1) % 4];
                        let mut cells = Vec::new();
                        let mut fits = true;
                        for (depth, line) in rows.iter().enumerate() {
                            for (a, slot) in line.iter().enumerate() {
                                let x = c + along.0 * a as i64 - dc * depth as i64;
                                let y = r + along.1 * a as i64 - dr * depth as i64;
                                if depth == 0 && !grid.get(x + dc, y + dr).is_wall() {
                                    fits = false;
                                }
                                let kind = slot.unwrap_or_else(|| grid.get(x, y));
                                cells.push((x, y, kind));
                            }
                        }
                        if fits && cells.iter().all(|&(x, y, kind)| ok(x, y, kind, &cells)) {
                            out.push(cells);
                        }
                    }
                }
            }
        }
        &Piece::Table {
            across,
            deep,
            chairs,
        } => {
            for r in 0..grid.height as i64 {
                for c in 0..grid.width as i64 {
                    let (w, h) = (across as i64, deep as i64);
                    // The table and a ring of open floor around it, for chairs and to walk round.
                    let clear = (r - 1..=r + h)
                        .all(|y| (c - 1..=c + w).all(|x| ok(x, y, Cell::Table, &[])));
                    if !clear {
                        continue;
                    }
                    let mut cells: Vec<(i64, i64, Cell)> = (r..r + h)
                        .flat_map(|y| (c..c + w).map(move |x| (x, y, Cell::Table)))
                        .collect();
                    let mut sides: Vec<(i64, i64)> = Vec::new();
                    sides.extend((c..c + w).flat_map(|x| [(x, r - 1), (x, r + h)]));
                    sides.extend((r..r + h).flat_map(|y| [(c - 1, y), (c + w, y)]));
                    sides.shuffle(rng);
                    cells.extend(
                        sides
                            .into_iter()
                            .take(chairs)
                            .map(|(x, y)| (x, y, Cell::Chair)),
                    );
                    out.push(cells);
                }
            }
        }
    }
    out
}
