//! A scene's top-down map (`GET /scenes/{id}/map.png`): its cells, the links between them and,
//! for a scene built from a capture, the cells dropped for a missing heading, the moves with
//! their evidence, and where each chosen frame was taken.
//!
//! Colours: a state's cell is light grey, a dropped cell orange; a link is green when walked,
//! blue when seen clear, grey when it rests on no evidence; a blocked pair is marked red, an
//! inferred pair that `--connect walked` left out pale; chosen frames are black dots. North
//! (+z, heading 0) is up.

use std::collections::BTreeSet;

use image::{ImageEncoder, Rgb, RgbImage};

use super::report::{CaptureReport, Evidence};
use crate::scene::{Scene, SceneError};

/// Pixels per cell.
const CELL_PX: i64 = 24;
/// Side of a cell's square.
const SQUARE: i64 = 18;
const MARGIN: i64 = 12;

const BACKGROUND: Rgb<u8> = Rgb([40, 40, 46]);
const CELL: Rgb<u8> = Rgb([215, 215, 210]);
const DROPPED: Rgb<u8> = Rgb([235, 150, 60]);
const WALKED: Rgb<u8> = Rgb([60, 170, 80]);
const SEEN_CLEAR: Rgb<u8> = Rgb([70, 130, 220]);
const NO_EVIDENCE: Rgb<u8> = Rgb([150, 150, 150]);
const BLOCKED: Rgb<u8> = Rgb([220, 50, 50]);
const LEFT_OUT: Rgb<u8> = Rgb([95, 95, 100]);
const CAMERA: Rgb<u8> = Rgb([10, 10, 10]);

struct Canvas {
    image: RgbImage,
    min: (i64, i64),
    max_j: i64,
}

impl Canvas {
    /// Pixel centre of a point in cell coordinates.
    fn centre(&self, at: [f64; 2]) -> (i64, i64) {
        let x = MARGIN + ((at[0] - self.min.0 as f64 + 0.5) * CELL_PX as f64) as i64;
        let y = MARGIN + ((self.max_j as f64 - at[1] + 0.5) * CELL_PX as f64) as i64;
        (x, y)
    }

    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, colour: Rgb<u8>) {
        let (w, h) = (self.image.width() as i64, self.image.height() as i64);
        for y in y0.max(0)..y1.min(h) {
            for x in x0.max(0)..x1.min(w) {
                self.image.put_pixel(x as u32, y as u32, colour);
            }
        }
    }

    fn cell(&mut self, (i, j): (i64, i64), colour: Rgb<u8>) {
        let (x, y) = self.centre([i as f64, j as f64]);
        self.rect(
            x - SQUARE / 2,
            y - SQUARE / 2,
            x + SQUARE / 2,
            y + SQUARE / 2,
            colour,
        );
    }

    /// A bar between two neighbouring cells' squares.
    fn link(&mut self, a: (i64, i64), b: (i64, i64), colour: Rgb<u8>, width: i64) {
        let (ax, ay) = self.centre([a.0 as f64, a.1 as f64]);
        let (bx, by) = self.centre([b.0 as f64, b.1 as f64]);
        let half = width / 2;
        if ay == by {
            let (x0, x1) = (ax.min(bx) + SQUARE / 2, ax.max(bx) - SQUARE / 2);
            self.rect(x0, ay - half, x1, ay + half + width % 2, colour);
        } else {
            let (y0, y1) = (ay.min(by) + SQUARE / 2, ay.max(by) - SQUARE / 2);
            self.rect(ax - half, y0, ax + half + width % 2, y1, colour);
        }
    }
}

/// The map as PNG bytes.
pub fn map_png(scene: &Scene) -> Result<Vec<u8>, SceneError> {
    let image = map(scene);
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| SceneError::io(scene.name(), format!("cannot encode the map: {e}")))?;
    Ok(png)
}

pub fn map(scene: &Scene) -> RgbImage {
    let grid = scene.grid_size();
    let report: Option<CaptureReport> = scene
        .capture_report()
        .and_then(|r| serde_json::from_value(r.clone()).ok());
    let cell_of = |x: f32, z: f32| ((x / grid).round() as i64, (z / grid).round() as i64);
    let cells: BTreeSet<(i64, i64)> = scene.poses().iter().map(|p| cell_of(p.x, p.z)).collect();
    let dropped: Vec<(i64, i64)> = report
        .iter()
        .flat_map(|r| r.dropped_cells.iter().map(|d| (d.cell[0], d.cell[1])))
        .collect();
    let all: Vec<(i64, i64)> = cells.iter().chain(dropped.iter()).copied().collect();
    let min = all
        .iter()
        .fold((i64::MAX, i64::MAX), |m, c| (m.0.min(c.0), m.1.min(c.1)));
    let max = all
        .iter()
        .fold((i64::MIN, i64::MIN), |m, c| (m.0.max(c.0), m.1.max(c.1)));
    let (cols, rows) = (max.0 - min.0 + 1, max.1 - min.1 + 1);
    let side = |n: i64| (2 * MARGIN + n * CELL_PX).clamp(1, 8192) as u32;
    let mut canvas = Canvas {
        image: RgbImage::from_pixel(side(cols), side(rows), BACKGROUND),
        min,
        max_j: max.1,
    };
    for &c in &cells {
        canvas.cell(c, CELL);
    }
    for &c in &dropped {
        canvas.cell(c, DROPPED);
    }
    match &report {
        Some(report) => {
            for link in &report.links {
                let (a, b) = ((link.from[0], link.from[1]), (link.to[0], link.to[1]));
                let colour = match (link.evidence, link.linked) {
                    (Evidence::Blocked, _) => BLOCKED,
                    (_, false) => LEFT_OUT,
                    (Evidence::Walked, _) => WALKED,
                    (Evidence::SeenClear, _) => SEEN_CLEAR,
                    (Evidence::NoEvidence, _) => NO_EVIDENCE,
                };
                let width = if link.evidence == Evidence::Blocked {
                    10
                } else {
                    6
                };
                canvas.link(a, b, colour, width);
            }
            for chosen in &report.chosen {
                let (x, y) = canvas.centre(chosen.at);
                canvas.rect(x - 1, y - 1, x + 2, y + 2, CAMERA);
            }
        }
        None => {
            for (state, row) in scene.transitions().iter().enumerate() {
                let here = scene.pose(state);
                if let Some(to) = row[0] {
                    let there = scene.pose(to as usize);
                    canvas.link(
                        cell_of(here.x, here.z),
                        cell_of(there.x, there.z),
                        WALKED,
                        6,
                    );
                }
            }
        }
    }
    canvas.image
}
