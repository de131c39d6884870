//! `hausr scene walk`: rendered captures of generated rooms, checked against their truth.

use std::collections::BTreeSet;

use hausr::scene::capture::Files;
use hausr::scene::render::{CameraPose, Plan, RenderOptions, Renderer, EYE, PITCH_DEGREES};
use hausr::scene::walk::{self, plan_walk, FrameKind, WalkFormats, WalkOptions, WalkSummary};

fn small(seed: u64) -> WalkOptions {
    WalkOptions {
        render: RenderOptions {
            width: 64,
            height: 48,
            seed,
            fov_degrees: 90.0,
        },
        seed,
        yaw_step_degrees: 10.0,
    }
}

fn tiny_walk(seed: u64, formats: WalkFormats) -> (Files, WalkSummary) {
    let plan = Plan::builtin("tiny").unwrap();
    walk::render("tiny", &plan, &small(seed), formats).unwrap()
}

#[test]
fn the_same_seed_writes_the_same_bytes() {
    let (a, sa) = tiny_walk(5, WalkFormats::ALL);
    let (b, _) = tiny_walk(5, WalkFormats::ALL);
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, bytes) in &a {
        assert!(bytes == &b[name], "{name} differs between two runs");
    }
    let frames = sa.frames;
    for layout in ["nerfstudio", "colmap", "odometry"] {
        let images = a
            .keys()
            .filter(|k| k.starts_with(&format!("{layout}/images/")))
            .count();
        assert_eq!(images, frames, "{layout}");
    }
    for name in [
        "walk.json",
        "nerfstudio/transforms.json",
        "colmap/sparse/0/cameras.txt",
        "colmap/sparse/0/images.txt",
        "colmap/sparse/0/points3D.txt",
        "odometry/poses.csv",
        "odometry/camera.json",
    ] {
        assert!(a.contains_key(name), "{name} missing");
    }
    let (c, _) = tiny_walk(6, WalkFormats::ALL);
    assert_ne!(a["walk.json"], c["walk.json"], "another seed, another walk");
}

#[test]
fn view_at_a_cell_centre_is_exactly_the_grid_view() {
    let plan = Plan::builtin("tiny").unwrap();
    let renderer = Renderer::new(&plan, &small(3).render).unwrap();
    for &(column, row) in &plan.free_cells() {
        for heading in [0u16, 90, 180, 270] {
            let pose = CameraPose::of_view(&plan, column, row, f64::from(heading));
            assert_eq!(pose.height, f64::from(EYE));
            assert_eq!(pose.pitch_degrees, f64::from(PITCH_DEGREES));
            let (image, depth) = renderer.view_at(&pose);
            assert_eq!(
                image.as_raw(),
                renderer.view(column, row, heading).as_raw(),
                "cell ({column}, {row}) heading {heading}"
            );
            assert!(depth.iter().all(|d| d.is_finite() && *d > 0.0));
        }
    }
}

#[test]
fn depth_is_z_depth_in_metres() {
    // tiny's row 1 is `#P...#`: from (4, 1) facing east the plain wall is a quarter metre
    // away, from (3, 1) three quarters.
    let plan = Plan::builtin("tiny").unwrap();
    let renderer = Renderer::new(&plan, &small(3).render).unwrap();
    let tilt = f64::from(PITCH_DEGREES).to_radians().cos();
    for (column, expected) in [(4, 0.25), (3, 0.75)] {
        let (_, depth) = renderer.view_at(&CameraPose::of_view(&plan, column, 1, 90.0));
        // The middle rows see that wall cell, at one z-depth across the row (a range along
        // the ray would grow toward the sides).
        for row in [23usize, 24] {
            for &d in &depth[row * 64 + 22..row * 64 + 42] {
                let d = f64::from(d);
                // The centre ray reaches the wall after `expected / cos(tilt)`; the rows
                // either side of the centre differ from it by under 2 mm.
                assert!(
                    (d - expected / tilt).abs() < 0.005,
                    "column {column}: depth {d} in row {row}, expected about {}",
                    expected / tilt
                );
            }
        }
    }
}

fn summary(files: &Files) -> serde_json::Value {
    serde_json::from_slice(&files["walk.json"]).unwrap()
}

