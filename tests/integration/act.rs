//! `POST /act` and the robot over real HTTP: each test starts the real server on port 0 with a
//! fresh data dir. Checkpoints come from real `train` jobs whose runner writes a freshly
//! initialised small model (`FreshModelRunner`), so a test has a servable checkpoint in
//! milliseconds; the policy layer is scaled up so greedy actions are decisive, not float noise.

use std::sync::Arc;

use crate::common;
use base64::engine::general_purpose::STANDARD as BASE64;
use base64::Engine;

use crate::common::http::problem;
use crate::common::provision::Provisioned;
use crate::common::server::TestServer;
use crate::common::tiny_scene;
use hausr::domain::DeviceChoice;
use hausr::domain::JobConfig;
use hausr::env::{decode, preprocess_view};
use hausr::infer::{InferenceSettings, PrecisionChoice};
use hausr::jobs::FreshModelRunner;
use hausr::nets::frames_from_u8;
use hausr::nets::{frames_to_float, HausrModel};
use hausr::robot::{self, GoalAs, RobotConfig};
use hausr::scene::{Action, Scene};
use hausr::server::ServeConfig;
use hausr::train::checkpoint::Checkpoint;
use reqwest::StatusCode;
use serde_json::{json, Value};
use tch::{Device, Kind, Tensor};

mod planner;

const RESOLUTION: u32 = 40;
const GOAL: usize = 0;

/// A small network, so every forward in these tests is cheap.
fn job_config() -> Value {
    json!({
        "steps": 1,
        "resolution": RESOLUTION,
        "seed": 7,
        "net": common::tiny_net_json(),
    })
}

/// This file's servers: one worker that writes sharpened fresh checkpoints at once, and /act
/// in f32 on one CPU thread.
trait ActServer {
    async fn start() -> TestServer;
    async fn start_with(configure: impl FnOnce(&mut ServeConfig)) -> TestServer;
    async fn provision(&self) -> Provisioned;
    async fn act(&self, body: &Value) -> reqwest::Response;
    async fn act_ok(&self, body: &Value) -> Value;
    fn checkpoint_dir(&self, id: &str) -> std::path::PathBuf;
}

impl ActServer for TestServer {
    async fn start() -> TestServer {
        <TestServer as ActServer>::start_with(|_| {}).await
    }

    async fn start_with(configure: impl FnOnce(&mut ServeConfig)) -> TestServer {
        let runner = Arc::new(FreshModelRunner { policy_scale: 50.0 });
        TestServer::launch(
            |config| {
                config.workers = 1;
                config.act = InferenceSettings {
                    device: DeviceChoice::Cpu,
                    threads: Some(1),
                    // These tests hold served answers to the in-process f32 policy within
                    // 1e-5; `auto` would serve bf16 on a CPU with native bfloat16.
                    precision: PrecisionChoice::F32,
                    ..InferenceSettings::default()
                };
                configure(config);
            },
            Some(runner),
        )
        .await
    }

    async fn provision(&self) -> Provisioned {
        self.provision_checkpoint(GOAL, job_config()).await
    }

    async fn act(&self, body: &Value) -> reqwest::Response {
        self.post_json("/act", body).await
    }

    async fn act_ok(&self, body: &Value) -> Value {
        let response = self.act(body).await;
        let status = response.status();
        let answer: Value = response.json().await.unwrap();
        assert_eq!(status, StatusCode::OK, "{answer}");
        answer
    }

    fn checkpoint_dir(&self, id: &str) -> std::path::PathBuf {
        self.data_dir().join("checkpoints").join(id)
    }
}

fn png(image: &image::RgbImage) -> String {
    BASE64.encode(robot::encode_png(image).unwrap())
}

fn jpeg(image: &image::RgbImage) -> String {
    let mut out = std::io::Cursor::new(Vec::new());
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode_image(image)
        .unwrap();
    BASE64.encode(out.into_inner())
}

/// Four states of the tiny scene, oldest first, and their frames as training preprocesses them.
const STACK_STATES: [usize; 4] = [5, 6, 7, 11];

fn raw_frames(scene: &Scene) -> Vec<u8> {
    STACK_STATES
        .iter()
        .flat_map(|&s| preprocess_view(scene.view(s), RESOLUTION))
        .collect()
}

fn probabilities(answer: &Value) -> Vec<f32> {
    answer["probabilities"]
        .as_array()
        .expect("probabilities")
        .iter()
        .map(|p| p.as_f64().unwrap() as f32)
        .collect()
}

fn load_model(dir: &std::path::Path) -> HausrModel {
    let checkpoint = Checkpoint::open(dir).unwrap();
    let mut model = HausrModel::new(
        &checkpoint.meta.net,
        checkpoint.meta.resolution,
        Device::Cpu,
    );
    model.load(&checkpoint.weights_path()).unwrap();
    model
}

/// π and V of the checkpoint for `frames` (4×R×R) and the goal state's view, computed in this
/// process straight from the networks, as evaluation computes them.
fn in_process_policy(
    model: &HausrModel,
    frames: &[u8],
    goal_view: &image::RgbImage,
) -> (Vec<f32>, f32) {
    let r = model.resolution;
    tch::no_grad(|| {
        let states = frames_from_u8(frames, 1, r, Device::Cpu);
        let goal_frame = preprocess_view(goal_view, r as u32);
        let goal = frames_to_float(&Tensor::from_slice(&goal_frame).view([1, 1, r, r]))
            .expand([-1, 4, -1, -1], false);
        let out = model
            .ac
            .heads(&model.ac.embed(&states), &model.ac.embed(&goal));
        let probabilities =
            Vec::<f32>::try_from(out.logits.softmax(-1, Kind::Float).view([-1])).unwrap();
        (probabilities, out.value.double_value(&[0]) as f32)
    })
}

