//! hausr across processes on real servers: one API server (`serve --workers 0`) and two
//! `hausr worker` processes, each with a data dir of its own, sharing only a PostgreSQL
//! database and an S3 bucket, one worker killed with SIGKILL mid-training; two `/act` replicas
//! with separate data dirs answering alike; the PostgreSQL server stopped under a worker's
//! running job for longer than its lease, and started again (the worker stops the job, the
//! lease requeues it, it resumes once); the S3 server stopped under a running job across a
//! checkpoint's publish and past the lease (the job goes back to the queue and resumes once,
//! from its last published checkpoint, and no reader sees a partial one); and unreachable
//! databases and object stores refused at start-up.
//!
//! The PostgreSQL and S3 servers are started (and stopped) by `tests/cluster.sh`; the tests
//! reach them, and take them down and up again, through [`common::servers`] (the script runs
//! the tests one at a time, so no other test sees an outage). Each test makes a database and a
//! key prefix of its own on them.

use crate::common;

use std::collections::{HashMap, HashSet};
use std::time::{Duration, Instant};

use crate::common::process::{collect_events, ended, poll, Process, Spawn};
use crate::common::servers::{self, Outage, Server};
use base64::Engine;
use reqwest::StatusCode;
use serde_json::{json, Value};

/// A database and a key prefix of the test's own on the script's servers, or `None` (with a
/// note) when they are not there.
fn shared_store() -> Option<(String, String)> {
    Some((servers::postgres_blocking()?, servers::s3()?))
}

/// `hausr serve --workers 0` on the shared store.
fn api_server(name: &str, database: &str, objects: &str, data: &std::path::Path) -> Process {
    Spawn::new(
        name,
        &[
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--workers",
            "0",
            "--no-demo",
        ],
    )
    .arg("--data-dir")
    .arg(data)
    .arg("--static-dir")
    .arg(data.join("no-static"))
    .arg("--act-device")
    .arg("cpu")
    .arg("--act-precision")
    .arg("f32")
    .env("DATABASE_URL", database)
    .env("HAUSR_OBJECT_STORE", objects)
    .start()
}

/// `hausr worker` with a short lease, so a killed worker's job is back in seconds.
fn worker(name: &str, database: &str, objects: &str, data: &std::path::Path) -> Process {
    Spawn::new(
        name,
        &[
            "worker",
            "--workers",
            "1",
            "--lease-s",
            "3",
            "--heartbeat-s",
            "0.5",
            "--idle-poll-s",
            "0.5",
            "--job-threads",
            "1",
        ],
    )
    .arg("--data-dir")
    .arg(data)
    .arg("--database-url")
    .arg(database)
    .arg("--object-store")
    .arg(objects)
    .start()
}

/// The checkpoint directories in a data dir, and whether each was fetched from the object
/// store (holds its version marker) rather than written there.
fn local_checkpoints(data: &std::path::Path) -> Vec<(String, bool)> {
    let mut found: Vec<(String, bool)> = std::fs::read_dir(data.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_dir())
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, p.join(".published").is_file())
        })
        .collect();
    found.sort();
    found
}

fn metrics_role(process: &Process) -> String {
    let text = process.get("/metrics").text().unwrap();
    text.lines()
        .find(|l| l.starts_with("hausr_process{"))
        .unwrap_or_else(|| {
            panic!(
                "no hausr_process line in {}'s /metrics:\n{text}",
                process.name()
            )
        })
        .to_owned()
}

const STEPS: u64 = 2000;
const REPORT_EVERY: u64 = 200;
const CHECKPOINT_EVERY: u64 = 400;

/// Queues a small training job of `steps` frames on the tiny scene `scene`; its id.
fn train(api: &Process, scene: &str, steps: u64) -> String {
    let job = api.post_json(
        "/jobs",
        &json!({"kind": "train", "scene": scene, "config": {
            "steps": steps, "resolution": 36, "agents": 8, "device": "cpu", "threads": 1,
            "report_every": REPORT_EVERY, "checkpoint_every": CHECKPOINT_EVERY,
            "net": common::tiny_net_json()}}),
        StatusCode::ACCEPTED,
    );
    job["id"].as_str().unwrap().to_owned()
}

