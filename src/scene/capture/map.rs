//! A scene's top-down map (`GET /scenes/{id}/map.png`), drawn for a person to read: about
//! [`WIDTH`] pixels wide, metres on both axes, north (+z, heading 0) up, and a legend of what
//! is drawn. It shows the scene's cells, the moves between them, the cells that no path joins
//! to the rest, and for a scene built from a capture the cells dropped for a heading no frame
//! faced (the missing sides marked), each link's evidence and where each chosen frame was
//! taken.
//!
//! Text is the public-domain 8×8 bitmap font of `font8x8`, drawn at twice its size: no font
//! file is needed at run time.

use std::collections::{BTreeMap, BTreeSet};

use image::{ImageEncoder, Rgb, RgbImage};

use super::report::{CaptureReport, Evidence};
use crate::scene::{Scene, SceneError};

/// The image's width (wider only when a scene has more columns than fit at the smallest cell).
pub const WIDTH: i64 = 800;
/// Pixels of a glyph's side: the 8×8 font at twice its size.
const GLYPH: i64 = 16;
const LEFT: i64 = 104;
const RIGHT: i64 = 24;
const TOP: i64 = 64;
/// Room under the plot for the x axis's ticks, labels and title.
const AXIS_BELOW: i64 = 64;
const LEGEND_ROW: i64 = 24;
/// The plot's largest height, so that a long narrow room still fits a screen.
const MAX_PLOT_HEIGHT: i64 = 880;
const MIN_CELL_PX: i64 = 6;
const MAX_CELL_PX: i64 = 80;
/// Least spacing of axis ticks, pixels.
const TICK_SPACING: i64 = 64;
/// Tick steps in metres, the smallest that keeps ticks [`TICK_SPACING`] apart is taken.
const TICK_STEPS: [f64; 10] = [0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0];

const BACKGROUND: Rgb<u8> = Rgb([40, 40, 46]);
const TEXT: Rgb<u8> = Rgb([235, 235, 235]);
const AXIS: Rgb<u8> = Rgb([160, 160, 165]);
const CELL: Rgb<u8> = Rgb([215, 215, 210]);
const CUT_OFF: Rgb<u8> = Rgb([190, 100, 210]);
const DROPPED: Rgb<u8> = Rgb([235, 150, 60]);
const MISSING_SIDE: Rgb<u8> = Rgb([200, 20, 20]);
const WALKED: Rgb<u8> = Rgb([60, 170, 80]);
const SEEN_CLEAR: Rgb<u8> = Rgb([70, 130, 220]);
const NO_EVIDENCE: Rgb<u8> = Rgb([150, 150, 150]);
const BLOCKED: Rgb<u8> = Rgb([220, 50, 50]);
const LEFT_OUT: Rgb<u8> = Rgb([95, 95, 100]);
const CAMERA: Rgb<u8> = Rgb([10, 10, 10]);

type Cell = (i64, i64);

/// What the map shows, in cell coordinates.
struct Contents {
    name: String,
    grid: f64,
    states: usize,
    /// Cells of states, and those of them no path joins to the largest group of cells.
    cells: BTreeSet<Cell>,
    cut_off: BTreeSet<Cell>,
    /// Dropped cells with the headings no frame faced.
    dropped: BTreeMap<Cell, Vec<u16>>,
    /// Links between cells and how each is drawn.
    links: Vec<(Cell, Cell, LinkStyle)>,
    /// Where chosen frames were taken (a captured scene).
    cameras: Vec<[f64; 2]>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum LinkStyle {
    Move,
    Walked,
    SeenClear,
    NoEvidence,
    LeftOut,
    Blocked,
}

impl LinkStyle {
    fn colour(self) -> Rgb<u8> {
        match self {
            LinkStyle::Move | LinkStyle::Walked => WALKED,
            LinkStyle::SeenClear => SEEN_CLEAR,
            LinkStyle::NoEvidence => NO_EVIDENCE,
            LinkStyle::LeftOut => LEFT_OUT,
            LinkStyle::Blocked => BLOCKED,
        }
    }

