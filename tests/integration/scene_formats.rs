//! Scene files end to end: real HDF5 dumps (written by hausr and, for the dtype and layout
//! variants real dumps have, by the hdf5 crate directly), real zip and tar.gz archives, and the
//! broken and hostile files a service receiving uploads must refuse with a usable message.

use std::io::{Cursor, Read, Write};
use std::path::{Path, PathBuf};

use hausr::scene::archive::{self, Limits};
use hausr::scene::hdf5::{self as zhu, DistanceCheck};
use hausr::scene::{Action, Pose, Scene, SceneError, SceneFormat, ViewFit};
use image::RgbImage;
use serde_json::{json, Value};

const W: u32 = 8;
const H: u32 = 6;

/// Heading index 0..4 to the (dx, dz) a forward step takes.
fn forward(heading: usize) -> (i64, i64) {
    [(0, 1), (1, 0), (0, -1), (-1, 0)][heading]
}

fn state_id(cx: i64, cz: i64, heading: usize) -> u32 {
    ((cx * 2 + cz) * 4) as u32 + heading as u32
}

/// A view whose every pixel says which state and where it is, so any mix-up shows.
fn view(state: usize, width: u32) -> RgbImage {
    RgbImage::from_fn(width, H, |x, y| {
        image::Rgb([(state * 15) as u8, (x * 30) as u8, (y * 40 + 3) as u8])
    })
}

/// 2x2 cells, four headings each: 16 states, walls around the outside.
fn tiny_parts() -> (Vec<Pose>, Vec<[Option<u32>; 4]>, Vec<RgbImage>) {
    let mut poses = Vec::new();
    let mut next = Vec::new();
    let mut views = Vec::new();
    for cx in 0..2i64 {
        for cz in 0..2i64 {
            for heading in 0..4usize {
                poses.push(Pose {
                    x: cx as f32 * 0.5,
                    z: cz as f32 * 0.5,
                    heading: heading as u16 * 90,
                });
                let step = |sign: i64| {
                    let (dx, dz) = forward(heading);
                    let (x, z) = (cx + sign * dx, cz + sign * dz);
                    ((0..2).contains(&x) && (0..2).contains(&z)).then(|| state_id(x, z, heading))
                };
                let mut row = [None; 4];
                row[Action::MoveForward.index()] = step(1);
                row[Action::MoveBackward.index()] = step(-1);
                row[Action::TurnLeft.index()] = Some(state_id(cx, cz, (heading + 3) % 4));
                row[Action::TurnRight.index()] = Some(state_id(cx, cz, (heading + 1) % 4));
                next.push(row);
                views.push(view(views.len(), W));
            }
        }
    }
    (poses, next, views)
}

fn tiny_scene() -> Scene {
    let (poses, next, views) = tiny_parts();
    Scene::new("tiny", "tiny", poses, next, views).expect("the fixture is valid")
}

fn assert_same_scene(a: &Scene, b: &Scene) {
    assert_eq!(a.len(), b.len());
    assert_eq!(a.poses(), b.poses());
    assert_eq!(a.transitions(), b.transitions());
    for state in 0..a.len() {
        assert_eq!(
            a.view(state).as_raw(),
            b.view(state).as_raw(),
            "view {state}"
        );
    }
    assert_eq!(a.distances(), b.distances());
}

/// The error's text names every one of `parts` (file, field, state...).
#[track_caller]
fn assert_names(error: &SceneError, parts: &[&str]) {
    let text = error.to_string();
    for part in parts {
        assert!(text.contains(part), "{text:?} should mention {part:?}");
    }
}

#[track_caller]
fn expect_err<T>(result: Result<T, SceneError>) -> SceneError {
    match result {
        Ok(_) => panic!("expected an error, got a scene"),
        Err(e) => e,
    }
}

// ---------------------------------------------------------------------------------------------
// HDF5
// ---------------------------------------------------------------------------------------------

/// The datasets of a dump, in FILE conventions, for tests to break one at a time.
struct Dump {
    observation: Vec<u8>,
    observation_shape: Vec<usize>,
    graph: Vec<i64>,
    graph_shape: Vec<usize>,
    location: Vec<f64>,
    rotation: Vec<f64>,
    distances: Option<Vec<i64>>,
    gzip: bool,
    leave_out: Option<&'static str>,
}

/// File column order of the dumps: MoveForward, RotateRight, RotateLeft, MoveBackward.
const FILE_ORDER: [Action; 4] = [
    Action::MoveForward,
    Action::TurnRight,
    Action::TurnLeft,
    Action::MoveBackward,
];

impl Dump {
    fn of(scene: &Scene) -> Dump {
        let n = scene.len();
        let observation = scene.views().flat_map(|v| v.as_raw().clone()).collect();
        let graph = scene
            .transitions()
            .iter()
            .flat_map(|row| FILE_ORDER.map(|a| row[a.index()].map_or(-1, i64::from)))
            .collect();
        let location = scene
            .poses()
            .iter()
            .flat_map(|p| [f64::from(p.x), f64::from(p.z)])
            .collect();
        let rotation = scene.poses().iter().map(|p| f64::from(p.heading)).collect();
        let mut distances = Vec::with_capacity(n * n);
        for from in 0..n {
            for to in 0..n {
                distances.push(scene.distance(from, to).map_or(-1, i64::from));
            }
        }
        Dump {
            observation,
            observation_shape: vec![n, H as usize, W as usize, 3],
            graph,
            graph_shape: vec![n, 4],
            location,
            rotation,
            distances: Some(distances),
            gzip: false,
            leave_out: None,
        }
    }

