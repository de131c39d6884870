//! Capture uploads over HTTP: `POST /scenes` with an archive holding a walk-through capture is
//! kept and answered `202` with a `capture` job; bad input is refused with a message naming
//! the problem, and nothing is stored (no scene row, no upload left in the data dir or the
//! object store).
//!
//! The successful build needs the capture builder (`scene::capture::build`), which is being
//! written: that test is ignored until it lands.

use crate::common;

use std::io::{Cursor, Write};
use std::time::Duration;

use hausr::scene::render::{Plan, RenderOptions, Renderer};
use hausr::scene::walk::{self, WalkFormats, WalkOptions};
use hausr::scene::HEADINGS;
use reqwest::StatusCode;
use serde_json::{json, Value};

use crate::common::http::{files_in, problem};
use crate::common::server::TestServer;

/// A zip of `files` (name, bytes), in order.
fn zip(files: &[(&str, Vec<u8>)]) -> Vec<u8> {
    let mut writer = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default();
    for (name, bytes) in files {
        writer.start_file(*name, options).unwrap();
        writer.write_all(bytes).unwrap();
    }
    writer.finish().unwrap().into_inner()
}

fn png(image: &image::RgbImage) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    image.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

const CAMERA_JSON: &str = r#"{"fl_x": 32, "fl_y": 32, "cx": 32, "cy": 24, "w": 64, "h": 48}"#;
const POSES_HEADER: &str = "image,x,y,yaw_degrees,height,pitch_degrees";

/// An odometry capture of the `tiny` layout: one 64×48 frame (fov 90°, so fl = w/2) per free
/// cell and heading from the renderer, at height 1.1 m looking 6° down. Poses follow REP 103:
/// x, y on the floor (the scene's x, z), yaw counter-clockwise from +x (90° − heading).
fn tiny_capture() -> Vec<(String, Vec<u8>)> {
    let plan = Plan::builtin("tiny").expect("the tiny layout");
    let options = RenderOptions {
        width: 64,
        height: 48,
        ..RenderOptions::default()
    };
    let renderer = Renderer::new(&plan, &options).unwrap();
    let mut poses = format!("{POSES_HEADER}\n");
    let mut files = Vec::new();
    for (column, row) in plan.free_cells() {
        let (x, y) = plan.position(column, row);
        for heading in HEADINGS {
            let name = format!("frames/{column}-{row}-{heading}.png");
            let yaw = 90.0 - f32::from(heading);
            poses.push_str(&format!("{name},{x},{y},{yaw},1.1,6\n"));
            files.push((name, png(&renderer.view(column, row, heading))));
        }
    }
    files.push(("poses.csv".into(), poses.into_bytes()));
    files.push(("camera.json".into(), CAMERA_JSON.as_bytes().to_vec()));
    files
}

fn zip_owned(files: &[(String, Vec<u8>)]) -> Vec<u8> {
    let borrowed: Vec<(&str, Vec<u8>)> =
        files.iter().map(|(n, b)| (n.as_str(), b.clone())).collect();
    zip(&borrowed)
}

/// A small odometry capture of two frames (enough to be detected and queued).
fn small_capture(poses: &str) -> Vec<u8> {
    let frame = png(&image::RgbImage::new(64, 48));
    zip(&[
        ("walk/poses.csv", poses.as_bytes().to_vec()),
        ("walk/camera.json", CAMERA_JSON.as_bytes().to_vec()),
        ("walk/a.png", frame.clone()),
        ("walk/b.png", frame),
    ])
}

fn two_poses() -> String {
    format!("{POSES_HEADER}\na.png,0,0,90,1.1,6\nb.png,0.5,0,90,1.1,6\n")
}

async fn upload(server: &TestServer, query: &str, body: Vec<u8>) -> reqwest::Response {
    server
        .post_bytes(&format!("/scenes{query}"), "application/zip", body)
        .await
}

/// Nothing of a refused or failed capture is kept: no scene, no upload.
async fn assert_nothing_stored(server: &TestServer) {
    let scenes: Value = server.get("/scenes").await.json().await.unwrap();
    assert_eq!(scenes["scenes"], Value::Array(vec![]), "{scenes}");
    let data = server.data_dir();
    assert_eq!(files_in(&data.join("captures")), Vec::<String>::new());
    assert_eq!(files_in(&data.join("scenes")), Vec::<String>::new());
}

