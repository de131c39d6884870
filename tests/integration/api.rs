//! The service over real HTTP: each test starts the real server on port 0 with a fresh data
//! dir and talks to it with reqwest. Scenes are the `tiny` layout rendered at 64×48, saved as
//! a native zip with `Scene::save`.
//!
//! Jobs are only queued here (the servers run no workers unless a test says so); the job
//! system's execution paths are tested beside it in `src/jobs/tests.rs`.

use crate::common;

use std::collections::BTreeSet;
use std::io::{Cursor, Read, Write};
use std::path::Path;

use hausr::domain::Preset;
use hausr::server::{self, ServeConfig};
use reqwest::StatusCode;
use serde_json::{json, Value};

use crate::common::http::{files_in, problem};
use crate::common::server::TestServer;
use crate::common::{tiny_scene, tiny_zip};

fn png(image: &image::RgbImage) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    image.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

fn jpeg(image: &image::RgbImage) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode_image(image)
        .unwrap();
    out.into_inner()
}

/// A `multipart/form-data` body with one file part; returns (content type, body).
fn multipart(field: &str, filename: &str, content_type: &str, bytes: &[u8]) -> (String, Vec<u8>) {
    let boundary = "hausr-test-boundary-7d1f";
    let mut body = Vec::new();
    // A text field first: the server must skip it and take the file.
    write!(
        body,
        "--{boundary}\r\nContent-Disposition: form-data; name=\"note\"\r\n\r\nhello\r\n"
    )
    .unwrap();
    write!(
        body,
        "--{boundary}\r\nContent-Disposition: form-data; name=\"{field}\"; filename=\"{filename}\"\r\nContent-Type: {content_type}\r\n\r\n"
    )
    .unwrap();
    body.extend_from_slice(bytes);
    write!(body, "\r\n--{boundary}--\r\n").unwrap();
    (format!("multipart/form-data; boundary={boundary}"), body)
}

/// This file's servers: no workers (jobs are only queued), the library's runner.
trait ApiServer {
    async fn start() -> TestServer;
    async fn start_with(configure: impl FnOnce(&mut ServeConfig)) -> TestServer;
    /// Uploads the tiny scene; returns its JSON.
    async fn upload_tiny(&self) -> Value;
}

impl ApiServer for TestServer {
    async fn start() -> TestServer {
        TestServer::launch(|_| {}, None).await
    }

    async fn start_with(configure: impl FnOnce(&mut ServeConfig)) -> TestServer {
        TestServer::launch(configure, None).await
    }