#[test]
fn the_walk_visits_along_a_tree_and_leaves_cells_out() {
    for layout in ["tiny", "bathroom"] {
        let plan = Plan::builtin(layout).unwrap();
        let walk = plan_walk(&plan, 11, 10.0);
        let free: BTreeSet<_> = plan.free_cells().into_iter().collect();
        let visited: BTreeSet<_> = walk.visited.iter().copied().collect();
        let skipped: BTreeSet<_> = walk.skipped.iter().copied().collect();
        assert_eq!(visited.len(), walk.visited.len(), "each cell visited once");
        assert!(!skipped.is_empty() && skipped.len() <= free.len() / 10 + 1);
        assert_eq!(&visited | &skipped, free);
        assert_eq!(walk.walked.len(), visited.len() - 1, "a tree");
        let adjacent = visited
            .iter()
            .flat_map(|&(c, r)| [(c + 1, r), (c, r + 1)].map(|n| ((c, r), n)))
            .filter(|(_, n)| visited.contains(n))
            .count();
        assert!(
            adjacent > walk.walked.len(),
            "{layout}: some neighbours are never walked between"
        );
        for cell in &walk.visited {
            let turns = walk
                .frames
                .iter()
                .filter(|f| f.kind == FrameKind::Turn && f.cell == *cell)
                .count();
            assert_eq!(turns, 36, "{layout}: a full turn at {cell:?}");
        }
        let changed = walk.frames.iter().filter(|f| f.gain.is_some()).count();
        let blurred = walk.frames.iter().filter(|f| f.blur.is_some()).count();
        let n = walk.frames.len() as f64;
        assert!(
            (0.04..0.2).contains(&(changed as f64 / n)),
            "{changed} of {n}"
        );
        assert!(
            (0.03..0.15).contains(&(blurred as f64 / n)),
            "{blurred} of {n}"
        );
        // No frame stands in a left-out cell.
        for frame in &walk.frames {
            for pose in [&frame.rendered, &frame.recorded] {
                let column = (pose.x / 0.5).round() as usize;
                let row = plan.height() - 1 - (pose.z / 0.5).round() as usize;
                assert!(
                    !skipped.contains(&(column, row)),
                    "a frame in a skipped cell"
                );
                assert!(plan.cell(column as i64, row as i64).is_free());
            }
            assert!(!skipped.contains(&frame.cell));
            assert!(frame.to.is_none_or(|to| !skipped.contains(&to)));
        }
    }
}

#[test]
fn nerfstudio_frames_look_along_the_rendered_heading() {
    let (files, truth) = tiny_walk(2, WalkFormats::ALL);
    let doc: serde_json::Value =
        serde_json::from_slice(&files["nerfstudio/transforms.json"]).unwrap();
    assert_eq!(doc["camera_model"], "OPENCV");
    assert_eq!(doc["w"], 64);
    assert_eq!(doc["h"], 48);
    assert!(
        (doc["fl_x"].as_f64().unwrap() - 32.0).abs() < 1e-9,
        "90° over 64 px"
    );
    assert_eq!(doc["cx"], 32.0);
    let frames = doc["frames"].as_array().unwrap();
    assert_eq!(frames.len(), truth.frames);
    for (i, (frame, t)) in frames.iter().zip(&truth.truth).enumerate() {
        assert_eq!(frame["file_path"], format!("images/frame_{i:05}.png"));
        let m: Vec<Vec<f64>> = serde_json::from_value(frame["transform_matrix"].clone()).unwrap();
        // The camera looks along −Z: in the Y-up world (Z = −scene z) that is the heading.
        let look = [-m[0][2], -m[1][2], -m[2][2]];
        let heading = look[0].atan2(-look[2]).to_degrees();
        let diff = (heading - t.rendered.yaw_degrees).rem_euclid(360.0);
        assert!(
            diff.min(360.0 - diff) < 3.0,
            "frame {i}: {heading} vs {}",
            t.rendered.yaw_degrees
        );
        let pitch = (-look[1]).asin().to_degrees();
        assert!((pitch - t.rendered.pitch_degrees).abs() < 3.0);
        // +Y is up-ish, and the centre is where the person stood, floor at Y = 0.
        assert!(m[1][1] > 0.9);
        assert!((m[0][3] - t.rendered.x).abs() < 0.05);
        assert!((m[1][3] - t.rendered.height).abs() < 0.05);
        assert!((m[2][3] + t.rendered.z).abs() < 0.05);
    }
    // Depth: 16-bit millimetres of the rendered z-depth.
    let depth = image::load_from_memory(&files["nerfstudio/depth/frame_00000.png"]).unwrap();
    let depth = depth.as_luma16().expect("16-bit greyscale").clone();
    assert_eq!(depth.dimensions(), (64, 48));
    let mm: Vec<u16> = depth.into_raw();
    assert!(
        mm.iter().all(|&d| d > 0 && d < 10_000),
        "in the room, in millimetres"
    );
}