    fn label(self) -> &'static str {
        match self {
            LinkStyle::Move => "a move between cells",
            LinkStyle::Walked => "move: the walk crossed it",
            LinkStyle::SeenClear => "move: seen clear (depth, points)",
            LinkStyle::NoEvidence => "move on no evidence",
            LinkStyle::LeftOut => "no move: not walked, left out",
            LinkStyle::Blocked => "no move: something seen between",
        }
    }
}

fn contents(scene: &Scene) -> Contents {
    let grid = scene.grid_size();
    let report: Option<CaptureReport> = scene
        .capture_report()
        .and_then(|r| serde_json::from_value(r.clone()).ok());
    let cell_of = |state: usize| {
        let p = scene.pose(state);
        ((p.x / grid).round() as i64, (p.z / grid).round() as i64)
    };
    let cells: BTreeSet<Cell> = (0..scene.len()).map(cell_of).collect();
    let mut joined: Vec<(Cell, Cell)> = Vec::new();
    for (state, row) in scene.transitions().iter().enumerate() {
        for next in row.iter().flatten() {
            let (a, b) = (cell_of(state), cell_of(*next as usize));
            if a != b {
                joined.push((a.min(b), a.max(b)));
            }
        }
    }
    joined.sort_unstable();
    joined.dedup();
    let cut_off = cut_off_cells(&cells, &joined);
    let dropped = report
        .iter()
        .flat_map(|r| &r.dropped_cells)
        .map(|d| ((d.cell[0], d.cell[1]), d.missing.clone()))
        .collect();
    let (links, cameras) = match &report {
        Some(report) => (
            report
                .links
                .iter()
                .map(|link| {
                    let style = match (link.evidence, link.linked) {
                        (Evidence::Blocked, _) => LinkStyle::Blocked,
                        (_, false) => LinkStyle::LeftOut,
                        (Evidence::Walked, _) => LinkStyle::Walked,
                        (Evidence::SeenClear, _) => LinkStyle::SeenClear,
                        (Evidence::NoEvidence, _) => LinkStyle::NoEvidence,
                    };
                    (
                        (link.from[0], link.from[1]),
                        (link.to[0], link.to[1]),
                        style,
                    )
                })
                .collect(),
            report.chosen.iter().map(|c| c.at).collect(),
        ),
        None => (
            joined
                .iter()
                .map(|&(a, b)| (a, b, LinkStyle::Move))
                .collect(),
            Vec::new(),
        ),
    };
    Contents {
        name: scene.name().to_owned(),
        grid: f64::from(grid),
        states: scene.len(),
        cells,
        cut_off,
        dropped,
        links,
        cameras,
    }
}