/// Waits until job `id` (of [`OUTAGE_STEPS`]) runs its first attempt on `worker` with a
/// checkpoint recorded, far enough from its end that it is still training when a server goes;
/// that checkpoint's step.
fn checkpointed_first_run(api: &Process, id: &str, worker: &str) -> u64 {
    let running = api.wait_for_job(id, |job| {
        ended(job)
            || job["checkpoint_step"]
                .as_u64()
                .is_some_and(|s| s > 0 && s + 4 * CHECKPOINT_EVERY <= OUTAGE_STEPS)
    });
    assert_eq!(running["status"], "running", "{running}");
    assert_eq!(running["worker"], json!(worker), "{running}");
    assert_eq!(running["attempts"], 1, "{running}");
    running["checkpoint_step"].as_u64().unwrap()
}

#[test]
fn two_workers_share_the_queue_a_killed_workers_job_resumes_on_the_other_and_act_replicas_agree() {
    let Some((database, objects)) = shared_store() else {
        return;
    };
    let started = Instant::now();
    // Nothing on disk is shared: each process has its own data dir (its cache), and files
    // travel through the object store.
    let data: Vec<tempfile::TempDir> = (0..4).map(|_| tempfile::tempdir().unwrap()).collect();
    let api = api_server("api", &database, &objects, data[0].path());
    let workers = [
        worker("worker-a", &database, &objects, data[1].path()),
        worker("worker-b", &database, &objects, data[2].path()),
    ];
    roles_are_told_apart(&api, &workers);

    let scene_id = api.upload_tiny_with_goals(&[3, 10]);

    // Six small training jobs; each one's event stream is read on the API server, which runs
    // none of them.
    let mut jobs = Vec::new();
    let mut streams = HashMap::new();
    for _ in 0..6 {
        let id = train(&api, &scene_id, STEPS);
        streams.insert(
            id.clone(),
            collect_events(&api.http, format!("{}/jobs/{id}/events", api.url)),
        );
        jobs.push(id);
    }

    // Kill whichever worker first holds a job that has a checkpoint and is not finished.
    let pid_names: HashMap<String, usize> = workers
        .iter()
        .enumerate()
        .map(|(i, w)| (format!("worker-{}-0", w.pid()), i))
        .collect();
    let (victim, killed_job, checkpointed) = poll(Duration::from_secs(300), || {
        let listing = api.get_json("/jobs?status=running");
        let found = listing["jobs"].as_array().unwrap().iter().find_map(|job| {
            let step = job["checkpoint_step"].as_u64()?;
            let worker = pid_names.get(job["worker"].as_str()?)?;
            (step > 0 && step + 2 * CHECKPOINT_EVERY <= STEPS)
                .then(|| (*worker, job["id"].as_str().unwrap().to_owned(), step))
        });
        found.ok_or_else(|| format!("no job got to a checkpoint:\n{}", api.log()))
    });
    let [a, b] = workers;
    let (killed, survivor) = if victim == 0 { (a, b) } else { (b, a) };
    eprintln!(
        "{:?} in: killing {} while job {killed_job} has a checkpoint at step {checkpointed}",
        started.elapsed(),
        killed.name()
    );
    killed.kill();

    for id in &jobs {
        let job = api.wait_for_job(id, ended);
        assert_eq!(job["status"], "succeeded", "{job}\n{}", survivor.log());
    }
    eprintln!("{:?} in: all six jobs succeeded", started.elapsed());

    each_job_ran_once_but_the_killed_one(&api, &jobs, &killed_job, &survivor);

    // Resumed, not restarted: the series continues after the checkpoint it resumed from, and
    // the second run's first report is past it (from scratch it would be REPORT_EVERY).
    let series = api.get_json(&format!("/jobs/{killed_job}/metrics"));
    let steps = common::series_steps(&series);
    assert!(steps.last() >= Some(&STEPS), "{steps:?}");
    assert!(
        steps.iter().any(|&s| s <= checkpointed) && steps.iter().any(|&s| s > checkpointed),
        "points from both runs: {steps:?}"
    );

    streams_saw_every_run(&jobs, streams, &killed_job, checkpointed, steps.len());

    let checkpoint_ids = every_checkpoint_is_whole(&api, &jobs);

    // The API server wrote no checkpoint: what it holds it fetched from the object store
    // (for the weights downloads above).
    let on_api = local_checkpoints(data[0].path());
    assert_eq!(on_api.len(), 6, "{on_api:?}");
    assert!(on_api.iter().all(|(_, fetched)| *fetched), "{on_api:?}");

    act_replicas_agree(
        &api,
        &database,
        &objects,
        data[3].path(),
        [&checkpoint_ids[0], &killed_checkpoint(&api, &killed_job)],
    );
    eprintln!("cluster test took {:?}", started.elapsed());
}