fn quaternion_to_rotation(q: [f64; 4]) -> [[f64; 3]; 3] {
    hausr::scene::capture::colmap::quaternion_to_rotation(&q)
}

#[test]
fn colmap_centres_are_the_recorded_ones_through_the_recorded_gauge() {
    let (files, truth) = tiny_walk(4, WalkFormats::ALL);
    let walk = summary(&files);
    let gauge = &walk["colmap"];
    let scale = gauge["scale"].as_f64().unwrap();
    assert!((0.3..=3.0).contains(&scale));
    assert!((gauge["meters_per_unit"].as_f64().unwrap() * scale - 1.0).abs() < 1e-12);
    let rot: [[f64; 3]; 3] = serde_json::from_value(gauge["rotation"].clone()).unwrap();
    let shift: [f64; 3] = serde_json::from_value(gauge["shift"].clone()).unwrap();
    let cameras = String::from_utf8(files["colmap/sparse/0/cameras.txt"].clone()).unwrap();
    assert!(cameras
        .lines()
        .any(|l| l.starts_with("1 SIMPLE_RADIAL 64 48 ")));
    let images = String::from_utf8(files["colmap/sparse/0/images.txt"].clone()).unwrap();
    let lines: Vec<&str> = images.lines().filter(|l| !l.starts_with('#')).collect();
    let mut seen = 0;
    for pair in lines.chunks(2) {
        let f: Vec<&str> = pair[0].split_whitespace().collect();
        let n: Vec<f64> = f[1..8].iter().map(|v| v.parse().unwrap()).collect();
        let r = quaternion_to_rotation([n[0], n[1], n[2], n[3]]);
        let t = [n[4], n[5], n[6]];
        let c: Vec<f64> = (0..3)
            .map(|i| -(0..3).map(|j| r[j][i] * t[j]).sum::<f64>())
            .collect();
        let index: usize = f[9]
            .trim_start_matches("frame_")
            .trim_end_matches(".png")
            .parse()
            .unwrap();
        let p = &truth.truth[index].recorded;
        let world = [p.x, p.height, -p.z];
        for i in 0..3 {
            let expected = scale * (0..3).map(|j| rot[i][j] * world[j]).sum::<f64>() + shift[i];
            assert!(
                (c[i] - expected).abs() < 1e-6 * (1.0 + expected.abs()),
                "frame {index}"
            );
        }
        // The camera's +Z (row 2 of world-to-camera) is the heading, rotated into the gauge.
        seen += 1;
    }
    assert_eq!(seen, truth.frames);
    let points = String::from_utf8(files["colmap/sparse/0/points3D.txt"].clone()).unwrap();
    let count = points
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .count();
    assert!(
        count > truth.frames * 100,
        "{count} points for {} frames",
        truth.frames
    );
}

