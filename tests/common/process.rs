//! The one harness for tests that run the `hausr` binary as a real process: spawn it with
//! arguments and environment on port 0, read the `hausr listening on http://ADDR` line it
//! prints, talk to it over blocking HTTP, and SIGKILL or stop it. Its stdout (the log) is kept
//! for failure messages. Dropping a [`Process`] kills it, so a failing test leaves nothing
//! running.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use reqwest::blocking::{Client, Response};
use reqwest::StatusCode;
use serde_json::Value;

/// How long a process may take to print its address (the demo scene renders first).
const START_TIMEOUT: Duration = Duration::from_secs(120);

/// A `hausr` command line to run.
pub struct Spawn {
    command: Command,
    name: String,
}

impl Spawn {
    /// `hausr ARGS…` with a quiet, colourless log, no API token from the environment, and no
    /// start-up measurement of the presets' speeds (see [`Spawn::calibrating`]).
    pub fn new(name: &str, args: &[&str]) -> Spawn {
        let mut command = Command::new(env!("CARGO_BIN_EXE_hausr"));
        command
            .args(args)
            .env("RUST_LOG", "hausr=info")
            .env("NO_COLOR", "1")
            .env_remove("HAUSR_API_TOKEN")
            .env_remove("DATABASE_URL")
            .env("HAUSR_NO_CALIBRATE", "1")
            .stdin(Stdio::null());
        Spawn {
            command,
            name: name.to_owned(),
        }
    }

    /// Lets `hausr serve` measure the presets' speeds at start-up, as it does by default.
    pub fn calibrating(mut self) -> Spawn {
        self.command.env_remove("HAUSR_NO_CALIBRATE");
        self
    }

    pub fn arg(mut self, arg: impl AsRef<std::ffi::OsStr>) -> Spawn {
        self.command.arg(arg);
        self
    }

    pub fn args(mut self, args: &[&str]) -> Spawn {
        self.command.args(args);
        self
    }

    pub fn env(mut self, key: &str, value: impl AsRef<std::ffi::OsStr>) -> Spawn {
        self.command.env(key, value);
        self
    }

    /// Starts it and waits for its address; panics with its output when it prints none.
    pub fn start(mut self) -> Process {
        let mut child = self
            .command
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("hausr starts");
        let stdout = child.stdout.take().unwrap();
        let log = Arc::new(Mutex::new(String::new()));
        let (found, address) = mpsc::channel();
        let sink = log.clone();
        // Drains stdout for the process's whole life: a full pipe would block its logging.
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(url) = line.strip_prefix("hausr listening on ") {
                    let _ = found.send(url.trim().to_owned());
                }
                let mut log = sink.lock().unwrap();
                log.push_str(&line);
                log.push('\n');
            }
        });
        let url = match address.recv_timeout(START_TIMEOUT) {
            Ok(url) => url,
            Err(_) => {
                let _ = child.kill();
                panic!(
                    "{} printed no address; its output:\n{}",
                    self.name,
                    log.lock().unwrap()
                );
            }
        };
        Process {
            child,
            name: self.name,
            url,
            log,
            http: Client::builder()
                .timeout(Duration::from_secs(60))
                .build()
                .unwrap(),
        }
    }

    /// Runs it to its exit (a start-up that must fail), with stdout and stderr together.
    pub fn run_to_exit(mut self, timeout: Duration) -> (ExitStatus, String) {
        let mut child = self
            .command
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("hausr starts");
        let deadline = Instant::now() + timeout;
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            if Instant::now() > deadline {
                let _ = child.kill();
                panic!("{} did not exit within {timeout:?}", self.name);
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let output = child.wait_with_output().unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        );
        (status, text)
    }
}

/// A running `hausr` process.
pub struct Process {
    child: Child,
    name: String,
    /// `http://ADDR`.
    pub url: String,
    log: Arc<Mutex<String>>,
    pub http: Client,
}

impl Process {
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Everything it has written on stdout so far.
    pub fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    pub fn get(&self, path: &str) -> Response {
        self.http
            .get(format!("{}{path}", self.url))
            .send()
            .unwrap_or_else(|e| panic!("{}: GET {path}: {e}\n{}", self.name, self.log()))
    }

    pub fn get_json(&self, path: &str) -> Value {
        let response = self.get(path);
        assert_eq!(
            response.status(),
            StatusCode::OK,
            "{}: GET {path}",
            self.name
        );
        response.json().unwrap()
    }