fn assert_close(a: &[f32], b: &[f32], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}");
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() <= 1e-5, "{what}: {a:?} vs {b:?}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn png_raw_and_in_process_policies_agree() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let raw = raw_frames(&scene);
    let pngs: Vec<String> = STACK_STATES.iter().map(|&s| png(scene.view(s))).collect();

    let by_png = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frames": pngs, "goal": {"goal_id": p.goal}}))
        .await;
    let by_raw = server
        .act_ok(
            &json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(&raw), "goal": p.goal}),
        )
        .await;
    let png_p = probabilities(&by_png);
    let raw_p = probabilities(&by_raw);
    // Views sent before come from the frame cache: same answer.
    let again = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frames": pngs, "goal": {"goal_id": p.goal}}))
        .await;
    assert_eq!(probabilities(&again), png_p);
    assert_eq!(png_p.len(), 4);
    assert!(
        (png_p.iter().sum::<f32>() - 1.0).abs() < 1e-5,
        "π sums to 1: {png_p:?}"
    );
    assert_eq!(
        png_p, raw_p,
        "PNG frames and the same frames raw give the same π"
    );
    assert_eq!(by_png["checkpoint"], json!(p.checkpoint));
    let best = (0..4).fold(0, |b, i| if png_p[i] > png_p[b] { i } else { b });
    assert_eq!(
        by_png["action"],
        json!(Action::ALL[best].name()),
        "greedy action is the argmax"
    );
    assert_eq!(by_png["value"], by_raw["value"]);

    // The served policy is the checkpoint's policy.
    let (expected, value) = in_process_policy(
        &load_model(&server.checkpoint_dir(&p.checkpoint)),
        &raw,
        scene.view(GOAL),
    );
    assert_close(&raw_p, &expected, "served π vs in-process π");
    assert!((by_raw["value"].as_f64().unwrap() as f32 - value).abs() <= 1e-5);

    // Every way of naming the goal (and the model) gives the same answer; the raw block may
    // come as `frames` too.
    let goal_image = png(scene.view(GOAL));
    for body in [
        json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(&raw), "goal": {"state": GOAL}}),
        json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(&raw), "goal": goal_image}),
        json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(&raw), "goal": {"image": format!("data:image/png;base64,{goal_image}")}}),
        json!({"checkpoint": p.checkpoint, "frames": BASE64.encode(&raw), "goal": p.goal}),
        json!({"scene": p.scene, "frames_raw": BASE64.encode(&raw), "goal": p.goal}),
    ] {
        let answer = server.act_ok(&body).await;
        assert_close(
            &probabilities(&answer),
            &raw_p,
            &format!("{}", body["goal"]),
        );
        assert_eq!(answer["checkpoint"], json!(p.checkpoint));
    }

    // JPEG frames of any size go through the same preprocessing: valid π, same shape.
    let jpegs: Vec<String> = STACK_STATES.iter().map(|&s| jpeg(scene.view(s))).collect();
    let by_jpeg = server
        .act_ok(
            &json!({"checkpoint": p.checkpoint, "frames": jpegs, "goal": p.goal, "sample": true}),
        )
        .await;
    let jpeg_p = probabilities(&by_jpeg);
    assert!((jpeg_p.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    assert!(Action::from_name(by_jpeg["action"].as_str().unwrap()).is_some());

    let metrics = server.metrics().await;
    assert!(
        metrics.contains(&format!(
            "hausr_act_queue_depth{{checkpoint=\"{}\"}} 0",
            p.checkpoint
        )),
        "{metrics}"
    );
    assert!(
        metrics.contains("hausr_act_goal_embeddings_total"),
        "{metrics}"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_early_fusion_checkpoint_is_served_as_its_networks_compute_it() {
    // Early fusion has no goal embedding of its own: what the goal cache keeps is the goal's
    // frames, four times R² wide instead of feature_dim. Served π is still the networks' π,
    // from a goal id (the goal's view, embedded in the batch), and again from the cache.
    let server = TestServer::start().await;
    let mut config = job_config();
    config["net"]["fusion"] = json!("early");
    let p = server.provision_checkpoint(GOAL, config).await;
    let scene = tiny_scene();
    let raw = raw_frames(&scene);
    let body =
        json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(&raw), "goal": p.goal});
    let first = probabilities(&server.act_ok(&body).await);
    let cached = probabilities(&server.act_ok(&body).await);
    assert_eq!(first, cached, "the cached goal is the embedded one");
    let model = load_model(&server.checkpoint_dir(&p.checkpoint));
    assert_eq!(model.ac.embedding_width(), 4 * i64::from(RESOLUTION).pow(2));
    let (expected, _) = in_process_policy(&model, &raw, scene.view(GOAL));
    assert_close(&first, &expected, "served π vs in-process π");
    let elsewhere = in_process_policy(&model, &raw, scene.view(GOAL + 7)).0;
    assert!(
        expected
            .iter()
            .zip(&elsewhere)
            .any(|(a, b)| (a - b).abs() > 1e-3),
        "another goal, another π: {expected:?} {elsewhere:?}"
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_act_requests_are_problems_that_name_the_fault() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let raw = BASE64.encode(raw_frames(&scene));
    let png0 = png(scene.view(0));
    let missing = uuid::Uuid::new_v4().to_string();

    // Another scene, with no checkpoint; and a pretrain checkpoint of the first scene.
    let other = server.provision_checkpoint(3, job_config()).await;
    let pretrain_checkpoint = pretrain_checkpoint(&server, &p.scene).await;
    let empty_scene = upload_scene(&server, &scene).await;

    let ck = p.checkpoint.as_str();
    let fixtures = BadActFixtures {
        ck: p.checkpoint.as_str(),
        raw: &raw,
        png0: &png0,
        goal: &p.goal,
        missing: &missing,
        empty_scene: &empty_scene["id"],
        pretrain_checkpoint: &pretrain_checkpoint,
        other_goal: &other.goal,
    };
    let cases = bad_act_bodies(&fixtures);
    for (body, needle) in cases {
        let detail = problem(server.act(&body).await, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert!(
            detail.contains(needle),
            "{body}: detail {detail:?} does not mention {needle:?}"
        );
    }
    let malformed = server
        .http
        .post(format!("{}/act", server.url))
        .header("content-type", "application/json")
        .body("{\"checkpoint\": ")
        .send()
        .await
        .unwrap();
    problem(malformed, StatusCode::BAD_REQUEST).await;
    let not_json = server
        .http
        .post(format!("{}/act", server.url))
        .header("content-type", "text/plain")
        .body("hello")
        .send()
        .await
        .unwrap();
    problem(not_json, StatusCode::UNSUPPORTED_MEDIA_TYPE).await;

    // After all that the model still answers.
    server
        .act_ok(&json!({"checkpoint": ck, "frames_raw": raw, "goal": p.goal}))
        .await;
    server.stop().await;
}

/// What [`bad_act_bodies`] builds its bodies from.
struct BadActFixtures<'a> {
    ck: &'a str,
    raw: &'a str,
    png0: &'a str,
    goal: &'a str,
    missing: &'a str,
    empty_scene: &'a Value,
    pretrain_checkpoint: &'a str,
    other_goal: &'a str,
}

/// `/act` bodies that are refused, each with what its problem's detail must mention.
fn bad_act_bodies(f: &BadActFixtures<'_>) -> Vec<(Value, &'static str)> {
    let BadActFixtures {
        ck,
        raw,
        png0,
        goal,
        missing,
        empty_scene,
        pretrain_checkpoint,
        ..
    } = *f;
    let mut bodies = vec![
        (json!({"frames_raw": raw, "goal": goal}), "\"checkpoint\""),
        (
            json!({"checkpoint": ck, "scene": empty_scene, "frames_raw": raw, "goal": goal}),
            "the scenes it knows",
        ),
        (
            json!({"checkpoint": "latest", "frames_raw": raw, "goal": goal}),
            "not an id",
        ),
        (
            json!({"checkpoint": missing, "frames_raw": raw, "goal": goal}),
            "does not exist",
        ),
        (
            json!({"scene": missing, "frames_raw": raw, "goal": goal}),
            "does not exist",
        ),
        (
            json!({"scene": empty_scene, "frames_raw": raw, "goal": goal}),
            "no trained checkpoint",
        ),
        (
            json!({"checkpoint": pretrain_checkpoint, "frames_raw": raw, "goal": goal}),
            "pretrain",
        ),
        (
            json!({"checkpoint": ck, "goal": goal}),
            "views are required",
        ),
        (
            json!({"checkpoint": ck, "frames": [png0, png0, png0], "goal": goal}),
            "must hold 4",
        ),
        (
            json!({"checkpoint": ck, "frames": [png0, png0, png0, 5], "goal": goal}),
            "frames[3]",
        ),
        (
            json!({"checkpoint": ck, "frames": [png0, png0, "%%%", png0], "goal": goal}),
            "frames[2] is not valid base64",
        ),
        (
            json!({"checkpoint": ck, "frames": [png0, BASE64.encode(b"not an image"), png0, png0], "goal": goal}),
            "frames[1]",
        ),
        (
            json!({"checkpoint": ck, "frames": {"a": 1}, "goal": goal}),
            "\"frames\" must be",
        ),
        (
            json!({"checkpoint": ck, "frames": [png0, png0, png0, png0], "frames_raw": raw, "goal": goal}),
            "not both",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": BASE64.encode([0u8; 100]), "goal": goal}),
            "frames_raw holds 100 bytes",
        ),
    ];
    bodies.extend(bad_act_goals(f));
    bodies
}

/// `/act` bodies refused for their goal or options, each with what the detail must mention.
fn bad_act_goals(f: &BadActFixtures<'_>) -> Vec<(Value, &'static str)> {
    let BadActFixtures {
        ck,
        raw,
        png0,
        goal,
        missing,
        other_goal,
        ..
    } = *f;
    vec![
        (
            json!({"checkpoint": ck, "frames_raw": raw}),
            "\"goal\" is required",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": missing}),
            "does not exist",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": other_goal}),
            "is a goal of scene",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": {"state": 4000}}),
            "not in scene",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": {"state": -1}}),
            "goal.state",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": {"where": 1}}),
            "unknown goal field",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": {"state": 1, "image": png0}}),
            "\"goal\" must be",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": "bm90IGFuIGltYWdl"}),
            "goal",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": 12}),
            "\"goal\" must be",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": goal, "temperature": 2}),
            "temperature",
        ),
        (
            json!({"checkpoint": ck, "frames_raw": raw, "goal": goal, "sample": "yes"}),
            "sample",
        ),
    ]
}

/// A pretrain job on `scene`, waited for; its checkpoint.
async fn pretrain_checkpoint(server: &TestServer, scene: &str) -> String {
    let pretrain: Value = server
        .http
        .post(format!("{}/jobs", server.url))
        .json(&json!({"kind": "pretrain", "scene": scene, "goals": [GOAL], "config": job_config()}))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let pretrain_checkpoint = pretrain["output_checkpoint"].as_str().unwrap().to_string();
    let mut finished = false;
    for _ in 0..500 {
        let job: Value = server
            .http
            .get(format!(
                "{}/jobs/{}",
                server.url,
                pretrain["id"].as_str().unwrap()
            ))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if job["status"] == "succeeded" {
            finished = true;
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    assert!(finished, "the pretrain job finishes");
    pretrain_checkpoint
}

/// `scene` uploaded as a scene of its own (no checkpoint trained there); the reply.
async fn upload_scene(server: &TestServer, scene: &Scene) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.zip");
    scene.save(&path).unwrap();
    server
        .http
        .post(format!("{}/scenes", server.url))
        .body(std::fs::read(path).unwrap())
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

/// A camera-sized rendition of a view (320×240), so that its JPEG decodes scaled (1/4 at
/// the tests' resolution).
fn camera_view(scene: &Scene, state: usize) -> image::RgbImage {
    image::imageops::resize(
        scene.view(state),
        320,
        240,
        image::imageops::FilterType::Triangle,
    )
}

/// A JPEG as libjpeg-turbo writes it: 4:2:0 like a camera's, baseline or progressive.
fn turbo_jpeg(image: &image::RgbImage, progressive: bool) -> Vec<u8> {
    let mut compressor = turbojpeg::Compressor::new().unwrap();
    compressor.set_quality(90).unwrap();
    compressor.set_subsamp(turbojpeg::Subsamp::Sub2x2).unwrap();
    compressor.set_progressive(progressive).unwrap();
    compressor
        .compress_to_vec(turbojpeg::Image {
            pixels: image.as_raw().as_slice(),
            width: image.width() as usize,
            pitch: image.width() as usize * 3,
            height: image.height() as usize,
            format: turbojpeg::PixelFormat::RGB,
        })
        .unwrap()
}

/// Offset of the JPEG segment with marker `marker` (0xC0: the baseline frame header).
fn jpeg_segment(bytes: &[u8], marker: u8) -> usize {
    let mut at = 2;
    while bytes[at + 1] != marker {
        at += 2 + usize::from(u16::from_be_bytes([bytes[at + 2], bytes[at + 3]]));
    }
    at
}

/// `jpeg` with the frame header claiming `height`×`width`.
fn jpeg_claiming(jpeg: &[u8], width: u16, height: u16) -> Vec<u8> {
    let sof = jpeg_segment(jpeg, 0xC0);
    let mut out = jpeg.to_vec();
    out[sof + 5..sof + 7].copy_from_slice(&height.to_be_bytes());
    out[sof + 7..sof + 9].copy_from_slice(&width.to_be_bytes());
    out
}

/// `png` with its header claiming `width`×`height` (the chunk's CRC recomputed).
fn png_claiming(png: &[u8], width: u32, height: u32) -> Vec<u8> {
    let mut out = png.to_vec();
    out[16..20].copy_from_slice(&width.to_be_bytes());
    out[20..24].copy_from_slice(&height.to_be_bytes());
    let mut crc = flate2::Crc::new();
    crc.update(&out[12..29]);
    out[29..33].copy_from_slice(&crc.sum().to_be_bytes());
    out
}

/// Camera JPEGs (scaled, luma-only decode), progressive JPEGs and 16-bit PNGs are served; the
/// frames the server computes from them are `env::decode::decode_frame`'s, exactly.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn camera_jpegs_progressive_jpegs_and_16_bit_pngs_are_served_as_decode_frame_decodes_them() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let views: Vec<image::RgbImage> = STACK_STATES
        .iter()
        .map(|&s| camera_view(&scene, s))
        .collect();
    let baseline: Vec<Vec<u8>> = views.iter().map(|v| turbo_jpeg(v, false)).collect();
    let decoded: Vec<u8> = baseline
        .iter()
        .flat_map(|j| decode::decode_frame(j, RESOLUTION).unwrap())
        .collect();
    let by_raw = probabilities(
        &server
            .act_ok(&json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(&decoded), "goal": p.goal}))
            .await,
    );
    let images = |files: &[Vec<u8>]| files.iter().map(|f| BASE64.encode(f)).collect::<Vec<_>>();
    let by_jpeg = probabilities(
        &server
            .act_ok(
                &json!({"checkpoint": p.checkpoint, "frames": images(&baseline), "goal": p.goal}),
            )
            .await,
    );
    assert_eq!(by_jpeg, by_raw, "JPEG frames are decode_frame's frames");

    let progressive: Vec<Vec<u8>> = views.iter().map(|v| turbo_jpeg(v, true)).collect();
    let by_progressive = probabilities(
        &server
            .act_ok(&json!({"checkpoint": p.checkpoint, "frames": images(&progressive), "goal": p.goal}))
            .await,
    );
    assert_eq!(
        by_progressive, by_raw,
        "a progressive JPEG holds the baseline's coefficients"
    );

    let png16: Vec<Vec<u8>> = STACK_STATES
        .iter()
        .map(|&s| {
            let view = scene.view(s);
            let wide: image::ImageBuffer<image::Rgb<u16>, Vec<u16>> =
                image::ImageBuffer::from_fn(view.width(), view.height(), |x, y| {
                    image::Rgb(view.get_pixel(x, y).0.map(|c| u16::from(c) * 257))
                });
            let mut out = std::io::Cursor::new(Vec::new());
            wide.write_to(&mut out, image::ImageFormat::Png).unwrap();
            out.into_inner()
        })
        .collect();
    let by_png16 = probabilities(
        &server
            .act_ok(&json!({"checkpoint": p.checkpoint, "frames": images(&png16), "goal": p.goal}))
            .await,
    );
    let exact = probabilities(
        &server
            .act_ok(&json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(raw_frames(&scene)), "goal": p.goal}))
            .await,
    );
    assert_eq!(
        by_png16, exact,
        "16-bit PNGs of the views are the views' exact frames"
    );
    server.stop().await;
}

