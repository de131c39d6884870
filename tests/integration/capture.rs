//! Scenes from walk-through captures: a generated room walked as a person with a phone would
//! (`hausr::scene::walk`), in each layout, built into a scene and compared with the same
//! room's exact grid; and the bad captures the CLI refuses.

use std::path::Path;
use std::process::Command;

use hausr::scene::capture::{self, compare, BuildOptions, Files};
use hausr::scene::render::{self, Plan, RenderOptions};
use hausr::scene::walk::{self, WalkFormats, WalkOptions};
use hausr::scene::Scene;

const W: u32 = 48;
const H: u32 = 36;

fn options(seed: u64) -> RenderOptions {
    RenderOptions {
        width: W,
        height: H,
        seed,
        ..RenderOptions::default()
    }
}

fn formats(layout: &str, colmap_binary: bool) -> WalkFormats {
    WalkFormats {
        nerfstudio: layout == "nerfstudio",
        colmap: layout == "colmap",
        odometry: layout == "odometry",
        colmap_binary,
    }
}

/// A walk of `plan` in one layout, its files relative to that layout's folder, and the COLMAP
/// scale a user would pass.
fn walked(plan: &Plan, seed: u64, layout: &str, colmap_binary: bool) -> (Files, f64) {
    let (files, summary) = walk_turning(plan, seed, layout, colmap_binary, 10.0);
    (files, summary.colmap.meters_per_unit)
}

/// A walk whose turns in place take a frame every `yaw_step` degrees, and its truth.
fn walk_turning(
    plan: &Plan,
    seed: u64,
    layout: &str,
    colmap_binary: bool,
    yaw_step: f64,
) -> (Files, walk::WalkSummary) {
    let walk_options = WalkOptions {
        render: options(seed),
        seed,
        yaw_step_degrees: yaw_step,
    };
    let (files, summary) =
        walk::render("test", plan, &walk_options, formats(layout, colmap_binary)).unwrap();
    let prefix = format!("{layout}/");
    let files = files
        .into_iter()
        .filter_map(|(n, b)| n.strip_prefix(&prefix).map(|n| (n.to_string(), b)))
        .collect();
    (files, summary)
}

fn build(files: &Files, options: BuildOptions) -> capture::Built {
    capture::build("walk", files, &options, &mut |_, _| {}).unwrap_or_else(|e| panic!("{e}"))
}

fn small(meters_per_unit: Option<f64>) -> BuildOptions {
    BuildOptions {
        width: W,
        height: H,
        meters_per_unit,
        ..BuildOptions::default()
    }
}

/// The captured scene against the exact grid: every captured state is one of the room's,
/// most of the room is there, the moves agree, and each view is near its exact one.
fn assert_like_exact(built: &capture::Built, exact: &Scene) -> compare::Comparison {
    let c = compare::compare(&built.scene, exact);
    let report = &built.report;
    assert_eq!(c.matched, c.captured_states, "{c}\n{report}");
    assert!(c.captured_states * 4 >= exact.len() * 3, "{c}\n{report}");
    assert_eq!(c.extra_moves, 0, "{c}\n{report}");
    assert_eq!(c.transitions_equal, c.transitions, "{c}\n{report}");
    assert!(c.view_difference[0] < 20.0, "{c}");
    assert!(c.views_nearest_own >= 0.9, "{c}");
    c
}

#[test]
fn a_nerfstudio_walk_builds_the_exact_grid_in_its_own_frame() {
    let plan = Plan::builtin("bathroom").unwrap();
    let exact = render::render_scene(&plan, "bathroom", &options(7)).unwrap();
    let (files, _) = walked(&plan, 7, "nerfstudio", false);
    let built = build(&files, small(None));
    let c = assert_like_exact(&built, &exact);
    // Metric and ARKit's axes: no turn, no shift; the floor from the depth maps.
    assert_eq!((c.quarter_turns, c.shift), (0, [0, 0]), "{c}");
    let height = built
        .report
        .camera_height
        .expect("the depth maps show the floor");
    assert!((height - 1.1).abs() < 0.05, "camera height {height}");
    assert!(built.report.edges.seen_clear > 0, "{}", built.report);
    assert!(!built.report.unused.is_empty());
    assert_other_views_are_the_states_own(&built, &exact);
}