    pub fn post(&self, path: &str, content_type: &str, body: Vec<u8>) -> Response {
        self.http
            .post(format!("{}{path}", self.url))
            .header("content-type", content_type)
            .body(body)
            .send()
            .unwrap_or_else(|e| panic!("{}: POST {path}: {e}\n{}", self.name, self.log()))
    }

    /// Uploads the tiny scene and registers `goals` of it; the scene's id.
    pub fn upload_tiny_with_goals(&self, goals: &[usize]) -> String {
        let scene = self.post("/scenes", "application/zip", super::tiny_zip().to_vec());
        assert_eq!(scene.status(), StatusCode::CREATED, "{}", self.name);
        let scene: Value = scene.json().unwrap();
        let id = scene["id"].as_str().unwrap().to_owned();
        for state in goals {
            self.post_json(
                &format!("/scenes/{id}/goals"),
                &serde_json::json!({ "state": state }),
                StatusCode::CREATED,
            );
        }
        id
    }

    /// POSTs JSON and expects `status`; returns the body.
    pub fn post_json(&self, path: &str, body: &Value, status: StatusCode) -> Value {
        let response = self.post(path, "application/json", body.to_string().into_bytes());
        let got = response.status();
        let text = response.text().unwrap_or_default();
        assert_eq!(got, status, "{}: POST {path} {body}: {text}", self.name);
        serde_json::from_str(&text).unwrap_or(Value::Null)
    }

    pub fn healthy(&self) -> bool {
        let health = self.get("/healthz");
        health.status() == StatusCode::OK && health.json::<Value>().unwrap()["status"] == "ok"
    }

    /// Polls the job until `done` holds (five minutes at most).
    pub fn wait_for_job(&self, job: &str, done: impl Fn(&Value) -> bool) -> Value {
        poll(Duration::from_secs(300), || {
            let current = self.get_json(&format!("/jobs/{job}"));
            if done(&current) {
                return Ok(current);
            }
            Err(format!("job never got there: {current}\n{}", self.log()))
        })
    }

    /// Waits until its log has a line with every one of `words`; the log.
    pub fn wait_for_log(&self, words: &[&str], within: Duration) -> String {
        poll(within, || {
            let log = self.log();
            if log.lines().any(|l| words.iter().all(|w| l.contains(w))) {
                return Ok(log);
            }
            Err(format!(
                "no line with {words:?} in {}'s log within {within:?}:\n{log}",
                self.name
            ))
        })
    }

    /// The process's id, for signals.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether it has not exited.
    pub fn is_running(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// SIGKILL (what `Child::kill` sends on Unix): no handler runs, nothing is flushed.
    pub fn kill(mut self) {
        self.child.kill().expect("the process can be killed");
        self.child.wait().expect("the killed process is reaped");
    }

    /// SIGTERM, then waits for a clean exit (`grace` at most, then SIGKILL).
    pub fn stop(mut self, grace: Duration) -> Option<ExitStatus> {
        // SAFETY: kill(2) on our own child's pid, which has not been reaped yet.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if let Some(status) = self.child.try_wait().unwrap() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        None
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Tries `attempt` every 50 ms until it gives a value; past `within`, panics with what its
/// last try said.
pub fn poll<T>(within: Duration, mut attempt: impl FnMut() -> Result<T, String>) -> T {
    let deadline = Instant::now() + within;
    loop {
        match attempt() {
            Ok(value) => return value,
            Err(why) => assert!(Instant::now() < deadline, "{why}"),
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Whether a job's status will not change any more.
pub fn ended(job: &Value) -> bool {
    matches!(
        job["status"].as_str(),
        Some("succeeded" | "failed" | "cancelled")
    )
}

/// Reads a job's Server-Sent Events stream to its end (the job's final status) on a thread;
/// the handle returns every `(event name, data)` received.
pub fn collect_events(http: &Client, url: String) -> std::thread::JoinHandle<Vec<(String, Value)>> {
    let http = http.clone();
    std::thread::spawn(move || {
        let response = http
            .get(&url)
            .timeout(Duration::from_secs(600))
            .send()
            .unwrap_or_else(|e| panic!("GET {url}: {e}"));
        assert_eq!(response.status(), StatusCode::OK, "GET {url}");
        let mut events = Vec::new();
        let mut name = String::new();
        for line in BufReader::new(response).lines() {
            let Ok(line) = line else { break };
            if let Some(event) = line.strip_prefix("event:") {
                name = event.trim().to_owned();
            } else if let Some(data) = line.strip_prefix("data:") {
                let data = serde_json::from_str(data.trim()).unwrap_or(Value::Null);
                events.push((std::mem::take(&mut name), data));
            }
        }
        events
    })
}