/// Every kind of bad image, as a frame or as the goal, is a 422 naming the frame at fault and
/// saying what is wrong, refused before any costly decoding; the server answers afterwards.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_images_are_422s_naming_the_frame_at_fault() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let (good, cases) = bad_image_files(&scene);
    let good = BASE64.encode(&good);
    let ck = p.checkpoint.as_str();
    for (what, file, needle) in cases {
        let bad = BASE64.encode(&file);
        let frames = json!([good, good, bad, good]);
        let detail = problem(
            server
                .act(&json!({"checkpoint": ck, "frames": frames, "goal": p.goal}))
                .await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
        assert!(
            detail.starts_with("frames[2]") && detail.contains(needle),
            "{what} as frames[2]: {detail:?}"
        );
        let detail = problem(
            server
                .act(&json!({"checkpoint": ck, "frames": [good, good, good, good], "goal": {"image": bad}}))
                .await,
            StatusCode::UNPROCESSABLE_ENTITY,
        )
        .await;
        assert!(
            detail.starts_with("goal") && detail.contains(needle),
            "{what} as the goal: {detail:?}"
        );
    }
    // The decoding threads are left in order.
    server
        .act_ok(&json!({"checkpoint": ck, "frames": [good, good, good, good], "goal": p.goal}))
        .await;
    server.stop().await;
}

