//! Summaries of a scene for `hausr scene inspect` and the API: size, grid extent, view size,
//! unreachable pairs and blocked moves.

use serde::Serialize;

use super::Scene;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneSummary {
    pub name: String,
    pub states: usize,
    /// Distinct grid cells (a cell holds up to four headings).
    pub cells: usize,
    pub view_width: u32,
    pub view_height: u32,
    /// Extent of the grid in metres: [min_x, max_x], [min_z, max_z].
    pub x_range: [f32; 2],
    pub z_range: [f32; 2],
    pub grid_size: f32,
    /// Ordered (from, to) pairs with no path.
    pub unreachable_pairs: usize,
    /// (state, action) pairs whose move is blocked.
    pub blocked_moves: usize,
    /// Longest shortest path between reachable states.
    pub diameter: u32,
}

pub fn summarize(scene: &Scene) -> SceneSummary {
    let poses = scene.poses();
    let fold = |f: fn(&super::Pose) -> f32| {
        poses
            .iter()
            .map(f)
            .fold([f32::INFINITY, f32::NEG_INFINITY], |[lo, hi], v| {
                [lo.min(v), hi.max(v)]
            })
    };
    let cells: std::collections::BTreeSet<(i64, i64)> = poses
        .iter()
        .map(|p| {
            let (x, z, _) = p.key(scene.grid_size());
            (x, z)
        })
        .collect();
    let (view_width, view_height) = scene.view_size();
    let mut diameter = 0;
    for from in 0..scene.len() {
        for to in 0..scene.len() {
            if let Some(d) = scene.distance(from, to) {
                diameter = diameter.max(d);
            }
        }
    }
    SceneSummary {
        name: scene.name().to_string(),
        states: scene.len(),
        cells: cells.len(),
        view_width,
        view_height,
        x_range: fold(|p| p.x),
        z_range: fold(|p| p.z),
        grid_size: scene.grid_size(),
        unreachable_pairs: scene.distances().unreachable_pairs(),
        blocked_moves: scene.blocked_moves(),
        diameter,
    }
}

impl std::fmt::Display for SceneSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "scene        {}", self.name)?;
        writeln!(
            f,
            "states       {} ({} cells × headings)",
            self.states, self.cells
        )?;
        writeln!(
            f,
            "views        {}×{} RGB",
            self.view_width, self.view_height
        )?;
        writeln!(
            f,
            "grid         x {:.1}..{:.1} m, z {:.1}..{:.1} m, {} m cells",
            self.x_range[0], self.x_range[1], self.z_range[0], self.z_range[1], self.grid_size
        )?;
        writeln!(f, "unreachable  {} ordered pairs", self.unreachable_pairs)?;
        writeln!(
            f,
            "blocked      {} of {} moves",
            self.blocked_moves,
            self.states * 4
        )?;
        write!(f, "diameter     {} steps", self.diameter)
    }
}