    fn write(&self, path: &Path) {
        let file = hdf5::File::create(path).unwrap();
        let put = |name: &str| self.leave_out != Some(name);
        if put("observation") {
            let mut chunk = self.observation_shape.clone();
            chunk[0] = 1;
            let builder = file
                .new_dataset::<u8>()
                .shape(self.observation_shape.clone());
            let builder = if self.gzip {
                builder.chunk(chunk).deflate(6)
            } else {
                builder
            };
            builder
                .create("observation")
                .unwrap()
                .write_raw(&self.observation)
                .unwrap();
        }
        if put("graph") {
            // int64, as some dumps have it.
            let builder = file.new_dataset::<i64>().shape(self.graph_shape.clone());
            let builder = if self.gzip {
                builder.chunk(self.graph_shape.clone()).deflate(6)
            } else {
                builder
            };
            builder
                .create("graph")
                .unwrap()
                .write_raw(&self.graph)
                .unwrap();
        }
        if put("location") {
            file.new_dataset::<f64>()
                .shape((self.location.len() / 2, 2))
                .create("location")
                .unwrap()
                .write_raw(&self.location)
                .unwrap();
        }
        if put("rotation") {
            file.new_dataset::<f64>()
                .shape((self.rotation.len(),))
                .create("rotation")
                .unwrap()
                .write_raw(&self.rotation)
                .unwrap();
        }
        if let Some(distances) = &self.distances {
            let n = (distances.len() as f64).sqrt() as usize;
            file.new_dataset::<i64>()
                .shape((n, n))
                .chunk((n, n))
                .deflate(6)
                .create("shortest_path_distance")
                .unwrap()
                .write_raw(distances)
                .unwrap();
        }
        // resnet_feature is present in real dumps and must be ignored.
        file.new_dataset::<f32>()
            .shape((self.rotation.len(), 2, 4))
            .create("resnet_feature")
            .unwrap()
            .write_raw(&vec![0.5f32; self.rotation.len() * 8])
            .unwrap();
        file.close().unwrap();
    }
}

fn temp_dir() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn dump_path(dir: &tempfile::TempDir, name: &str) -> PathBuf {
    dir.path().join(name)
}

#[test]
fn hdf5_written_by_hausr_reads_back_losslessly() {
    let dir = temp_dir();
    let path = dump_path(&dir, "bathroom_02.h5");
    let scene = tiny_scene();
    zhu::write(&scene, &path).unwrap();
    let (back, report) = zhu::read_checked(&path, &path.display().to_string()).unwrap();
    assert_same_scene(&scene, &back);
    assert_eq!(back.name(), "bathroom_02");
    assert_eq!(report.distance_check, DistanceCheck::Agreed);
    assert_eq!(report.warning(), None);
    // No temporary file is left beside the target.
    let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(names.len(), 1);

    // The layout is the Zhu one: int32 graph in file order, -1 for blocked.
    let file = hdf5::File::open(&path).unwrap();
    let graph = file.dataset("graph").unwrap().read_raw::<i32>().unwrap();
    assert_eq!(file.dataset("graph").unwrap().shape(), vec![16, 4]);
    assert_eq!(
        file.dataset("observation").unwrap().shape(),
        vec![16, H as usize, W as usize, 3]
    );
    let row0 = scene.transitions()[0];
    for (column, action) in FILE_ORDER.iter().enumerate() {
        assert_eq!(graph[column], row0[action.index()].map_or(-1, |s| s as i32));
    }
}

#[test]
fn hdf5_file_action_order_maps_to_hausr_order() {
    let dir = temp_dir();
    let path = dump_path(&dir, "order.h5");
    let scene = tiny_scene();
    Dump::of(&scene).write(&path);
    let back = zhu::read(&path).unwrap();
    // State 0 faces +z at cell (0,0): RotateRight (file column 1) leads to heading 90.
    let file = hdf5::File::open(&path).unwrap();
    let graph = file.dataset("graph").unwrap().read_raw::<i64>().unwrap();
    assert_eq!(graph[1] as usize, back.step(0, Action::TurnRight));
    assert_eq!(graph[2] as usize, back.step(0, Action::TurnLeft));
    assert_eq!(graph[0] as usize, back.step(0, Action::MoveForward));
    assert_eq!(back.pose(back.step(0, Action::TurnRight)).heading, 90);
    assert_eq!(back.pose(back.step(0, Action::TurnLeft)).heading, 270);
    assert_eq!(back.transitions()[0][Action::MoveBackward.index()], None);
    assert_same_scene(&scene, &back);
}

#[test]
fn hdf5_int64_gzip_and_unreachable_as_1000_agree() {
    let dir = temp_dir();
    let path = dump_path(&dir, "gz.h5");
    let (poses, mut next, views) = tiny_parts();
    // State 15 becomes a dead end nobody enters: unreachable pairs exist.
    for row in next.iter_mut() {
        for s in row.iter_mut() {
            if *s == Some(15) {
                *s = None;
            }
        }
    }
    let scene = Scene::new("t", "gz", poses, next, views).unwrap();
    assert!(scene.distances().unreachable_pairs() > 0);
    let mut dump = Dump::of(&scene);
    dump.gzip = true;
    for d in dump.distances.as_mut().unwrap() {
        if *d == -1 {
            *d = 1000;
        }
    }
    dump.write(&path);
    let (back, report) = zhu::read_checked(&path, "gz.h5").unwrap();
    assert_eq!(report.distance_check, DistanceCheck::Agreed);
    assert_same_scene(&scene, &back);
}

/// Replaces a dataset of an existing dump with `values` stored as `T`.
fn replace_dataset<T: hdf5::H5Type>(path: &Path, name: &str, shape: Vec<usize>, values: &[T]) {
    let file = hdf5::File::open_rw(path).unwrap();
    file.unlink(name).unwrap();
    file.new_dataset::<T>()
        .shape(shape)
        .create(name)
        .unwrap()
        .write_raw(values)
        .unwrap();
    file.close().unwrap();
}