/// An image file `/act` refuses: what it is, its bytes, what the refusal must mention.
type BadImage = (&'static str, Vec<u8>, &'static str);

/// A good camera JPEG of `scene`, and image files `/act` refuses, each with its name and what
/// the refusal must mention.
fn bad_image_files(scene: &Scene) -> (Vec<u8>, Vec<BadImage>) {
    let good = turbo_jpeg(&camera_view(scene, 5), false);
    let good_png = robot::encode_png(scene.view(5)).unwrap();
    let cmyk = {
        let pixels = vec![100u8; 64 * 48 * 4];
        turbojpeg::Compressor::new()
            .unwrap()
            .compress_to_vec(turbojpeg::Image {
                pixels: pixels.as_slice(),
                width: 64,
                pitch: 64 * 4,
                height: 48,
                format: turbojpeg::PixelFormat::CMYK,
            })
            .unwrap()
    };
    let twelve_bit = {
        let mut out = good.clone();
        out[jpeg_segment(&good, 0xC0) + 4] = 12;
        out
    };
    let corrupt = {
        let mut out = good.clone();
        let middle = out.len() / 2;
        out[middle..middle + 64].fill(0xFF);
        out
    };
    let cases: Vec<BadImage> = vec![
        (
            "not an image",
            b"<html>not an image</html>".to_vec(),
            "expected a PNG or JPEG",
        ),
        ("empty", Vec::new(), "empty"),
        (
            "truncated JPEG",
            good[..good.len() / 2].to_vec(),
            "does not decode",
        ),
        ("corrupt JPEG", corrupt, "does not decode"),
        (
            "zero-sized JPEG",
            jpeg_claiming(&good, 0, 0),
            "does not decode",
        ),
        ("CMYK JPEG", cmyk, "CMYK"),
        ("12-bit JPEG", twelve_bit, "precision"),
        (
            "decompression bomb (JPEG)",
            jpeg_claiming(&good, 65_000, 65_000),
            "at most 8192 pixels a side",
        ),
        (
            "decompression bomb (PNG)",
            png_claiming(&good_png, 1 << 20, 1 << 20),
            "at most 8192 pixels a side",
        ),
        (
            "zero-sized PNG",
            png_claiming(&good_png, 0, 0),
            "does not decode",
        ),
        (
            "truncated PNG",
            good_png[..good_png.len() / 2].to_vec(),
            "does not decode",
        ),
    ];
    (good, cases)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_requests_are_all_answered() {
    let server = Arc::new(TestServer::start().await);
    let p = server.provision().await;
    let scene = tiny_scene();
    let raw = BASE64.encode(raw_frames(&scene));
    let body = json!({"checkpoint": p.checkpoint, "frames_raw": raw, "goal": p.goal});
    let alone = probabilities(&server.act_ok(&body).await);
    let mut tasks = Vec::new();
    for _ in 0..32 {
        let server = server.clone();
        let body = body.clone();
        tasks.push(tokio::spawn(async move { server.act_ok(&body).await }));
    }
    for task in tasks {
        let answer = task.await.unwrap();
        // Batched with others or not, the same inputs give the same policy.
        assert_close(&probabilities(&answer), &alone, "a batched answer");
    }
    let metrics = server.metrics().await;
    let line = metrics
        .lines()
        .find(|l| l.starts_with("hausr_act_batched_requests_total"))
        .expect("the batched requests counter");
    assert!(line.ends_with(" 33"), "{line}");
    Arc::into_inner(server)
        .expect("no other holder")
        .stop()
        .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_answers_503_with_retry_after() {
    let server = Arc::new(
        TestServer::start_with(|config| {
            config.act.queue_capacity = 1;
            config.act.max_batch = 1;
        })
        .await,
    );
    // The paper-sized network, so a forward takes long enough for the queue to fill.
    let p = server
        .provision_checkpoint(GOAL, json!({"steps": 1, "resolution": 110}))
        .await;
    let raw: Vec<u8> = STACK_STATES
        .iter()
        .flat_map(|&s| preprocess_view(tiny_scene().view(s), 110))
        .collect();
    let body =
        json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(&raw), "goal": p.goal});
    server.act_ok(&body).await;
    let mut refused = 0;
    for _ in 0..20 {
        let mut tasks = Vec::new();
        for _ in 0..48 {
            let server = server.clone();
            let body = body.clone();
            tasks.push(tokio::spawn(async move { server.act(&body).await }));
        }
        for task in tasks {
            let response = task.await.unwrap();
            match response.status() {
                StatusCode::OK => {}
                StatusCode::SERVICE_UNAVAILABLE => {
                    assert_eq!(
                        response
                            .headers()
                            .get("retry-after")
                            .and_then(|v| v.to_str().ok()),
                        Some("1")
                    );
                    let detail = problem(response, StatusCode::SERVICE_UNAVAILABLE).await;
                    assert!(detail.contains("queue"), "{detail}");
                    refused += 1;
                }
                other => panic!("unexpected status {other}"),
            }
        }
        if refused > 0 {
            break;
        }
    }
    assert!(
        refused > 0,
        "a queue of one never filled under 48 concurrent requests"
    );
    // The server is still fine afterwards.
    server.act_ok(&body).await;
    Arc::into_inner(server)
        .expect("no other holder")
        .stop()
        .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_robot_over_http_walks_as_greedy_in_process_evaluation() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let (episodes, max_steps, seed) = (6, 40, 3);

    let config = JobConfig {
        evaluation: hausr::domain::EvaluationConfig {
            greedy: true,
            episodes,
        },
        run: hausr::domain::RunConfig {
            max_steps: Some(max_steps),
            seed,
            device: DeviceChoice::Cpu,
            threads: Some(1),
            ..hausr::domain::RunConfig::default()
        },
        ..JobConfig::default()
    };
    let dir = server.checkpoint_dir(&p.checkpoint);
    let eval_scene = scene.clone();
    let evaluation = tokio::task::spawn_blocking(move || {
        hausr::train::evaluate(
            &eval_scene,
            &[GOAL],
            &dir,
            &config,
            &mut hausr::train::NoProgress,
        )
    })
    .await
    .unwrap()
    .unwrap();
    let expected = &evaluation.goals[0];

    let walks = greedy_walks(&server, &p.checkpoint, episodes, max_steps, seed);

    // One new view per step of an /act episode (PNG and raw), and the whole window each step.
    for (raw, goal_as, checkpoint, resend_window) in [
        (false, GoalAs::Image, None, false),
        (true, GoalAs::State, Some(p.checkpoint.clone()), false),
        (false, GoalAs::State, None, true),
    ] {
        let robot_config = RobotConfig {
            server: server.url.clone(),
            checkpoint,
            goal: GOAL,
            goal_as,
            episodes,
            max_steps,
            raw,
            seed,
            resend_window,
            ..RobotConfig::default()
        };
        let robot_scene = scene.clone();
        let report = tokio::task::spawn_blocking(move || robot::run(robot_scene, &robot_config))
            .await
            .unwrap()
            .expect("the robot runs");
        let robot_walks: Vec<_> = report
            .outcomes
            .iter()
            .map(|o| (o.start, o.success, o.length, o.end))
            .collect();
        assert_eq!(
            robot_walks, walks,
            "raw {raw}: episode by episode, over HTTP vs in process"
        );
        assert_eq!(report.checkpoint, p.checkpoint);
        report_matches_the_evaluation(&report, expected, episodes, resend_window, raw);
    }
    server.stop().await;
}