/// The cells outside the largest group that moves join (turns stay in a cell, so a cell's
/// states are one group): no path leads from them to the rest, or back.
fn cut_off_cells(cells: &BTreeSet<Cell>, joined: &[(Cell, Cell)]) -> BTreeSet<Cell> {
    let index: BTreeMap<Cell, usize> = cells.iter().enumerate().map(|(i, c)| (*c, i)).collect();
    let mut parent: Vec<usize> = (0..cells.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (a, b) in joined {
        let (ra, rb) = (root(&mut parent, index[a]), root(&mut parent, index[b]));
        parent[ra] = rb;
    }
    let roots: Vec<usize> = (0..cells.len()).map(|i| root(&mut parent, i)).collect();
    let mut sizes: BTreeMap<usize, usize> = BTreeMap::new();
    for r in &roots {
        *sizes.entry(*r).or_default() += 1;
    }
    let largest = sizes
        .iter()
        .max_by_key(|(r, n)| (**n, std::cmp::Reverse(**r)))
        .map(|(r, _)| *r);
    cells
        .iter()
        .zip(&roots)
        .filter(|(_, r)| Some(**r) != largest)
        .map(|(c, _)| *c)
        .collect()
}

/// Where things go on the image.
struct Frame {
    cell_px: i64,
    min: Cell,
    max: Cell,
    plot_bottom: i64,
}

impl Frame {
    fn new(contents: &Contents) -> Frame {
        let all = contents.cells.iter().chain(contents.dropped.keys());
        let (mut min, mut max) = ((i64::MAX, i64::MAX), (i64::MIN, i64::MIN));
        for c in all {
            min = (min.0.min(c.0), min.1.min(c.1));
            max = (max.0.max(c.0), max.1.max(c.1));
        }
        if min.0 > max.0 {
            (min, max) = ((0, 0), (0, 0));
        }
        let (cols, rows) = (max.0 - min.0 + 1, max.1 - min.1 + 1);
        let cell_px = ((WIDTH - LEFT - RIGHT) / cols)
            .min(MAX_PLOT_HEIGHT / rows)
            .clamp(MIN_CELL_PX, MAX_CELL_PX);
        Frame {
            cell_px,
            min,
            max,
            plot_bottom: TOP + rows * cell_px,
        }
    }

    fn plot_right(&self) -> i64 {
        LEFT + (self.max.0 - self.min.0 + 1) * self.cell_px
    }

    /// Pixel of a point in (continuous) cell coordinates.
    fn at(&self, i: f64, j: f64) -> (i64, i64) {
        let px = self.cell_px as f64;
        let x = LEFT as f64 + (i - self.min.0 as f64 + 0.5) * px;
        let y = TOP as f64 + (self.max.1 as f64 - j + 0.5) * px;
        (x.round() as i64, y.round() as i64)
    }

    fn centre(&self, c: Cell) -> (i64, i64) {
        self.at(c.0 as f64, c.1 as f64)
    }

    fn square(&self) -> i64 {
        (self.cell_px * 3 / 4).max(3)
    }

    fn link_width(&self, style: LinkStyle) -> i64 {
        let width = (self.cell_px / 4).max(2);
        if style == LinkStyle::Blocked {
            width + width / 2 + 1
        } else {
            width
        }
    }
}

struct Canvas {
    image: RgbImage,
}

impl Canvas {
    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, colour: Rgb<u8>) {
        let (w, h) = (self.image.width() as i64, self.image.height() as i64);
        for y in y0.max(0)..y1.min(h) {
            for x in x0.max(0)..x1.min(w) {
                self.image.put_pixel(x as u32, y as u32, colour);
            }
        }
    }

    /// A square of side `side` centred on `(x, y)`.
    fn square(&mut self, (x, y): (i64, i64), side: i64, colour: Rgb<u8>) {
        let (a, b) = (side / 2, side - side / 2);
        self.rect(x - a, y - a, x + b, y + b, colour);
    }

    /// `text` with its top left at `(x, y)` (ASCII; anything else as '?').
    fn text(&mut self, x: i64, y: i64, text: &str, colour: Rgb<u8>) {
        let scale = GLYPH / 8;
        for (n, ch) in text.chars().enumerate() {
            let code = if ch.is_ascii() {
                ch as usize
            } else {
                '?' as usize
            };
            let glyph = font8x8::legacy::BASIC_LEGACY[code];
            let left = x + n as i64 * GLYPH;
            for (row, bits) in glyph.iter().enumerate() {
                for column in 0..8 {
                    if bits >> column & 1 == 1 {
                        let (px, py) = (left + column * scale, y + row as i64 * scale);
                        self.rect(px, py, px + scale, py + scale, colour);
                    }
                }
            }
        }
    }

    fn text_width(text: &str) -> i64 {
        text.chars().count() as i64 * GLYPH
    }

    /// A bar between two neighbouring cells' squares.
    fn link(&mut self, frame: &Frame, a: Cell, b: Cell, style: LinkStyle) {
        let ((ax, ay), (bx, by)) = (frame.centre(a), frame.centre(b));
        let (width, half_square) = (frame.link_width(style), frame.square() / 2);
        let half = width / 2;
        if ay == by {
            let (x0, x1) = (ax.min(bx) + half_square, ax.max(bx) - half_square);
            self.rect(x0, ay - half, x1, ay - half + width, style.colour());
        } else {
            let (y0, y1) = (ay.min(by) + half_square, ay.max(by) - half_square);
            self.rect(ax - half, y0, ax - half + width, y1, style.colour());
        }
    }

    /// Red bars on a dropped cell's sides that no frame faced (heading 0 faces +z, up).
    fn missing_sides(&mut self, frame: &Frame, cell: Cell, missing: &[u16]) {
        let (x, y) = frame.centre(cell);
        let side = frame.square();
        let (half, bar) = (side / 2, (side / 5).max(2));
        for heading in missing {
            let (x0, y0, x1, y1) = match heading {
                0 => (x - half, y - half, x + half, y - half + bar),
                90 => (x + half - bar, y - half, x + half, y + half),
                180 => (x - half, y + half - bar, x + half, y + half),
                _ => (x - half, y - half, x - half + bar, y + half),
            };
            self.rect(x0, y0, x1, y1, MISSING_SIDE);
        }
    }
}