#[test]
fn hdf5_wider_integer_views_and_graphs_are_converted_and_range_checked() {
    let dir = temp_dir();
    let path = dump_path(&dir, "wide.h5");
    let scene = tiny_scene();
    let dump = Dump::of(&scene);
    dump.write(&path);
    let shape = dump.observation_shape.clone();
    let wide: Vec<i32> = dump.observation.iter().map(|&v| i32::from(v)).collect();
    replace_dataset(&path, "observation", shape.clone(), &wide);
    // uint16 cannot hold -1, so blocked moves become self-loops, which BFS treats the same.
    let graph: Vec<u16> = dump
        .graph
        .iter()
        .enumerate()
        .map(|(i, &v)| if v == -1 { (i / 4) as u16 } else { v as u16 })
        .collect();
    replace_dataset(&path, "graph", vec![16, 4], &graph);
    let back = zhu::read(&path).unwrap();
    for state in 0..scene.len() {
        assert_eq!(back.view(state).as_raw(), scene.view(state).as_raw());
    }
    assert_eq!(back.step(0, Action::MoveBackward), 0);

    let mut too_bright = wide.clone();
    too_bright[(W * H * 3) as usize * 9 + 5] = 300;
    replace_dataset(&path, "observation", shape, &too_bright);
    assert_names(
        &expect_err(zhu::read(&path)),
        &["wide.h5", "observation", "(state 9)", "300"],
    );
}

#[test]
fn hdf5_float_graph_is_refused() {
    let dir = temp_dir();
    let path = dump_path(&dir, "floatgraph.h5");
    let dump = Dump::of(&tiny_scene());
    dump.write(&path);
    let graph: Vec<f64> = dump.graph.iter().map(|&v| v as f64 + 0.5).collect();
    replace_dataset(&path, "graph", vec![16, 4], &graph);
    assert_names(
        &expect_err(zhu::read(&path)),
        &["floatgraph.h5", "graph", "integer"],
    );
}

#[test]
fn hdf5_without_distances_reports_absent() {
    let dir = temp_dir();
    let path = dump_path(&dir, "nodist.h5");
    let mut dump = Dump::of(&tiny_scene());
    dump.distances = None;
    dump.write(&path);
    let (_, report) = zhu::read_checked(&path, "nodist.h5").unwrap();
    assert_eq!(report.distance_check, DistanceCheck::Absent);
}

#[test]
fn hdf5_rotations_close_to_multiples_of_90_are_normalised() {
    let dir = temp_dir();
    let path = dump_path(&dir, "rot.h5");
    let scene = tiny_scene();
    let mut dump = Dump::of(&scene);
    // 90 with float noise, -90 meaning 270, 360 meaning 0, 180 - 1e-4.
    for (state, r) in dump.rotation.iter_mut().enumerate() {
        *r = match *r as u16 {
            90 => 90.000_000_1,
            270 => -90.0,
            0 if state % 8 == 0 => 360.0,
            180 => 179.9999,
            other => f64::from(other),
        };
    }
    dump.write(&path);
    let back = zhu::read(&path).unwrap();
    assert_eq!(back.poses(), scene.poses());
}

#[test]
fn hdf5_disagreeing_distances_keep_bfs_and_are_reported() {
    let dir = temp_dir();
    let path = dump_path(&dir, "wrong.h5");
    let scene = tiny_scene();
    let mut dump = Dump::of(&scene);
    let distances = dump.distances.as_mut().unwrap();
    distances[16 + 2] += 1; // 1 -> 2
    distances[3 * 16 + 7] = -1; // 3 -> 7 called unreachable
    dump.write(&path);
    let (back, report) = zhu::read_checked(&path, "wrong.h5").unwrap();
    match report.distance_check {
        DistanceCheck::Disagreed { pairs, example } => {
            assert_eq!(pairs, 2);
            assert_eq!((example.from, example.to), (1, 2));
            assert_eq!(example.bfs, scene.distance(1, 2));
            assert_eq!(example.file, f64::from(scene.distance(1, 2).unwrap() + 1));
        }
        other => panic!("expected a disagreement, got {other:?}"),
    }
    assert!(report.warning().unwrap().contains("2 pairs"));
    assert_eq!(back.distances(), scene.distances());
    // The plain readers still succeed: BFS is authoritative.
    assert_same_scene(&scene, &zhu::read(&path).unwrap());
    assert_same_scene(&scene, &Scene::load(&path).unwrap());
}

#[test]
fn hdf5_missing_dataset_is_named() {
    for missing in ["observation", "graph", "location", "rotation"] {
        let dir = temp_dir();
        let path = dump_path(&dir, "missing.h5");
        let mut dump = Dump::of(&tiny_scene());
        dump.leave_out = Some(missing);
        dump.write(&path);
        let err = expect_err(zhu::read(&path));
        assert_names(&err, &[&path.display().to_string(), missing, "missing"]);
    }
}

#[test]
fn hdf5_wrong_shapes_are_named() {
    let dir = temp_dir();
    let scene = tiny_scene();

    let path = dump_path(&dir, "graph3.h5");
    let mut dump = Dump::of(&scene);
    dump.graph.truncate(16 * 3);
    dump.graph_shape = vec![16, 3];
    dump.write(&path);
    assert_names(
        &expect_err(zhu::read(&path)),
        &["graph3.h5", "graph", "(N, 4)"],
    );

    let path = dump_path(&dir, "obs.h5");
    let mut dump = Dump::of(&scene);
    dump.observation_shape = vec![16, H as usize, W as usize * 3];
    dump.write(&path);
    assert_names(
        &expect_err(zhu::read(&path)),
        &["obs.h5", "observation", "shape"],
    );

    let path = dump_path(&dir, "count.h5");
    let mut dump = Dump::of(&scene);
    dump.observation.truncate(15 * (W * H * 3) as usize);
    dump.observation_shape[0] = 15;
    dump.write(&path);
    assert_names(
        &expect_err(zhu::read(&path)),
        &["count.h5", "observation", "15 states", "graph has 16"],
    );

    let path = dump_path(&dir, "rotcount.h5");
    let mut dump = Dump::of(&scene);
    dump.rotation.pop();
    dump.write(&path);
    assert_names(
        &expect_err(zhu::read(&path)),
        &["rotcount.h5", "rotation", "15 states"],
    );
}

#[test]
fn hdf5_graph_index_out_of_range_names_the_state() {
    let dir = temp_dir();
    let scene = tiny_scene();
    for (bad, column) in [(16i64, 0usize), (-2, 2)] {
        let path = dump_path(&dir, "range.h5");
        let mut dump = Dump::of(&scene);
        dump.graph[5 * 4 + column] = bad;
        dump.write(&path);
        let err = expect_err(zhu::read(&path));
        assert_names(&err, &["range.h5", "graph", "(state 5)", &bad.to_string()]);
        assert!(matches!(err, SceneError::Invalid { state: Some(5), .. }));
    }
}