/// The API server and the workers say in `/metrics` what they are and which stores they
/// share; a worker serves no API.
fn roles_are_told_apart(api: &Process, workers: &[Process]) {
    assert!(
        metrics_role(api).contains("role=\"api\""),
        "{}",
        metrics_role(api)
    );
    assert!(metrics_role(api).contains("database=\"PostgreSQL\""));
    assert!(metrics_role(api).contains("files=\"s3\""));
    for w in workers {
        assert!(
            metrics_role(w).contains("role=\"worker\""),
            "{}",
            metrics_role(w)
        );
        // A worker serves no API.
        assert_eq!(w.get("/scenes").status(), StatusCode::NOT_FOUND);
    }
}

/// Exactly once: one checkpoint per job, every job run once except `killed_job`, which ran
/// twice (the second time on `survivor`, the only worker left).
fn each_job_ran_once_but_the_killed_one(
    api: &Process,
    jobs: &[String],
    killed_job: &str,
    survivor: &Process,
) {
    let checkpoints = api.get_json("/checkpoints?limit=100");
    let owners: Vec<&str> = checkpoints["checkpoints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["job"].as_str().unwrap())
        .collect();
    assert_eq!(owners.len(), 6, "{checkpoints}");
    assert_eq!(owners.iter().collect::<HashSet<_>>().len(), 6);
    for id in jobs {
        let job = api.get_json(&format!("/jobs/{id}"));
        let expected = if id == killed_job { 2 } else { 1 };
        assert_eq!(job["attempts"], expected, "{job}");
    }
    assert!(
        survivor.log().lines().any(|l| l.contains("job started")
            && l.contains(killed_job)
            && l.contains("attempt=2")),
        "the survivor took over the killed job:\n{}",
        survivor.log()
    );
}

/// No half checkpoint: every job's checkpoint is registered finished at its full budget and
/// its weights download; their ids.
fn every_checkpoint_is_whole(api: &Process, jobs: &[String]) -> Vec<String> {
    let mut checkpoint_ids = Vec::new();
    for id in jobs {
        let job = api.get_json(&format!("/jobs/{id}"));
        let checkpoint = job["output_checkpoint"].as_str().unwrap().to_owned();
        let detail = api.get_json(&format!("/checkpoints/{checkpoint}"));
        assert_eq!(detail["finished"], true, "{detail}");
        assert!(detail["steps"].as_u64().unwrap() >= STEPS, "{detail}");
        let weights = api.get(&format!("/checkpoints/{checkpoint}/weights"));
        assert_eq!(weights.status(), StatusCode::OK);
        assert!(!weights.bytes().unwrap().is_empty());
        checkpoint_ids.push(checkpoint);
    }
    checkpoint_ids
}

/// The API server's event streams of `jobs` saw every job's progress (though another process
/// ran them), and for `killed_job` both runs, the second starting past its checkpoint at
/// `checkpointed`.
fn streams_saw_every_run(
    jobs: &[String],
    mut streams: HashMap<String, std::thread::JoinHandle<Vec<(String, Value)>>>,
    killed_job: &str,
    checkpointed: u64,
    points: usize,
) {
    for id in jobs {
        let events = streams.remove(id).unwrap().join().unwrap();
        let progress: Vec<u64> = events
            .iter()
            .filter(|(name, _)| name == "progress")
            .map(|(_, e)| e["step"].as_u64().unwrap())
            .collect();
        assert!(
            !progress.is_empty(),
            "job {id}: no progress on the stream: {events:?}"
        );
        let last = events.last().unwrap();
        assert_eq!(
            (last.0.as_str(), last.1["job"]["status"].as_str()),
            ("status", Some("succeeded")),
            "{events:?}"
        );
        if *id == killed_job {
            let second_run = events
                .iter()
                .position(|(name, e)| {
                    name == "status" && e["job"]["attempts"] == 2 && e["job"]["status"] == "running"
                })
                .unwrap_or_else(|| panic!("no second run on the stream: {events:?}"));
            let first_report = events[second_run..]
                .iter()
                .find(|(name, _)| name == "progress")
                .map(|(_, e)| e["step"].as_u64().unwrap())
                .expect("the second run reported progress");
            assert!(
                first_report > checkpointed,
                "the second run started at {first_report}, before the checkpoint at {checkpointed}: {events:?}"
            );
            eprintln!(
                "killed job: checkpoint at {checkpointed}, second run's first report at {first_report}, {points} points in its series"
            );
        }
    }
}

/// Two /act replicas over the same store, the second (started here) with an empty data dir
/// in `replica_dir`, give the same π for the same request with each of `checkpoints`.
fn act_replicas_agree(
    api: &Process,
    database: &str,
    objects: &str,
    replica_dir: &std::path::Path,
    checkpoints: [&String; 2],
) {
    let replica = api_server("api-2", database, objects, replica_dir);
    assert_eq!(local_checkpoints(replica_dir), Vec::new());
    let frames: Vec<u8> = (0..4 * 36 * 36).map(|i| (i * 7 % 251) as u8).collect();
    let frames = base64::engine::general_purpose::STANDARD.encode(&frames);
    for checkpoint in checkpoints {
        let body = json!({"checkpoint": checkpoint, "frames_raw": frames, "goal": {"state": 10}});
        let answers: Vec<Value> = [api, &replica]
            .iter()
            .map(|server| server.post_json("/act", &body, StatusCode::OK))
            .collect();
        assert_eq!(
            answers[0]["probabilities"], answers[1]["probabilities"],
            "{answers:?}"
        );
        assert_eq!(answers[0]["value"], answers[1]["value"]);
        assert_eq!(answers[0]["checkpoint"], json!(checkpoint));
        assert!(
            local_checkpoints(replica_dir).contains(&(checkpoint.clone(), true)),
            "the replica fetched {checkpoint}"
        );
    }
}

/// Index of the first line of `log` holding every one of `words`.
fn line_of(log: &str, words: &[&str]) -> Option<usize> {
    log.lines()
        .position(|l| words.iter().all(|w| l.contains(w)))
}

const OUTAGE_STEPS: u64 = 8000;

#[test]
fn a_database_outage_stops_the_workers_job_which_is_requeued_by_its_lease_and_resumes_once() {
    let Some((database, objects)) = shared_store().filter(|_| Outage::available(Server::Postgres))
    else {
        return;
    };
    let started = Instant::now();
    let data: Vec<tempfile::TempDir> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    let api = api_server("api", &database, &objects, data[0].path());
    let mut worker = worker("worker", &database, &objects, data[1].path());
    let worker_name = format!("worker-{}-0", worker.pid());
    let lease = Duration::from_secs(3);

    let scene_id = api.upload_tiny_with_goals(&[3, 10]);
    let id = train(&api, &scene_id, OUTAGE_STEPS);
    let checkpointed = checkpointed_first_run(&api, &id, &worker_name);

    // The whole server goes, for longer than the lease: every connection is cut and new ones
    // are refused.
    let mut outage = Outage::start(Server::Postgres);
    // Unable to renew its lease, the worker stops the job itself (before the lease can run
    // out and another claim could start it), and stays up.
    let log = worker.wait_for_log(
        &[&id, "could not renew the job's lease; stopping it"],
        Duration::from_secs(30),
    );
    assert!(worker.is_running(), "{log}");
    servers::wait_until_elapsed(outage.since(), lease + Duration::from_secs(1));
    assert!(worker.is_running(), "{}", worker.log());
    assert!(
        line_of(&worker.log(), &["job started", &id, "attempt=2"]).is_none(),
        "no second run while the database is down:\n{}",
        worker.log()
    );
    outage.end();

    // Requeued by its expired lease and claimed again by the same worker, which still claims;
    // every look at the row shows one worker (or none, while queued) on it. The second run's
    // row starts at the checkpoint (from scratch its first step would be REPORT_EVERY).
    let mut second_run_from = None;
    let finished = poll(Duration::from_secs(120), || {
        let response = api
            .http
            .get(format!("{}/jobs/{id}", api.url))
            .send()
            .ok()
            .filter(|r| r.status() == StatusCode::OK);
        if let Some(response) = response {
            let row: Value = response.json().unwrap();
            assert!(
                row["worker"].is_null() || row["worker"] == json!(worker_name),
                "{row}"
            );
            if row["status"] == "running" && row["attempts"] == 2 && second_run_from.is_none() {
                second_run_from = Some(row["step"].as_u64().unwrap());
            }
            if ended(&row) {
                return Ok(row);
            }
        }
        Err(format!(
            "the job did not finish after the outage:\n{}",
            worker.log()
        ))
    });
    let log = worker.log();
    assert_eq!(finished["status"], "succeeded", "{finished}\n{log}");
    let second_run_from = second_run_from.expect("the second run was seen running");
    assert!(
        second_run_from >= checkpointed,
        "the second run started at step {second_run_from}, before the checkpoint at {checkpointed}"
    );
    assert_eq!(finished["attempts"], 2, "{finished}\n{log}");
    assert!(worker.is_running(), "{log}");

    runs_never_overlapped(&log, &id);
    let points = resumed_once_into_one_checkpoint(&api, &id, &finished, checkpointed);
    eprintln!(
        "outage test took {:?}: checkpoint at {checkpointed} before the outage, second run from {second_run_from}, {} points",
        started.elapsed(),
        points
    );
}

/// In a worker's `log`, job `id`'s first run was over (stopped for its lease) before the
/// second began, each began once, and the job succeeded once.
fn runs_never_overlapped(log: &str, id: &str) {
    let first_start = line_of(log, &["job started", id, "attempt=1"]).expect("first run");
    let first_stop = line_of(log, &["stopped a job whose lease was lost", id])
        .unwrap_or_else(|| panic!("the first run stopped for its lease:\n{log}"));
    let second_start = line_of(log, &["job started", id, "attempt=2"])
        .unwrap_or_else(|| panic!("a second run:\n{log}"));
    assert!(
        first_start < first_stop && first_stop < second_start,
        "runs overlap:\n{log}"
    );
    assert_eq!(log.matches("job started").count(), 2, "{log}");
    assert_eq!(
        log.lines()
            .filter(|l| l.contains("job ended") && l.contains("succeeded"))
            .count(),
        1,
        "{log}"
    );
}

/// Job `id`, `finished` after an outage that stopped it past its checkpoint at
/// `checkpointed`: resumed, not restarted (the series runs up without a repeat, where a
/// restart would report REPORT_EVERY again, with points from both sides of the checkpoint),
/// into one checkpoint finished at the full budget. How many points its series has.
fn resumed_once_into_one_checkpoint(
    api: &Process,
    id: &str,
    finished: &Value,
    checkpointed: u64,
) -> usize {
    let series = api.get_json(&format!("/jobs/{id}/metrics"));
    let steps = common::series_steps(&series);
    assert!(steps.last() >= Some(&OUTAGE_STEPS), "{steps:?}");
    assert!(
        steps.iter().any(|&s| s <= checkpointed) && steps.iter().any(|&s| s > checkpointed),
        "{steps:?}"
    );

    // One checkpoint, finished at the full budget.
    let checkpoints = api.get_json("/checkpoints?limit=100");
    let all = checkpoints["checkpoints"].as_array().unwrap();
    assert_eq!(all.len(), 1, "{checkpoints}");
    assert_eq!(all[0]["job"], json!(id));
    let detail = api.get_json(&format!(
        "/checkpoints/{}",
        finished["output_checkpoint"].as_str().unwrap()
    ));
    assert_eq!(detail["finished"], true, "{detail}");
    assert!(
        detail["steps"].as_u64().unwrap() >= OUTAGE_STEPS,
        "{detail}"
    );
    steps.len()
}

/// Whether `bytes` is a whole safetensors file: its header's length, the header (JSON), and
/// exactly the data its tensors' offsets span.
fn whole_safetensors(bytes: &[u8]) -> bool {
    let Some(length) = bytes.get(..8) else {
        return false;
    };
    let length = u64::from_le_bytes(length.try_into().unwrap()) as usize;
    let Some(header) = bytes.get(8..8 + length) else {
        return false;
    };
    let Ok(Value::Object(header)) = serde_json::from_slice::<Value>(header) else {
        return false;
    };
    let end = header
        .values()
        .filter_map(|t| t["data_offsets"][1].as_u64())
        .max()
        .unwrap_or(0) as usize;
    !header.is_empty() && bytes.len() == 8 + length + end
}

/// What the readers of a checkpoint got while a test ran: GETs of its detail and weights and
/// `/act` with it, over and over on their own thread until the handle is told to stop.
struct Readers {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<HashMap<String, usize>>,
}

impl Readers {
    /// Reads `checkpoints` on `url` until [`Readers::finish`]; panics on a 200 that answers a
    /// partial checkpoint (weights that are not a whole file, a π that is not a distribution).
    fn start(url: &str, checkpoints: Vec<String>) -> Readers {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (url, done) = (url.to_owned(), stop.clone());
        let frames = base64::engine::general_purpose::STANDARD.encode(
            (0..4 * 36 * 36)
                .map(|i| (i * 7 % 251) as u8)
                .collect::<Vec<u8>>(),
        );
        let thread = std::thread::spawn(move || {
            let http = reqwest::blocking::Client::builder()
                .timeout(Duration::from_secs(60))
                .build()
                .unwrap();
            let mut seen: HashMap<String, usize> = HashMap::new();
            while !done.load(std::sync::atomic::Ordering::SeqCst) {
                for id in &checkpoints {
                    let weights = http.get(format!("{url}/checkpoints/{id}/weights")).send();
                    if let Ok(response) = weights {
                        let status = response.status();
                        if status == StatusCode::OK {
                            let bytes = response.bytes().unwrap_or_default();
                            assert!(
                                whole_safetensors(&bytes),
                                "checkpoint {id}: partial weights ({} bytes)",
                                bytes.len()
                            );
                        }
                        *seen.entry(format!("weights {status}")).or_default() += 1;
                    }
                    let detail = http.get(format!("{url}/checkpoints/{id}")).send();
                    if let Ok(response) = detail {
                        let status = response.status();
                        if status == StatusCode::OK {
                            let detail: Value = response.json().unwrap();
                            assert!(detail["meta"].is_object(), "checkpoint {id}: {detail}");
                        }
                        *seen.entry(format!("detail {status}")).or_default() += 1;
                    }
                    let body =
                        json!({"checkpoint": id, "frames_raw": frames, "goal": {"state": 10}});
                    if let Ok(response) = http.post(format!("{url}/act")).json(&body).send() {
                        let status = response.status();
                        if status == StatusCode::OK {
                            let answer: Value = response.json().unwrap();
                            let total: f64 = answer["probabilities"]
                                .as_array()
                                .unwrap_or_else(|| panic!("checkpoint {id}: {answer}"))
                                .iter()
                                .map(|p| p.as_f64().unwrap())
                                .sum();
                            assert!((total - 1.0).abs() < 1e-3, "checkpoint {id}: {answer}");
                        }
                        *seen.entry(format!("act {status}")).or_default() += 1;
                    }
                }
                std::thread::sleep(Duration::from_millis(100));
            }
            seen
        });
        Readers { stop, thread }
    }

    /// Stops them; how many answers of each kind they got.
    fn finish(self) -> HashMap<String, usize> {
        self.stop.store(true, std::sync::atomic::Ordering::SeqCst);
        self.thread
            .join()
            .expect("no reader saw a partial checkpoint")
    }
}

#[test]
fn an_object_store_outage_requeues_the_running_job_which_resumes_once_from_its_last_published_checkpoint(
) {
    let Some((database, objects)) = shared_store().filter(|_| Outage::available(Server::S3)) else {
        return;
    };
    let started = Instant::now();
    let data: Vec<tempfile::TempDir> = (0..2).map(|_| tempfile::tempdir().unwrap()).collect();
    let api = api_server("api", &database, &objects, data[0].path());
    let worker = worker("worker", &database, &objects, data[1].path());
    let worker_name = format!("worker-{}-0", worker.pid());
    let lease = Duration::from_secs(3);
    let scene_id = api.upload_tiny_with_goals(&[3, 10]);

    // A checkpoint finished before the outage, read throughout beside the running job's.
    let earlier = api.wait_for_job(&train(&api, &scene_id, CHECKPOINT_EVERY), ended);
    assert_eq!(
        earlier["status"],
        "succeeded",
        "{earlier}\n{}",
        worker.log()
    );
    let earlier_checkpoint = earlier["output_checkpoint"].as_str().unwrap().to_owned();
    let earlier_weights = api
        .get(&format!("/checkpoints/{earlier_checkpoint}/weights"))
        .bytes()
        .unwrap();
    assert!(whole_safetensors(&earlier_weights));

    let id = train(&api, &scene_id, OUTAGE_STEPS);
    let output = api.get_json(&format!("/jobs/{id}"))["output_checkpoint"]
        .as_str()
        .unwrap()
        .to_owned();
    let readers = Readers::start(&api.url, vec![earlier_checkpoint.clone(), output.clone()]);
    let published_before = checkpointed_first_run(&api, &id, &worker_name);

    // The S3 server goes: the job's next publish (a checkpoint's, or the last one's if it
    // finishes first) fails once the object store client's retries give up. The job goes back
    // to the queue, and the worker, up all along, claims nothing while the store is down.
    let mut outage = Outage::start(Server::S3);
    let requeued = "the job goes back to the queue";
    let log = worker.wait_for_log(&[&id, requeued], Duration::from_secs(240));
    let requeued_after = outage.since().elapsed();
    assert!(
        line_of(&log, &["could not publish a checkpoint", &id]).is_some(),
        "a publish failed:\n{log}"
    );
    let requeued = api.get_json(&format!("/jobs/{id}"));
    assert_eq!(requeued["status"], "queued", "{requeued}\n{log}");
    // Wound back to the last checkpoint it published (one may have landed as the server went).
    let resume_from = requeued["checkpoint_step"].as_u64().unwrap();
    assert!(resume_from >= published_before, "{requeued}");
    assert_eq!(requeued["step"].as_u64(), Some(resume_from), "{requeued}");
    // Down past the lease after that: still queued, never claimed again meanwhile.
    let past_the_lease = requeued_after + lease + Duration::from_secs(1);
    servers::wait_until_elapsed(outage.since(), past_the_lease);
    let waiting = api.get_json(&format!("/jobs/{id}"));
    assert_eq!(
        (waiting["status"].as_str(), waiting["attempts"].as_u64()),
        (Some("queued"), Some(1)),
        "{waiting}\n{}",
        worker.log()
    );
    assert!(line_of(&worker.log(), &["job started", &id, "attempt=2"]).is_none());
    outage.end();
    eprintln!(
        "{:?} in: S3 back (the job was requeued {requeued_after:?} into the outage, at step {resume_from})",
        started.elapsed()
    );

    claimed_once_more_and_resumed(&api, &worker, &id, &output, resume_from);

    // The readers saw whole checkpoints or none: the earlier one as it was, the job's the
    // version its worker wrote last.
    std::thread::sleep(Duration::from_secs(1));
    let seen = readers.finish();
    let weights = |id: &str| {
        api.get(&format!("/checkpoints/{id}/weights"))
            .bytes()
            .unwrap()
    };
    assert!(weights(&earlier_checkpoint) == earlier_weights);
    let written = data[1].path().join("checkpoints").join(&output);
    let written = std::fs::read(written.join("weights.safetensors")).unwrap();
    assert!(
        weights(&output).as_ref() == written.as_slice(),
        "the job's weights are those its worker wrote last"
    );
    assert!(seen.get("act 200 OK").is_some_and(|&n| n > 0), "{seen:?}");
    eprintln!(
        "S3 outage test took {:?}: published at {published_before} before the outage, resumed once from {resume_from}; readers saw {seen:?}",
        started.elapsed()
    );
}

/// Job `id`, requeued with its checkpoint at `resume_from`: claimed once more by `worker`,
/// resumed from that checkpoint (points from both runs), and finished into `output` at its
/// full budget.
fn claimed_once_more_and_resumed(
    api: &Process,
    worker: &Process,
    id: &str,
    output: &str,
    resume_from: u64,
) {
    let finished = api.wait_for_job(id, ended);
    let log = worker.log();
    assert_eq!(finished["status"], "succeeded", "{finished}\n{log}");
    assert_eq!(finished["attempts"], 2, "{finished}\n{log}");
    assert_eq!(
        log.lines()
            .filter(|l| l.contains("job started") && l.contains(id))
            .count(),
        2,
        "{log}"
    );
    let steps = common::series_steps(&api.get_json(&format!("/jobs/{id}/metrics")));
    assert!(steps.last() >= Some(&OUTAGE_STEPS), "{steps:?}");
    assert!(
        steps.iter().any(|&s| s <= resume_from) && steps.iter().any(|&s| s > resume_from),
        "points from both runs: {steps:?}"
    );
    let detail = api.get_json(&format!("/checkpoints/{output}"));
    assert_eq!(detail["finished"], true, "{detail}");
    assert!(
        detail["steps"].as_u64().unwrap() >= OUTAGE_STEPS,
        "{detail}"
    );
}

fn killed_checkpoint(api: &Process, job: &str) -> String {
    api.get_json(&format!("/jobs/{job}"))["output_checkpoint"]
        .as_str()
        .unwrap()
        .to_owned()
}

/// `hausr serve` and `hausr worker` on a fresh data dir with `configure`'s flags, each run to
/// its exit: each must fail, saying `says` and not `secret`.
fn refused_at_start_up(configure: impl Fn(Spawn) -> Spawn, says: &str, secret: &str) {
    let data = tempfile::tempdir().unwrap();
    for args in [
        vec!["serve", "--addr", "127.0.0.1:0", "--no-demo"],
        vec!["worker"],
    ] {
        let spawn = Spawn::new(args[0], &args)
            .arg("--data-dir")
            .arg(data.path());
        let (status, output) = configure(spawn).run_to_exit(Duration::from_secs(60));
        assert!(!status.success(), "{args:?}: {output}");
        assert!(output.contains(says), "{args:?}: {output}");
        assert!(!output.contains(secret), "{args:?}: {output}");
    }
}

#[test]
fn an_unreachable_database_stops_start_up_with_its_name_and_url_without_the_password() {
    // Nothing listens on the discard port of the loopback: refused at once.
    refused_at_start_up(
        |spawn| {
            spawn
                .arg("--database-url")
                .arg("postgres://hausr:s3cret@127.0.0.1:9/hausr")
        },
        "PostgreSQL at postgres://hausr:***@127.0.0.1:9/hausr is unreachable",
        "s3cret",
    );
}

#[test]
fn an_unreachable_object_store_stops_start_up_naming_it_without_secrets() {
    // Nothing listens on the discard port of the loopback: refused at once.
    refused_at_start_up(
        |spawn| {
            spawn
                .arg("--object-store")
                .arg("s3://hausr-nowhere/some/prefix")
                .env("AWS_ENDPOINT_URL", "http://127.0.0.1:9")
                .env("AWS_ALLOW_HTTP", "true")
                .env("AWS_REGION", "us-east-1")
                .env("AWS_ACCESS_KEY_ID", "hausr")
                .env("AWS_SECRET_ACCESS_KEY", "s3cret-key")
        },
        "object store s3://hausr-nowhere/some/prefix is unreachable",
        "s3cret-key",
    );
    // Nor is a URL of another kind.
    refused_at_start_up(
        |spawn| spawn.arg("--object-store").arg("ftp://user:pw@host/x"),
        "unsupported object store URL ftp://user:***@host/x",
        "user:pw",
    );
}