/// The tick step, metres: ticks at least [`TICK_SPACING`] pixels apart.
fn tick_step(grid: f64, cell_px: i64) -> f64 {
    let per_metre = cell_px as f64 / grid;
    TICK_STEPS
        .into_iter()
        .find(|step| step * per_metre >= TICK_SPACING as f64)
        .unwrap_or(TICK_STEPS[TICK_STEPS.len() - 1])
}

/// A number of metres as a label: no trailing zeros.
fn metres(value: f64) -> String {
    let text = format!("{:.2}", value + 0.0);
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".into()
    } else {
        text.into()
    }
}

/// What a legend row shows beside its words.
enum Swatch {
    Cell(Rgb<u8>),
    Dropped,
    Link(LinkStyle),
    Camera,
}

fn legend(contents: &Contents) -> Vec<(Swatch, String)> {
    let mut rows = vec![(
        Swatch::Cell(CELL),
        "a cell: four states, one a heading".to_owned(),
    )];
    if !contents.cut_off.is_empty() {
        rows.push((
            Swatch::Cell(CUT_OFF),
            format!(
                "cut off: no path joins it to the rest ({})",
                contents.cut_off.len()
            ),
        ));
    }
    if !contents.dropped.is_empty() {
        rows.push((
            Swatch::Dropped,
            format!(
                "dropped ({}): no frame faced the red side",
                contents.dropped.len()
            ),
        ));
    }
    let styles: BTreeSet<LinkStyle> = contents.links.iter().map(|(_, _, s)| *s).collect();
    for style in styles {
        rows.push((Swatch::Link(style), style.label().to_owned()));
    }
    if !contents.cameras.is_empty() {
        rows.push((Swatch::Camera, "where a chosen frame was taken".to_owned()));
    }
    rows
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
    let contents = contents(scene);
    let frame = Frame::new(&contents);
    let rows = legend(&contents);
    let width = (frame.plot_right() + RIGHT).max(WIDTH);
    let height = frame.plot_bottom + AXIS_BELOW + rows.len() as i64 * LEGEND_ROW + 16;
    let mut canvas = Canvas {
        image: RgbImage::from_pixel(
            width.clamp(1, 8192) as u32,
            height.clamp(1, 8192) as u32,
            BACKGROUND,
        ),
    };
    let title = format!(
        "{}: {} states in {} cells of {} m",
        contents.name,
        contents.states,
        contents.cells.len(),
        metres(contents.grid)
    );
    canvas.text(LEFT, 8, &title, TEXT);
    axes(&mut canvas, &frame, contents.grid);
    draw_scene(&mut canvas, &frame, &contents);
    let mut y = frame.plot_bottom + AXIS_BELOW;
    for (swatch, words) in &rows {
        let centre = (LEFT + 8, y + GLYPH / 2);
        match swatch {
            Swatch::Cell(colour) => canvas.square(centre, GLYPH, *colour),
            Swatch::Dropped => {
                canvas.square(centre, GLYPH, DROPPED);
                canvas.rect(LEFT, y, LEFT + GLYPH, y + 4, MISSING_SIDE);
            }
            Swatch::Link(style) => {
                let half = frame.link_width(*style).min(GLYPH) / 2;
                canvas.rect(
                    LEFT - 4,
                    centre.1 - half,
                    LEFT + GLYPH + 4,
                    centre.1 + half.max(1),
                    style.colour(),
                );
            }
            Swatch::Camera => canvas.square(centre, 6, CAMERA),
        }
        canvas.text(LEFT + GLYPH + 16, y, words, TEXT);
        y += LEGEND_ROW;
    }
    canvas.image
}