#[test]
fn hdf5_bad_heading_names_the_state() {
    let dir = temp_dir();
    let path = dump_path(&dir, "heading.h5");
    let mut dump = Dump::of(&tiny_scene());
    dump.rotation[3] = 45.0;
    dump.write(&path);
    assert_names(
        &expect_err(zhu::read(&path)),
        &["heading.h5", "rotation", "(state 3)", "45"],
    );
}

#[test]
fn hdf5_wrong_distance_shape_is_named() {
    let dir = temp_dir();
    let path = dump_path(&dir, "dshape.h5");
    let mut dump = Dump::of(&tiny_scene());
    dump.distances = Some(vec![0; 9]);
    dump.write(&path);
    assert_names(
        &expect_err(zhu::read(&path)),
        &["dshape.h5", "shortest_path_distance", "shape"],
    );
}

#[test]
fn hdf5_truncated_file_is_an_error_not_a_panic() {
    let dir = temp_dir();
    let path = dump_path(&dir, "cut.h5");
    zhu::write(&tiny_scene(), &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    for keep in [bytes.len() / 2, bytes.len() - 100, 600, 16] {
        std::fs::write(&path, &bytes[..keep]).unwrap();
        let err = expect_err(zhu::read(&path));
        assert_names(&err, &["cut.h5"]);
        // Scene::load sniffs it as HDF5 and fails the same way.
        assert_names(&expect_err(Scene::load(&path)), &["cut.h5"]);
    }
}

#[test]
fn hdf5_reader_refuses_a_non_hdf5_file() {
    let dir = temp_dir();
    let path = dump_path(&dir, "fake.h5");
    std::fs::write(&path, b"this is not an HDF5 file, just text pretending").unwrap();
    let err = expect_err(zhu::read(&path));
    assert_names(&err, &["fake.h5", "HDF5"]);
    let err = expect_err(Scene::load(&path));
    assert!(matches!(err, SceneError::UnknownFormat { .. }), "{err}");
    assert_names(&err, &["fake.h5"]);
    let err = expect_err(zhu::read(&dir.path().join("absent.h5")));
    assert_names(&err, &["absent.h5"]);
}

#[test]
fn load_and_from_bytes_dispatch_by_content() {
    let dir = temp_dir();
    let scene = tiny_scene();
    // Misleading extensions: content decides.
    let h5 = dump_path(&dir, "really_hdf5.zip");
    zhu::write(&scene, &h5).unwrap();
    assert_same_scene(&scene, &Scene::load(&h5).unwrap());
    let zip = dump_path(&dir, "really_zip.h5");
    std::fs::write(&zip, archive::write_zip_bytes(&scene).unwrap()).unwrap();
    assert_same_scene(&scene, &Scene::load(&zip).unwrap());
    let tgz = dump_path(&dir, "really_tgz.bin");
    std::fs::write(&tgz, archive::write_tar_gz_bytes(&scene).unwrap()).unwrap();
    assert_same_scene(&scene, &Scene::load(&tgz).unwrap());

    let limits = Limits::default();
    let h5_bytes = std::fs::read(&h5).unwrap();
    assert_eq!(SceneFormat::sniff(&h5_bytes), Some(SceneFormat::Hdf5));
    let from_upload = Scene::from_bytes("kitchen_02.h5", &h5_bytes, &limits).unwrap();
    assert_same_scene(&scene, &from_upload);
    assert_eq!(from_upload.name(), "kitchen_02");
    let zip_bytes = std::fs::read(&zip).unwrap();
    assert_eq!(SceneFormat::sniff(&zip_bytes), Some(SceneFormat::Zip));
    assert_same_scene(
        &scene,
        &Scene::from_bytes("up.zip", &zip_bytes, &limits).unwrap(),
    );
    let tgz_bytes = std::fs::read(&tgz).unwrap();
    assert_eq!(SceneFormat::sniff(&tgz_bytes), Some(SceneFormat::TarGz));
    assert_same_scene(
        &scene,
        &Scene::from_bytes("up.tgz", &tgz_bytes, &limits).unwrap(),
    );

    let err = expect_err(Scene::from_bytes("notes.txt", b"hello world", &limits));
    assert!(matches!(err, SceneError::UnknownFormat { .. }));
    assert_names(&err, &["notes.txt"]);
    let small = Limits {
        max_input_bytes: 100,
        ..Limits::default()
    };
    let err = expect_err(Scene::from_bytes("big.zip", &zip_bytes, &small));
    assert!(matches!(err, SceneError::TooLarge { .. }));
    let err = expect_err(archive::read_bytes("big.zip", &zip_bytes, &small));
    assert_names(&err, &["big.zip", "100"]);
}

// ---------------------------------------------------------------------------------------------
// Native archives
// ---------------------------------------------------------------------------------------------

#[test]
fn zip_round_trip_is_pixel_exact() {
    let scene = tiny_scene();
    let bytes = archive::write_zip_bytes(&scene).unwrap();
    let back = archive::read_bytes("t.zip", &bytes, &Limits::default()).unwrap();
    assert_same_scene(&scene, &back);
    assert_eq!(back.name(), "tiny");
    // Deterministic: the same scene always gives the same bytes.
    assert_eq!(bytes, archive::write_zip_bytes(&scene).unwrap());

    let dir = temp_dir();
    let path = dir.path().join("scene.zip");
    scene.save(&path).unwrap();
    assert_same_scene(&scene, &Scene::load(&path).unwrap());
    // Overwriting goes through a temporary file too and leaves nothing else behind.
    archive::write(&scene, &path).unwrap();
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn tar_gz_round_trip_is_pixel_exact() {
    let scene = tiny_scene();
    let dir = temp_dir();
    for name in ["scene.tar.gz", "scene.tgz"] {
        let path = dir.path().join(name);
        archive::write(&scene, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(
            SceneFormat::sniff(&bytes),
            Some(SceneFormat::TarGz),
            "{name}"
        );
        assert_same_scene(&scene, &Scene::load(&path).unwrap());
    }
    let bytes = archive::write_tar_gz_bytes(&scene).unwrap();
    assert_eq!(bytes, archive::write_tar_gz_bytes(&scene).unwrap());
}

#[test]
fn written_manifest_has_the_documented_shape() {
    let entries = entries_of(&tiny_scene());
    assert_eq!(entries[0].0, "scene.json");
    let manifest: Value = serde_json::from_slice(&entries[0].1).unwrap();
    assert_eq!(manifest["format"], "hausr-scene");
    assert_eq!(manifest["version"], 1);
    assert_eq!(manifest["grid_size"], 0.5);
    assert_eq!(manifest["view"], json!({"width": W, "height": H}));
    assert_eq!(
        manifest["actions"],
        json!(["move_forward", "move_backward", "turn_left", "turn_right"])
    );
    assert_eq!(manifest["states"][0]["view"], "views/00000.png");
    assert_eq!(manifest["states"][0]["heading"], 0);
    assert_eq!(manifest["states"][0]["next"][1], Value::Null);
    let names: Vec<&str> = entries.iter().map(|(n, _)| n.as_str()).collect();
    let mut sorted = names.clone();
    sorted.sort();
    assert_eq!(names, sorted, "entries are written in a fixed order");
}

/// The entries of hausr's own zip for `scene`, in archive order.
fn entries_of(scene: &Scene) -> Vec<(String, Vec<u8>)> {
    let bytes = archive::write_zip_bytes(scene).unwrap();
    let mut zip = zip::ZipArchive::new(Cursor::new(bytes)).unwrap();
    (0..zip.len())
        .map(|i| {
            let mut file = zip.by_index(i).unwrap();
            let mut data = Vec::new();
            file.read_to_end(&mut data).unwrap();
            (file.name().to_string(), data)
        })
        .collect()
}

fn manifest_of(entries: &[(String, Vec<u8>)]) -> Value {
    serde_json::from_slice(&entries[0].1).unwrap()
}

fn with_manifest(entries: &[(String, Vec<u8>)], manifest: &Value) -> Vec<(String, Vec<u8>)> {
    let mut out = entries.to_vec();
    out[0].1 = serde_json::to_vec(manifest).unwrap();
    out
}

fn zip_of(entries: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut zip = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for (name, data) in entries {
        if name.ends_with('/') {
            zip.add_directory(name.trim_end_matches('/'), options)
                .unwrap();
        } else {
            zip.start_file(name.as_str(), options).unwrap();
            zip.write_all(data).unwrap();
        }
    }
    zip.finish().unwrap().into_inner()
}

fn tar_gz_of(entries: &[(String, Vec<u8>)]) -> Vec<u8> {
    let gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    let mut tar = tar::Builder::new(gz);
    for (name, data) in entries {
        let mut header = tar::Header::new_gnu();
        header.set_size(data.len() as u64);
        header.set_mode(0o644);
        header.set_entry_type(tar::EntryType::Regular);
        // Write the name bytes raw so that hostile names reach the reader unaltered.
        let raw = name.as_bytes();
        header.as_old_mut().name[..raw.len()].copy_from_slice(raw);
        header.set_cksum();
        tar.append(&header, data.as_slice()).unwrap();
    }
    tar.into_inner().unwrap().finish().unwrap()
}

fn read_zip(entries: &[(String, Vec<u8>)]) -> Result<Scene, SceneError> {
    archive::read_bytes("upload.zip", &zip_of(entries), &Limits::default())
}

fn read_tgz(entries: &[(String, Vec<u8>)]) -> Result<Scene, SceneError> {
    archive::read_bytes("upload.tar.gz", &tar_gz_of(entries), &Limits::default())
}

/// Applies `edit` to the manifest of the tiny scene and reads the result as zip and tar.gz,
/// expecting both to fail naming `parts`.
fn manifest_error(edit: impl Fn(&mut Value), parts: &[&str]) {
    let entries = entries_of(&tiny_scene());
    let mut manifest = manifest_of(&entries);
    edit(&mut manifest);
    let entries = with_manifest(&entries, &manifest);
    assert_names(
        &expect_err(read_zip(&entries)),
        &[&["upload.zip"], parts].concat(),
    );
    assert_names(
        &expect_err(read_tgz(&entries)),
        &[&["upload.tar.gz"], parts].concat(),
    );
}

#[test]
fn hand_made_archives_in_any_entry_order_and_folder_read() {
    let scene = tiny_scene();
    let mut entries = entries_of(&scene);
    entries.reverse();
    assert_same_scene(&scene, &read_zip(&entries).unwrap());
    assert_same_scene(&scene, &read_tgz(&entries).unwrap());
    // Zipping a folder gives one top-level directory, with its directory entry.
    let mut nested: Vec<(String, Vec<u8>)> = vec![("myscene/".into(), vec![])];
    nested.extend(
        entries
            .iter()
            .map(|(n, d)| (format!("myscene/{n}"), d.clone())),
    );
    assert_same_scene(&scene, &read_zip(&nested).unwrap());
    // `./` prefixes as `tar -C dir .` writes them.
    let dotted: Vec<_> = entries
        .iter()
        .map(|(n, d)| (format!("./{n}"), d.clone()))
        .collect();
    assert_same_scene(&scene, &read_tgz(&dotted).unwrap());
}

#[test]
fn actions_in_another_order_are_mapped() {
    let scene = tiny_scene();
    let entries = entries_of(&scene);
    let mut manifest = manifest_of(&entries);
    manifest["actions"] = json!(["turn_right", "turn_left", "move_backward", "move_forward"]);
    for state in manifest["states"].as_array_mut().unwrap() {
        let n = state["next"].as_array().unwrap().clone();
        state["next"] = json!([n[3], n[2], n[1], n[0]]);
    }
    let back = read_zip(&with_manifest(&entries, &manifest)).unwrap();
    assert_same_scene(&scene, &back);
}

#[test]
fn jpeg_views_are_accepted() {
    let scene = tiny_scene();
    let entries = entries_of(&scene);
    let mut manifest = manifest_of(&entries);
    let mut jpeg_entries = vec![entries[0].clone()];
    for (state, view) in scene.views().enumerate() {
        let mut jpeg = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95)
            .encode_image(view)
            .unwrap();
        let name = format!("views/{state}.jpg");
        manifest["states"][state]["view"] = json!(name);
        jpeg_entries.push((name, jpeg));
    }
    let back = read_zip(&with_manifest(&jpeg_entries, &manifest)).unwrap();
    assert_eq!(back.view_size(), (W, H));
    assert_eq!(back.poses(), scene.poses());
    // Lossy, but each view still carries its own state's colour.
    for state in 0..scene.len() {
        let got = back.view(state).get_pixel(4, 3)[0] as i32;
        let want = scene.view(state).get_pixel(4, 3)[0] as i32;
        assert!((got - want).abs() < 20, "state {state}: {got} vs {want}");
    }
}

#[test]
fn path_traversal_and_absolute_paths_are_refused() {
    let entries = entries_of(&tiny_scene());
    for bad in ["../x", "views/../../x", "/etc/passwd", "views\\00000.png"] {
        let mut hostile = entries.clone();
        hostile.push((bad.to_string(), b"gotcha".to_vec()));
        let err = expect_err(read_zip(&hostile));
        assert!(
            matches!(err, SceneError::UnsafeArchive { .. }),
            "{bad}: {err}"
        );
        // Names are quoted as Rust strings so control characters cannot reach a terminal.
        assert_names(&err, &["upload.zip", &format!("{bad:?}")]);
        let err = expect_err(read_tgz(&hostile));
        assert!(
            matches!(err, SceneError::UnsafeArchive { .. }),
            "{bad}: {err}"
        );
        assert_names(&err, &["upload.tar.gz"]);
    }
    // A manifest pointing outside the archive is refused too.
    manifest_error(
        |m| m["states"][2]["view"] = json!("../../etc/passwd"),
        &["scene.json: states[2].view", "(state 2)"],
    );
    manifest_error(
        |m| m["states"][2]["view"] = json!("/views/00002.png"),
        &["scene.json: states[2].view"],
    );
}

#[test]
fn links_in_tar_are_refused() {
    let entries = entries_of(&tiny_scene());
    let gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    let mut tar = tar::Builder::new(gz);
    for (name, data) in &entries {
        let mut header = tar::Header::new_gnu();
        header.set_size(data.len() as u64);
        header.set_mode(0o644);
        tar.append_data(&mut header, name, data.as_slice()).unwrap();
    }
    let mut link = tar::Header::new_gnu();
    link.set_entry_type(tar::EntryType::Symlink);
    link.set_size(0);
    tar.append_link(&mut link, "views/evil.png", "/etc/passwd")
        .unwrap();
    let bytes = tar.into_inner().unwrap().finish().unwrap();
    let err = expect_err(archive::read_bytes("l.tgz", &bytes, &Limits::default()));
    assert_names(&err, &["l.tgz", "views/evil.png", "link"]);
}

#[test]
fn too_many_entries_are_refused() {
    let mut entries = entries_of(&tiny_scene());
    for i in 0..10 {
        entries.push((format!("extra/{i}.txt"), b"x".to_vec()));
    }
    let limits = Limits {
        max_entries: 20,
        ..Limits::default()
    };
    let err = expect_err(archive::read_bytes("many.zip", &zip_of(&entries), &limits));
    assert_names(&err, &["many.zip", "entries", "20"]);
    let err = expect_err(archive::read_bytes(
        "many.tgz",
        &tar_gz_of(&entries),
        &limits,
    ));
    assert_names(&err, &["many.tgz", "entries", "20"]);
    // The same archive is fine under the default limits.
    read_zip(&entries).unwrap();
}

#[test]
fn archive_bombs_are_refused() {
    let mut entries = entries_of(&tiny_scene());
    entries.push(("padding.bin".into(), vec![0u8; 8 << 20]));
    let bomb_zip = zip_of(&entries);
    let bomb_tgz = tar_gz_of(&entries);
    assert!(bomb_zip.len() < 200 << 10);

    // Ratio: 8 MiB of zeros deflate a thousandfold.
    let err = expect_err(archive::read_bytes(
        "bomb.zip",
        &bomb_zip,
        &Limits::default(),
    ));
    assert!(matches!(err, SceneError::UnsafeArchive { .. }), "{err}");
    assert_names(&err, &["bomb.zip", "padding.bin", "ratio"]);
    let err = expect_err(archive::read_bytes(
        "bomb.tgz",
        &bomb_tgz,
        &Limits::default(),
    ));
    assert!(matches!(err, SceneError::UnsafeArchive { .. }), "{err}");
    assert_names(&err, &["bomb.tgz", "ratio"]);

    // Total size, counted from the bytes decompressed.
    let small = Limits {
        max_total_uncompressed: 1 << 20,
        max_ratio: 1 << 20,
        ..Limits::default()
    };
    for (name, bytes) in [("bomb.zip", &bomb_zip), ("bomb.tgz", &bomb_tgz)] {
        let err = expect_err(archive::read_bytes(name, bytes, &small));
        assert!(matches!(err, SceneError::TooLarge { .. }), "{err}");
        assert_names(&err, &[name, "uncompressed", "1048576"]);
    }
}

#[test]
fn missing_manifest_is_named() {
    let entries = entries_of(&tiny_scene());
    let without: Vec<_> = entries[1..].to_vec();
    assert_names(
        &expect_err(read_zip(&without)),
        &["upload.zip", "scene.json", "missing"],
    );
    assert_names(
        &expect_err(read_tgz(&without)),
        &["upload.tar.gz", "scene.json", "missing"],
    );
}

#[test]
fn missing_view_is_named() {
    let entries = entries_of(&tiny_scene());
    let without: Vec<_> = entries
        .iter()
        .filter(|(n, _)| n != "views/00003.png")
        .cloned()
        .collect();
    let err = expect_err(read_zip(&without));
    assert_names(
        &err,
        &["upload.zip", "views/00003.png", "(state 3)", "missing"],
    );
    assert_names(
        &expect_err(read_tgz(&without)),
        &["views/00003.png", "(state 3)"],
    );
}

#[test]
fn undecodable_view_is_named() {
    let mut entries = entries_of(&tiny_scene());
    entries[4].1 = b"\x89PNG\r\n\x1a\nthis is no png".to_vec();
    assert_eq!(entries[4].0, "views/00003.png");
    assert_names(
        &expect_err(read_zip(&entries)),
        &["upload.zip", "views/00003.png", "(state 3)", "decode"],
    );
    entries[4].1 = b"plain text".to_vec();
    assert_names(
        &expect_err(read_tgz(&entries)),
        &["upload.tar.gz", "views/00003.png", "(state 3)"],
    );
}

#[test]
fn views_of_different_sizes_are_named() {
    let mut entries = entries_of(&tiny_scene());
    let mut png = Vec::new();
    view(5, W + 1)
        .write_to(&mut Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    entries[6].1 = png;
    assert_names(
        &expect_err(read_zip(&entries)),
        &["upload.zip", "views/00005.png", "(state 5)", "9x6"],
    );
}

#[test]
fn duplicate_states_are_named() {
    manifest_error(
        |m| {
            m["states"][5]["x"] = m["states"][1]["x"].clone();
            m["states"][5]["z"] = m["states"][1]["z"].clone();
            m["states"][5]["heading"] = m["states"][1]["heading"].clone();
        },
        &["scene.json: states[5]", "(state 5)", "duplicate of state 1"],
    );
}

#[test]
fn unknown_heading_is_named() {
    manifest_error(
        |m| m["states"][2]["heading"] = json!(45),
        &["scene.json: states[2].heading", "(state 2)", "45"],
    );
    manifest_error(
        |m| m["states"][2]["heading"] = json!(-90),
        &["scene.json: states[2].heading", "(state 2)"],
    );
}

#[test]
fn unknown_manifest_fields_are_named() {
    manifest_error(
        |m| m["colour"] = json!("red"),
        &["scene.json", "unknown field `colour`"],
    );
    manifest_error(
        |m| m["states"][4]["headin"] = json!(0),
        &[
            "scene.json: states[4]",
            "(state 4)",
            "unknown field `headin`",
        ],
    );
    manifest_error(
        |m| m["view"]["depth"] = json!(3),
        &["scene.json", "unknown field `depth`"],
    );
}

#[test]
fn out_of_range_next_is_named() {
    manifest_error(
        |m| m["states"][1]["next"][2] = json!(16),
        &["scene.json: states[1].next", "(state 1)", "turn_left", "16"],
    );
    manifest_error(
        |m| m["states"][1]["next"][0] = json!(-1),
        &["scene.json: states[1].next", "(state 1)"],
    );
    manifest_error(
        |m| m["states"][1]["next"] = json!([0, 1, 2]),
        &["scene.json: states[1].next", "(state 1)", "3 entries"],
    );
}

#[test]
fn other_manifest_mistakes_are_named() {
    manifest_error(
        |m| m["states"][3]["id"] = json!(4),
        &["scene.json: states[3].id", "(state 3)"],
    );
    manifest_error(
        |m| m["format"] = json!("zhu"),
        &["scene.json: format", "hausr-scene"],
    );
    manifest_error(
        |m| m["version"] = json!(4),
        &["scene.json: version", "version 4", "versions 1 to 3"],
    );
    manifest_error(
        |m| m["grid_size"] = json!(0.25),
        &["scene.json: grid_size", "0.25"],
    );
    manifest_error(
        |m| m["actions"][1] = json!("jump"),
        &["scene.json: actions", "jump"],
    );
    manifest_error(
        |m| m["states"] = json!([]),
        &["scene.json: states", "no states"],
    );
    manifest_error(
        |m| m["view"]["width"] = json!(10),
        &["views/00000.png", "(state 0)", "10x6"],
    );
    manifest_error(
        |m| {
            m.as_object_mut().unwrap().remove("states");
        },
        &["scene.json", "missing field `states`"],
    );
    let mut entries = entries_of(&tiny_scene());
    entries[0].1 = b"{\"format\": \"hausr-scene\", ".to_vec();
    assert_names(
        &expect_err(read_zip(&entries)),
        &["upload.zip", "scene.json", "JSON"],
    );
}

#[test]
fn duplicate_entry_names_are_refused() {
    let mut entries = entries_of(&tiny_scene());
    entries.push(("views/00002.png".into(), entries[1].1.clone()));
    let err = expect_err(read_tgz(&entries));
    assert_names(&err, &["upload.tar.gz", "views/00002.png", "duplicate"]);

    // The zip writer refuses duplicates, so make two names equal after writing.
    let mut entries = entries_of(&tiny_scene());
    entries.push(("views/0000X.png".into(), entries[1].1.clone()));
    let mut bytes = zip_of(&entries);
    let mut replaced = 0;
    for at in 0..bytes.len() - 15 {
        if &bytes[at..at + 15] == b"views/0000X.png" {
            bytes[at + 10] = b'2';
            replaced += 1;
        }
    }
    assert_eq!(replaced, 2, "local and central header");
    let err = expect_err(archive::read_bytes("dup.zip", &bytes, &Limits::default()));
    assert_names(&err, &["dup.zip", "views/00002.png", "duplicate"]);

    // Names that differ only by `./` are the same file.
    let mut entries = entries_of(&tiny_scene());
    entries.push(("./views/00002.png".into(), entries[1].1.clone()));
    let err = expect_err(read_zip(&entries));
    assert_names(&err, &["upload.zip", "views/00002.png", "duplicate"]);
}

#[test]
fn corrupt_archives_are_errors() {
    let bytes = archive::write_zip_bytes(&tiny_scene()).unwrap();
    for keep in [bytes.len() / 2, 30] {
        let err = expect_err(archive::read_bytes(
            "cut.zip",
            &bytes[..keep],
            &Limits::default(),
        ));
        assert_names(&err, &["cut.zip"]);
    }
    let bytes = archive::write_tar_gz_bytes(&tiny_scene()).unwrap();
    let err = expect_err(archive::read_bytes(
        "cut.tgz",
        &bytes[..bytes.len() / 2],
        &Limits::default(),
    ));
    assert_names(&err, &["cut.tgz"]);
}

// ---------------------------------------------------------------------------------------------
// Version 3: several views a state, with their fits.

fn fit(offset_m: f32) -> ViewFit {
    ViewFit {
        offset_m,
        heading_error_degrees: 2.5,
        sharpness: 0.25,
        frames: 1,
    }
}

/// The tiny scene with two more views of state 3 and one of state 7, every view fitted.
fn many_view_scene() -> Scene {
    let mut more = vec![Vec::new(); 16];
    more[3] = vec![view(100, W), view(101, W)];
    more[7] = vec![view(102, W)];
    let fits = (0..16)
        .map(|s| {
            (0..1 + more[s].len())
                .map(|k| fit(0.01 * k as f32))
                .collect()
        })
        .collect();
    tiny_scene()
        .with_more_views("tiny", more, Some(fits))
        .unwrap()
}

#[track_caller]
fn assert_same_views(a: &Scene, b: &Scene) {
    assert_same_scene(a, b);
    assert_eq!(a.total_views(), b.total_views());
    for state in 0..a.len() {
        let raw = |s: &Scene| -> Vec<Vec<u8>> {
            s.state_views(state).map(|v| v.as_raw().clone()).collect()
        };
        assert_eq!(raw(a), raw(b), "views of state {state}");
        assert_eq!(
            a.view_fits(state),
            b.view_fits(state),
            "fits of state {state}"
        );
    }
}

#[test]
fn version_3_keeps_every_view_and_fit_in_zip_and_tar_gz() {
    let scene = many_view_scene();
    assert_eq!(
        (
            scene.total_views(),
            scene.view_count(3),
            scene.view_count(0)
        ),
        (19, 3, 1)
    );
    // Views are numbered best first, then the others state by state.
    assert_eq!(
        [
            scene.view_index(3, 0),
            scene.view_index(3, 1),
            scene.view_index(3, 2),
            scene.view_index(7, 1)
        ],
        [3, 16, 17, 18]
    );
    let zip = archive::write_zip_bytes(&scene).unwrap();
    assert_same_views(
        &scene,
        &archive::read_bytes("t.zip", &zip, &Limits::default()).unwrap(),
    );
    let tgz = archive::write_tar_gz_bytes(&scene).unwrap();
    assert_same_views(
        &scene,
        &archive::read_bytes("t.tar.gz", &tgz, &Limits::default()).unwrap(),
    );

    let manifest = manifest_of(&entries_of(&scene));
    assert_eq!(manifest["version"], 3);
    assert_eq!(manifest["view_count"], 19);
    assert_eq!(manifest["states"][3]["view"], "views/00003.png");
    assert_eq!(
        manifest["states"][3]["more_views"][1]["view"],
        "views/00003_2.png"
    );
    assert_eq!(
        manifest["states"][3]["more_views"][1]["fit"]["offset_m"],
        0.02
    );
    assert!(manifest["states"][0].get("more_views").is_none());
    // A scene of one view a state and no fits is still written at the oldest version.
    assert_eq!(manifest_of(&entries_of(&tiny_scene()))["version"], 1);
    // HDF5 holds one view a state: the best.
    let dir = temp_dir();
    let path = dump_path(&dir, "many.h5");
    scene.save(&path).unwrap();
    let back = Scene::load(&path).unwrap();
    assert_same_scene(&scene, &back);
    assert_eq!(back.total_views(), 16);
}

/// Applies `edit` to the many-view scene's manifest; both archive kinds must fail naming `parts`.
fn many_view_error(edit: impl Fn(&mut Value), parts: &[&str]) {
    let entries = entries_of(&many_view_scene());
    let mut manifest = manifest_of(&entries);
    edit(&mut manifest);
    let entries = with_manifest(&entries, &manifest);
    for error in [
        expect_err(read_zip(&entries)),
        expect_err(read_tgz(&entries)),
    ] {
        assert_names(&error, parts);
    }
}

#[test]
fn version_3_fields_the_archive_contradicts_are_refused_by_name() {
    many_view_error(
        |m| m["view_count"] = json!(18),
        &["view_count", "18", "19 views"],
    );
    many_view_error(
        |m| m["version"] = json!(2),
        &["view_count", "needs version 3"],
    );
    many_view_error(
        |m| {
            m["version"] = json!(2);
            m.as_object_mut().unwrap().remove("view_count");
        },
        &["states[0].fit", "needs version 3"],
    );
    many_view_error(
        |m| m["states"][3]["more_views"][0]["fit"]["offset_m"] = json!(-0.1),
        &["states[3].more_views[0].fit", "offset_m -0.1"],
    );
    many_view_error(
        |m| m["states"][3]["more_views"][1]["fit"]["heading_error_degrees"] = json!(400),
        &["states[3].more_views[1].fit", "heading_error_degrees"],
    );
    many_view_error(
        |m| {
            m["states"][7]["more_views"][0]
                .as_object_mut()
                .unwrap()
                .remove("fit");
        },
        &["states[7].more_views[0].fit", "missing"],
    );
    many_view_error(
        |m| {
            m["states"][5].as_object_mut().unwrap().remove("fit");
        },
        &["states[5].fit", "missing", "all or none"],
    );
    many_view_error(
        |m| m["states"][3]["more_views"][0]["view"] = json!("views/nowhere.png"),
        &[
            "views/nowhere.png",
            "states[3].more_views[0].view",
            "missing",
        ],
    );
    many_view_error(
        |m| m["states"][3]["more_views"][0]["angle"] = json!(3),
        &["states[3]", "angle"],
    );
}

#[test]
fn another_view_of_the_wrong_size_is_refused_by_state() {
    let mut more = vec![Vec::new(); 16];
    more[4] = vec![view(1, W + 1)];
    let error = expect_err(tiny_scene().with_more_views("odd", more, None));
    assert_names(
        &error,
        &["odd", "views", "state 4", &format!("{}x{H}", W + 1)],
    );
}
