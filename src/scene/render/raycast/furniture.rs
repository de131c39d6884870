//! Furniture as primitives: each furniture cell of a plan becomes a few cuboids, cylinders and
//! spheres, placed in the frame of the object it belongs to, each with a material.

use super::cell::CellInfo;
use super::geometry::{v3, Dir, Shape};
use super::{CEILING, S};
use crate::scene::render::plan::Cell;

/// Surface appearance of a primitive; faces of one primitive are told apart by their normal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Mat {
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
pub(super) struct Prim {
    pub(super) shape: Shape,
    pub(super) mat: Mat,
}

pub(super) fn shadows_floor(kind: Cell) -> bool {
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

/// Half a cell: the across or depth coordinate of a cell's middle.
const MID: f32 = S * 0.5;

/// Primitives of one cell, appended to `out`. Each object kind has a builder of its own; the
/// order in which a builder pushes its shapes is kept as it was, as the renderer may depend on it.
pub(super) fn build(
    info: &CellInfo,
    c: usize,
    r: usize,
    kitchen_sink: bool,
    walls: &[Dir],
    out: &mut Vec<Prim>,
) {
    let f = Frame::new(info, c, r);
    let mut add = |shape: Shape, mat: Mat| out.push(Prim { shape, mat });
    let add = &mut add;
    match info.kind {
        Cell::Bathtub => bathtub(&f, add),
        Cell::Toilet => toilet(&f, add),
        Cell::Sink if kitchen_sink => kitchen_sink_unit(&f, add),
        Cell::Sink => washbasin(&f, add),
        Cell::Cabinet => cabinet(&f, add),
        Cell::Counter => counter(&f, add),
        Cell::Fridge => fridge(&f, add),
        Cell::Stove => stove(&f, add),
        Cell::Washer => washer(&f, add),
        Cell::Sofa => sofa(&f, add),
        Cell::Table => table(&f, add),
        Cell::Chair => chair(&f, add),
        Cell::Bed => bed(&f, add),
        Cell::Shelf => shelf(&f, add),
        Cell::Television => television(&f, add),
        Cell::Plant => plant(&f, add),
        Cell::Lamp => lamp(&f, add),
        Cell::Doorway => doorway_trim(&f, walls, add),
        _ => {}
    }
}

fn bathtub(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.55), Mat::Tub);
}

/// A round bowl with the cistern against the back wall.
fn toilet(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cylinder(MID, 0.3, 0.16, 0.0, 0.42), Mat::ToiletBowl);
    add(f.cuboid(0.07, S - 0.07, 0.02, 0.18, 0.3, 0.8), Mat::Enamel);
}

/// A sink in a kitchen: a counter with a sink top, and a tap with a spout.
fn kitchen_sink_unit(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.9), Mat::Counter);
    add(f.cuboid(0.0, S, 0.0, S, 0.9, 0.95), Mat::KitchenSinkTop);
    add(f.cylinder(MID, 0.05, 0.018, 0.95, 1.22), Mat::Chrome);
    add(
        f.cuboid(MID - 0.015, MID + 0.015, 0.05, 0.2, 1.19, 1.22),
        Mat::Chrome,
    );
}

/// A sink anywhere else: a basin on a pedestal, with a short tap.
fn washbasin(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cylinder(MID, 0.17, 0.07, 0.0, 0.72), Mat::Enamel);
    add(f.cuboid(0.03, S - 0.03, 0.02, 0.42, 0.72, 0.87), Mat::Basin);
    add(f.cylinder(MID, 0.05, 0.018, 0.87, 1.0), Mat::Chrome);
}

fn cabinet(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.9), Mat::Cabinet);
}

fn counter(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.9), Mat::Counter);
    add(f.cuboid(0.0, S, 0.0, S, 0.9, 0.95), Mat::CounterTop);
}

/// Inset at the ends of its run and from the wall and front, so a fridge shows as an
/// appliance standing apart from the units beside it.
fn fridge(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    let (a0, a1) = f.across(0.015);
    let (d0, d1) = f.depth(0.02, 0.03);
    add(f.cuboid(a0, a1, d0, d1, 0.0, 1.85), Mat::Fridge);
}

fn stove(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cuboid(0.0, S, 0.0, S, 0.0, 0.92), Mat::Stove);
}

/// Inset like the fridge, so a washer stands apart from the units beside it.
fn washer(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    let (a0, a1) = f.across(0.015);
    let (d0, d1) = f.depth(0.02, 0.04);
    add(f.cuboid(a0, a1, d0, d1, 0.0, 0.86), Mat::Washer);
}

/// Seat cushion on a wooden base; the backrest and arms only on the cells at the group's back
/// and ends, so a run of cells makes one sofa.
fn sofa(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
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

/// A top spanning the whole group, with legs only under the group's corners.
fn table(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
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

/// Seat, four legs, then the backrest.
fn chair(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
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

/// Frame and mattress over the whole group; headboard and pillow on the cells at its back.
fn bed(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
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

fn shelf(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    let (a0, a1) = f.across(0.01);
    add(f.cuboid(a0, a1, 0.0, 0.32, 0.0, 1.9), Mat::Shelf);
}

/// A low stand with the screen above it; the cell at the group's start also carries the
/// bracket that holds the screen up.
fn television(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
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

/// Pot, trunk and two spheres of leaves, the smaller one off-centre.
fn plant(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cylinder(MID, MID, 0.13, 0.0, 0.32), Mat::Pot);
    add(f.cylinder(MID, MID, 0.02, 0.32, 0.58), Mat::Trunk);
    let (x, z) = f.point(MID, MID);
    add(
        Shape::Sphere {
            c: v3(x, 0.78, z),
            r: 0.22,
        },
        Mat::Leaves,
    );
    let (x2, z2) = f.point(MID + 0.06, MID - 0.04);
    add(
        Shape::Sphere {
            c: v3(x2, 1.0, z2),
            r: 0.14,
        },
        Mat::Leaves,
    );
}

/// A floor lamp: base, pole and shade.
fn lamp(f: &Frame, add: &mut impl FnMut(Shape, Mat)) {
    add(f.cylinder(MID, MID, 0.14, 0.0, 0.03), Mat::DarkMetal);
    add(f.cylinder(MID, MID, 0.015, 0.03, 1.32), Mat::DarkMetal);
    add(f.cylinder(MID, MID, 0.2, 1.32, 1.62), Mat::LampShade);
}

/// A doorway's lintel up to the ceiling, and a thin jamb along each of its `walls`. Built in
/// world coordinates, not the frame: a doorway has no back wall to face.
fn doorway_trim(f: &Frame, walls: &[Dir], add: &mut impl FnMut(Shape, Mat)) {
    let (x0, z0) = (f.x0, f.z0);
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