/// The plot's frame, ticks every [`tick_step`] metres labelled in metres, and axis titles.
fn axes(canvas: &mut Canvas, frame: &Frame, grid: f64) {
    let (right, bottom) = (frame.plot_right(), frame.plot_bottom);
    canvas.rect(LEFT - 2, TOP, LEFT, bottom + 2, AXIS);
    canvas.rect(LEFT - 2, bottom, right, bottom + 2, AXIS);
    let step = tick_step(grid, frame.cell_px);
    let metre = |cell: i64| cell as f64 * grid;
    let (x_lo, x_hi) = (
        metre(frame.min.0) - grid / 2.0,
        metre(frame.max.0) + grid / 2.0,
    );
    let mut tick = (x_lo / step).ceil() * step;
    while tick <= x_hi + 1e-9 {
        let (x, _) = frame.at(tick / grid, 0.0);
        canvas.rect(x - 1, bottom + 2, x + 1, bottom + 8, AXIS);
        let label = metres(tick);
        canvas.text(
            x - Canvas::text_width(&label) / 2,
            bottom + 12,
            &label,
            TEXT,
        );
        tick += step;
    }
    let (z_lo, z_hi) = (
        metre(frame.min.1) - grid / 2.0,
        metre(frame.max.1) + grid / 2.0,
    );
    let mut tick = (z_lo / step).ceil() * step;
    while tick <= z_hi + 1e-9 {
        let (_, y) = frame.at(0.0, tick / grid);
        canvas.rect(LEFT - 8, y - 1, LEFT - 2, y + 1, AXIS);
        let label = metres(tick);
        canvas.text(
            LEFT - 12 - Canvas::text_width(&label),
            y - GLYPH / 2,
            &label,
            TEXT,
        );
        tick += step;
    }
    let x_title = "x (m)";
    canvas.text(
        (LEFT + right - Canvas::text_width(x_title)) / 2,
        bottom + 12 + GLYPH + 8,
        x_title,
        TEXT,
    );
    canvas.text(8, TOP - GLYPH - 12, "z (m), north up", TEXT);
}