    async fn upload_tiny(&self) -> Value {
        let response = self
            .post_bytes("/scenes", "application/zip", tiny_zip().to_vec())
            .await;
        assert_eq!(response.status(), StatusCode::CREATED);
        response.json().await.unwrap()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scenes_upload_list_describe_view_and_delete() {
    let server = TestServer::start().await;
    let scene = tiny_scene();

    let response = server
        .post_bytes("/scenes", "application/zip", tiny_zip().to_vec())
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let location = response.headers()["location"].to_str().unwrap().to_owned();
    let created: Value = response.json().await.unwrap();
    let id = created["id"].as_str().unwrap().to_owned();
    assert_eq!(location, format!("/scenes/{id}"));
    assert_eq!(created["name"], "tiny");
    assert_eq!(created["states"], 40);
    assert_eq!(
        (
            created["view_width"].as_u64(),
            created["view_height"].as_u64()
        ),
        (Some(64), Some(48))
    );
    assert_eq!(
        created["unreachable_pairs"],
        scene.distances().unreachable_pairs()
    );
    assert_eq!(created["source_format"], "zip");
    assert_eq!(
        files_in(&server.data_dir().join("scenes")),
        vec![format!("{id}.zip")]
    );

    // A tar.gz upload of the same scene is stored as a zip too.
    let tar_gz = hausr::scene::archive::write_tar_gz_bytes(&scene).unwrap();
    let response = server
        .post_bytes("/scenes", "application/gzip", tar_gz)
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let second: Value = response.json().await.unwrap();
    assert_eq!(second["source_format"], "tar.gz");
    let second_id = second["id"].as_str().unwrap();
    assert!(server
        .data_dir()
        .join("scenes")
        .join(format!("{second_id}.zip"))
        .is_file());

    let listed: Value = server.get("/scenes").await.json().await.unwrap();
    let ids: Vec<&str> = listed["scenes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, vec![id.as_str(), second_id]);
    scene_detail_is_the_record_and_more(&server, &id, &created).await;

    let response = server.get(&format!("/scenes/{id}/states/5/view")).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(response.headers()["content-type"], "image/png");
    let view = image::load_from_memory(&response.bytes().await.unwrap())
        .unwrap()
        .into_rgb8();
    assert_eq!(&view, scene.view(5));

    unknown_states_and_scenes_are_404s(&server, &id).await;

    assert_eq!(
        server.delete(&format!("/scenes/{id}")).await.status(),
        StatusCode::NO_CONTENT
    );
    problem(
        server.get(&format!("/scenes/{id}")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    problem(
        server.delete(&format!("/scenes/{id}")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    assert_eq!(
        files_in(&server.data_dir().join("scenes")),
        vec![format!("{second_id}.zip")]
    );
    server.stop().await;
}

/// `GET /scenes/{id}`: the listing's record `created` plus every state's pose, the grid, the
/// camera and (for a captured scene) the capture report.
async fn scene_detail_is_the_record_and_more(server: &TestServer, id: &str, created: &Value) {
    let mut described: Value = server
        .get(&format!("/scenes/{id}"))
        .await
        .json()
        .await
        .unwrap();
    let detail = described.as_object_mut().unwrap();
    let poses = detail.remove("poses").unwrap();
    assert_eq!(detail.remove("grid_size").unwrap(), 0.5);
    assert_eq!(detail.remove("camera").unwrap()["fov_degrees"], 90.0);
    assert_eq!(detail.remove("capture").unwrap(), Value::Null);
    // One view a state in a rendered scene.
    assert_eq!(detail.remove("total_views").unwrap(), created["states"]);
    let view_counts = detail.remove("view_counts").unwrap();
    assert!(view_counts.as_array().unwrap().iter().all(|n| n == 1));
    assert_eq!(
        poses.as_array().unwrap().len() as u64,
        created["states"].as_u64().unwrap()
    );
    assert!([0, 90, 180, 270].contains(&poses[5]["heading"].as_u64().unwrap()));
    assert_eq!(&described, created);
}

/// A state past the scene's last, a negative one, an id that is no uuid (or a path in
/// disguise: nothing outside the data dir is read) and an unknown scene: problems, 404.
async fn unknown_states_and_scenes_are_404s(server: &TestServer, id: &str) {
    let detail = problem(
        server.get(&format!("/scenes/{id}/states/40/view")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    assert!(detail.contains("40"), "{detail}");
    problem(
        server.get(&format!("/scenes/{id}/states/-1/view")).await,
        StatusCode::NOT_FOUND,
    )
    .await;
    let detail = problem(
        server.get("/scenes/not-a-uuid").await,
        StatusCode::NOT_FOUND,
    )
    .await;
    assert!(detail.contains("not-a-uuid"), "{detail}");
    problem(
        server.get("/scenes/..%2F..%2Fetc%2Fpasswd").await,
        StatusCode::NOT_FOUND,
    )
    .await;
    problem(
        server
            .get(&format!("/scenes/{}", uuid::Uuid::new_v4()))
            .await,
        StatusCode::NOT_FOUND,
    )
    .await;
}

/// A photo that two states match about as well names no goal: the 422 names both, and
/// nothing is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_goal_photo_two_states_match_alike_is_refused_naming_both() {
    let server = TestServer::start().await;
    let tiny = tiny_scene();
    // State 9 shows what state 4 shows.
    let mut views: Vec<image::RgbImage> = tiny.views().cloned().collect();
    views[9] = views[4].clone();
    let twin = hausr::scene::Scene::on_grid(
        "twin",
        "twin",
        tiny.poses().to_vec(),
        tiny.transitions().to_vec(),
        views,
        tiny.grid_size(),
    )
    .unwrap();
    let zip = crate::common::scene_zip(&twin);
    let response = server.post_bytes("/scenes", "application/zip", zip).await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let id = response.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let goals = format!("/scenes/{id}/goals");
    let detail = problem(
        server
            .post_bytes(&goals, "image/png", png(tiny.view(4)))
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(
        detail.contains("state 4") && detail.contains("state 9"),
        "{detail}"
    );
    let listed: Value = server.get(&goals).await.json().await.unwrap();
    assert_eq!(listed["goals"], json!([]));
    // Any other view still names its state.
    let response = server
        .post_bytes(&goals, "image/png", png(tiny.view(5)))
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    // The same photo with the views after its right turns tells the twins apart.
    let turn: Vec<Vec<u8>> = std::iter::successors(Some(4), |&s| {
        Some(tiny.step(s, hausr::scene::Action::TurnRight))
    })
    .take(4)
    .map(|s| png(tiny.view(s)))
    .collect();
    let (content_type, body) = multipart_turn(&turn);
    let named: Value = server
        .post_bytes(&goals, &content_type, body)
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        (named["state"].as_u64(), named["photos"].as_u64()),
        (Some(4), Some(4)),
        "{named}"
    );
    // Five photos are more than a turn; a broken second photo is named.
    let five = [&turn[..], &turn[..1]].concat();
    let (content_type, body) = multipart_turn(&five);
    let detail = problem(
        server.post_bytes(&goals, &content_type, body).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(
        detail.contains("5 images") && detail.contains("at most 4"),
        "{detail}"
    );
    let (content_type, body) = multipart_turn(&[turn[0].clone(), turn[1][..40].to_vec()]);
    let detail = problem(
        server.post_bytes(&goals, &content_type, body).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.starts_with("image 2 of 2"), "{detail}");
    server.stop().await;
}

/// A multipart body of PNG files, one part each, in order.
fn multipart_turn(files: &[Vec<u8>]) -> (String, Vec<u8>) {
    let boundary = "hausr-test-boundary-turn";
    let mut body = Vec::new();
    for (i, bytes) in files.iter().enumerate() {
        write!(
            body,
            "--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"turn-{i}.png\"\r\nContent-Type: image/png\r\n\r\n"
        )
        .unwrap();
        body.extend_from_slice(bytes);
        body.extend_from_slice(b"\r\n");
    }
    write!(body, "--{boundary}--\r\n").unwrap();
    (format!("multipart/form-data; boundary={boundary}"), body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn goals_by_state_by_raw_image_and_by_multipart() {
    let server = TestServer::start().await;
    let scene = tiny_scene();
    let id = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let goals = format!("/scenes/{id}/goals");

    let response = server.post_json(&goals, &json!({"state": 3})).await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let by_state: Value = response.json().await.unwrap();
    assert_eq!(
        (by_state["state"].as_u64(), by_state["source"].as_str()),
        (Some(3), Some("state"))
    );
    assert_eq!(by_state["pose"]["heading"], scene.pose(3).heading);
    // The same state again is the same goal.
    let response = server.post_json(&goals, &json!({"state": 3})).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(
        response.json::<Value>().await.unwrap()["id"],
        by_state["id"]
    );

    let response = server
        .post_bytes(&goals, "image/png", png(scene.view(7)))
        .await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let by_png: Value = response.json().await.unwrap();
    assert_eq!(by_png["state"], 7);
    assert_eq!(by_png["source"], "image");
    assert!(
        by_png["match_distance"].as_f64().unwrap() < 0.01,
        "{by_png}"
    );
    // The answer names the runner-up, a state that is not the match, farther away.
    assert_ne!(by_png["runner_up"]["state"], 7, "{by_png}");
    assert!(
        by_png["runner_up"]["distance"].as_f64().unwrap() > 2.0,
        "{by_png}"
    );
    let image_file = server
        .data_dir()
        .join("goals")
        .join(format!("{}.png", by_png["id"].as_str().unwrap()));
    assert!(image_file.is_file());

    let (content_type, body) = multipart("image", "goal.jpg", "image/jpeg", &jpeg(scene.view(22)));
    let response = server.post_bytes(&goals, &content_type, body).await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let by_multipart: Value = response.json().await.unwrap();
    assert_eq!(by_multipart["state"], 22, "{by_multipart}");
    let distance = by_multipart["match_distance"].as_f64().unwrap();
    assert!(
        distance > 0.0 && distance < 5.0,
        "a JPEG is close, not exact: {distance}"
    );

    bad_goals_are_refused(&server, &goals).await;

    let listed: Value = server.get(&goals).await.json().await.unwrap();
    let states: Vec<u64> = listed["goals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["state"].as_u64().unwrap())
        .collect();
    assert_eq!(states, vec![3, 7, 22]);
    // Refused images left no files behind.
    assert_eq!(files_in(&server.data_dir().join("goals")).len(), 2);
    server.stop().await;
}

/// Goals `POST {goals}` refuses: noise that looks like no view (refused, never guessed), a
/// state not in the scene, an unknown key, broken JSON, bytes that are no image, a truncated
/// PNG, and any goal of an unknown scene.
async fn bad_goals_are_refused(server: &TestServer, goals: &str) {
    let scene = tiny_scene();
    let mut seed = 12345u32;
    let noise = image::RgbImage::from_fn(64, 48, |_, _| {
        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let v = (seed >> 24) as u8;
        image::Rgb([v, v.wrapping_mul(7), v.wrapping_mul(13)])
    });
    let detail = problem(
        server.post_bytes(goals, "image/png", png(&noise)).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("matches no view"), "{detail}");

    let detail = problem(
        server.post_json(goals, &json!({"state": 40})).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("40"), "{detail}");
    let detail = problem(
        server.post_json(goals, &json!({"stat": 1})).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("stat"), "{detail}");
    problem(
        server
            .post_bytes(goals, "application/json", b"{\"state\":".to_vec())
            .await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    problem(
        server
            .post_bytes(goals, "image/png", b"not an image at all".to_vec())
            .await,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
    )
    .await;
    let mut truncated = png(scene.view(1));
    truncated.truncate(truncated.len() / 2);
    problem(
        server.post_bytes(goals, "image/png", truncated).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    let missing = format!("/scenes/{}/goals", uuid::Uuid::new_v4());
    problem(
        server.post_json(&missing, &json!({"state": 1})).await,
        StatusCode::NOT_FOUND,
    )
    .await;
}

/// A zip whose entries are the tiny scene's plus `extra` (name, bytes).
fn zip_with_extra(extra: &[(&str, &[u8])]) -> Vec<u8> {
    let mut source = zip::ZipArchive::new(Cursor::new(tiny_zip())).unwrap();
    let mut out = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default();
    for (name, bytes) in extra {
        out.start_file(*name, options).unwrap();
        out.write_all(bytes).unwrap();
    }
    for index in 0..source.len() {
        let mut entry = source.by_index(index).unwrap();
        let name = entry.name().to_owned();
        let mut bytes = Vec::new();
        entry.read_to_end(&mut bytes).unwrap();
        out.start_file(name, options).unwrap();
        out.write_all(&bytes).unwrap();
    }
    out.finish().unwrap().into_inner()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_uploads_are_refused_with_problems_and_nothing_is_stored() {
    let server = TestServer::start_with(|config| config.max_upload_bytes = 1 << 20).await;
    let zip = tiny_zip();
    assert!(zip.len() < 1 << 20, "the valid scene fits the limit");

    let detail = problem(
        server
            .post_bytes(
                "/scenes",
                "application/zip",
                b"hello, this is no scene".to_vec(),
            )
            .await,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
    )
    .await;
    assert!(detail.contains("not a scene file"), "{detail}");
    problem(
        server
            .post_bytes("/scenes", "application/zip", Vec::new())
            .await,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
    )
    .await;

    let truncated = zip[..zip.len() / 2].to_vec();
    let response = server
        .post_bytes("/scenes", "application/zip", truncated)
        .await;
    assert!(response.status().is_client_error(), "{}", response.status());
    problem(response, StatusCode::UNPROCESSABLE_ENTITY).await;

    let traversal = zip_with_extra(&[("../../evil.txt", b"escaped")]);
    let detail = problem(
        server
            .post_bytes("/scenes", "application/zip", traversal)
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains(".."), "{detail}");
    let absolute = zip_with_extra(&[("/tmp/hausr-evil.txt", b"escaped")]);
    problem(
        server
            .post_bytes("/scenes", "application/zip", absolute)
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;

    // A gzip stream that is not a tar of a scene.
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    gz.write_all(b"just some text, not a tar").unwrap();
    let response = server
        .post_bytes("/scenes", "application/gzip", gz.finish().unwrap())
        .await;
    assert!(response.status().is_client_error(), "{}", response.status());

    oversized_and_partless_uploads_are_refused(&server).await;

    let listed: Value = server.get("/scenes").await.json().await.unwrap();
    assert_eq!(listed["scenes"], json!([]));
    assert!(files_in(&server.data_dir().join("scenes")).is_empty());
    assert!(!server.data_dir().join("evil.txt").exists());
    assert!(!server
        .data_dir()
        .parent()
        .unwrap()
        .join("evil.txt")
        .exists());
    assert!(!Path::new("/tmp/hausr-evil.txt").exists());
    assert!(server.healthy().await, "the server is still up");

    // And a good upload still works, as multipart.
    let (content_type, body) = multipart("file", "tiny.zip", "application/zip", zip);
    let response = server.post_bytes("/scenes", &content_type, body).await;
    assert_eq!(response.status(), StatusCode::CREATED);
    server.stop().await;
}

/// Uploads over the server's limit (1 MiB here), raw and as multipart, and a multipart body
/// without a file part: refused.
async fn oversized_and_partless_uploads_are_refused(server: &TestServer) {
    let big = vec![b'P'; 2 << 20];
    problem(
        server
            .post_bytes("/scenes", "application/zip", big.clone())
            .await,
        StatusCode::PAYLOAD_TOO_LARGE,
    )
    .await;
    let (content_type, body) = multipart("file", "big.zip", "application/zip", &big);
    problem(
        server.post_bytes("/scenes", &content_type, body).await,
        StatusCode::PAYLOAD_TOO_LARGE,
    )
    .await;
    // A multipart body without a file part.
    let boundary = "b0undary";
    let body = format!("--{boundary}\r\nContent-Disposition: form-data; name=\"note\"\r\n\r\nhi\r\n--{boundary}--\r\n");
    let content_type = format!("multipart/form-data; boundary={boundary}");
    problem(
        server
            .post_bytes("/scenes", &content_type, body.into_bytes())
            .await,
        StatusCode::BAD_REQUEST,
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn job_submissions_are_validated_queued_listed_and_cancelled() {
    let server = TestServer::start().await;
    let scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let other_scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let goal = register_goal(&server, &scene, 3).await;
    let foreign_goal = register_goal(&server, &other_scene, 4).await;
    bad_submissions_are_refused_and_nothing_is_queued(&server, &scene, &foreign_goal["id"]).await;

    let response = server
        .post_json("/jobs", &json!({"kind": "pretrain", "scene": scene, "goals": [goal["id"], 5, 5], "config": {"steps": 10}}))
        .await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    let location = response.headers()["location"].to_str().unwrap().to_owned();
    let job: Value = response.json().await.unwrap();
    let job_id = job["id"].as_str().unwrap().to_owned();
    assert_eq!(location, format!("/jobs/{job_id}"));
    assert_eq!(job["status"], "queued");
    assert_eq!(job["goals"], json!([3, 5]));
    assert_eq!(job["config"]["steps"], 10);
    assert_eq!(
        job["config"]["agents"], 32,
        "defaults are resolved into the stored config"
    );
    // Without goals, a job takes the scene's registered ones.
    let second: Value = server
        .post_json(
            "/jobs",
            &json!({"kind": "train", "scene": scene, "config": {"steps": 10}}),
        )
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(second["goals"], json!([3]));

    queued_jobs_list_by_filter_and_wait(&server, &location, &other_scene, &job).await;

    let detail = problem(
        server.delete(&format!("/scenes/{scene}")).await,
        StatusCode::CONFLICT,
    )
    .await;
    assert!(detail.contains("job"), "{detail}");

    let response = server
        .request(reqwest::Method::POST, &format!("/jobs/{job_id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), StatusCode::OK);
    assert_eq!(
        response.json::<Value>().await.unwrap()["status"],
        "cancelled"
    );
    let again = server
        .request(reqwest::Method::POST, &format!("/jobs/{job_id}/cancel"))
        .send()
        .await
        .unwrap();
    problem(again, StatusCode::CONFLICT).await;
    let second_id = second["id"].as_str().unwrap();
    server
        .request(reqwest::Method::POST, &format!("/jobs/{second_id}/cancel"))
        .send()
        .await
        .unwrap();

    a_cancelled_job_has_no_series_and_its_stream_ends(&server, &job_id).await;

    assert_eq!(
        server.delete(&format!("/scenes/{scene}")).await.status(),
        StatusCode::NO_CONTENT
    );
    let kept: Value = server.get(&location).await.json().await.unwrap();
    assert_eq!(
        kept["scene"],
        Value::Null,
        "an ended job outlives its scene"
    );
    server.stop().await;
}

/// A job cancelled before it ran: no metric series; its event stream is its final status,
/// then the end of the stream. An unknown job has no stream.
async fn a_cancelled_job_has_no_series_and_its_stream_ends(server: &TestServer, job_id: &str) {
    let series: Value = server
        .get(&format!("/jobs/{job_id}/metrics"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(series["points"], json!([]));
    let events = server.get(&format!("/jobs/{job_id}/events")).await;
    assert_eq!(events.headers()["content-type"], "text/event-stream");
    let text = events.text().await.unwrap();
    assert!(text.starts_with("event: status\ndata: "), "{text}");
    assert!(text.contains("\"status\":\"cancelled\""), "{text}");
    problem(
        server
            .get(&format!("/jobs/{}/events", uuid::Uuid::new_v4()))
            .await,
        StatusCode::NOT_FOUND,
    )
    .await;
}

/// Job bodies `POST /jobs` refuses for `scene`, each with a word its problem names.
fn refused_submissions(scene: &str, foreign_goal: &Value) -> Vec<(Value, &'static str)> {
    vec![
        (json!({"kind": "dance", "scene": scene}), "dance"),
        (
            json!({"kind": "pretrain", "scene": scene, "config": {"stepz": 10}}),
            "stepz",
        ),
        (
            json!({"kind": "pretrain", "scene": scene, "config": {"agents": 0}}),
            "agents",
        ),
        (
            json!({"kind": "pretrain", "scene": scene, "config": {"steps": "many"}}),
            "invalid type",
        ),
        // 2^32 threads would reach libtorch as 0 and abort the server when the job started.
        (
            json!({"kind": "pretrain", "scene": scene, "config": {"threads": 4_294_967_296u64}}),
            "threads",
        ),
        (
            json!({"kind": "pretrain", "scene": scene, "goals": [999]}),
            "999",
        ),
        (
            json!({"kind": "pretrain", "scene": scene, "goals": [foreign_goal]}),
            "belongs to",
        ),
        (
            json!({"kind": "pretrain", "scene": scene, "goals": ["kitchen"]}),
            "kitchen",
        ),
        (
            json!({"kind": "finetune", "scene": scene}),
            "needs a checkpoint",
        ),
        (
            json!({"kind": "evaluate", "scene": scene, "checkpoint": uuid::Uuid::new_v4()}),
            "does not exist",
        ),
        (
            json!({"kind": "train", "scene": scene, "checkpoint": "latest"}),
            "latest",
        ),
        (
            json!({"kind": "pretrain", "scene": scene, "checkpoint": uuid::Uuid::new_v4()}),
            "takes no checkpoint",
        ),
        (
            json!({"kind": "pretrain", "scene": uuid::Uuid::new_v4()}),
            "does not exist",
        ),
        (json!({"kind": "pretrain"}), "scene is required"),
        (
            json!({"kind": "pretrain", "scene": scene, "priority": 9}),
            "priority",
        ),
        (json!({"scene": scene}), "kind"),
    ]
}

/// Registers state `state` of `scene` as a goal; the goal's JSON.
async fn register_goal(server: &TestServer, scene: &str, state: usize) -> Value {
    server
        .post_json(&format!("/scenes/{scene}/goals"), &json!({"state": state}))
        .await
        .json()
        .await
        .unwrap()
}

/// What `POST /jobs` refuses, each with a problem naming the fault: unknown kinds and keys,
/// bad values, goals of another scene, a missing or needless checkpoint, a missing scene, a
/// scene with no goals, a body that is not JSON; none of them is queued.
async fn bad_submissions_are_refused_and_nothing_is_queued(
    server: &TestServer,
    scene: &str,
    foreign_goal: &Value,
) {
    for (body, reason) in refused_submissions(scene, foreign_goal) {
        let response = server.post_json("/jobs", &body).await;
        assert_eq!(
            response.status(),
            StatusCode::UNPROCESSABLE_ENTITY,
            "{body}"
        );
        let detail = problem(response, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert!(detail.contains(reason), "{body}: {detail}");
    }
    // A scene without goals cannot train without naming some.
    let goalless = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let detail = problem(
        server
            .post_json(
                "/jobs",
                &json!({"kind": "train", "scene": goalless, "goals": []}),
            )
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("no goals"), "{detail}");
    problem(
        server
            .post_bytes("/jobs", "application/json", b"{\"kind\":".to_vec())
            .await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    problem(
        server
            .post_bytes("/jobs", "text/plain", b"pretrain".to_vec())
            .await,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
    )
    .await;
    let listed: Value = server.get("/jobs").await.json().await.unwrap();
    assert_eq!(listed["jobs"], json!([]), "nothing refused was queued");
}

/// The two queued jobs of [`job_submissions_are_validated_queued_listed_and_cancelled`] listed
/// by status, kind and scene, bad filters refused; `job` fetched at `location`, and held by
/// `?wait=` until the time is up.
async fn queued_jobs_list_by_filter_and_wait(
    server: &TestServer,
    location: &str,
    other_scene: &str,
    job: &Value,
) {
    let queued: Value = server
        .get("/jobs?status=queued")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(queued["jobs"].as_array().unwrap().len(), 2);
    let pretrains: Value = server
        .get("/jobs?kind=pretrain")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(pretrains["jobs"].as_array().unwrap().len(), 1);
    let by_scene: Value = server
        .get(&format!("/jobs?scene={other_scene}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(by_scene["jobs"], json!([]));
    problem(
        server.get("/jobs?status=sleeping").await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    problem(
        server.get("/jobs?limit=lots").await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    let fetched: Value = server.get(location).await.json().await.unwrap();
    assert_eq!(fetched["id"], job["id"]);
    // `?wait=` holds a job that never starts (no workers here) until the time is up, then
    // answers it as it is; more than 60 s, or not a number of seconds, is refused.
    let waited: Value = server
        .get(&format!("{location}?wait=1"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(waited["status"], "queued", "{waited}");
    for bad in ["61", "soon", "-1"] {
        let detail = problem(
            server.get(&format!("{location}?wait={bad}")).await,
            StatusCode::BAD_REQUEST,
        )
        .await;
        assert!(detail.contains("wait"), "wait={bad}: {detail}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn checkpoint_routes_answer_problems_for_unknown_checkpoints() {
    let server = TestServer::start().await;
    let listed: Value = server.get("/checkpoints").await.json().await.unwrap();
    assert_eq!(listed["checkpoints"], json!([]));
    problem(
        server.get("/checkpoints?kind=evaluate").await,
        StatusCode::BAD_REQUEST,
    )
    .await;
    let missing = uuid::Uuid::new_v4();
    for path in ["", "/weights", "/evaluation"] {
        problem(
            server.get(&format!("/checkpoints/{missing}{path}")).await,
            StatusCode::NOT_FOUND,
        )
        .await;
    }
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_token_guards_every_route_but_healthz_when_set() {
    let server =
        TestServer::start_with(|config| config.api_token = Some("s3cret-token".into())).await;
    let anonymous = reqwest::Client::new();
    let health = anonymous
        .get(format!("{}/healthz", server.url))
        .send()
        .await
        .unwrap();
    assert_eq!(health.status(), StatusCode::OK);
    for path in ["/scenes", "/jobs", "/checkpoints", "/metrics"] {
        let response = anonymous
            .get(format!("{}{path}", server.url))
            .send()
            .await
            .unwrap();
        assert!(response.headers()["www-authenticate"]
            .to_str()
            .unwrap()
            .starts_with("Bearer"));
        problem(response, StatusCode::UNAUTHORIZED).await;
        let wrong = anonymous
            .get(format!("{}{path}", server.url))
            .bearer_auth("s3cret-tokem")
            .send()
            .await
            .unwrap();
        problem(wrong, StatusCode::UNAUTHORIZED).await;
        assert_eq!(
            server.get(path).await.status(),
            StatusCode::OK,
            "{path} with the token"
        );
    }
    let upload = anonymous
        .post(format!("{}/scenes", server.url))
        .body(tiny_zip().to_vec())
        .send()
        .await
        .unwrap();
    problem(upload, StatusCode::UNAUTHORIZED).await;
    assert!(files_in(&server.data_dir().join("scenes")).is_empty());
    server.stop().await;

    let open = TestServer::start().await;
    assert_eq!(
        reqwest::get(format!("{}/scenes", open.url))
            .await
            .unwrap()
            .status(),
        StatusCode::OK
    );
    open.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_health_static_files_and_fallbacks() {
    let static_dir = tempfile::tempdir().unwrap();
    std::fs::write(static_dir.path().join("index.html"), "<p>hausr</p>").unwrap();
    let static_path = static_dir.path().to_path_buf();
    let server = TestServer::start_with(|config| config.static_dir = Some(static_path)).await;
    let scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    server
        .post_json(
            "/jobs",
            &json!({"kind": "pretrain", "scene": scene, "goals": [1]}),
        )
        .await;
    server.get(&format!("/scenes/{scene}")).await;

    let health: Value = server.get("/healthz").await.json().await.unwrap();
    assert_eq!(health["status"], "ok");
    let response = server.get("/metrics").await;
    assert!(response.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/plain"));
    let text = response.text().await.unwrap();
    // Every family the server writes is in openapi.yaml's list; the per-model ones appear only
    // with a model loaded, so the two the docs tell users to read are checked by name too.
    let spec: Value = serde_yaml::from_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml")).unwrap(),
    )
    .unwrap();
    let listed = spec["paths"]["/metrics"]["get"]["description"]
        .as_str()
        .unwrap();
    for family in text.lines().filter_map(|l| l.strip_prefix("# TYPE ")) {
        let name = family.split_whitespace().next().unwrap();
        assert!(
            listed.contains(&format!("`{name}`")) || listed.contains(&format!("`{name}{{")),
            "/metrics family {name} is not in openapi.yaml's list"
        );
    }
    for family in ["hausr_process", "hausr_act_model_info"] {
        assert!(listed.contains(&format!("`{family}{{")), "{family}");
    }
    for expected in [
        "hausr_http_requests_total{method=\"POST\",route=\"/scenes\",status=\"201\"} 1",
        "hausr_http_requests_total{method=\"GET\",route=\"/scenes/{id}\",status=\"200\"} 1",
        "hausr_http_request_duration_seconds_bucket{method=\"GET\",route=\"/healthz\",le=\"+Inf\"} 1",
        "hausr_job_queue_depth 1",
        "hausr_jobs{status=\"queued\"} 1",
        "hausr_jobs{status=\"running\"} 0",
    ] {
        assert!(text.contains(expected), "missing {expected} in\n{text}");
    }

    let page = server.get("/").await;
    assert_eq!(page.status(), StatusCode::OK);
    assert_eq!(page.text().await.unwrap(), "<p>hausr</p>");
    problem(server.get("/no/such/page").await, StatusCode::NOT_FOUND).await;
    problem(server.get("/../../etc/passwd").await, StatusCode::NOT_FOUND).await;
    let put = server
        .request(reqwest::Method::PUT, "/scenes")
        .send()
        .await
        .unwrap();
    problem(put, StatusCode::METHOD_NOT_ALLOWED).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fresh_data_dir_gets_the_demo_scene_once() {
    let data = tempfile::tempdir().unwrap();
    let config = ServeConfig {
        addr: "127.0.0.1:0".parse().unwrap(),
        data_dir: data.path().to_path_buf(),
        workers: 0,
        static_dir: None,
        demo_scene: true,
        ..ServeConfig::default()
    };
    let server = server::start(config.clone()).await.unwrap();
    let listed: Value = reqwest::get(format!("{}/scenes", server.url()))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let scenes = listed["scenes"].as_array().unwrap();
    assert_eq!(scenes.len(), 1);
    assert_eq!(scenes[0]["name"], hausr::scene::render::DEFAULT_LAYOUT);
    assert_eq!(scenes[0]["source_format"], "generated");
    // The data dir is one server's at a time.
    let err = server::start(config.clone())
        .await
        .err()
        .expect("a second server on the same data dir is refused");
    assert!(format!("{err:#}").contains("in use"), "{err:#}");
    server.shutdown().await.unwrap();

    let server = server::start(config).await.unwrap();
    let listed: Value = reqwest::get(format!("{}/scenes", server.url()))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        listed["scenes"].as_array().unwrap().len(),
        1,
        "no second demo scene"
    );
    server.shutdown().await.unwrap();
}

const METHODS: [&str; 5] = ["get", "post", "put", "patch", "delete"];

/// `/scenes/{id}/states/{state}/view` → a path that route matches.
fn sample_path(template: &str) -> String {
    let id = uuid::Uuid::new_v4().to_string();
    template
        .replace("{id}", &id)
        .replace("{state}", "0")
        .replace("{name}", "an-alias")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_documents_every_route_and_parses() {
    let text =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml")).unwrap();
    let spec: Value = serde_yaml::from_str(&text).expect("openapi.yaml parses");
    assert!(
        spec["openapi"].as_str().unwrap().starts_with("3.1"),
        "OpenAPI 3.1"
    );
    let documented: BTreeSet<String> = spec["paths"].as_object().unwrap().keys().cloned().collect();
    let served: BTreeSet<String> = hausr::api::route_paths()
        .iter()
        .map(|p| p.to_string())
        .collect();
    assert_eq!(
        served.difference(&documented).collect::<Vec<_>>(),
        Vec::<&String>::new(),
        "routes missing from openapi.yaml"
    );
    assert_eq!(
        documented.difference(&served).collect::<Vec<_>>(),
        Vec::<&String>::new(),
        "openapi.yaml documents paths the router does not serve"
    );

    documented_methods_are_served(&spec, &served).await;

    // Every $ref resolves.
    fn refs(value: &Value, out: &mut Vec<String>) {
        match value {
            Value::Object(map) => {
                for (key, inner) in map {
                    match (key.as_str(), inner) {
                        ("$ref", Value::String(target)) => out.push(target.clone()),
                        _ => refs(inner, out),
                    }
                }
            }
            Value::Array(items) => items.iter().for_each(|item| refs(item, out)),
            _ => {}
        }
    }
    let mut targets = Vec::new();
    refs(&spec, &mut targets);
    for target in targets {
        let pointer = target.strip_prefix('#').expect("local refs only");
        assert!(spec.pointer(pointer).is_some(), "unresolved $ref {target}");
    }

    config_keys_are_documented(&spec);
}

/// Which methods each `served` path answers (anything but 405 means the router takes it) is
/// what `spec` documents, each with its responses.
async fn documented_methods_are_served(spec: &Value, served: &BTreeSet<String>) {
    let server = TestServer::start().await;
    for path in served {
        let operations = &spec["paths"][path];
        for method in METHODS {
            let response = server
                .request(method.to_uppercase().parse().unwrap(), &sample_path(path))
                .send()
                .await
                .unwrap();
            let is_served = response.status() != StatusCode::METHOD_NOT_ALLOWED;
            let is_documented = operations.get(method).is_some();
            assert_eq!(
                is_served,
                is_documented,
                "{} {path}: served {is_served}, documented {is_documented}",
                method.to_uppercase()
            );
            if is_documented {
                let responses = operations[method]["responses"]
                    .as_object()
                    .expect("responses");
                assert!(
                    !responses.is_empty(),
                    "{method} {path} documents no responses"
                );
            }
        }
    }
    server.stop().await;
}

/// The config schema of `spec` lists exactly the keys a job config has, its network's too, and
/// docs/training.md's "Every config key" has a row for each.
fn config_keys_are_documented(spec: &Value) {
    let config = serde_json::to_value(hausr::domain::JobConfig::default()).unwrap();
    let keys: BTreeSet<&String> = config.as_object().unwrap().keys().collect();
    let schema = &spec["components"]["schemas"]["JobConfigOverrides"]["properties"];
    let documented_keys: BTreeSet<&String> = schema.as_object().unwrap().keys().collect();
    assert_eq!(
        keys, documented_keys,
        "JobConfigOverrides in openapi.yaml vs JobConfig"
    );
    let net: BTreeSet<&String> = config["net"].as_object().unwrap().keys().collect();
    let documented_net: BTreeSet<&String> = spec["components"]["schemas"]["NetConfig"]
        ["properties"]
        .as_object()
        .unwrap()
        .keys()
        .collect();
    assert_eq!(
        net, documented_net,
        "NetConfig in openapi.yaml vs NetConfig"
    );

    // docs/training.md's "Every config key" has a row for each.
    let training =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/training.md")).unwrap();
    let rows: Vec<String> = keys
        .iter()
        .map(|k| k.to_string())
        .chain(net.iter().map(|k| format!("net.{k}")))
        .collect();
    let undocumented: Vec<&String> = rows
        .iter()
        .filter(|k| !training.contains(&format!("| `{k}` |")))
        .collect();
    assert!(
        undocumented.is_empty(),
        "config keys missing from docs/training.md's table: {undocumented:?}"
    );
}

/// Network sizes and settings that train in seconds on two cores.
fn quick(overrides: Value) -> Value {
    let mut config = json!({
        "resolution": 36,
        "agents": 4,
        "epochs": 1,
        "device": "cpu",
        "threads": 2,
        "report_every": 320,
        "checkpoint_every": 640,
        "lambda_warmup_iterations": 40,
        "net": common::tiny_net_json()
    });
    for (key, value) in overrides.as_object().unwrap() {
        config[key] = value.clone();
    }
    config
}

impl TestServer {
    async fn submit(&self, body: Value) -> Value {
        let response = self.post_json("/jobs", &body).await;
        assert_eq!(response.status(), StatusCode::ACCEPTED, "{body}");
        response.json().await.unwrap()
    }

    async fn cancel(&self, job: &str) -> reqwest::Response {
        self.request(reqwest::Method::POST, &format!("/jobs/{job}/cancel"))
            .send()
            .await
            .unwrap()
    }

    /// Polls the job until `done` holds (at most two minutes).
    async fn wait_for_job(&self, job: &str, done: impl Fn(&Value) -> bool) -> Value {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
        loop {
            let current: Value = self
                .get(&format!("/jobs/{job}"))
                .await
                .json()
                .await
                .unwrap();
            if done(&current) {
                return current;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "job never got there: {current}"
            );
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
    }

    /// Waits for the job's end with `GET /jobs/{id}?wait=60`, as a client without a poll
    /// loop would (at most two minutes).
    async fn wait_until_ended(&self, job: &str) -> Value {
        for _ in 0..2 {
            let current: Value = self
                .get(&format!("/jobs/{job}?wait=60"))
                .await
                .json()
                .await
                .unwrap();
            if ended(&current) {
                return current;
            }
        }
        panic!("job {job} did not end within two minutes");
    }

    /// Reads the job's event stream to its end: (event name, data) pairs.
    async fn follow(&self, job: &str) -> Vec<(String, Value)> {
        let mut response = self.get(&format!("/jobs/{job}/events")).await;
        let mut text = String::new();
        let read = async {
            while let Some(chunk) = response.chunk().await.unwrap() {
                text.push_str(std::str::from_utf8(&chunk).unwrap());
            }
        };
        tokio::time::timeout(std::time::Duration::from_secs(120), read)
            .await
            .expect("the stream ends with the job");
        text.split("\n\n")
            .filter_map(|block| {
                let name = block.lines().find_map(|l| l.strip_prefix("event: "))?;
                let data = block.lines().find_map(|l| l.strip_prefix("data: "))?;
                Some((name.to_owned(), serde_json::from_str(data).unwrap()))
            })
            .collect()
    }
}

/// Every run under `logdir` as TensorBoard's reader sees it (`tests/scripts/read_tensorboard.py`
/// in the project's venv).
fn read_tensorboard(logdir: &Path) -> Value {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let output = std::process::Command::new(root.join(".venv/bin/python"))
        .arg(root.join("tests/scripts/read_tensorboard.py"))
        .arg(logdir)
        .output()
        .expect("the venv's python runs (make venv)");
    assert!(
        output.status.success(),
        "read_tensorboard.py: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    serde_json::from_slice(&output.stdout).unwrap()
}

fn ended(job: &Value) -> bool {
    matches!(
        job["status"].as_str(),
        Some("succeeded" | "failed" | "cancelled")
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pretrain_train_and_evaluate_run_end_to_end() {
    let server = TestServer::start_with(|config| config.workers = 1).await;
    let scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    for state in [3, 10] {
        server
            .post_json(&format!("/scenes/{scene}/goals"), &json!({"state": state}))
            .await;
    }

    let (pretrain_id, pretrained) = pretrain_streams_its_progress(&server, &scene).await;
    let pretrain_id = pretrain_id.as_str();

    // Scene, resolution and network sizes come from the checkpoint.
    let train = server
        .submit(json!({"kind": "train", "checkpoint": pretrained, "config": {"steps": 1280, "agents": 4, "epochs": 1, "device": "cpu",
                       "threads": 2, "report_every": 320, "checkpoint_every": 640}}))
        .await;
    assert_eq!(train["scene"], json!(scene));
    assert_eq!(train["goals"], json!([3, 10]));
    assert_eq!(train["config"]["resolution"], 36);
    let train_id = train["id"].as_str().unwrap();
    let trained_job = server.wait_until_ended(train_id).await;
    assert_eq!(trained_job["status"], "succeeded", "{trained_job}");
    assert_eq!(trained_job["progress"], 1.0);
    assert!(trained_job["metrics"].is_object());
    let series: Value = server
        .get(&format!("/jobs/{train_id}/metrics"))
        .await
        .json()
        .await
        .unwrap();
    let steps = common::series_steps(&series);
    assert!(steps.len() >= 3, "{steps:?}");
    metrics_csv_matches_the_series(&server, train_id, &series, steps.len()).await;
    let points = series["points"].as_array().unwrap();
    // The resolved config comes back in a form a job accepts, and resolves to itself.
    let response = server.get(&format!("/jobs/{train_id}/config")).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert!(response.headers()["content-disposition"]
        .to_str()
        .unwrap()
        .contains(".json"));
    let config: Value = response.json().await.unwrap();
    assert_eq!(config, train["config"]);
    let trained = trained_job["output_checkpoint"]
        .as_str()
        .unwrap()
        .to_owned();

    let detail = trained_checkpoint_knows_its_lineage(&server, &trained, &pretrained).await;
    problem(
        server
            .get(&format!("/checkpoints/{trained}/evaluation"))
            .await,
        StatusCode::NOT_FOUND,
    )
    .await;

    let evaluation = evaluate_job_reports_per_goal(&server, &trained).await;

    let jobs = JobIds {
        pretrain: pretrain_id,
        train: train_id,
        evaluate: evaluation["job"].as_str().unwrap(),
    };
    tensorboard_holds_the_jobs_series(&server, &jobs, points, &train, &detail, &evaluation).await;

    let listed: Value = server
        .get(&format!("/checkpoints?scene={scene}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(listed["checkpoints"].as_array().unwrap().len(), 2);
    let pretrains: Value = server
        .get("/checkpoints?kind=pretrain")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(pretrains["checkpoints"][0]["id"], json!(pretrained));
    // Last, as it queues another training job: the downloaded config, submitted as it is,
    // resolves to the same settings.
    let again = server
        .submit(json!({"kind": "train", "checkpoint": pretrained, "config": config}))
        .await;
    assert_eq!(again["config"], train["config"]);
    assert_eq!(again["preset"], train["preset"]);
    server.cancel(again["id"].as_str().unwrap()).await;
    server.stop().await;
}

/// A pretrain job on `scene`, followed on its event stream: progress events, then its final
/// status, succeeded; the job's id and its checkpoint.
async fn pretrain_streams_its_progress(server: &TestServer, scene: &str) -> (String, String) {
    let pretrain = server
        .submit(json!({"kind": "pretrain", "scene": scene, "config": quick(json!({"steps": 400, "batch_size": 32}))}))
        .await;
    let pretrain_id = pretrain["id"].as_str().unwrap().to_owned();
    let events = server.follow(&pretrain_id).await;
    let names: Vec<&str> = events.iter().map(|(name, _)| name.as_str()).collect();
    assert!(names.contains(&"progress"), "{names:?}");
    let (last_name, last) = events.last().unwrap();
    assert_eq!(last_name, "status");
    assert_eq!(last["job"]["status"], "succeeded", "{last}");
    let pretrained = last["job"]["output_checkpoint"]
        .as_str()
        .unwrap()
        .to_owned();
    (pretrain_id, pretrained)
}

/// An evaluate job on `trained` (goals 3 and 10): the checkpoint's evaluation, per goal for
/// the agent and the random walk, and the same as CSV.
async fn evaluate_job_reports_per_goal(server: &TestServer, trained: &str) -> Value {
    let evaluate = server
        .submit(json!({"kind": "evaluate", "checkpoint": trained, "config": {"episodes": 3, "max_steps": 40, "device": "cpu", "threads": 2}}))
        .await;
    let evaluated = server
        .wait_for_job(evaluate["id"].as_str().unwrap(), ended)
        .await;
    assert_eq!(evaluated["status"], "succeeded", "{evaluated}");
    let evaluation: Value = server
        .get(&format!("/checkpoints/{trained}/evaluation"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(evaluation["job"], evaluate["id"]);
    assert_eq!(evaluation["report"]["checkpoint"], json!(trained));
    let goals: Vec<u64> = evaluation["report"]["goals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["goal"].as_u64().unwrap())
        .collect();
    assert_eq!(goals, vec![3, 10]);
    assert_eq!(evaluation["report"]["random"].as_array().unwrap().len(), 2);
    evaluations_csv_matches_the_report(server, trained, &evaluation).await;
    evaluation
}

/// `GET /checkpoints/{trained}`: a finished hausr train checkpoint whose parent is
/// `pretrained` (which lists it as its child), and its weights as a safetensors download; the
/// checkpoint's detail.
async fn trained_checkpoint_knows_its_lineage(
    server: &TestServer,
    trained: &str,
    pretrained: &str,
) -> Value {
    let detail: Value = server
        .get(&format!("/checkpoints/{trained}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        (detail["kind"].as_str(), detail["method"].as_str()),
        (Some("train"), Some("hausr"))
    );
    assert_eq!(detail["finished"], true);
    assert_eq!(detail["parent"], json!(pretrained));
    assert_eq!(detail["ancestors"][0]["id"], json!(pretrained));
    assert_eq!(detail["meta"]["resolution"], 36);
    let parent: Value = server
        .get(&format!("/checkpoints/{pretrained}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(parent["children"][0]["id"], json!(trained));

    let weights = server.get(&format!("/checkpoints/{trained}/weights")).await;
    assert_eq!(weights.status(), StatusCode::OK);
    let bytes = weights.bytes().await.unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: Value =
        serde_json::from_slice(&bytes[8..8 + header_len]).expect("a safetensors header");
    assert!(header.as_object().unwrap().len() > 4, "tensors listed");
    detail
}

/// `GET /jobs/{id}/metrics.csv`: the series of `GET /jobs/{id}/metrics`, a row per point and
/// every metric a column.
async fn metrics_csv_matches_the_series(
    server: &TestServer,
    job: &str,
    series: &Value,
    len: usize,
) {
    let response = server.get(&format!("/jobs/{job}/metrics.csv")).await;
    assert_eq!(response.status(), StatusCode::OK);
    assert!(response.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/csv"));
    let csv_text = response.text().await.unwrap();
    let mut reader = csv::Reader::from_reader(csv_text.as_bytes());
    let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
    assert_eq!(
        header[..4],
        ["step", "total_steps", "frames_per_second", "recorded_at"]
    );
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), len, "{csv_text}");
    let points = series["points"].as_array().unwrap();
    for (row, point) in rows.iter().zip(points) {
        assert_eq!(row[0].parse::<u64>().unwrap(), point["step"]);
        for (name, value) in point["metrics"].as_object().unwrap() {
            let column = header.iter().position(|h| h == name).expect(name);
            match value.as_f64() {
                Some(v) => assert_eq!(row[column].parse::<f64>().unwrap(), v, "{name}"),
                None => assert_eq!(&row[column], "", "{name}"),
            }
        }
    }
}

/// `GET /checkpoints/{id}/evaluations.csv`: the per-goal table of the checkpoint's evaluation,
/// the agent's rows, then the random walk's.
async fn evaluations_csv_matches_the_report(
    server: &TestServer,
    trained: &str,
    evaluation: &Value,
) {
    let csv_text = server
        .get(&format!("/checkpoints/{trained}/evaluations.csv"))
        .await
        .text()
        .await
        .unwrap();
    let mut reader = csv::Reader::from_reader(csv_text.as_bytes());
    let header: Vec<String> = reader.headers().unwrap().iter().map(String::from).collect();
    let column = |name: &str| header.iter().position(|h| h == name).expect(name);
    let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 4, "{csv_text}");
    for (row, (policy, expected)) in rows.iter().zip(
        evaluation["report"]["goals"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| ("agent", g))
            .chain(
                evaluation["report"]["random"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|g| ("random", g)),
            ),
    ) {
        assert_eq!(&row[column("policy")], policy);
        assert_eq!(
            &row[column("evaluation_job")],
            evaluation["job"].as_str().unwrap()
        );
        assert_eq!(
            row[column("goal")].parse::<u64>().unwrap(),
            expected["goal"]
        );
        for name in ["success_rate", "spl", "mean_length"] {
            assert_eq!(
                row[column(name)].parse::<f64>().unwrap(),
                expected[name].as_f64().unwrap(),
                "{policy} {name}"
            );
        }
    }
}

/// The jobs of [`pretrain_train_and_evaluate_run_end_to_end`].
struct JobIds<'a> {
    pretrain: &'a str,
    train: &'a str,
    evaluate: &'a str,
}

/// TensorBoard: the train job's run, downloaded and read back by TensorBoard's own reader,
/// holds the series the API serves (`points`), its config, and the evaluation's per-goal
/// figures; the pretrain job's run sits beside it, and an evaluation has none.
async fn tensorboard_holds_the_jobs_series(
    server: &TestServer,
    jobs: &JobIds<'_>,
    points: &[Value],
    train: &Value,
    detail: &Value,
    evaluation: &Value,
) {
    let (pretrain_id, train_id) = (jobs.pretrain, jobs.train);
    let response = server.get(&format!("/jobs/{train_id}/tensorboard")).await;
    assert_eq!(response.status(), StatusCode::OK);
    let tar = response.bytes().await.unwrap();
    let logdir = tempfile::tempdir().unwrap();
    tar::Archive::new(Cursor::new(tar.to_vec()))
        .unpack(logdir.path())
        .unwrap();
    let runs = read_tensorboard(logdir.path());
    let runs = runs.as_object().unwrap();
    assert_eq!(runs.len(), 1, "{runs:?}");
    let (run_name, run) = runs.iter().next().unwrap();
    assert!(
        run_name.starts_with(&format!("{}/", tiny_scene().name()))
            && run_name.ends_with(&format!("-train-{train_id}")),
        "{run_name}"
    );
    for point in points {
        for (name, value) in point["metrics"].as_object().unwrap() {
            let Some(value) = value.as_f64() else {
                continue;
            };
            let curve = run["scalars"][format!("train/{name}")].as_array().unwrap();
            let at = curve
                .iter()
                .find(|p| p[0] == point["step"])
                .unwrap_or_else(|| panic!("train/{name} has no step {}", point["step"]));
            let read = at[1].as_f64().unwrap();
            assert!(
                (read - value).abs() <= 1e-6 * value.abs().max(1.0),
                "train/{name} at {}: {read} against {value}",
                point["step"]
            );
        }
    }
    let text = run["text"]["config"][0].as_str().unwrap();
    let logged: Value = serde_json::from_str(&text.lines().map(str::trim).collect::<String>())
        .unwrap_or_else(|e| panic!("{e}: {text}"));
    assert_eq!(logged, train["config"]);
    let checkpoint_steps = detail["steps"].as_u64().unwrap();
    for goal in evaluation["report"]["goals"].as_array().unwrap() {
        let tag = format!("evaluation/agent/goal_{}/spl", goal["goal"]);
        let curve = run["scalars"][&tag]
            .as_array()
            .unwrap_or_else(|| panic!("{tag}"));
        assert_eq!(curve[0][0], checkpoint_steps, "{tag}");
        let read = curve[0][1].as_f64().unwrap();
        assert!((read - goal["spl"].as_f64().unwrap()).abs() < 1e-6, "{tag}");
    }
    // The pretrain job's run sits beside it, in the scene's directory.
    let scene_dir = server
        .data_dir()
        .join("tensorboard")
        .join(tiny_scene().name());
    let mut beside: Vec<String> = std::fs::read_dir(&scene_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    beside.sort();
    assert!(
        beside[0].ends_with(&format!("-pretrain-{pretrain_id}")),
        "{beside:?}"
    );
    problem(
        server
            .get(&format!("/jobs/{}/tensorboard", jobs.evaluate))
            .await,
        StatusCode::NOT_FOUND,
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_stops_a_running_training_job_and_keeps_its_checkpoint() {
    let server = TestServer::start_with(|config| config.workers = 1).await;
    let scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let job = server
        .submit(json!({"kind": "baseline", "scene": scene, "goals": [3], "config": quick(json!({"steps": 100_000_000}))}))
        .await;
    let id = job["id"].as_str().unwrap();
    server
        .wait_for_job(id, |j| j["step"].as_u64() > Some(0))
        .await;

    let asked = std::time::Instant::now();
    let response = server.cancel(id).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    let cancelled = server.wait_for_job(id, ended).await;
    assert!(
        asked.elapsed() < std::time::Duration::from_secs(10),
        "stopped after {:?}",
        asked.elapsed()
    );
    assert_eq!(cancelled["status"], "cancelled", "{cancelled}");
    let checkpoint = cancelled["output_checkpoint"].as_str().unwrap();
    let detail: Value = server
        .get(&format!("/checkpoints/{checkpoint}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(detail["finished"], false);
    assert!(detail["steps"].as_u64().unwrap() > 0);
    assert_eq!(detail["method"], "baseline");
    problem(server.cancel(id).await, StatusCode::CONFLICT).await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_server_finishes_the_job_from_its_checkpoint() {
    let server = TestServer::start_with(|config| config.workers = 1).await;
    let scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let job = server
        .submit(json!({"kind": "train", "scene": scene, "goals": [3, 10], "config": quick(json!({"steps": 3200, "report_every": 160, "checkpoint_every": 320}))}))
        .await;
    let id = job["id"].as_str().unwrap().to_owned();
    let before = server
        .wait_for_job(&id, |j| j["checkpoint_step"].as_u64() > Some(0))
        .await;
    assert_eq!(before["status"], "running");

    let server = server.restart().await;
    let requeued: Value = server
        .get(&format!("/jobs/{id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_ne!(requeued["status"], "cancelled");
    let finished = server.wait_for_job(&id, ended).await;
    assert_eq!(finished["status"], "succeeded", "{finished}");
    assert_eq!(finished["attempts"], 2, "it ran again after the restart");
    let checkpoint = finished["output_checkpoint"].as_str().unwrap();
    let detail: Value = server
        .get(&format!("/checkpoints/{checkpoint}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(detail["finished"], true);
    assert!(detail["steps"].as_u64().unwrap() >= 3200);
    // The series is one run: wound back to the checkpoint at the restart, never repeating a step.
    let series: Value = server
        .get(&format!("/jobs/{id}/metrics"))
        .await
        .json()
        .await
        .unwrap();
    common::series_steps(&series);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn presets_resolve_by_device_and_name_and_the_reply_says_which() {
    // Jobs that name no preset, on a server with no workers (they stay queued).
    let server = TestServer::start().await;
    let scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let defaults = server
        .submit(json!({"kind": "pretrain", "scene": scene, "goals": [3]}))
        .await;
    let device_default = if tch::Cuda::is_available() {
        "paper"
    } else {
        "cpu"
    };
    assert_eq!(defaults["preset"], device_default, "{defaults}");
    assert_eq!(defaults["config"]["preset"], device_default);
    if device_default == "cpu" {
        assert_eq!(defaults["config"]["resolution"], 48);
        assert_eq!(defaults["config"]["threads"], 1);
        assert_eq!(
            defaults["config"]["steps"], 20_000,
            "the pretrain budget, not training's"
        );
        assert_eq!(defaults["config"]["net"]["feature_dim"], 128);
    }
    assert!(
        defaults["expected_seconds"].is_null(),
        "nothing measured here"
    );
    let echoed: Value = server
        .get(&format!("/jobs/{}", defaults["id"].as_str().unwrap()))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        (&echoed["preset"], &echoed["config"]),
        (&defaults["preset"], &defaults["config"])
    );
    let cuda = server
        .submit(
            json!({"kind": "train", "scene": scene, "goals": [3], "config": {"device": "cuda"}}),
        )
        .await;
    assert_eq!(
        cuda["preset"], "paper",
        "a job for a GPU gets the paper's settings"
    );
    assert_eq!(cuda["config"]["resolution"], 110);
    let named = server
        .submit(json!({"kind": "train", "scene": scene, "goals": [3], "config": {"preset": "quick", "steps": 999}}))
        .await;
    assert_eq!(named["preset"], "quick");
    assert_eq!(
        (
            named["config"]["steps"].as_u64(),
            named["config"]["resolution"].as_u64()
        ),
        (Some(999), Some(36))
    );
    for (config, expected) in [
        (
            json!({"preset": "gpu"}),
            "unknown preset 'gpu'; known presets: cpu, paper, quick, capture",
        ),
        (
            json!({"preset": 7}),
            "config key 'preset' must be a preset name",
        ),
    ] {
        let detail = problem(
            server
                .post_json(
                    "/jobs",
                    &json!({"kind": "train", "scene": scene, "goals": [3], "config": config}),
                )
                .await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
        assert!(detail.contains(expected), "{detail}");
    }
    server.stop().await;
}

/// `GET /presets`: the three presets, each job kind's config, and the device's default.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn presets_are_listed_with_each_kinds_config_and_the_default() {
    let server = TestServer::start().await;
    let device_default = if tch::Cuda::is_available() {
        "paper"
    } else {
        "cpu"
    };
    let listed: Value = server.get("/presets").await.json().await.unwrap();
    assert_eq!(listed["default"], device_default);
    let names: Vec<&str> = listed["presets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["cpu", "paper", "quick", "capture"]);
    assert_eq!(
        listed["presets"][0]["jobs"]["pretrain"]["config"]["steps"],
        20_000
    );
    assert_eq!(
        listed["presets"][0]["jobs"]["train"]["config"]["steps"],
        1_500_000
    );
    assert_eq!(
        listed["presets"][2]["jobs"]["train"]["config"]["steps"],
        150_000
    );
    server.stop().await;
}

/// The server's own default preset, over the device's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_servers_default_preset_comes_before_the_devices() {
    let server = TestServer::start_with(|config| config.preset = Some(Preset::Quick)).await;
    let scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let job = server
        .submit(json!({"kind": "train", "scene": scene, "goals": [3]}))
        .await;
    assert_eq!(job["preset"], "quick");
    server.stop().await;
}

/// A checkpoint's preset carries on; a preset that cannot build its networks is refused; a
/// finished job's time becomes the expected time of the next one like it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_checkpoints_preset_carries_on_and_a_finished_job_times_the_next() {
    let server = TestServer::start_with(|config| config.workers = 1).await;
    let scene = server.upload_tiny().await["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let pretrain = json!({"kind": "pretrain", "scene": scene, "goals": [3, 10],
                          "config": {"preset": "quick", "steps": 400, "batch_size": 32, "device": "cpu"}});
    let first = server.submit(pretrain.clone()).await;
    assert!(first["expected_seconds"].is_null());
    let first = server
        .wait_for_job(first["id"].as_str().unwrap(), ended)
        .await;
    assert_eq!(first["status"], "succeeded", "{first}");
    let checkpoint = first["output_checkpoint"].as_str().unwrap().to_owned();
    let record: Value = server
        .get(&format!("/checkpoints/{checkpoint}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(record["preset"], "quick");
    let second = server.submit(pretrain).await;
    let expected = second["expected_seconds"]
        .as_f64()
        .expect("measured by the first");
    assert!(expected > 0.0 && expected < 600.0, "{expected}");
    server
        .wait_for_job(second["id"].as_str().unwrap(), ended)
        .await;

    let detail = problem(
        server
            .post_json(
                "/jobs",
                &json!({"kind": "train", "checkpoint": checkpoint, "config": {"preset": "paper"}}),
            )
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(
        detail.contains(
            "preset 'paper' trains at resolution 110, but the checkpoint was trained at 36"
        ),
        "{detail}"
    );
    let train = server
        .submit(json!({"kind": "train", "checkpoint": checkpoint, "goals": [3, 10],
                       "config": {"steps": 640, "agents": 4, "epochs": 1, "report_every": 320, "checkpoint_every": 640}}))
        .await;
    assert_eq!(train["preset"], "quick", "the checkpoint's preset");
    assert_eq!(train["config"]["net"], first["config"]["net"]);
    let train = server
        .wait_for_job(train["id"].as_str().unwrap(), ended)
        .await;
    assert_eq!(train["status"], "succeeded", "{train}");
    server.stop().await;
}

/// A generated room (`--layout random --seed K`) at 64×48, as a native zip.
fn random_room_zip(seed: u64) -> Vec<u8> {
    let options = hausr::scene::render::RenderOptions {
        width: 64,
        height: 48,
        seed,
        ..Default::default()
    };
    let scene = hausr::scene::render::generate("random", &options).expect("a random room renders");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("room.zip");
    scene.save(&path).unwrap();
    std::fs::read(path).unwrap()
}

impl TestServer {
    async fn upload_zip(&self, zip: Vec<u8>) -> (String, u64) {
        let response = self.post_bytes("/scenes", "application/zip", zip).await;
        assert_eq!(response.status(), StatusCode::CREATED);
        let scene: Value = response.json().await.unwrap();
        (
            scene["id"].as_str().unwrap().to_owned(),
            scene["states"].as_u64().unwrap(),
        )
    }

    /// Runs a job to success; returns its row.
    async fn run_job(&self, body: Value) -> Value {
        let job = self.submit(body).await;
        let done = self.wait_for_job(job["id"].as_str().unwrap(), ended).await;
        assert_eq!(done["status"], "succeeded", "{done}");
        done
    }

    async fn checkpoint_rooms(&self, checkpoint: &str) -> Vec<String> {
        let detail: Value = self
            .get(&format!("/checkpoints/{checkpoint}"))
            .await
            .json()
            .await
            .unwrap();
        detail["scenes"]
            .as_array()
            .unwrap_or_else(|| panic!("the checkpoint lists its scenes: {detail}"))
            .iter()
            .map(|s| s["key"].as_str().unwrap().to_owned())
            .collect()
    }
}

/// The state representation pretrained over many rooms' views and moves (issue 30's first
/// lever), then the actor-critic trained in two of them, with frame augmentation on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pretrain_over_many_rooms_seeds_a_train_job_in_some_of_them() {
    let server = TestServer::start_with(|config| config.workers = 1).await;
    let mut rooms = Vec::new();
    for seed in [11, 12, 13] {
        let (scene, states) = server.upload_zip(random_room_zip(seed)).await;
        rooms.push((scene, states));
    }
    let entry = |(scene, states): &(String, u64)| json!({"scene": scene, "goals": [0, states / 2]});
    let all: Vec<Value> = rooms.iter().map(entry).collect();
    let pretrain = server
        .run_job(json!({"kind": "pretrain", "scenes": all, "config": quick(json!({"steps": 600, "batch_size": 32}))}))
        .await;
    let pretrained = pretrain["output_checkpoint"].as_str().unwrap().to_owned();
    let keys: Vec<String> = rooms.iter().map(|(scene, _)| scene.clone()).collect();
    assert_eq!(server.checkpoint_rooms(&pretrained).await, keys);
    let detail: Value = server
        .get(&format!("/checkpoints/{pretrained}"))
        .await
        .json()
        .await
        .unwrap();
    let states: u64 = rooms.iter().map(|(_, states)| states).sum();
    assert_eq!(detail["meta"]["scene_states"], json!(states), "{detail}");

    // Two of its three rooms, the last two, in another order than the pretrain's.
    let some = json!([entry(&rooms[2]), entry(&rooms[1])]);
    let config = json!({"steps": 320, "agents": 4, "epochs": 1, "device": "cpu", "threads": 2,
                        "report_every": 160, "augment_shift": 2, "augment_brightness": 0.1,
                        "augment_contrast": 0.1});
    let train = server
        .run_job(
            json!({"kind": "train", "checkpoint": pretrained, "scenes": some, "config": config}),
        )
        .await;
    let trained = train["output_checkpoint"].as_str().unwrap().to_owned();
    assert_eq!(
        server.checkpoint_rooms(&trained).await,
        [keys[2].clone(), keys[1].clone()]
    );
    let detail: Value = server
        .get(&format!("/checkpoints/{trained}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        detail["meta"]["config"]["augment_shift"],
        json!(2),
        "{detail}"
    );
    // The trained checkpoint serves both rooms it trained in.
    let evaluation = server
        .run_job(
            json!({"kind": "evaluate", "checkpoint": trained, "scenes": [entry(&rooms[1])],
                        "config": {"episodes": 2, "max_steps": 20, "device": "cpu", "threads": 2}}),
        )
        .await;
    assert_eq!(evaluation["status"], "succeeded");
    let report: Value = server
        .get(&format!("/checkpoints/{trained}/evaluation"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(report["report"]["room"], json!(keys[1]), "{report}");
    assert_eq!(report["report"]["room_known"], json!(true), "{report}");
    // An augmentation out of range is refused at submission, naming its key.
    let detail = problem(
        server
            .post_json(
                "/jobs",
                &json!({"kind": "train", "checkpoint": pretrained, "scenes": some,
                                        "config": {"augment_brightness": 0.9}}),
            )
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("augment_brightness"), "{detail}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn multi_room_jobs_train_evaluate_act_and_finetune_into_a_new_room() {
    use base64::Engine;
    let server = TestServer::start_with(|config| config.workers = 1).await;
    let (a, _) = server.upload_zip(tiny_zip().to_vec()).await;
    let (b, b_states) = server.upload_zip(random_room_zip(3)).await;
    let (c, _) = server.upload_zip(random_room_zip(5)).await;

    bad_room_lists_are_refused(&server, &a, &b, b_states).await;

    // Two rooms: pretrain, then train, side by side.
    let rooms = json!([{"scene": a, "goals": [3, 10]}, {"scene": b, "goals": [0, 5]}]);
    let pretrain = server
        .run_job(json!({"kind": "pretrain", "scenes": rooms, "config": quick(json!({"steps": 400, "batch_size": 32}))}))
        .await;
    assert_eq!(pretrain["scene"], json!(a));
    assert_eq!(pretrain["goals"], json!([3, 10]));
    assert_eq!(pretrain["scenes"][1]["scene"], json!(b));
    assert_eq!(pretrain["scenes"][1]["goals"], json!([0, 5]));
    assert_eq!(pretrain["scenes"][1]["name"], "random-3");
    let pretrained = pretrain["output_checkpoint"].as_str().unwrap().to_owned();
    // Two learners: each exchanges a gradient for every room's branch, even one its own
    // minibatch never went through.
    let fast = json!({"steps": 640, "agents": 8, "epochs": 1, "device": "cpu", "threads": 2,
                      "report_every": 320, "checkpoint_every": 640,
                      "adaptation_transitions": 200, "adaptation_updates": 10});
    let train = server
        .run_job(
            json!({"kind": "train", "checkpoint": pretrained, "scenes": rooms, "config": fast}),
        )
        .await;
    let trained = train["output_checkpoint"].as_str().unwrap().to_owned();
    assert_eq!(
        server.checkpoint_rooms(&trained).await,
        [a.clone(), b.clone()]
    );
    let listed: Value = server
        .get(&format!("/checkpoints?scene={b}&kind=train"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        listed["checkpoints"][0]["id"],
        json!(trained),
        "found by its second room"
    );

    rooms_evaluate_known_and_zero_shot(&server, &trained, &pretrained, [&a, &b, &c]).await;

    let raw = base64::engine::general_purpose::STANDARD.encode(vec![90u8; 4 * 36 * 36]);
    act_answers_in_every_room(&server, &trained, &raw, [&a, &b, &c]).await;

    // A finetune into a third room keeps the first two.
    let finetune = server
        .run_job(json!({"kind": "finetune", "checkpoint": trained, "scenes": [{"scene": c, "goals": [0, 7]}], "config": fast}))
        .await;
    let adapted = finetune["output_checkpoint"].as_str().unwrap().to_owned();
    assert_eq!(
        server.checkpoint_rooms(&adapted).await,
        [a.clone(), b.clone(), c.clone()]
    );

    // A train job takes rooms its pretrain checkpoint was made on, not one it never saw.
    let detail = problem(
        server
            .post_json("/jobs", &json!({"kind": "train", "checkpoint": pretrained, "scenes": [{"scene": c, "goals": [3]}]}))
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(
        detail.contains("the pretrain checkpoint was made on 2 rooms")
            && detail.contains(&format!("scene {c}")),
        "{detail}"
    );

    a_one_room_checkpoint_acts_in_no_other(&server, &a, &b, &raw).await;
    server.stop().await;
}

/// A checkpoint of room `a` alone has no branch for `b`: `/act` there is refused, listing the
/// one scene it knows.
async fn a_one_room_checkpoint_acts_in_no_other(server: &TestServer, a: &str, b: &str, raw: &str) {
    let pretrain_a = server
        .run_job(json!({"kind": "pretrain", "scenes": [{"scene": a, "goals": [3]}], "config": quick(json!({"steps": 200, "batch_size": 32}))}))
        .await;
    let single = server
        .run_job(json!({"kind": "train", "checkpoint": pretrain_a["output_checkpoint"], "scenes": [{"scene": a, "goals": [3]}],
                        "config": {"steps": 320, "agents": 4, "epochs": 1, "device": "cpu", "threads": 2, "report_every": 320}}))
        .await;
    let single = single["output_checkpoint"].as_str().unwrap().to_owned();
    assert_eq!(server.checkpoint_rooms(&single).await, [a.to_owned()]);
    let detail = problem(
        server
            .post_json(
                "/act",
                &json!({"checkpoint": single, "scene": b, "frames_raw": raw, "goal": {"state": 3}}),
            )
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(
        detail.contains("the scenes it knows") && detail.contains(a),
        "{detail}"
    );
}

/// Bad room lists, each refused naming its entry; nothing is queued.
async fn bad_room_lists_are_refused(server: &TestServer, a: &str, b: &str, b_states: u64) {
    let missing = "00000000-0000-4000-8000-000000000000";
    let bad: Vec<(Value, String)> = vec![
        (
            json!({"kind": "pretrain", "scenes": []}),
            "scenes is empty".into(),
        ),
        (
            json!({"kind": "pretrain", "scenes": [{"scene": a, "goals": [3]}, {"scene": a, "goals": [4]}]}),
            format!("scenes[1]: scene {a} is listed twice"),
        ),
        (
            json!({"kind": "train", "scenes": [{"scene": a, "goals": [3]}, {"scene": missing, "goals": [4]}]}),
            format!("scenes[1]: scene {missing} does not exist"),
        ),
        (
            json!({"kind": "train", "scenes": [{"scene": a, "goals": [3]}, {"scene": b, "goals": [b_states]}]}),
            format!("scenes[1]: goal state {b_states} is not in scene {b}"),
        ),
        (
            json!({"kind": "train", "scene": a, "scenes": [{"scene": b, "goals": [0]}]}),
            "not both".into(),
        ),
    ];
    for (body, expected) in &bad {
        let detail = problem(
            server.post_json("/jobs", body).await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
        assert!(detail.contains(expected.as_str()), "{body}: {detail}");
    }
    let queued: Value = server.get("/jobs").await.json().await.unwrap();
    assert_eq!(queued["jobs"].as_array().unwrap().len(), 0);
}

/// The house `trained` (rooms `a` and `b`) evaluated in each room it knows and zero-shot in
/// `c`; every evaluation stays readable, one per room, newest first (the web page's table).
async fn rooms_evaluate_known_and_zero_shot(
    server: &TestServer,
    trained: &str,
    pretrained: &str,
    [a, b, c]: [&String; 3],
) {
    let missing = "00000000-0000-4000-8000-000000000000";
    for (scene, goals, known) in [
        (a, json!([3]), true),
        (b, json!([5]), true),
        (c, json!([0, 7]), false),
    ] {
        server
            .run_job(json!({"kind": "evaluate", "checkpoint": trained, "scenes": [{"scene": scene, "goals": goals}],
                            "config": {"episodes": 2, "max_steps": 20, "device": "cpu", "threads": 2}}))
            .await;
        let evaluation: Value = server
            .get(&format!("/checkpoints/{trained}/evaluation"))
            .await
            .json()
            .await
            .unwrap();
        let report = &evaluation["report"];
        assert_eq!(report["room"], json!(scene), "{report}");
        assert_eq!(report["room_known"], json!(known), "{report}");
        let evaluated: Vec<&Value> = report["goals"]
            .as_array()
            .unwrap()
            .iter()
            .map(|g| &g["goal"])
            .collect();
        assert_eq!(json!(evaluated), goals);
    }
    // Every evaluation stays readable, one per room, newest first: the web page's table.
    let all: Value = server
        .get(&format!("/checkpoints/{trained}/evaluations"))
        .await
        .json()
        .await
        .unwrap();
    let rooms_evaluated: Vec<(&Value, &Value)> = all["evaluations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (&e["report"]["room"], &e["report"]["room_known"]))
        .collect();
    assert_eq!(
        rooms_evaluated,
        [
            (&json!(c), &json!(false)),
            (&json!(b), &json!(true)),
            (&json!(a), &json!(true))
        ],
        "{all}"
    );
    let none: Value = server
        .get(&format!("/checkpoints/{pretrained}/evaluations"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(none, json!({"evaluations": []}));
    assert_eq!(
        server
            .get(&format!("/checkpoints/{missing}/evaluations"))
            .await
            .status(),
        StatusCode::NOT_FOUND
    );
}

/// `/act` with the house `trained` in each room, through its branch, and zero-shot in `c`; a
/// scene alone finds the newest checkpoint trained there, its second room included.
async fn act_answers_in_every_room(
    server: &TestServer,
    trained: &str,
    raw: &str,
    [a, b, c]: [&String; 3],
) {
    for (scene, known) in [(a, true), (b, true), (c, false)] {
        let response = server
            .post_json("/act", &json!({"checkpoint": trained, "scene": scene, "frames_raw": raw, "goal": {"state": 3}}))
            .await;
        assert_eq!(response.status(), StatusCode::OK);
        let answer: Value = response.json().await.unwrap();
        assert_eq!(answer["scene"], json!(scene));
        assert_eq!(answer["scene_known"], json!(known), "{answer}");
        let total: f64 = answer["probabilities"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_f64().unwrap())
            .sum();
        assert!((total - 1.0).abs() < 1e-3, "{answer}");
    }
    // A scene alone finds the newest checkpoint trained there, its second room included.
    let by_scene: Value = server
        .post_json(
            "/act",
            &json!({"scene": b, "frames_raw": raw, "goal": {"state": 5}}),
        )
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(by_scene["checkpoint"], json!(trained), "{by_scene}");
}
