//! What building a scene from a capture found: printed by the CLI, answered by the capture job,
//! kept in the scene (its manifest's `capture`) and drawn as its map.

use std::fmt;

use serde::{Deserialize, Serialize};

/// The report of one build. Lengths are metres, angles degrees, cells integer grid
/// coordinates (x, z): the state at cell (i, j) sits at x = i·grid, z = j·grid.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CaptureReport {
    pub layout: String,
    /// What the reader chose that the user should know.
    pub notes: Vec<String>,
    pub frames_read: usize,
    pub frames_used: usize,
    /// Views no single frame covered, composed from the frames of their turn in place that
    /// cover them together, and how many frames those are.
    #[serde(default)]
    pub composed_views: usize,
    #[serde(default)]
    pub composed_from: usize,
    /// Views kept beside the states' best (a slot's other candidate frames), and the states
    /// that have only their best.
    #[serde(default)]
    pub other_views: usize,
    #[serde(default)]
    pub states_with_one_view: usize,
    /// Every frame not used, with its reason.
    pub unused: Vec<UnusedFrame>,
    /// Unused frames counted by reason kind.
    pub unused_by_reason: Vec<(String, usize)>,
    pub grid: f64,
    pub meters_per_unit: f64,
    /// Where the scale came from: "given", "the file's units", "camera height".
    pub scale_from: String,
    /// The up direction, in the capture's axes, and from what.
    pub up: [f64; 3],
    pub up_from: String,
    /// Camera height above the floor, metres, when the floor is known.
    pub camera_height: Option<f64>,
    pub grid_yaw: f64,
    pub grid_origin: [f64; 2],
    /// The views' camera.
    pub fov: f64,
    pub tilt: f64,
    /// Extent of the walk (all frames), metres along the grid's x and z.
    pub extent: [f64; 2],
    pub cells: usize,
    pub states: usize,
    /// Cells that had frames for some headings but not all four.
    pub dropped_cells: Vec<DroppedCell>,
    /// Distance of the chosen frames from their cell's centre (metres) and heading error
    /// (degrees): median and 95th percentile.
    pub position_error: [f64; 2],
    pub heading_error: [f64; 2],
    pub edges: EdgeCounts,
    pub unreachable_pairs: usize,
    /// Which frame each state's view came from, and where it was taken (cell coordinates).
    pub chosen: Vec<ChosenView>,
    /// Links between cells with their evidence.
    pub links: Vec<Link>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnusedFrame {
    pub frame: String,
    pub reason: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DroppedCell {
    pub cell: [i64; 2],
    /// Headings (0, 90, 180, 270) no frame covered.
    pub missing: Vec<u16>,
}

/// Neighbouring covered cells, by what the capture says between them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EdgeCounts {
    /// Crossed by the walk: linked.
    pub walked: usize,
    /// Not walked, seen clear (depth or points): linked unless `connect` is `walked`.
    pub seen_clear: usize,
    /// Not walked, no evidence either way: linked only when `connect` is `evidence`.
    pub no_evidence: usize,
    /// Something seen between them: not linked.
    pub blocked: usize,
    /// Of all of them, those the scene has as moves (older reports: none counted).
    #[serde(default)]
    pub linked: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChosenView {
    pub state: usize,
    /// The frame, or a composed view's widest part.
    pub frame: String,
    /// Where the frame was taken, in cell coordinates.
    pub at: [f64; 2],
    /// A composed view's frames, the widest first; empty for a view of one frame.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub composed_of: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Evidence {
    Walked,
    SeenClear,
    NoEvidence,
    Blocked,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Link {
    pub from: [i64; 2],
    pub to: [i64; 2],
    pub evidence: Evidence,
    /// Whether the scene has the move.
    pub linked: bool,
}

impl fmt::Display for CaptureReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "layout        {}", self.layout)?;
        for note in &self.notes {
            writeln!(f, "note          {note}")?;
        }
        writeln!(
            f,
            "frames        {} read, {} used, {} unused",
            self.frames_read,
            self.frames_used,
            self.unused.len()
        )?;
        for (reason, count) in &self.unused_by_reason {
            writeln!(f, "  unused      {count} {reason}")?;
        }
        if self.composed_views > 0 {
            writeln!(
                f,
                "composed      {} views that no single frame covered, from {} frames of their turns",
                self.composed_views, self.composed_from
            )?;
        }
        writeln!(
            f,
            "views kept    {} beside the states' best; {} of {} states have one view only",
            self.other_views, self.states_with_one_view, self.states
        )?;
        writeln!(
            f,
            "scale         {} m per unit ({}); up {:.3?} ({})",
            self.meters_per_unit, self.scale_from, self.up, self.up_from
        )?;
        if let Some(h) = self.camera_height {
            writeln!(f, "camera        {h:.2} m above the floor")?;
        }
        writeln!(
            f,
            "views         fov {:.1}°, tilt {:.1}° down",
            self.fov, self.tilt
        )?;
        writeln!(
            f,
            "walk extent   {:.2} × {:.2} m (check this against the room: a wrong scale shows here)",
            self.extent[0], self.extent[1]
        )?;
        writeln!(
            f,
            "grid          {} m cells, yaw {:.2}°, origin ({:.3}, {:.3}) m",
            self.grid, self.grid_yaw, self.grid_origin[0], self.grid_origin[1]
        )?;
        writeln!(
            f,
            "cells         {} ({} states); {} dropped for a missing heading",
            self.cells,
            self.states,
            self.dropped_cells.len()
        )?;
        writeln!(
            f,
            "chosen frames position error median {:.3} m, p95 {:.3} m; heading error median {:.1}°, p95 {:.1}°",
            self.position_error[0], self.position_error[1], self.heading_error[0], self.heading_error[1]
        )?;
        let e = &self.edges;
        writeln!(
            f,
            "edges         {} walked, {} seen clear, {} on no evidence, {} blocked; {} linked",
            e.walked, e.seen_clear, e.no_evidence, e.blocked, e.linked
        )?;
        write!(f, "unreachable   {} pairs", self.unreachable_pairs)
    }
}