fn draw_scene(canvas: &mut Canvas, frame: &Frame, contents: &Contents) {
    let side = frame.square();
    for &cell in &contents.cells {
        let colour = if contents.cut_off.contains(&cell) {
            CUT_OFF
        } else {
            CELL
        };
        canvas.square(frame.centre(cell), side, colour);
    }
    for (&cell, missing) in &contents.dropped {
        canvas.square(frame.centre(cell), side, DROPPED);
        canvas.missing_sides(frame, cell, missing);
    }
    for &(a, b, style) in &contents.links {
        canvas.link(frame, a, b, style);
    }
    let dot = (frame.cell_px / 10).max(3);
    for at in &contents.cameras {
        canvas.square(frame.at(at[0], at[1]), dot, CAMERA);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::capture::report::DroppedCell;
    use crate::scene::render::{render_scene, Plan, RenderOptions};

    fn small() -> RenderOptions {
        RenderOptions {
            width: 16,
            height: 12,
            ..RenderOptions::default()
        }
    }

    /// A plan of a room of six cells and, behind a wall, a room of one.
    fn two_rooms() -> Scene {
        let plan = Plan::parse(
            "
            #####
            #...#
            #...#
            #####
            #.###
            #####
            ",
        )
        .unwrap();
        render_scene(&plan, "two rooms", &small()).unwrap()
    }

    fn pixel(image: &RgbImage, (x, y): (i64, i64)) -> Rgb<u8> {
        *image.get_pixel(x as u32, y as u32)
    }

    fn cell_of(scene: &Scene, state: usize) -> Cell {
        let grid = scene.grid_size();
        let p = scene.pose(state);
        ((p.x / grid).round() as i64, (p.z / grid).round() as i64)
    }

    #[test]
    fn a_cell_no_path_reaches_is_marked_cut_off_and_the_legend_says_so() {
        let scene = two_rooms();
        let contents = contents(&scene);
        assert_eq!(contents.cells.len(), 7);
        assert_eq!(contents.cut_off.len(), 1, "{:?}", contents.cut_off);
        let lone = *contents.cut_off.iter().next().unwrap();
        let image = map(&scene);
        assert!(
            (WIDTH as u32 - 50..=WIDTH as u32 + 50).contains(&image.width()),
            "{} px wide",
            image.width()
        );
        let frame = Frame::new(&contents);
        assert!(frame.cell_px >= 40, "cells of {} px", frame.cell_px);
        assert_eq!(pixel(&image, frame.centre(lone)), CUT_OFF);
        let joined = contents.cells.iter().find(|c| **c != lone).unwrap();
        assert_eq!(pixel(&image, frame.centre(*joined)), CELL);
        let rows = legend(&contents);
        assert!(rows.iter().any(|(_, words)| words.contains("cut off")));
        // The legend's swatch of it is drawn below the axes.
        let first_row = frame.plot_bottom + AXIS_BELOW;
        assert_eq!(
            pixel(&image, (LEFT + 8, first_row + LEGEND_ROW + GLYPH / 2)),
            CUT_OFF
        );
        // Text is drawn: the title's row holds the text colour.
        let title_row = (0..image.width()).filter(|&x| *image.get_pixel(x, 12) == TEXT);
        assert!(title_row.count() > 20);
    }

    #[test]
    fn a_dropped_cell_shows_the_sides_no_frame_faced() {
        let scene = two_rooms();
        let top = (0..scene.len())
            .map(|s| cell_of(&scene, s))
            .max_by_key(|c| c.1)
            .unwrap();
        let dropped = (top.0, top.1 + 1);
        let report = CaptureReport {
            dropped_cells: vec![DroppedCell {
                cell: [dropped.0, dropped.1],
                missing: vec![0, 90],
            }],
            ..CaptureReport::default()
        };
        let scene = scene.with_capture_report(serde_json::to_value(&report).unwrap());
        let contents = contents(&scene);
        let frame = Frame::new(&contents);
        let image = map(&scene);
        let (x, y) = frame.centre(dropped);
        let half = frame.square() / 2;
        assert_eq!(pixel(&image, (x, y)), DROPPED);
        assert_eq!(pixel(&image, (x, y - half + 1)), MISSING_SIDE, "north side");
        assert_eq!(pixel(&image, (x + half - 1, y)), MISSING_SIDE, "east side");
        assert_eq!(
            pixel(&image, (x, y + half - 1)),
            DROPPED,
            "south side faced"
        );
        assert_eq!(pixel(&image, (x - half + 1, y)), DROPPED, "west side faced");
        assert!(legend(&contents)
            .iter()
            .any(|(_, words)| words.contains("dropped (1)")));
    }

    #[test]
    fn ticks_are_metres_a_readable_distance_apart() {
        assert_eq!(tick_step(0.5, 80), 0.5);
        assert_eq!(tick_step(0.5, 20), 2.0);
        assert_eq!(metres(1.5), "1.5");
        assert_eq!(metres(2.0), "2");
        assert_eq!(metres(-0.0), "0");
        assert_eq!(metres(0.25), "0.25");
    }
}