/// A turn of a frame every 10° gives states other candidate frames: they are kept as the
/// state's other views, each within the tolerances, fitted no better than the best, and as
/// near the exact view as views are.
fn assert_other_views_are_the_states_own(built: &capture::Built, exact: &Scene) {
    let (scene, report) = (&built.scene, &built.report);
    assert!(scene.has_more_views(), "{report}");
    assert_eq!(
        scene.total_views() - scene.len(),
        report.other_views,
        "{report}"
    );
    let ones = (0..scene.len())
        .filter(|&s| scene.view_count(s) == 1)
        .count();
    assert_eq!(ones, report.states_with_one_view);
    assert!(scene.state_views(0).count() <= 4);
    let options = BuildOptions::default();
    let grid = scene.grid_size();
    let difference = |a: &image::RgbImage, b: &image::RgbImage| {
        let sum: u64 = a
            .as_raw()
            .iter()
            .zip(b.as_raw())
            .map(|(x, y)| u64::from(x.abs_diff(*y)))
            .sum();
        sum as f64 / a.as_raw().len() as f64
    };
    let mut others = Vec::new();
    for state in 0..scene.len() {
        let fits = scene
            .view_fits(state)
            .expect("a captured scene records its views' fits");
        assert_eq!(fits.len(), scene.view_count(state));
        for fit in &fits[1..] {
            assert_eq!(fit.frames, 1);
            assert!(
                f64::from(fit.offset_m) <= options.max_offset * f64::from(grid) + 1e-4,
                "{fit:?}"
            );
            assert!(
                f64::from(fit.heading_error_degrees) <= options.max_heading_error + 1e-4,
                "{fit:?}"
            );
        }
        let pose = scene.pose(state);
        let twin = exact
            .poses()
            .iter()
            .position(|p| p.key(grid) == pose.key(grid))
            .expect("every captured state is one of the room's");
        for view in scene.state_views(state).skip(1) {
            others.push(difference(view, exact.view(twin)));
        }
    }
    others.sort_by(f64::total_cmp);
    let median = others[others.len() / 2];
    assert!(
        median < 20.0,
        "other views' difference from the exact view: median {median}"
    );
}

/// Six photos a turn, 60° apart with a hand's jitter, leave most headings to no single frame:
/// their views are composed from the turn's frames that cover them together.
#[test]
fn six_photos_a_turn_yield_every_heading_of_the_cells_they_visit() {
    let plan = Plan::builtin("kitchen").unwrap();
    let exact = render::render_scene(&plan, "kitchen", &options(11)).unwrap();
    let (files, summary) = walk_turning(&plan, 11, "nerfstudio", false, 60.0);
    let built = build(&files, small(None));
    let visited_states = summary.visited.len() * 4;
    assert!(
        built.scene.len() * 100 >= visited_states * 95,
        "{} of {visited_states} states\n{}",
        built.scene.len(),
        built.report
    );
    let report = &built.report;
    assert!(report.composed_views * 4 >= built.scene.len(), "{report}");
    assert!(report.composed_from > report.composed_views, "{report}");
    let composed = report.chosen.iter().filter(|c| c.composed_of.len() > 1);
    assert_eq!(composed.count(), report.composed_views);
    assert_eq!(report.fov, 90.0, "{report}");
    let c = assert_like_exact(&built, &exact);
    assert_eq!((c.quarter_turns, c.shift), (0, [0, 0]), "{c}");
}

#[test]
fn an_odometry_walk_builds_the_exact_grid() {
    let plan = Plan::builtin("bathroom").unwrap();
    let exact = render::render_scene(&plan, "bathroom", &options(3)).unwrap();
    let (files, _) = walked(&plan, 3, "odometry", false);
    // No depth: edges the walk never crossed rest on no evidence, and by default the scene
    // links only what was walked: fewer moves than the room has, none it lacks.
    let built = build(&files, small(None));
    let edges = &built.report.edges;
    assert_eq!(edges.seen_clear, 0);
    assert!(edges.no_evidence > 0);
    assert_eq!(edges.linked, edges.walked, "{}", built.report);
    let w = compare::compare(&built.scene, &exact);
    assert_eq!((w.matched, w.extra_moves), (w.captured_states, 0), "{w}");
    assert!(w.missing_moves > 0, "{w}");
    // `connect=evidence` links the edges on no evidence too: in this room, whose neighbouring
    // free cells have no wall between them, that is the exact grid.
    let inferred = build(
        &files,
        BuildOptions {
            connect: capture::Connect::Evidence,
            ..small(None)
        },
    );
    assert_eq!(
        inferred.report.edges.linked,
        edges.walked + edges.no_evidence
    );
    let c = assert_like_exact(&inferred, &exact);
    assert_eq!((c.quarter_turns, c.shift), (0, [0, 0]), "{c}");
}

#[test]
fn a_colmap_model_in_a_turned_shifted_scaled_frame_builds_the_exact_grid() {
    let plan = Plan::builtin("kitchen").unwrap();
    let exact = render::render_scene(&plan, "kitchen", &options(5)).unwrap();
    for binary in [false, true] {
        let (files, meters_per_unit) = walked(&plan, 5, "colmap", binary);
        let built = build(&files, small(Some(meters_per_unit)));
        assert_like_exact(&built, &exact);
        assert!((built.report.meters_per_unit - meters_per_unit).abs() < 1e-9);
        // The scale from the camera's height over the floor that points3D shows instead.
        let by_height = build(
            &files,
            BuildOptions {
                camera_height: Some(1.1),
                ..small(None)
            },
        );
        let ratio = by_height.report.meters_per_unit / meters_per_unit;
        assert!(
            (ratio - 1.0).abs() < 0.05,
            "scale from the height off by {ratio}"
        );
    }
}