/// The evaluation episodes of goal [`GOAL`] from `seed`, walked greedily with the checkpoint in
/// this process, one forward per step: each walk's start, arrival, length and end state.
fn greedy_walks(
    server: &TestServer,
    checkpoint: &str,
    episodes: usize,
    max_steps: u32,
    seed: u64,
) -> Vec<(usize, bool, u32, usize)> {
    let scene = tiny_scene();
    let model = load_model(&server.checkpoint_dir(checkpoint));
    let mut walks = Vec::new();
    for start in robot::evaluation_starts(&scene, GOAL, episodes, seed).unwrap() {
        let env_config = hausr::env::EnvConfig {
            max_steps,
            ..hausr::env::EnvConfig::evaluation()
        };
        let mut env = hausr::env::NavEnv::new(scene.clone(), GOAL, env_config).unwrap();
        env.reset_to(start);
        loop {
            let frames: Vec<u8> = env
                .stack()
                .iter()
                .flat_map(|&s| preprocess_view(scene.view(s as usize), RESOLUTION))
                .collect();
            let (pi, _) = in_process_policy(&model, &frames, scene.view(GOAL));
            let best = (0..4).fold(0, |b, i| if pi[i] > pi[b] { i } else { b });
            let step = env.step(Action::ALL[best]);
            if step.done {
                walks.push((start, step.reached_goal, step.steps, env.state()));
                break;
            }
        }
    }

    walks
}

/// A robot's report over HTTP against the in-process evaluation's row for the same episodes:
/// the same success, lengths, SPL and starts; one `/act` call a step (and one at an arrival);
/// a window sent once a walk, or every step with `resend_window`.
fn report_matches_the_evaluation(
    report: &robot::RobotReport,
    expected: &hausr::train::GoalEvaluation,
    episodes: usize,
    resend_window: bool,
    raw: bool,
) {
    assert_eq!(report.episodes, episodes);
    let expected_episode_steps = if resend_window {
        0
    } else {
        report.steps - episodes
    };
    assert_eq!(
        report.episode_steps, expected_episode_steps,
        "raw {raw}, resend_window {resend_window}: each walk sends its window once"
    );
    assert_eq!(
        report.success_rate, expected.success_rate,
        "raw {raw}: success over HTTP vs in process"
    );
    assert_eq!(
        report.mean_length, expected.mean_length,
        "raw {raw}: mean length over HTTP vs in process"
    );
    assert!((report.spl - expected.spl).abs() < 1e-12, "raw {raw}: SPL");
    let shortest = report
        .outcomes
        .iter()
        .map(|o| f64::from(o.shortest))
        .sum::<f64>()
        / episodes as f64;
    assert_eq!(
        shortest, expected.mean_shortest,
        "the same starts as evaluate"
    );
    // One /act call per step, and one more where the episode ended at the goal (does the
    // robot know it has arrived?) or stopped on `arrived` elsewhere.
    assert_eq!(
        report.steps,
        report
            .outcomes
            .iter()
            .map(|o| o.length as usize + usize::from(o.success || o.stopped_elsewhere))
            .sum::<usize>()
    );
    assert!(
        report.outcomes.iter().all(|o| !o.stopped_elsewhere),
        "no false arrival in the tiny room"
    );
    for o in &report.outcomes {
        assert!(!o.stopped_at_goal || o.success);
    }
    assert!(report.latency_ms_p50 > 0.0 && report.latency_ms_p99 >= report.latency_ms_p50);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bf16_serving_is_close_to_f32_and_says_so_in_metrics() {
    let server =
        TestServer::start_with(|config| config.act.precision = PrecisionChoice::Bf16).await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let raw = raw_frames(&scene);
    let answer = server
        .act_ok(
            &json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(&raw), "goal": p.goal}),
        )
        .await;
    let served = probabilities(&answer);
    assert!(
        (served.iter().sum::<f32>() - 1.0).abs() < 1e-3,
        "{served:?}"
    );
    let (exact, _) = in_process_policy(
        &load_model(&server.checkpoint_dir(&p.checkpoint)),
        &raw,
        scene.view(GOAL),
    );
    for (b, f) in served.iter().zip(&exact) {
        assert!((b - f).abs() < 0.1, "bf16 {served:?} vs f32 {exact:?}");
    }
    let metrics = server.metrics().await;
    let info = format!(
        "hausr_act_model_info{{checkpoint=\"{}\",precision=\"bf16\"",
        p.checkpoint
    );
    assert!(metrics.contains(&info), "{info} in\n{metrics}");
    server.stop().await;
}

// Issue 28: aliases, provenance, episodes and `arrived`.