/// Polls a job until it ends.
async fn ended(server: &TestServer, job: &str) -> Value {
    for _ in 0..600 {
        let job: Value = server
            .get(&format!("/jobs/{job}"))
            .await
            .json()
            .await
            .unwrap();
        if ["succeeded", "failed", "cancelled"].contains(&job["status"].as_str().unwrap()) {
            return job;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("job {job} did not end within a minute");
}

/// Bad input is refused with a message holding every one of `needles`, wherever it is found:
/// at the upload (a 4xx) or by the job (failed). Either way nothing is stored.
async fn assert_refused(server: &TestServer, query: &str, body: Vec<u8>, needles: &[&str]) {
    let response = upload(server, query, body).await;
    let message = if response.status() == StatusCode::ACCEPTED {
        let job: Value = response.json().await.unwrap();
        let job = ended(server, job["id"].as_str().unwrap()).await;
        assert_eq!(job["status"], "failed", "{job}");
        assert_eq!(job["output_scene"], Value::Null, "{job}");
        job["error"].as_str().unwrap().to_owned()
    } else {
        assert!(response.status().is_client_error(), "{}", response.status());
        let status = response.status();
        problem(response, status).await
    };
    for needle in needles {
        assert!(
            message.contains(needle),
            "{message:?} does not name {needle:?}"
        );
    }
    assert_nothing_stored(server).await;
}

async fn start_with_worker() -> TestServer {
    TestServer::launch(|config| config.workers = 1, None).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_capture_upload_is_accepted_as_a_capture_job() {
    let objects = tempfile::tempdir().unwrap();
    let url = format!("file://{}", objects.path().display());
    let server = TestServer::launch(|config| config.object_store = Some(url), None).await;
    let query = "?grid=0.5&meters_per_unit=1&camera_height=1.1&fov=90&connect=walked&name=walk";
    let response = upload(&server, query, small_capture(&two_poses())).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    let location = response.headers()["location"].to_str().unwrap().to_owned();
    let job: Value = response.json().await.unwrap();
    let id = job["id"].as_str().unwrap();
    assert_eq!(location, format!("/jobs/{id}"));
    assert_eq!(job["kind"], "capture");
    assert_eq!(job["status"], "queued");
    assert_eq!(job["output_scene"], Value::Null);
    assert_eq!(job["result"], Value::Null);
    assert_eq!(job["output_checkpoint"], Value::Null);
    let config = &job["config"];
    assert_eq!(config["grid"], 0.5);
    assert_eq!(config["meters_per_unit"], 1.0);
    assert_eq!(config["camera_height"], 1.1);
    assert_eq!(config["fov"], 90.0);
    assert_eq!(config["connect"], "walked");
    assert_eq!(config["name"], "walk");
    assert_eq!(config["width"], 400, "defaults fill the rest");

    // Kept in the data dir and in the object store, for any worker.
    assert_eq!(files_in(&server.data_dir().join("captures")), vec![id]);
    assert_eq!(files_in(&objects.path().join("captures")), vec![id]);
    let listed: Value = server.get("/jobs?kind=capture").await.json().await.unwrap();
    assert_eq!(listed["jobs"][0]["id"], id);
    // POST /jobs does not take the kind.
    let refused = server
        .post_json("/jobs", &serde_json::json!({ "kind": "capture" }))
        .await;
    assert!(problem(refused, StatusCode::UNPROCESSABLE_ENTITY)
        .await
        .contains("POST /scenes"));

    // Cancelling the queued job removes its upload everywhere.
    let cancelled = server
        .request(reqwest::Method::POST, &format!("/jobs/{id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(cancelled.status(), StatusCode::OK);
    assert_eq!(
        files_in(&server.data_dir().join("captures")),
        Vec::<String>::new()
    );
    assert_eq!(
        files_in(&objects.path().join("captures")),
        Vec::<String>::new()
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failed_build_stores_nothing_and_removes_its_upload() {
    let server = start_with_worker().await;
    // Two frames read well, but cover no cell in all four headings: only the build finds it.
    let response = upload(&server, "", small_capture(&two_poses())).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    let job: Value = response.json().await.unwrap();
    let job = ended(&server, job["id"].as_str().unwrap()).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert!(!job["error"].as_str().unwrap().is_empty(), "{job}");
    assert_eq!(job["output_scene"], Value::Null);
    assert_eq!(job["result"], Value::Null);
    assert_nothing_stored(&server).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_query_parameters_are_refused_by_name() {
    let server = TestServer::launch(|_| {}, None).await;
    let body = || small_capture(&two_poses());
    let detail = problem(
        upload(&server, "?colour=red", body()).await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    assert!(detail.contains("colour"), "{detail}");
    for (query, named) in [
        ("?grid=wide", "grid"),
        ("?grid=NaN", "grid"),
        ("?grid=-1", "grid"),
        ("?fov=181", "fov"),
        ("?connect=always", "connect"),
        ("?width=0", "width"),
        ("?grid_origin=1", "grid_origin"),
    ] {
        let detail = problem(
            upload(&server, query, body()).await,
            StatusCode::BAD_REQUEST,
        )
        .await;
        assert!(detail.contains(named), "{query}: {detail}");
    }
    // A native scene takes no build options.
    let detail = problem(
        upload(&server, "?grid=0.5", common::tiny_zip().to_vec()).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("native scene"), "{detail}");
    assert_nothing_stored(&server).await;
    let jobs: Value = server.get("/jobs").await.json().await.unwrap();
    assert_eq!(jobs["jobs"], Value::Array(vec![]));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_archive_of_neither_kind_says_what_was_looked_for() {
    let server = TestServer::launch(|_| {}, None).await;
    let body = zip(&[("notes/readme.txt", b"hello".to_vec())]);
    let detail = problem(
        upload(&server, "", body).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    for needle in ["scene.json", "transforms.json", "poses.csv", "images.txt"] {
        assert!(detail.contains(needle), "{detail}");
    }
    assert_nothing_stored(&server).await;
    server.stop().await;
}

/// An odometry log of two frames with `header` (rows `a.png,0,0,90` and `b.png,0.5,0,90`
/// with a height where the header has one), with or without its `camera.json`.
fn odometry_upload(header: &str, camera: bool) -> Vec<u8> {
    let frame = png(&image::RgbImage::new(64, 48));
    let height = if header.contains("height") {
        ",1.1"
    } else {
        ""
    };
    let poses = format!("{header}\na.png,0,0,90{height}\nb.png,0.5,0,90{height}\n");
    let mut files = vec![
        ("walk/poses.csv", poses.into_bytes()),
        ("walk/a.png", frame.clone()),
        ("walk/b.png", frame),
    ];
    if camera {
        files.push(("walk/camera.json", CAMERA_JSON.as_bytes().to_vec()));
    }
    zip(&files)
}

/// The refusal of an upload that must not be queued: its status is `status` and its detail
/// names every one of `needles` and no command-line flag.
async fn refused_before_queuing(
    server: &TestServer,
    query: &str,
    body: Vec<u8>,
    status: StatusCode,
    needles: &[&str],
) {
    let detail = problem(upload(server, query, body).await, status).await;
    for needle in needles {
        assert!(
            detail.contains(needle),
            "{query}: {needle:?} not in {detail:?}"
        );
    }
    assert!(!detail.contains("--"), "{query}: a CLI flag in {detail:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn what_a_capture_lacks_is_refused_before_the_202_naming_the_query_parameter() {
    let server = TestServer::launch(|_| {}, None).await;
    let bare = "image,x,y,yaw_degrees";
    // Neither a height nor intrinsics: both parameters named at once.
    refused_before_queuing(
        &server,
        "",
        odometry_upload(bare, false),
        StatusCode::BAD_REQUEST,
        &[
            "camera_height",
            "capture_fov",
            "height column",
            "camera.json",
        ],
    )
    .await;
    refused_before_queuing(
        &server,
        "?camera_height=1.1",
        odometry_upload(bare, false),
        StatusCode::BAD_REQUEST,
        &["capture_fov"],
    )
    .await;
    refused_before_queuing(
        &server,
        "?capture_fov=90",
        odometry_upload(bare, true),
        StatusCode::BAD_REQUEST,
        &["camera_height"],
    )
    .await;
    // Given, but out of range or unknown: named as given.
    refused_before_queuing(
        &server,
        "?camera_height=1.1&capture_fov=5",
        odometry_upload(bare, false),
        StatusCode::BAD_REQUEST,
        &["'capture_fov'"],
    )
    .await;
    refused_before_queuing(
        &server,
        "?capture-fov=90",
        odometry_upload(bare, false),
        StatusCode::BAD_REQUEST,
        &["capture-fov"],
    )
    .await;
    // What the reader finds is found before the 202 too: a log of no rows, a missing image.
    refused_before_queuing(
        &server,
        "",
        small_capture(&format!("{POSES_HEADER}\n")),
        StatusCode::UNPROCESSABLE_ENTITY,
        &["poses.csv", "no rows"],
    )
    .await;
    let poses = format!("{}missing.png,1,0,90,1.1,6\n", two_poses());
    refused_before_queuing(
        &server,
        "",
        small_capture(&poses),
        StatusCode::UNPROCESSABLE_ENTITY,
        &["missing.png"],
    )
    .await;
    assert_nothing_stored(&server).await;
    let jobs: Value = server.get("/jobs").await.json().await.unwrap();
    assert_eq!(jobs["jobs"], Value::Array(vec![]), "{jobs}");
    // Given what it lacks, the same log is queued.
    let response = upload(
        &server,
        "?camera_height=1.1&capture_fov=90",
        odometry_upload(bare, false),
    )
    .await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_colmap_model_without_a_scale_is_refused() {
    let server = start_with_worker().await;
    let body = zip(&[
        (
            "sparse/0/cameras.txt",
            b"1 PINHOLE 64 48 32 32 32 24\n".to_vec(),
        ),
        ("sparse/0/images.txt", b"".to_vec()),
        ("sparse/0/points3D.txt", b"".to_vec()),
    ]);
    refused_before_queuing(
        &server,
        "",
        body,
        StatusCode::BAD_REQUEST,
        &["meters_per_unit", "camera_height"],
    )
    .await;
    assert_nothing_stored(&server).await;
    server.stop().await;
}

/// A walk of the tiny room as a COLMAP model, its points left out when `points` is false.
fn colmap_walk(points: bool) -> Vec<u8> {
    let options = WalkOptions {
        render: RenderOptions {
            width: 64,
            height: 48,
            seed: 3,
            fov_degrees: 90.0,
        },
        seed: 3,
        yaw_step_degrees: 30.0,
    };
    let formats = WalkFormats {
        nerfstudio: false,
        colmap: true,
        odometry: false,
        colmap_binary: false,
    };
    let (files, _) =
        walk::render("tiny", &Plan::builtin("tiny").unwrap(), &options, formats).unwrap();
    let files: Vec<(String, Vec<u8>)> = files
        .into_iter()
        .filter_map(|(name, bytes)| {
            let name = name.strip_prefix("colmap/")?.to_owned();
            let bytes = if name.ends_with("points3D.txt") && !points {
                b"# no points\n".to_vec()
            } else {
                bytes
            };
            Some((name, bytes))
        })
        .collect();
    zip_owned(&files)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_colmap_model_whose_points_show_no_floor_is_refused_before_the_202() {
    let server = TestServer::launch(|_| {}, None).await;
    // `camera_height` gives the scale only over a floor the points show; these show none.
    refused_before_queuing(
        &server,
        "?camera_height=1.1",
        colmap_walk(false),
        StatusCode::BAD_REQUEST,
        &["meters_per_unit", "no floor"],
    )
    .await;
    assert_nothing_stored(&server).await;
    let jobs: Value = server.get("/jobs").await.json().await.unwrap();
    assert_eq!(jobs["jobs"], Value::Array(vec![]), "{jobs}");
    // With its points, or with the scale given, the same walk is queued.
    for (query, points) in [("?camera_height=1.1", true), ("?meters_per_unit=1", false)] {
        let response = upload(&server, query, colmap_walk(points)).await;
        assert_eq!(
            response.status(),
            StatusCode::ACCEPTED,
            "{query}, points {points}"
        );
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn archive_tricks_are_refused() {
    let server = start_with_worker().await;
    let frame = png(&image::RgbImage::new(64, 48));
    let escaping = zip(&[
        ("poses.csv", two_poses().into_bytes()),
        ("a.png", frame.clone()),
        ("../b.png", frame.clone()),
    ]);
    let detail = problem(
        upload(&server, "", escaping).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(
        detail.contains("archive rejected") && detail.contains(".."),
        "{detail}"
    );

    // A tar.gz whose frame is a symlink out of the archive.
    let mut tar = tar::Builder::new(flate2::write::GzEncoder::new(
        Vec::new(),
        flate2::Compression::fast(),
    ));
    let poses = two_poses().into_bytes();
    let mut header = tar::Header::new_gnu();
    header.set_size(poses.len() as u64);
    header.set_mode(0o644);
    tar.append_data(&mut header, "poses.csv", poses.as_slice())
        .unwrap();
    let mut link = tar::Header::new_gnu();
    link.set_entry_type(tar::EntryType::Symlink);
    link.set_size(0);
    tar.append_link(&mut link, "a.png", "/etc/passwd").unwrap();
    let body = tar.into_inner().unwrap().finish().unwrap();
    let response = server.post_bytes("/scenes", "application/gzip", body).await;
    let detail = problem(response, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(detail.contains("archive rejected"), "{detail}");
    assert_nothing_stored(&server).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_capture_missing_an_image_is_refused_naming_it() {
    let server = start_with_worker().await;
    let poses = format!("{}missing.png,1,0,90,1.1,6\n", two_poses());
    assert_refused(&server, "", small_capture(&poses), &["missing.png"]).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_capture_with_a_nan_pose_is_refused_naming_it() {
    let server = start_with_worker().await;
    let poses = format!("{POSES_HEADER}\na.png,0,0,90,1.1,6\nb.png,NaN,0,90,1.1,6\n");
    assert_refused(&server, "", small_capture(&poses), &["b.png"]).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_odometry_capture_of_the_tiny_layout_becomes_a_scene() {
    let server = start_with_worker().await;
    let query = "?grid=0.5&camera_height=1.1&fov=90&width=64&height=48&name=tiny-walk";
    let response = upload(&server, query, zip_owned(&tiny_capture())).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    let job: Value = response.json().await.unwrap();
    let job = ended(&server, job["id"].as_str().unwrap()).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["progress"], 1.0);
    let report = &job["result"];
    assert_eq!(report["layout"], "odometry", "{report}");
    assert_eq!(report["frames_read"], 40, "{report}");
    let scene_id = job["output_scene"].as_str().expect("the built scene");

    let scene: Value = server
        .get(&format!("/scenes/{scene_id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(scene["name"], "tiny-walk");
    assert_eq!(scene["source_format"], "capture");
    assert_eq!(scene["states"], 40, "one state per cell and heading");
    assert_eq!(scene["view_width"], 64);
    assert_eq!(scene["grid_size"], 0.5);
    assert_eq!(scene["camera"]["fov_degrees"], 90.0);
    assert_eq!(&scene["capture"], report);
    let map = server.get(&format!("/scenes/{scene_id}/map.png")).await;
    assert_eq!(map.status(), StatusCode::OK);
    assert_eq!(map.headers()["content-type"], "image/png");
    let bytes = map.bytes().await.unwrap();
    image::load_from_memory(&bytes).expect("the map is a PNG");
    assert_eq!(
        files_in(&server.data_dir().join("captures")),
        Vec::<String>::new()
    );
    a_job_in_a_captured_room_gets_the_capture_preset(&server, scene_id).await;
    server.stop().await;
}

/// With no preset named, a job in a captured room on a CPU gets `capture` (the levers
/// measured there) and says so; one naming a preset gets it.
async fn a_job_in_a_captured_room_gets_the_capture_preset(server: &TestServer, scene: &str) {
    for (config, preset, preprocessing, imitation) in [
        (json!({"steps": 10}), "capture", 3, 1.0),
        (json!({"steps": 10, "preset": "cpu"}), "cpu", 2, 0.0),
    ] {
        let body = json!({"kind": "pretrain", "scene": scene, "goals": [3], "config": config});
        let response = server.post_json("/jobs", &body).await;
        assert_eq!(response.status(), StatusCode::ACCEPTED);
        let job: Value = response.json().await.unwrap();
        assert_eq!(job["preset"], preset, "{job}");
        assert_eq!(job["config"]["preprocessing"], preprocessing, "{job}");
        assert_eq!(job["config"]["imitation_weight"], imitation, "{job}");
        let ended = ended(server, job["id"].as_str().unwrap()).await;
        assert_eq!(ended["status"], "succeeded", "{ended}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_native_scene_is_stored_as_before_and_describes_its_grid_and_camera() {
    let server = TestServer::launch(|_| {}, None).await;
    let response = upload(&server, "", common::tiny_zip().to_vec()).await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let scene: Value = response.json().await.unwrap();
    let detail: Value = server
        .get(&format!("/scenes/{}", scene["id"].as_str().unwrap()))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(detail["grid_size"], 0.5);
    assert_eq!(detail["camera"]["fov_degrees"], 90.0, "{detail}");
    assert_eq!(detail["capture"], Value::Null);
    let missing = server
        .get(&format!("/scenes/{}/map.png", uuid::Uuid::new_v4()))
        .await;
    assert_eq!(missing.status(), StatusCode::NOT_FOUND);
    server.stop().await;
}
