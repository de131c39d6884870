//! What the renderer knows of one cell: the world's builder fills it in and the furniture,
//! surfaces and lighting read it, so it lives apart from all of them.

use super::geometry::Dir;
use crate::scene::render::plan::Cell;

/// What the renderer knows of one cell.
#[derive(Debug, Clone)]
pub(super) struct CellInfo {
    pub(super) kind: Cell,
    /// Room index; for walls unused (a wall takes the room it faces). Picks the room's style
    /// and the lights that reach it.
    pub(super) zone: u32,
    pub(super) wood: bool,
    pub(super) prims: (u32, u32),
    /// Bounding box (x0, z0, x1, z1) of the group of like cells this cell belongs to, so a
    /// run of counter or a two-cell window is drawn as one piece.
    pub(super) group: [f32; 4],
    pub(super) group_id: u32,
    /// Side the object's back is against.
    pub(super) back: Dir,
    /// Darkens the floor next to it (contact shadow).
    pub(super) shadows_floor: bool,
}

impl CellInfo {
    /// The cell every lookup off the plan answers with: a bare wall, so rays leaving the
    /// plan stop at its edge.
    pub(super) fn outside_wall() -> CellInfo {
        CellInfo {
            kind: Cell::Wall,
            zone: 0,
            wood: false,
            prims: (0, 0),
            group: [0.0; 4],
            group_id: 0,
            back: Dir::S,
            shadows_floor: true,
        }
    }
}