/// Many robots' deploy scripts moving aliases at once: every PUT is answered, none with the
/// database's "locked" (a read-then-write transaction on SQLite that lost the race).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_alias_puts_all_succeed() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let puts = (0..48).map(|i| {
        server
            .request(reqwest::Method::PUT, &format!("/aliases/robot-{}", i % 6))
            .json(&json!({ "checkpoint": p.checkpoint }))
            .send()
    });
    let answers = futures::future::join_all(puts).await;
    let mut created = 0;
    for answer in answers {
        let answer = answer.unwrap();
        let status = answer.status();
        let body = answer.text().await.unwrap();
        assert!(status.is_success(), "{status}: {body}");
        created += usize::from(status == StatusCode::CREATED);
    }
    assert_eq!(created, 6, "each alias is created once, then moved");
    let listed: Value = server.get("/aliases").await.json().await.unwrap();
    assert_eq!(listed["aliases"].as_array().unwrap().len(), 6);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn aliases_pin_a_checkpoint_wherever_an_id_goes() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let raw = BASE64.encode(raw_frames(&tiny_scene()));
    let put = |name: &str, checkpoint: &str| {
        server
            .request(reqwest::Method::PUT, &format!("/aliases/{name}"))
            .json(&json!({ "checkpoint": checkpoint }))
            .send()
    };
    assert_eq!(
        put("prod", &p.checkpoint).await.unwrap().status(),
        StatusCode::CREATED
    );
    let moved = put("prod", &p.checkpoint).await.unwrap();
    assert_eq!(moved.status(), StatusCode::OK, "putting it again moves it");
    let alias: Value = server.get("/aliases/prod").await.json().await.unwrap();
    assert_eq!(alias["checkpoint"], json!(p.checkpoint));
    let listed: Value = server.get("/aliases").await.json().await.unwrap();
    assert_eq!(listed["aliases"][0]["name"], json!("prod"));

    // /act by alias answers as by id, and says why its checkpoint answered.
    let by_alias = server
        .act_ok(&json!({"checkpoint": "prod", "frames_raw": raw, "goal": p.goal}))
        .await;
    let by_id = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frames_raw": raw, "goal": p.goal}))
        .await;
    assert_eq!(by_alias["checkpoint"], json!(p.checkpoint));
    assert_eq!(by_alias["chosen_by"], json!("alias 'prod'"));
    assert_eq!(by_alias["alias"], json!("prod"));
    assert_eq!(by_id["chosen_by"], json!("checkpoint"));
    assert_eq!(probabilities(&by_alias), probabilities(&by_id));
    let by_scene = server
        .act_ok(&json!({"scene": p.scene, "frames_raw": raw, "goal": p.goal}))
        .await;
    assert!(
        by_scene["chosen_by"]
            .as_str()
            .unwrap()
            .starts_with("scene: the newest"),
        "{by_scene}"
    );
    // GET /checkpoints/{alias}, and a job from an alias.
    let detail: Value = server.get("/checkpoints/prod").await.json().await.unwrap();
    assert_eq!(detail["id"], json!(p.checkpoint));
    let job = server
        .post_json("/jobs", &json!({"kind": "evaluate", "checkpoint": "prod"}))
        .await;
    let status = job.status();
    let job: Value = job.json().await.unwrap();
    assert!(status.is_success(), "{job}");
    assert!(job.to_string().contains(&p.checkpoint), "{job}");

    // Bad names and targets are refused, naming what is wrong.
    for (name, checkpoint, needle) in [
        ("Prod", p.checkpoint.as_str(), "not a valid name"),
        (
            "c0ffee00-0000-4000-8000-000000000001",
            p.checkpoint.as_str(),
            "is a UUID",
        ),
        (
            "other",
            "c0ffee00-0000-4000-8000-000000000001",
            "does not exist",
        ),
        ("other", "nothing-here", "neither a checkpoint id"),
    ] {
        let response = put(name, checkpoint).await.unwrap();
        let detail = problem(response, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert!(detail.contains(needle), "{name} → {checkpoint}: {detail}");
    }
    assert_eq!(
        server.delete("/aliases/prod").await.status(),
        StatusCode::NO_CONTENT
    );
    assert_eq!(
        server.delete("/aliases/prod").await.status(),
        StatusCode::NOT_FOUND
    );
    let gone = server
        .act(&json!({"checkpoint": "prod", "frames_raw": raw, "goal": p.goal}))
        .await;
    let detail = problem(gone, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(detail.contains("no alias has that name"), "{detail}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn checkpoints_record_provenance_and_refuse_other_preprocessing() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let detail: Value = server
        .get(&format!("/checkpoints/{}", p.checkpoint))
        .await
        .json()
        .await
        .unwrap();
    let provenance = &detail["meta"]["provenance"];
    assert_eq!(
        provenance["hausr_version"],
        json!(env!("CARGO_PKG_VERSION"))
    );
    assert_eq!(provenance["preprocessing"], json!(2));
    assert!(!provenance["git_commit"].as_str().unwrap().is_empty());
    let contract = &detail["camera_contract"];
    assert_eq!(contract["resolution"], json!(RESOLUTION));
    assert_eq!(contract["rooms"][0]["scene"], json!(p.scene));
    assert!(contract["preprocessing"]
        .as_str()
        .unwrap()
        .contains("Rec. 601"));
    assert!(contract["rooms"][0]["view_width"].as_u64().unwrap() > 0);

    // A checkpoint from before provenance was recorded reads as the current preprocessing;
    // one of another preprocessing is refused, saying why.
    let meta_path = server.checkpoint_dir(&p.checkpoint).join("meta.json");
    let mut meta: Value =
        serde_json::from_str(&std::fs::read_to_string(&meta_path).unwrap()).unwrap();
    meta.as_object_mut().unwrap().remove("provenance");
    std::fs::write(&meta_path, meta.to_string()).unwrap();
    let old: Value = server
        .get(&format!("/checkpoints/{}", p.checkpoint))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(old["meta"]["provenance"]["preprocessing"], json!(2));
    assert_eq!(old["meta"]["provenance"]["git_commit"], json!("unknown"));
    meta["provenance"] = json!({"hausr_version": "0.0.9", "git_commit": "abc", "preprocessing": 1});
    std::fs::write(&meta_path, meta.to_string()).unwrap();
    let raw = BASE64.encode(raw_frames(&tiny_scene()));
    let refused = server
        .act(&json!({"checkpoint": p.checkpoint, "frames_raw": raw, "goal": p.goal}))
        .await;
    let detail = problem(refused, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(
        detail.contains("preprocessing version 1") && detail.contains("commit abc"),
        "{detail}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_episode_keeps_the_window_and_sends_one_frame() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let frame = |s: usize| preprocess_view(scene.view(s), RESOLUTION);
    let window =
        |states: &[usize]| BASE64.encode(states.iter().flat_map(|&s| frame(s)).collect::<Vec<_>>());

    let started = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frames_raw": window(&[5, 6, 7, 11]), "goal": p.goal, "episode": "new"}))
        .await;
    let episode = started["episode"]
        .as_str()
        .expect("an episode id")
        .to_owned();
    // Two steps of one frame each: the window is then 7, 11, 3, 9.
    for s in [3, 9] {
        let step = server
            .act_ok(&json!({"episode": episode, "frame_raw": BASE64.encode(frame(s))}))
            .await;
        assert_eq!(step["episode"], json!(episode));
        assert_eq!(step["checkpoint"], json!(p.checkpoint));
    }
    let png_step = server
        .act_ok(&json!({"episode": episode, "frame": png(scene.view(2))}))
        .await;
    let four = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frames_raw": window(&[11, 3, 9, 2]), "goal": p.goal}))
        .await;
    assert_close(
        &probabilities(&png_step),
        &probabilities(&four),
        "an episode step against its window sent whole",
    );
    assert!(four.get("episode").is_none());

    // The first-frame rule: one frame stands for four.
    let one = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frame_raw": BASE64.encode(frame(4)), "goal": p.goal}))
        .await;
    let repeated = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frames_raw": window(&[4, 4, 4, 4]), "goal": p.goal}))
        .await;
    assert_eq!(probabilities(&one), probabilities(&repeated));

    // A step names only its frame; an unknown episode is 404, telling the robot to start again.
    let named = server
        .act(&json!({"episode": episode, "checkpoint": p.checkpoint, "frame_raw": BASE64.encode(frame(1))}))
        .await;
    let detail = problem(named, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(
        detail.contains("sends only") && detail.contains("checkpoint"),
        "{detail}"
    );
    let short = server
        .act(&json!({"episode": episode, "frame_raw": BASE64.encode([0u8; 10])}))
        .await;
    let detail = problem(short, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(detail.contains("frame_raw holds 10 bytes"), "{detail}");
    let unknown = server
        .act(&json!({"episode": "c0ffee00-0000-4000-8000-000000000001", "frame_raw": BASE64.encode(frame(1))}))
        .await;
    let detail = problem(unknown, StatusCode::NOT_FOUND).await;
    assert!(detail.contains("start it again"), "{detail}");
    let bad = server
        .act(&json!({"episode": "old", "frame_raw": BASE64.encode(frame(1))}))
        .await;
    assert!(problem(bad, StatusCode::UNPROCESSABLE_ENTITY)
        .await
        .contains("\"episode\""));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answer_says_whether_the_robot_has_arrived() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let frame = |s: usize| BASE64.encode(preprocess_view(scene.view(s), RESOLUTION));
    let at_goal = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frame_raw": frame(GOAL), "goal": p.goal}))
        .await;
    assert_eq!(at_goal["arrived"], json!(true), "{at_goal}");
    let arrival = &at_goal["arrival"];
    assert_eq!(
        arrival["calibrated"],
        json!(true),
        "a fresh checkpoint is calibrated too"
    );
    assert_eq!(arrival["signal"], json!("frame-distance"));
    assert_eq!(arrival["distance"], json!(0.0));
    assert!(arrival["probability"].as_f64().unwrap() >= arrival["threshold"].as_f64().unwrap());
    // Its calibration on the trained goal, in the checkpoint: every state against the goal.
    let detail: Value = server
        .get(&format!("/checkpoints/{}", p.checkpoint))
        .await
        .json()
        .await
        .unwrap();
    let calibration = &detail["meta"]["arrival"];
    // The goal's one view and its two shifted variants are the photos, each compared with
    // every other frame of the room's views and the variants.
    let (photos, variants) = (3, 2);
    assert_eq!(
        calibration["pairs"],
        json!(photos * (scene.len() + variants - 1))
    );
    assert_eq!(calibration["positives"], json!(photos * (photos - 1)));
    assert!(
        calibration["precision"].as_f64().unwrap() >= 0.95,
        "{calibration}"
    );
    assert_eq!(calibration["recall"], json!(1.0));
    let mut called = 0;
    for s in (0..scene.len()).filter(|&s| s != GOAL) {
        let answer = server
            .act_ok(&json!({"checkpoint": p.checkpoint, "frame_raw": frame(s), "goal": p.goal}))
            .await;
        let probability = answer["arrival"]["probability"].as_f64().unwrap();
        assert_eq!(
            answer["arrived"].as_bool().unwrap(),
            answer["arrival"]["distance"].as_f64().unwrap()
                <= answer["arrival"]["max_distance"].as_f64().unwrap()
        );
        assert!(probability < arrival["probability"].as_f64().unwrap());
        called += usize::from(answer["arrived"].as_bool().unwrap());
    }
    assert_eq!(
        called, 0,
        "no other view of the tiny room is taken for the goal's"
    );
}

#[test]
fn the_arrival_threshold_keeps_precision_with_a_margin() {
    use hausr::env::arrival::fit;
    // Goals at distance 0, 0.5 and 1; a near-duplicate negative at 1.5; the rest far.
    let mut pairs = vec![(0.0, true), (1.0, true), (1.5, false), (0.5, true)];
    pairs.extend((0..100).map(|i| (20.0 + f64::from(i), false)));
    let c = fit(&mut pairs);
    assert_eq!(c.max_distance, 1.25, "halfway to the next distance seen");
    assert_eq!((c.precision, c.recall), (Some(1.0), Some(1.0)));
    assert_eq!(c.reached_target_precision, Some(true));
    assert!(c.slope < 0.0, "{c:?}");
    assert!(c.probability(0.0) > c.threshold && c.probability(30.0) < c.threshold);
    assert!(c.arrived(1.0) && !c.arrived(1.5));
    // Every goal with an identical twin elsewhere: precision 0.5 at best, and it says so.
    let mut twins = vec![
        (0.0, true),
        (0.0, false),
        (0.0, true),
        (0.0, false),
        (9.0, false),
    ];
    let c = fit(&mut twins);
    assert_eq!((c.precision, c.recall), (Some(0.5), Some(1.0)));
    assert_eq!(
        c.reached_target_precision,
        Some(false),
        "said in a field of its own"
    );
    let fallback = hausr::domain::ArrivalCalibration::fallback();
    assert!((fallback.probability(fallback.max_distance) - fallback.threshold).abs() < 1e-9);
}

/// A checkpoint of preprocessing version 3 takes version 2's frames like any other and
/// normalises them itself: a frame at another exposure is, to it, the same frame.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_version_3_checkpoint_normalises_the_frames_it_is_sent() {
    let server = TestServer::start().await;
    let plain = server.provision().await;
    let normalised = server
        .provision_checkpoint(GOAL, {
            let mut config = job_config();
            config["preprocessing"] = json!(3);
            config
        })
        .await;
    let detail: Value = server
        .get(&format!("/checkpoints/{}", normalised.checkpoint))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(detail["meta"]["provenance"]["preprocessing"], json!(3));
    let contract = &detail["camera_contract"];
    assert_eq!(contract["preprocessing_version"], json!(3));
    assert!(
        contract["preprocessing"]
            .as_str()
            .unwrap()
            .contains("standard deviation 32"),
        "{contract}"
    );
    let scene = tiny_scene();
    let frames = raw_frames(&scene);
    let darker: Vec<u8> = frames
        .iter()
        .map(|&v| (f32::from(v) * 0.7).round() as u8)
        .collect();
    let answer = |p: &Provisioned, pixels: &[u8]| {
        let body = json!({"checkpoint": p.checkpoint, "frames_raw": BASE64.encode(pixels), "goal": p.goal});
        let server = &server;
        async move { server.act_ok(&body).await }
    };
    let (as_sent, dark) = (
        answer(&normalised, &frames).await,
        answer(&normalised, &darker).await,
    );
    let gap = |a: &Value, b: &Value| {
        probabilities(a)
            .iter()
            .zip(probabilities(b))
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max)
    };
    let distance = |a: &Value| a["arrival"]["distance"].as_f64().unwrap();
    assert!(gap(&as_sent, &dark) < 0.02, "{as_sent} against {dark}");
    assert!(
        (distance(&as_sent) - distance(&dark)).abs() < 1.5,
        "{as_sent} against {dark}"
    );
    // Version 2 sees the exposure: the newest frame is far from what it was.
    let (plain_sent, plain_dark) = (answer(&plain, &frames).await, answer(&plain, &darker).await);
    assert!(
        distance(&plain_dark) > distance(&plain_sent) + 10.0,
        "{plain_sent} against {plain_dark}"
    );
    // A fine-tune continues its checkpoint's preprocessing and may not ask for another.
    let refused = server
        .post_json(
            "/jobs",
            &json!({"kind": "finetune", "checkpoint": normalised.checkpoint, "scene": normalised.scene, "goals": [GOAL], "config": {"preprocessing": 2}}),
        )
        .await;
    let detail = problem(refused, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(
        detail.contains("'preprocessing' is 2") && detail.contains("version 3"),
        "{detail}"
    );
}

/// `GET /checkpoints/{id}` says what each action does in each room, and what it says is what
/// the room's transitions do: a move is one cell of `grid_size` along the heading (heading 0
/// faces +z, 90 faces +x), a turn changes the heading by the stated degrees, and a blocked
/// action (no transition) leaves the robot where it was.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn checkpoints_state_their_moves_as_the_room_makes_them() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let detail: Value = server
        .get(&format!("/checkpoints/{}", p.checkpoint))
        .await
        .json()
        .await
        .unwrap();
    let moves = &detail["moves"];
    assert!(moves["blocked"].as_str().unwrap().contains("where it was"));
    assert!(moves["frame"].as_str().unwrap().contains("REP 103"));
    let room = &moves["rooms"][0];
    assert_eq!(room["scene"], json!(p.scene));
    let scene = tiny_scene();
    assert_eq!(room["grid_size"], json!(scene.grid_size()));
    let actions = room["actions"].as_array().unwrap();
    let names: Vec<&str> = actions
        .iter()
        .map(|a| a["action"].as_str().unwrap())
        .collect();
    let order: Vec<&str> = Action::ALL.iter().map(|a| a.name()).collect();
    assert_eq!(names, order, "in /act's order");
    assert_eq!(actions[3]["heading_change_degrees"], json!(90));
    assert_eq!(
        actions[2]["yaw_change_rad"],
        json!(std::f64::consts::FRAC_PI_2)
    );
    let (mut moved, mut blocked) = (0, 0);
    for state in 0..scene.len() {
        let here = scene.pose(state);
        for (index, stated) in actions.iter().enumerate() {
            let Some(next) = scene.transitions()[state][index] else {
                blocked += 1;
                continue;
            };
            moved += 1;
            let there = scene.pose(next as usize);
            let forward = stated["forward_m"].as_f64().unwrap();
            let heading = f64::from(here.heading).to_radians();
            let (dx, dz) = (forward * heading.sin(), forward * heading.cos());
            assert!(
                (f64::from(there.x - here.x) - dx).abs() < 1e-4
                    && (f64::from(there.z - here.z) - dz).abs() < 1e-4,
                "state {state}, {}: {here:?} → {there:?}, stated {stated}",
                names[index]
            );
            let turn = stated["heading_change_degrees"].as_i64().unwrap();
            assert_eq!(
                i64::from(there.heading),
                (i64::from(here.heading) + turn).rem_euclid(360),
                "state {state}, {}",
                names[index]
            );
            let yaw = stated["yaw_change_rad"].as_f64().unwrap();
            assert!((yaw + (turn as f64).to_radians()).abs() < 1e-9, "{stated}");
        }
    }
    assert!(moved > 0 && blocked > 0, "{moved} moves, {blocked} blocked");
}

/// An image goal is matched against the checkpoint's room by the goal-matching rule and the
/// answer says where: a view of the room names its state; a photo of nowhere is answered
/// with a warning, or refused under `strict_goal`, on window requests and episode starts.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_image_goal_is_matched_against_the_room_it_is_used_in() {
    let server = TestServer::start().await;
    let p = server.provision().await;
    let scene = tiny_scene();
    let raw = BASE64.encode(raw_frames(&scene));
    let view = png(scene.view(GOAL));
    for body in [
        json!({"checkpoint": p.checkpoint, "frames_raw": raw, "goal": view}),
        json!({"checkpoint": p.checkpoint, "scene": p.scene, "frames_raw": raw, "goal": {"image": view}, "strict_goal": true}),
    ] {
        let answer = server.act_ok(&body).await;
        let matched = &answer["goal_match"];
        assert_eq!(matched["verdict"], "matched", "{answer}");
        assert_eq!(matched["scene"], json!(p.scene));
        assert_eq!(matched["state"], json!(GOAL));
        assert_eq!(matched["distance"], json!(0.0));
        assert!(
            matched["runner_up"]["distance"].as_f64().unwrap() > 0.0,
            "{matched}"
        );
        assert!(answer.get("warnings").is_none(), "{answer}");
    }
    // A goal id names its state already: nothing to match.
    let by_id = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frames_raw": raw, "goal": p.goal}))
        .await;
    assert!(by_id.get("goal_match").is_none(), "{by_id}");

    // Noise is no place of the room.
    let mut seed = 7u32;
    let noise = image::RgbImage::from_fn(64, 48, |_, _| {
        seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        image::Rgb([(seed >> 24) as u8, (seed >> 16) as u8, (seed >> 8) as u8])
    });
    let nowhere = png(&noise);
    let warned = server
        .act_ok(&json!({"checkpoint": p.checkpoint, "frames_raw": raw, "goal": nowhere, "episode": "new"}))
        .await;
    assert_eq!(warned["goal_match"]["verdict"], "no_match", "{warned}");
    let warning = warned["warnings"][0].as_str().unwrap();
    assert!(warning.contains("matches no view"), "{warning}");
    assert!(
        warned["episode"].is_string(),
        "the episode starts all the same"
    );
    // Its steps keep the goal and say nothing more of it.
    let step = server
        .act_ok(&json!({"episode": warned["episode"], "frame": png(scene.view(2))}))
        .await;
    assert!(
        step.get("goal_match").is_none() && step.get("warnings").is_none(),
        "{step}"
    );
    // Asked for strict goals, the same request is refused, naming why.
    for body in [
        json!({"checkpoint": p.checkpoint, "frames_raw": raw, "goal": nowhere, "strict_goal": true}),
        json!({"checkpoint": p.checkpoint, "frames_raw": raw, "goal": nowhere, "strict_goal": true, "episode": "new"}),
    ] {
        let detail = problem(server.act(&body).await, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert!(
            detail.contains("strict_goal") && detail.contains("matches no view"),
            "{detail}"
        );
    }
    // A step names no goal, so it takes no strict_goal either.
    let detail = problem(
        server
            .act(&json!({"episode": warned["episode"], "frame": png(scene.view(2)), "strict_goal": true}))
            .await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("strict_goal"), "{detail}");
}