#[test]
fn odometry_is_rep103_with_a_level_camera() {
    let (files, truth) = tiny_walk(
        8,
        WalkFormats {
            nerfstudio: false,
            colmap: false,
            odometry: true,
            colmap_binary: false,
        },
    );
    assert!(!files
        .keys()
        .any(|k| k.starts_with("nerfstudio/") || k.starts_with("colmap/")));
    let csv = String::from_utf8(files["odometry/poses.csv"].clone()).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("image,x,y,yaw_degrees,height,pitch_degrees")
    );
    for (i, (line, t)) in lines.zip(&truth.truth).enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f[0], format!("images/frame_{i:05}.png"));
        let v: Vec<f64> = f[1..].iter().map(|x| x.parse().unwrap()).collect();
        assert!((v[0] - t.rendered.x).abs() < 0.05 && (v[1] - t.rendered.z).abs() < 0.05);
        let diff = (v[2] - (90.0 - t.rendered.yaw_degrees)).rem_euclid(360.0);
        assert!(diff.min(360.0 - diff) < 3.0);
        assert!((-180.0..=180.0).contains(&v[2]));
        assert_eq!(v[4], f64::from(PITCH_DEGREES));
    }
    let camera: serde_json::Value = serde_json::from_slice(&files["odometry/camera.json"]).unwrap();
    assert_eq!(camera["w"], 64);
}

#[test]
fn written_folders_are_complete_or_absent() {
    let temp = tempfile::tempdir().unwrap();
    let dir = temp.path().join("capture");
    let plan = Plan::builtin("tiny").unwrap();
    let formats = WalkFormats {
        nerfstudio: false,
        colmap: true,
        odometry: false,
        colmap_binary: true,
    };
    let written = walk::write(&dir, "tiny", &plan, &small(1), formats).unwrap();
    for name in ["cameras.bin", "images.bin", "points3D.bin"] {
        assert!(dir.join("colmap/sparse/0").join(name).is_file(), "{name}");
    }
    assert!(dir.join("walk.json").is_file());
    assert_eq!(
        std::fs::read_dir(dir.join("colmap/images"))
            .unwrap()
            .count(),
        written.frames
    );
    // Nothing else is left beside it, and a second write refuses to overwrite.
    assert_eq!(std::fs::read_dir(temp.path()).unwrap().count(), 1);
    assert!(walk::write(&dir, "tiny", &plan, &small(1), formats).is_err());
    assert_eq!(std::fs::read_dir(temp.path()).unwrap().count(), 1);
}

/// The layouts' files alone, as an upload of that layout would hold them.
fn layout_files(files: &Files, layout: &str) -> Files {
    files
        .iter()
        .filter_map(|(k, v)| {
            k.strip_prefix(&format!("{layout}/"))
                .map(|k| (k.to_string(), v.clone()))
        })
        .collect()
}

#[test]
fn the_readers_read_every_layout_back() {
    use hausr::scene::capture::{read, Layout, ReadOptions};
    let (files, truth) = tiny_walk(9, WalkFormats::ALL);
    let walk = summary(&files);
    let scale = walk["colmap"]["scale"].as_f64().unwrap();
    for (layout, kind) in [
        ("nerfstudio", Layout::Nerfstudio),
        ("colmap", Layout::Colmap),
        ("odometry", Layout::Odometry),
    ] {
        let capture = read(
            layout,
            &layout_files(&files, layout),
            &ReadOptions::default(),
        )
        .unwrap_or_else(|e| panic!("{layout}: {e}"));
        assert_eq!(capture.layout, kind);
        assert_eq!(capture.frames.len(), truth.frames, "{layout}");
        // Distances between consecutive camera centres, in metres, are the recorded ones.
        let units = if kind == Layout::Colmap {
            1.0 / scale
        } else {
            1.0
        };
        for (pair, t) in capture.frames.windows(2).zip(truth.truth.windows(2)) {
            let d = |a: [f64; 3], b: [f64; 3]| {
                (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
            };
            let read = d(pair[0].centre, pair[1].centre) * units;
            let p = |f: &hausr::scene::walk::WalkFrame| {
                let r = if kind == Layout::Odometry {
                    f.robot().1
                } else {
                    f.recorded
                };
                [r.x, r.height, r.z]
            };
            let expected = d(p(&t[0]), p(&t[1]));
            assert!(
                (read - expected).abs() < 1e-4,
                "{layout}: {read} vs {expected}"
            );
        }
        // The intrinsics come through: 90° over 64 pixels.
        let first = &capture.frames[0];
        let fx = first.camera.fx;
        assert!((fx - 32.0).abs() < 1e-6, "{layout}: fx {fx}");
    }
}