#[test]
fn a_captured_scene_round_trips_through_its_archive_with_its_camera_and_report() {
    let plan = Plan::builtin("tiny").unwrap();
    let (files, _) = walked(&plan, 1, "odometry", false);
    let built = build(&files, small(None));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("room.zip");
    built.scene.save(&path).unwrap();
    let back = Scene::load(&path).unwrap();
    assert_eq!(back.camera(), built.scene.camera());
    assert_eq!(back.grid_size(), built.scene.grid_size());
    assert_eq!(back.total_views(), built.scene.total_views());
    for state in 0..back.len() {
        assert_eq!(
            back.view_fits(state),
            built.scene.view_fits(state),
            "state {state}"
        );
        assert!(
            back.state_views(state).eq(built.scene.state_views(state)),
            "state {state}"
        );
    }
    let (a, b) = (
        serde_json::to_string(back.capture_report().unwrap()).unwrap(),
        serde_json::to_string(built.scene.capture_report().unwrap()).unwrap(),
    );
    let at = a
        .bytes()
        .zip(b.bytes())
        .position(|(x, y)| x != y)
        .unwrap_or(a.len().min(b.len()));
    assert_eq!(
        a,
        b,
        "first difference at {at}: {:?} vs {:?}",
        &a[at.saturating_sub(80)..(at + 40).min(a.len())],
        &b[at.saturating_sub(80)..(at + 40).min(b.len())]
    );
    assert_eq!(back.transitions(), built.scene.transitions());
    let png = capture::map::map_png(&back).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
}

fn hausr(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_hausr"))
        .args(args)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

fn write_files(dir: &Path, files: &Files) {
    for (name, bytes) in files {
        let path = dir.join(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, bytes).unwrap();
    }
}

#[test]
fn the_cli_builds_a_walk_folder_and_refuses_bad_captures() {
    let plan = Plan::builtin("tiny").unwrap();
    let root = tempfile::tempdir().unwrap();
    let (odometry, _) = walked(&plan, 2, "odometry", false);
    let good = root.path().join("good");
    write_files(&good, &odometry);
    let out = root.path().join("room.zip");
    let (ok, text) = hausr(&[
        "scene",
        "from-capture",
        good.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--width",
        "48",
        "--height",
        "36",
    ]);
    assert!(ok, "{text}");
    assert!(
        text.contains("walk extent") && text.contains("states"),
        "{text}"
    );
    assert!(Scene::load(&out).is_ok());

    let refuse = |name: &str, files: &Files, extra: &[&str], wanted: &[&str]| {
        let dir = root.path().join(name);
        write_files(&dir, files);
        let target = root.path().join(format!("{name}.zip"));
        let mut args = vec![
            "scene",
            "from-capture",
            dir.to_str().unwrap(),
            "-o",
            target.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let (ok, text) = hausr(&args);
        assert!(!ok, "{name}: accepted\n{text}");
        for w in wanted {
            assert!(text.contains(w), "{name}: {w:?} not in\n{text}");
        }
        assert!(!target.exists(), "{name}: a scene was written");
    };
    // A NaN pose, named by its line.
    let mut nan = odometry.clone();
    let csv = String::from_utf8(nan["poses.csv"].clone()).unwrap();
    let mut lines: Vec<String> = csv.lines().map(str::to_string).collect();
    let mut fields: Vec<String> = lines[3].split(',').map(str::to_string).collect();
    fields[1] = "NaN".into();
    lines[3] = fields.join(",");
    nan.insert("poses.csv".into(), (lines.join("\n") + "\n").into_bytes());
    refuse("nan", &nan, &[], &["poses.csv", "line 4"]);
    // A missing image, by name.
    let mut missing = odometry.clone();
    let image = missing
        .keys()
        .find(|k| k.ends_with(".png"))
        .unwrap()
        .clone();
    missing.remove(&image);
    refuse("missing", &missing, &[], &[image.as_str()]);
    // An image of another size than its camera says.
    let mut resized = odometry.clone();
    let small = image::RgbImage::new(20, 10);
    let mut png = Vec::new();
    small
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    resized.insert(image.clone(), png);
    refuse("resized", &resized, &[], &[image.as_str(), "20x10"]);
    // A COLMAP model with no scale given: the command names its own flags.
    let (colmap, _) = walked(&plan, 2, "colmap", false);
    refuse(
        "colmap",
        &colmap,
        &[],
        &["--meters-per-unit", "--camera-height"],
    );
    // Too few cells: one cell's frames only.
    let mut one = odometry.clone();
    let csv = String::from_utf8(one["poses.csv"].clone()).unwrap();
    let head: Vec<&str> = csv.lines().take(12).collect();
    one.insert("poses.csv".into(), (head.join("\n") + "\n").into_bytes());
    refuse("few", &one, &[], &["cell"]);
}
