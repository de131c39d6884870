//! The web page end to end, in a real browser: headless Chromium (Debian's `chromium`) driven
//! through `chromedriver` (`chromium-driver`) against the real server, with real (tiny) jobs
//! running. It checks that the jobs list shows a running job and its progress advancing, that
//! the job page draws live curves and another job's beside them, that an evaluation's per-goal
//! chart draws the API's success and SPL per goal beside the random walk's, that a multi-room
//! job's page has a row per room, that a scene's thumbnails load and a click makes a goal, that
//! uploading works, that the start-work form shows the API's own message for a refused
//! request, that a cancel from the list stops a job, that a server with a token asks for it
//! once, and that the browser logged no console errors. A screenshot of each page is kept in
//! `target/e2e-screenshots/`.
//!
//! Without the browser the test fails and says what to install; `HAUSR_SKIP_BROWSER=1` skips
//! it instead. `HAUSR_CHROMIUM` and `HAUSR_CHROMEDRIVER` override where they are looked for.

use crate::common;
mod webdriver;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::common::process::{Process, Spawn};
use hausr::scene::render::{generate, RenderOptions};
use hausr::scene::Scene;
use serde_json::{json, Value};
use webdriver::{Browser, ENTER};

const DESKTOP: (u32, u32) = (1280, 900);
const PHONE: (u32, u32) = (390, 844);
const WAIT: Duration = Duration::from_secs(60);

/// Training settings small enough for a two-core machine (the API tests' `quick`).
fn quick(overrides: Value) -> Value {
    let mut config = json!({
        "resolution": 36,
        "agents": 4,
        "epochs": 1,
        "device": "cpu",
        "threads": 1,
        "report_every": 320,
        "checkpoint_every": 640,
        "lambda_warmup_iterations": 40,
        // Goal 20 stays unseen: never drawn as an auxiliary goal, so the evaluation marks it so.
        "held_out_goals": [20],
        "net": common::tiny_net_json()
    });
    for (key, value) in overrides.as_object().unwrap() {
        config[key] = value.clone();
    }
    config
}

fn screenshot_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("target"));
    let dir = target.join("e2e-screenshots");
    std::fs::create_dir_all(&dir).expect("creating the screenshot folder");
    let _ = std::fs::remove_file(dir.join("failure.png"));
    dir
}

/// The `tiny` layout (40 states) at 64×48, as a native zip file, and state 7's view as a PNG
/// (an image to register a goal from).
fn tiny_files(dir: &Path) -> (PathBuf, PathBuf) {
    let options = RenderOptions {
        width: 64,
        height: 48,
        ..RenderOptions::default()
    };
    let scene = generate("tiny", &options).expect("the tiny layout renders");
    let zip = dir.join("tiny.zip");
    scene.save(&zip).expect("the scene saves");
    let png = dir.join("state-7.png");
    scene.view(7).save(&png).expect("the view saves");
    (zip, png)
}

/// The real server on a free port over a fresh data dir, serving `static/`.
/// A `hausr serve` process (see [`common::process`]) on a data dir of its own.
struct Server {
    process: Process,
    url: String,
    token: Option<String>,
    _data: tempfile::TempDir,
}

impl Server {
    fn start(workers: usize, token: Option<&str>) -> Server {
        let data = tempfile::tempdir().unwrap();
        let mut spawn = Spawn::new(
            "hausr serve",
            &[
                "serve",
                "--addr",
                "127.0.0.1:0",
                "--no-demo",
                "--job-threads",
                "1",
            ],
        )
        .arg("--workers")
        .arg(workers.to_string())
        .arg("--data-dir")
        .arg(data.path())
        .arg("--static-dir")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("static"));
        match token {
            Some(token) => spawn = spawn.env("HAUSR_API_TOKEN", token),
            // The main server measures the presets' speeds, so the form can show their times.
            None => spawn = spawn.calibrating(),
        }
        let process = spawn.start();
        let url = process.url.clone();
        Server {
            process,
            url,
            token: token.map(str::to_owned),
            _data: data,
        }
    }

    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::blocking::RequestBuilder {
        let builder = self
            .process
            .http
            .request(method, format!("{}{path}", self.url));
        match &self.token {
            Some(token) => builder.bearer_auth(token),
            None => builder,
        }
    }

    fn get(&self, path: &str) -> Value {
        let response = self.request(reqwest::Method::GET, path).send().unwrap();
        assert!(
            response.status().is_success(),
            "GET {path}: {}",
            response.status()
        );
        response.json().unwrap()
    }

    /// POSTs JSON; returns (status, body).
    fn post(&self, path: &str, body: &Value) -> (u16, Value) {
        let response = self
            .request(reqwest::Method::POST, path)
            .json(body)
            .send()
            .unwrap();
        let status = response.status().as_u16();
        (status, response.json().unwrap_or(Value::Null))
    }

    fn upload_scene(&self, zip: &Path) -> String {
        let response = self
            .request(reqwest::Method::POST, "/scenes")
            .header("content-type", "application/zip")
            .body(std::fs::read(zip).unwrap())
            .send()
            .unwrap();
        assert_eq!(response.status().as_u16(), 201);
        response.json::<Value>().unwrap()["id"]
            .as_str()
            .unwrap()
            .to_owned()
    }

    fn submit(&self, body: Value) -> Value {
        let (status, job) = self.post("/jobs", &body);
        assert_eq!(status, 202, "submitting {body}: {job}");
        job
    }

    fn wait_job(&self, id: &str, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + Duration::from_secs(240);
        loop {
            let job = self.get(&format!("/jobs/{id}"));
            if done(&job) {
                return job;
            }
            assert!(
                job["status"] != "failed",
                "job {id} failed while waiting for {what}: {job}"
            );
            assert!(
                Instant::now() < deadline,
                "timed out waiting for {what}: {job}"
            );
            std::thread::sleep(Duration::from_millis(300));
        }
    }

    /// SIGTERM: running jobs checkpoint and stop, then the process exits cleanly.
    fn stop(self) {
        let status = self.process.stop(Duration::from_secs(40));
        assert!(
            status.is_some_and(|s| s.success()),
            "the server shuts down cleanly: {status:?}"
        );
    }
}

fn succeeded(job: &Value) -> bool {
    job["status"] == "succeeded"
}

/// The page under test with its console log collected as it goes.
struct Page {
    browser: Browser,
    base: String,
    shots: PathBuf,
    errors: Vec<String>,
    size: (u32, u32),
}

impl Page {
    fn open(&mut self, route: &str) {
        let url = format!("{}/{route}", self.base);
        // A fresh document each time (a hash change alone would keep the old page's state).
        self.browser.goto("about:blank").unwrap();
        self.browser
            .goto(&url)
            .unwrap_or_else(|e| panic!("opening {url}: {e}"));
        self.wait("the page to start", "return document.readyState === 'complete' && !!(document.querySelector('nav.main-nav a[aria-current]') || document.querySelector('#main > *'));", vec![]);
    }

    fn wait(&self, what: &str, script: &str, args: Vec<Value>) -> Value {
        self.browser
            .wait_for(what, WAIT, script, args)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    fn js(&self, script: &str, args: Vec<Value>) -> Value {
        self.browser
            .execute(script, args)
            .unwrap_or_else(|e| panic!("running {script}: {e}"))
    }

    fn element(&self, css: &str) -> String {
        self.browser
            .wait_element(css, WAIT)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    fn click(&self, css: &str) {
        let element = self.element(css);
        // Clear of the sticky header (chromedriver does not scroll what is already in view).
        self.js(
            "document.querySelector(arguments[0]).scrollIntoView({block: 'center'});",
            vec![json!(css)],
        );
        self.browser
            .click(&element)
            .unwrap_or_else(|e| panic!("clicking {css}: {e}"));
    }

    fn type_into(&self, css: &str, text: &str) {
        let element = self.element(css);
        self.browser.clear(&element).ok();
        self.browser
            .send_keys(&element, text)
            .unwrap_or_else(|e| panic!("typing into {css}: {e}"));
    }

    fn resize(&mut self, size: (u32, u32)) {
        self.size = size;
        self.browser.set_window_size(size.0, size.1).unwrap();
    }

    fn shot(&mut self, name: &str) {
        let path = self.shots.join(format!("{name}.png"));
        // Let the last repaint and image decodes land.
        std::thread::sleep(Duration::from_millis(300));
        self.browser
            .screenshot_page(&path, 6000)
            .unwrap_or_else(|e| panic!("screenshot {name}: {e}"));
    }

    /// Keeps the browser's errors so far, except those matching one of `allowed`.
    fn collect_console(&mut self, allowed: &[&str]) {
        for entry in self.browser.console_log().unwrap_or_default() {
            let level = entry["level"].as_str().unwrap_or("");
            let message = entry["message"].as_str().unwrap_or("").to_owned();
            if level == "SEVERE" && !allowed.iter().any(|a| message.contains(a)) {
                self.errors.push(message);
            }
        }
    }

    fn assert_no_console_errors(&mut self, phase: &str) {
        self.collect_console(&[]);
        assert!(
            self.errors.is_empty(),
            "the browser logged errors ({phase}):\n{}",
            self.errors.join("\n")
        );
    }
}

impl Drop for Page {
    /// After a failed assertion: keep a picture of what the page showed, and its console.
    fn drop(&mut self) {
        if std::thread::panicking() {
            let path = self.shots.join("failure.png");
            if let Ok(png) = self.browser.screenshot() {
                let _ = std::fs::write(&path, png);
                eprintln!("the page at the failure: {}", path.display());
            }
            if let Ok(url) = self.browser.execute("return location.href;", vec![]) {
                eprintln!("its address: {url}");
            }
            self.collect_console(&[]);
            for error in &self.errors {
                eprintln!("console: {error}");
            }
        }
    }
}

fn browser_binaries() -> Option<(PathBuf, PathBuf)> {
    if std::env::var("HAUSR_SKIP_BROWSER").is_ok_and(|v| v == "1") {
        eprintln!("skipping the browser test: HAUSR_SKIP_BROWSER=1");
        return None;
    }
    let chromium = webdriver::find_executable(
        "HAUSR_CHROMIUM",
        &[
            "/usr/bin/chromium",
            "chromium",
            "chromium-browser",
            "google-chrome",
        ],
    );
    let driver = webdriver::find_executable(
        "HAUSR_CHROMEDRIVER",
        &["/usr/bin/chromedriver", "chromedriver"],
    );
    match (chromium, driver) {
        (Some(chromium), Some(driver)) => Some((chromium, driver)),
        (chromium, driver) => {
            let missing: Vec<&str> = [
                chromium.is_none().then_some("chromium"),
                driver.is_none().then_some("chromedriver"),
            ]
            .into_iter()
            .flatten()
            .collect();
            panic!(
                "the browser test needs headless Chromium and chromedriver; not found: {}. \
                 Install Debian's packages `chromium` and `chromium-driver` (`make deps` does), \
                 point HAUSR_CHROMIUM / HAUSR_CHROMEDRIVER at them, or set HAUSR_SKIP_BROWSER=1 \
                 to skip this test.",
                missing.join(" and ")
            )
        }
    }
}

fn start_browser(chromium: &Path, driver: &Path, shots: &Path, base: &str, log: &str) -> Page {
    let browser = Browser::start(chromium, driver, &shots.join(log))
        .unwrap_or_else(|e| panic!("starting the browser: {e}"));
    let mut page = Page {
        browser,
        base: base.to_owned(),
        shots: shots.to_path_buf(),
        errors: Vec::new(),
        size: DESKTOP,
    };
    page.resize(DESKTOP);
    page
}

/// One browser tour at a time: each runs a server with jobs, and CI has two cores.
static ONE_TOUR_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_tour_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_TOUR_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The main tour's server, browser and the jobs it starts, shared by its steps (each a
/// function below, run in order by [`the_web_page_in_a_real_browser`]).
struct Tour {
    page: Page,
    server: Server,
    scene: String,
    zip: PathBuf,
    goal_png: PathBuf,
    /// Runs for the whole tour, until the list cancels it.
    long_id: String,
    hausr: Value,
    baseline: Value,
    pretrain: Value,
    _files: tempfile::TempDir,
    _alone: std::sync::MutexGuard<'static, ()>,
}

impl Tour {
    /// A server with a scene of two goals and, on its two workers, one long job that runs
    /// for the whole tour beside HAUSR, the baseline and a pretraining trained briefly.
    /// None when the browser test is skipped.
    fn start() -> Option<Tour> {
        let (chromium, driver) = browser_binaries()?;
        let alone = one_tour_at_a_time();
        let shots = screenshot_dir();
        let files = tempfile::tempdir().unwrap();
        let (zip, goal_png) = tiny_files(files.path());

        let server = Server::start(2, None);
        let scene = server.upload_scene(&zip);
        for state in [3, 10] {
            let (status, _) =
                server.post(&format!("/scenes/{scene}/goals"), &json!({"state": state}));
            assert_eq!(status, 201);
        }
        let long = server.submit(json!({"kind": "train", "scene": scene,
            "config": quick(json!({"steps": 1_500_000, "report_every": 160, "checkpoint_every": 1_000_000}))}));
        let hausr = server.submit(
            json!({"kind": "train", "scene": scene, "config": quick(json!({"steps": 1280}))}),
        );
        let baseline = server.submit(
            json!({"kind": "baseline", "scene": scene, "config": quick(json!({"steps": 1280}))}),
        );
        let pretrain = server.submit(json!({"kind": "pretrain", "scene": scene, "config": quick(json!({"steps": 400, "batch_size": 32, "report_every": 40}))}));
        let page = start_browser(&chromium, &driver, &shots, &server.url, "chromedriver.log");
        Some(Tour {
            page,
            long_id: long["id"].as_str().unwrap().to_owned(),
            server,
            scene,
            zip,
            goal_png,
            hausr,
            baseline,
            pretrain,
            _files: files,
            _alone: alone,
        })
    }

    /// The long job's row in the jobs list.
    fn long_row(&self) -> String {
        format!("tr[data-job-id='{}']", self.long_id)
    }

    /// Waits for a job the tour started to succeed, and returns it as it then is.
    fn succeeded(&self, job: &Value, what: &str) -> Value {
        self.server
            .wait_job(job["id"].as_str().unwrap(), what, succeeded)
    }
}

/// The per-goal chart's panel of `figure` (`success_rate` or `spl`).
fn per_goal(figure: &str) -> String {
    format!("svg.per-goal[data-figure='{figure}']")
}

/// The page's per-goal bars of `series` in the panel of `figure`, as { goal: value }.
fn bar_values(page: &Page, figure: &str, series: &str) -> Value {
    page.js(
        "return Object.fromEntries([...document.querySelectorAll(`${arguments[0]} rect.bar[data-series='${arguments[1]}']`)].map(r => [r.dataset.goal, Number(r.dataset.value)]));",
        vec![json!(per_goal(figure)), json!(series)],
    )
}

/// Asserts that the bars of `series` in the panel of `figure` are `rows`' values of it, goal
/// by goal (`rows` being an evaluation report's `goals` or `random`).
fn assert_bars_are(page: &Page, figure: &str, series: &str, rows: &Value) {
    let drawn = bar_values(page, figure, series);
    let rows = rows.as_array().unwrap();
    assert_eq!(
        drawn.as_object().unwrap().len(),
        rows.len(),
        "one {series} {figure} bar per goal: {drawn}"
    );
    for row in rows {
        let goal = row["goal"].to_string();
        let expected = row[figure].as_f64().unwrap();
        let shown = drawn[&goal]
            .as_f64()
            .unwrap_or_else(|| panic!("a {series} {figure} bar for goal {goal}: {drawn}"));
        assert!(
            (shown - expected).abs() < 1e-9,
            "goal {goal}'s {series} {figure}: drawn {shown}, the API says {expected}"
        );
    }
}

#[test]
fn the_web_page_in_a_real_browser() {
    let Some(mut tour) = Tour::start() else {
        return;
    };
    the_jobs_list_shows_the_running_job_advance(&mut tour);
    a_running_jobs_page_draws_live_curves(&mut tour);
    a_scene_makes_goals_from_a_click_a_key_and_an_image(&mut tour);
    the_scenes_list_uploads_a_scene(&mut tour);
    the_form_shows_preset_times_and_the_apis_refusal(&mut tour);
    let evaluation = an_evaluation_from_the_form_draws_a_bar_per_goal(&mut tour);
    an_evaluation_shows_success_and_spl_beside_the_baseline_and_random(&mut tour, &evaluation);
    a_job_page_draws_a_second_jobs_curves_beside_its_own(&mut tour);
    a_pretraining_page_draws_its_losses(&mut tour);
    the_pages_fit_a_phone(&mut tour, &evaluation);
    a_cancel_from_the_list_stops_the_job(&mut tour);
    tour.page.assert_no_console_errors("the whole tour");
    let Tour { page, server, .. } = tour;
    drop(page);
    server.stop();
}

/// The jobs list: the long job appears and its progress advances, live.
fn the_jobs_list_shows_the_running_job_advance(tour: &mut Tour) {
    let row = tour.long_row();
    let page = &mut tour.page;
    page.open("#/jobs");
    page.element(&row);
    let first_step = page
        .wait(
            "the long job to report progress in the list",
            "const r = document.querySelector(arguments[0]); return r && Number(r.dataset.step) > 0 && Number(r.dataset.step);",
            vec![json!(row)],
        )
        .as_f64()
        .unwrap();
    let later_step = page
        .wait(
            "the long job's progress to advance in the list",
            "const r = document.querySelector(arguments[0]); const s = Number(r.dataset.step); return s > arguments[1] && s;",
            vec![json!(row), json!(first_step)],
        )
        .as_f64()
        .unwrap();
    assert!(later_step > first_step);
    let listed = page.js(
        "return [...document.querySelectorAll('tr[data-job-id]')].map(r => r.dataset.jobId);",
        vec![],
    );
    for job in [
        &json!(tour.long_id),
        &tour.hausr["id"],
        &tour.baseline["id"],
    ] {
        assert!(
            listed.as_array().unwrap().contains(job),
            "job {job} is listed: {listed}"
        );
    }
    let bar = page.js(
        "const r = document.querySelector(arguments[0]); return { value: r.querySelector('progress').value, fps: r.querySelector('[data-label=\"Frames/s\"]').textContent, status: r.dataset.status };",
        vec![json!(row)],
    );
    assert_eq!(bar["status"], "running", "{bar}");
    assert!(bar["value"].as_f64().unwrap() > 0.0, "{bar}");
    page.shot("jobs");
    page.assert_no_console_errors("jobs list");
}

/// The running job's page: every primary curve drawn, and growing live.
fn a_running_jobs_page_draws_live_curves(tour: &mut Tour) {
    let page = &mut tour.page;
    page.open(&format!("#/jobs/{}", tour.long_id));
    let points = page
        .wait(
            "the episode-length curve to get points",
            "const f = document.querySelector('figure[data-metric=\"episode_length\"]'); const n = f ? Number(f.dataset.points) : 0; return n >= 2 && n;",
            vec![],
        )
        .as_f64()
        .unwrap();
    page.wait(
        "the curves to grow live",
        "const f = document.querySelector('figure[data-metric=\"value_loss\"]'); return Number(f.dataset.points) > arguments[0];",
        vec![json!(points)],
    );
    let curves = page.js(
        "return [...document.querySelectorAll('figure[data-metric]')].filter(f => f.querySelector('path.chart-line')).map(f => f.dataset.metric);",
        vec![],
    );
    for metric in [
        "episode_length",
        "success_rate",
        "value_loss",
        "psi_loss",
        "policy_loss",
        "entropy",
        "fps",
    ] {
        assert!(
            curves.as_array().unwrap().contains(&json!(metric)),
            "a {metric} curve is drawn: {curves}"
        );
    }
    page.shot("job-running");
}

/// A scene: every thumbnail loads; a click, the keyboard and an image each make a goal.
fn a_scene_makes_goals_from_a_click_a_key_and_an_image(tour: &mut Tour) {
    let page = &mut tour.page;
    page.open(&format!("#/scenes/{}", tour.scene));
    page.element("#views button.view");
    let count = page.js(
        "return document.querySelectorAll('#views img.thumb').length;",
        vec![],
    );
    assert_eq!(count, 40, "one thumbnail per state");
    // The server's map of the scene is shown for a scene not built from a capture too, at
    // the width it is drawn, and no missing panel leaves a stray "null".
    let map_width = page.wait(
        "the server's map to load",
        "const m = document.querySelector('#server-map img'); if (!m) return false; m.scrollIntoView({block: 'center'}); return m.complete && m.naturalWidth;",
        vec![],
    );
    assert!(
        map_width.as_u64().unwrap() >= 700,
        "map {map_width} px wide"
    );
    let main_text = page.js("return document.querySelector('#main').innerText;", vec![]);
    assert!(!main_text.as_str().unwrap().contains("null"), "{main_text}");
    page.wait(
        "every thumbnail to load",
        "const imgs = [...document.querySelectorAll('#views img.thumb')];
         const waiting = imgs.filter(i => !(i.complete && i.naturalWidth > 0));
         if (waiting.length) { waiting[0].scrollIntoView({block: 'center'}); return false; }
         window.scrollTo(0, 0); return true;",
        vec![],
    );
    page.click("#views button.view[data-state='20']");
    page.wait(
        "state 20 to become a goal",
        "return document.querySelector(\"#views button.view[data-state='20']\").classList.contains('is-goal');",
        vec![],
    );
    let keyboard = page.element("#views button.view[data-state='21']");
    page.browser.send_keys(&keyboard, ENTER).unwrap();
    page.wait(
        "state 21 to become a goal from the keyboard",
        "return document.querySelector(\"#views button.view[data-state='21']\").classList.contains('is-goal');",
        vec![],
    );
    // A goal from an image: the view of state 7, matched back to state 7.
    let image = page.element("#goal-image");
    page.browser
        .send_keys(&image, &tour.goal_png.display().to_string())
        .unwrap();
    page.click("#goal-image-form button[type=submit]");
    page.wait(
        "the goal matched from the image",
        "return !!document.querySelector(\".goal-card[data-state='7']\") && document.querySelector('#goal-image-form .ok')?.textContent;",
        vec![],
    );
    let goals = tour.server.get(&format!("/scenes/{}/goals", tour.scene));
    let states: Vec<u64> = goals["goals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["state"].as_u64().unwrap())
        .collect();
    assert_eq!(states, vec![3, 10, 20, 21, 7]);
    page.js("window.scrollTo(0, 0);", vec![]);
    page.shot("scene");
    page.assert_no_console_errors("scene page");
}

/// The scenes list, and an upload through its form that opens the new scene.
fn the_scenes_list_uploads_a_scene(tour: &mut Tour) {
    let page = &mut tour.page;
    page.open("#/scenes");
    page.wait(
        "the scene card's thumbnail",
        "const i = document.querySelector('.scene-card img'); return i && i.complete && i.naturalWidth > 0;",
        vec![],
    );
    page.shot("scenes");
    let file = page.element("#scene-file");
    page.browser
        .send_keys(&file, &tour.zip.display().to_string())
        .unwrap();
    page.click("#scene-upload button[type=submit]");
    let uploaded = page.wait(
        "the uploaded scene's page",
        "const m = /^#\\/scenes\\/([0-9a-f-]{36})$/.exec(location.hash); return m && m[1] !== arguments[0] && document.querySelector('#views') && m[1];",
        vec![json!(tour.scene)],
    );
    assert_eq!(
        tour.server.get("/scenes")["scenes"]
            .as_array()
            .unwrap()
            .len(),
        2,
        "uploaded {uploaded}"
    );
}

/// The start-work form offers the presets with their times on this server, blank fields show
/// the chosen preset's values, and a refused request shows the API's own detail by the field.
fn the_form_shows_preset_times_and_the_apis_refusal(tour: &mut Tour) {
    let page = &mut tour.page;
    let scene = &tour.scene;
    page.open(&format!("#/new?kind=train&scene={scene}"));
    let options = page.wait(
        "the presets with their times",
        "const o = [...document.querySelectorAll('#field-preset option')].map((o) => o.textContent); return o.length === 5 && o.some((t) => t.startsWith('quick') && t.includes(' here')) && o;",
        vec![],
    );
    let options: Vec<String> = serde_json::from_value(options).unwrap();
    assert!(
        options[0].contains("default") && options[0].contains("cpu"),
        "{options:?}"
    );
    assert!(options[2].starts_with("paper"), "{options:?}");
    assert!(options[4].starts_with("capture"), "{options:?}");
    let choose = "const s = document.querySelector('#field-preset'); s.value = arguments[0]; s.dispatchEvent(new Event('change', { bubbles: true })); return document.querySelector('#field-steps').placeholder;";
    assert_eq!(page.js(choose, vec![json!("quick")]), "150,000");
    assert_eq!(page.js(choose, vec![json!("")]), "1,500,000");

    page.element("#field-agents");
    page.type_into("#field-agents", "0");
    page.click("#job-form button[type=submit]");
    let shown = page.wait(
        "the API's message in the form",
        "const e = document.querySelector('#error-agents'); return e && !e.hidden && e.textContent;",
        vec![],
    );
    let (status, problem) = tour.server.post(
        "/jobs",
        &json!({"kind": "train", "scene": scene, "config": {"agents": 0}}),
    );
    assert_eq!(status, 422);
    assert_eq!(shown, problem["detail"], "the field shows the API's detail");
    let summary = page.js(
        "return document.querySelector('.form-summary [role=alert]').textContent;",
        vec![],
    );
    assert!(
        summary
            .as_str()
            .unwrap()
            .contains(problem["detail"].as_str().unwrap()),
        "{summary}"
    );
    assert_eq!(
        page.js("return document.activeElement.id;", vec![]),
        "field-agents",
        "focus goes to the field at fault"
    );
    page.shot("new-job-refused");
    // The browser logs the refused request itself as a failed load; nothing else may be logged.
    page.collect_console(&[
        "/jobs - Failed to load resource: the server responded with a status of 422",
    ]);
}

/// An evaluation of the HAUSR checkpoint queued through the form, on trained and unseen
/// goals: its page, open while it runs, draws a bar per goal when it ends. Returns its id.
fn an_evaluation_from_the_form_draws_a_bar_per_goal(tour: &mut Tour) -> String {
    let hausr = tour.succeeded(&tour.hausr, "the HAUSR training");
    let checkpoint = hausr["output_checkpoint"].as_str().unwrap().to_owned();
    let page = &mut tour.page;
    page.open(&format!("#/new?kind=evaluate&checkpoint={checkpoint}"));
    page.wait(
        "the checkpoint to be chosen",
        "return document.querySelector('#field-checkpoint').value === arguments[0];",
        vec![json!(checkpoint)],
    );
    page.type_into("#field-goals", "3, 10, 20");
    page.type_into("#field-episodes", "3");
    page.type_into("#field-max_steps", "40");
    page.type_into("#field-threads", "1");
    page.click("#job-form button[type=submit]");
    let evaluation_id = page
        .wait(
            "the evaluation's page",
            "const m = /^#\\/jobs\\/([0-9a-f-]{36})$/.exec(location.hash); return m && m[1];",
            vec![],
        )
        .as_str()
        .unwrap()
        .to_owned();
    let evaluation = tour.server.get(&format!("/jobs/{evaluation_id}"));
    assert_eq!(evaluation["kind"], "evaluate");
    assert_eq!(evaluation["goals"], json!([3, 10, 20]));
    assert_eq!(evaluation["config"]["episodes"], 3);
    tour.server
        .wait_job(&evaluation_id, "the HAUSR evaluation", succeeded);
    let primary = format!("{} rect.bar.primary", per_goal("success_rate"));
    page.wait(
        "the per-goal chart",
        "return document.querySelectorAll(arguments[0]).length > 0;",
        vec![json!(primary)],
    );
    let bars = page.js(
        "return document.querySelectorAll(arguments[0]).length;",
        vec![json!(primary)],
    );
    assert_eq!(bars, 3, "one bar per goal");
    evaluation_id
}

/// With the baseline and a planner evaluated too, the evaluation's page draws success and SPL
/// per goal for HAUSR, the baseline, the planner and the random walk, each bar the API's
/// figure, under one legend.
fn an_evaluation_shows_success_and_spl_beside_the_baseline_and_random(
    tour: &mut Tour,
    evaluation_id: &str,
) {
    let baseline = tour.succeeded(&tour.baseline, "the baseline training");
    let planner = tour.server.submit(
        json!({"kind": "planner", "scene": tour.scene, "goals": [3, 10],
        "config": {"resolution": 36}}),
    );
    let planner = tour.succeeded(&planner, "the planner job");
    let mut others = Vec::new();
    for (method, checkpoint) in [("baseline", &baseline), ("planner", &planner)] {
        let checkpoint = checkpoint["output_checkpoint"].clone();
        let evaluation = tour.server.submit(
            json!({"kind": "evaluate", "checkpoint": checkpoint, "goals": [3, 10, 20],
            "config": {"episodes": 3, "max_steps": 40, "device": "cpu", "threads": 1}}),
        );
        tour.succeeded(&evaluation, &format!("the {method} evaluation"));
        others.push((method, checkpoint));
    }
    let page = &mut tour.page;
    page.open(&format!("#/jobs/{evaluation_id}"));
    page.wait(
        "HAUSR, the baseline and the planner side by side",
        "return document.querySelectorAll(`${arguments[0]} rect.bar[data-series='planner']`).length === 3;",
        vec![json!(per_goal("success_rate"))],
    );
    let figure = page.js(
        "const q = (css) => document.querySelectorAll(`${arguments[0]} ${css}`).length;
         return { primary: q('rect.bar.primary'),
                  random: q(\"rect.bar[data-series='random']\"),
                  trained: q('rect.bar.primary.group-trained'),
                  unseen: q('rect.bar.primary.group-unseen'),
                  panels: document.querySelectorAll('svg.per-goal').length,
                  axes: [...document.querySelectorAll('svg.per-goal .axis-label')].map(t => t.textContent),
                  rows: document.querySelectorAll('.eval-table tbody tr').length,
                  legend: [...document.querySelectorAll('.legend li')].map(l => l.textContent) };",
        vec![json!(per_goal("success_rate"))],
    );
    assert_eq!(figure["primary"], 3, "{figure}");
    assert_eq!(figure["random"], 3, "{figure}");
    assert_eq!(
        (figure["trained"].as_u64(), figure["unseen"].as_u64()),
        (Some(2), Some(1)),
        "{figure}"
    );
    assert_eq!(figure["panels"], 2, "success and SPL: {figure}");
    assert_eq!(figure["axes"], json!(["Success rate", "SPL"]), "{figure}");
    assert_eq!(figure["rows"], 3, "{figure}");
    assert_eq!(
        figure["legend"],
        json!(["HAUSR", "Baseline (A3C)", "Planner", "Random policy"]),
        "one legend for both panels: {figure}"
    );
    // Each bar is the API's figure: this evaluation's and the random walk's on its starts.
    let checkpoint = tour.server.get(&format!("/jobs/{evaluation_id}"))["checkpoint"].clone();
    let evaluation = tour.server.get(&format!(
        "/checkpoints/{}/evaluation",
        checkpoint.as_str().unwrap()
    ));
    let report = &evaluation["report"];
    for figure in ["success_rate", "spl"] {
        assert_bars_are(page, figure, "policy", &report["goals"]);
        assert_bars_are(page, figure, "random", &report["random"]);
        // Each other method's bars are its own evaluation's figures.
        for (method, checkpoint) in &others {
            let theirs = tour.server.get(&format!(
                "/checkpoints/{}/evaluation",
                checkpoint.as_str().unwrap()
            ));
            assert_bars_are(page, figure, method, &theirs["report"]["goals"]);
        }
    }
    page.shot("evaluation");
}

/// The finished HAUSR job's page, with its checkpoint's evaluation, draws the baseline's curves
/// over its own once the baseline is picked, names both in each legend, and drops them again.
fn a_job_page_draws_a_second_jobs_curves_beside_its_own(tour: &mut Tour) {
    let hausr_id = tour.hausr["id"].as_str().unwrap().to_owned();
    let baseline_id = tour.baseline["id"].as_str().unwrap().to_owned();
    // Each job's points that carry a value loss, the curve looked at below.
    let reported = |id: &str| {
        tour.server.get(&format!("/jobs/{id}/metrics"))["points"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|p| p["metrics"]["value_loss"].is_number())
            .count()
    };
    let (own, other) = (reported(&hausr_id), reported(&baseline_id));
    assert!(own > 1 && other > 1, "both jobs reported: {own}, {other}");
    let page = &mut tour.page;
    page.open(&format!("#/jobs/{hausr_id}"));
    page.element("svg.per-goal");
    page.shot("job-finished");

    // An option has no box of its own to wait for, so the wait is for it to exist.
    page.wait(
        "the baseline offered to compare with",
        "return !!document.querySelector(`#compare-job option[value='${arguments[0]}']`);",
        vec![json!(baseline_id)],
    );
    assert_eq!(
        page.js(
            "return document.querySelector(`#compare-job option[value='${arguments[0]}']`);",
            vec![json!(hausr_id)]
        ),
        Value::Null,
        "a job is not offered to compare with itself"
    );
    assert_eq!(
        page.js(
            "return document.querySelector(\"label[for='compare-job']\").textContent;",
            vec![]
        ),
        "Compare with"
    );
    page.js(
        "const s = document.querySelector('#compare-job'); s.value = arguments[0]; s.dispatchEvent(new Event('change', { bubbles: true }));",
        vec![json!(baseline_id)],
    );
    let chart = "figure[data-metric='value_loss']";
    let drawn = page.wait(
        "the baseline's curve over this job's",
        "const f = document.querySelector(arguments[0]); return f.dataset.seriesPoints && f.dataset.seriesPoints.split(',').length === 2 && f.querySelectorAll('path.chart-line').length === 2 && { points: f.dataset.seriesPoints, legend: [...f.querySelectorAll('.legend li')].map(l => l.textContent), legendShown: !f.querySelector('.legend').hidden };",
        vec![json!(chart)],
    );
    assert_eq!(
        drawn["points"],
        format!("{own},{other}"),
        "every reported point of both jobs: {drawn}"
    );
    assert_eq!(drawn["legendShown"], true, "{drawn}");
    let legend: Vec<String> = serde_json::from_value(drawn["legend"].clone()).unwrap();
    assert_eq!(legend.len(), 2, "{drawn}");
    assert!(
        legend[0].contains(&hausr_id[..8]) && legend[0].contains("this job"),
        "the legend names this job first: {legend:?}"
    );
    assert!(
        legend[1].contains(&baseline_id[..8]) && legend[1].contains("Baseline"),
        "the legend names the baseline job: {legend:?}"
    );
    let compared = page.js(
        "return [...document.querySelectorAll('.charts figure[data-metric]')].filter(f => f.querySelectorAll('path.chart-line').length === 2).map(f => f.dataset.metric);",
        vec![],
    );
    for metric in ["value_loss", "policy_loss", "entropy", "fps"] {
        assert!(
            compared.as_array().unwrap().contains(&json!(metric)),
            "the {metric} curves of both jobs are drawn: {compared}"
        );
    }
    page.shot("job-compared");

    page.click("#compare-remove");
    page.wait(
        "the comparison taken off",
        "const f = document.querySelector(arguments[0]); return f.dataset.seriesPoints === arguments[1] && f.querySelectorAll('path.chart-line').length === 1 && f.querySelector('.legend').hidden;",
        vec![json!(chart), json!(own.to_string())],
    );
    assert_eq!(
        page.js(
            "return document.querySelector('#compare-remove').hidden;",
            vec![]
        ),
        true
    );
}

/// A pretraining job's page: its loss curves.
fn a_pretraining_page_draws_its_losses(tour: &mut Tour) {
    let pretrain = tour.succeeded(&tour.pretrain, "the pretraining");
    let page = &mut tour.page;
    page.open(&format!("#/jobs/{}", pretrain["id"].as_str().unwrap()));
    page.wait(
        "the pretraining loss curves",
        "const f = document.querySelector('figure[data-metric=\"autoencoder_loss\"]'); return f && Number(f.dataset.points) >= 1;",
        vec![],
    );
    page.shot("job-pretrain");
    page.assert_no_console_errors("job pages");
}

/// The pages at a phone's width (screenshots to look at).
fn the_pages_fit_a_phone(tour: &mut Tour, evaluation_id: &str) {
    let row = tour.long_row();
    let page = &mut tour.page;
    page.resize(PHONE);
    page.open("#/jobs");
    page.element(&row);
    page.shot("phone-jobs");
    page.open(&format!("#/jobs/{evaluation_id}"));
    page.element("svg.per-goal");
    page.shot("phone-evaluation");
    page.open(&format!("#/scenes/{}", tour.scene));
    page.element("#views button.view");
    page.shot("phone-scene");
    page.open("#/new");
    page.element("#field-steps");
    page.shot("phone-new-job");
    page.resize(DESKTOP);
}

/// Cancel from the list: the running job stops and the list says so, live.
fn a_cancel_from_the_list_stops_the_job(tour: &mut Tour) {
    let row = tour.long_row();
    let page = &mut tour.page;
    page.open("#/jobs");
    page.click(&format!("{row} button[data-action='cancel']"));
    page.wait(
        "the cancelled job to show as cancelled",
        "return document.querySelector(arguments[0]).dataset.status === 'cancelled';",
        vec![json!(row)],
    );
    let cancelled = tour.server.get(&format!("/jobs/{}", tour.long_id));
    assert_eq!(cancelled["status"], "cancelled");
    page.shot("jobs-after-cancel");
}

/// A server with a token: the page asks for it once, says when it is refused, keeps it, and
/// sends it.
#[test]
fn a_server_with_a_token_asks_for_it_once() {
    let Some((chromium, driver)) = browser_binaries() else {
        return;
    };
    let _alone = one_tour_at_a_time();
    let shots = screenshot_dir();
    let files = tempfile::tempdir().unwrap();
    let (zip, _) = tiny_files(files.path());
    let token = "e2e-secret-token";
    let guarded = Server::start(0, Some(token));
    guarded.upload_scene(&zip);
    let mut page = start_browser(
        &chromium,
        &driver,
        &shots,
        &guarded.url,
        "chromedriver-token.log",
    );
    page.open("#/scenes");
    page.element("#token-dialog[open] #token-input");
    page.shot("token-asked");
    page.type_into("#token-input", "not-the-token");
    page.browser
        .send_keys(&page.element("#token-input"), ENTER)
        .unwrap();
    page.wait(
        "the dialog to say the token was refused",
        "const e = document.querySelector('#token-dialog .token-error'); return document.querySelector('#token-dialog').open && !e.hidden && e.textContent;",
        vec![],
    );
    page.type_into("#token-input", token);
    page.click("#token-dialog button[type=submit]");
    page.wait(
        "the scenes behind the token, with their thumbnail",
        "const i = document.querySelector('.scene-card img'); return !document.querySelector('#token-dialog').open && i && i.complete && i.naturalWidth > 0;",
        vec![],
    );
    page.open("#/scenes");
    page.wait(
        "the page to remember the token",
        "const i = document.querySelector('.scene-card img'); return i && i.complete && i.naturalWidth > 0;",
        vec![],
    );
    assert_eq!(
        page.js(
            "return document.querySelector('#token-dialog').open;",
            vec![]
        ),
        false
    );
    assert_eq!(
        page.js("return localStorage.getItem('hausr.token');", vec![]),
        token
    );
    page.shot("token-accepted");
    // The refused requests themselves are logged by the browser as failed loads (401).
    page.collect_console(&["status of 401"]);
    page.assert_no_console_errors("the token flow");
    drop(page);
    guarded.stop();
}

/// A generated room (`--layout random --seed SEED`) at 64×48, as a native zip file.
fn random_room_file(dir: &Path, seed: u64) -> PathBuf {
    let options = RenderOptions {
        width: 64,
        height: 48,
        seed,
        ..RenderOptions::default()
    };
    let scene: Scene = generate("random", &options).expect("a random room renders");
    let zip = dir.join(format!("room-{seed}.zip"));
    scene.save(&zip).expect("the scene saves");
    zip
}

/// The page's text in the cell `figure` of the room row of `room`.
fn room_cell(page: &Page, room: &str, figure: &str) -> String {
    page.js(
        "const c = document.querySelector(`tr.room-row[data-room='${arguments[0]}'] td[data-figure='${arguments[1]}']`); return c ? c.textContent : null;",
        vec![json!(room), json!(figure)],
    )
    .as_str()
    .unwrap_or_else(|| panic!("room {room} has a {figure} cell"))
    .to_owned()
}

/// The text and the exact value (`data-value`) of the cell `figure` in the row of `room` in a
/// multi-room job's own rooms table.
fn job_room_cell(page: &Page, room: &str, figure: &str) -> (String, f64) {
    let cell = page.js(
        "const c = document.querySelector(`table.job-rooms tr.job-room[data-room='${arguments[0]}'] td[data-figure='${arguments[1]}']`); return c && [c.textContent, Number(c.dataset.value)];",
        vec![json!(room), json!(figure)],
    );
    let text = cell[0]
        .as_str()
        .unwrap_or_else(|| panic!("room {room} has a {figure} cell in the job's rooms: {cell}"));
    (text.to_owned(), cell[1].as_f64().unwrap_or(f64::NAN))
}

fn percent(fraction: &Value) -> String {
    format!("{}%", (fraction.as_f64().unwrap() * 100.0).round())
}

/// The multi-room test's server and jobs: rooms a and b trained together (goal 20 held out
/// in a), that checkpoint evaluated in room a and zero-shot in room c (room b not at all),
/// room c trained from scratch, and a finetune of the checkpoint into room c.
struct House {
    page: Page,
    server: Server,
    a: String,
    b: String,
    c: String,
    /// The two-room training, succeeded.
    two: Value,
    in_a: Value,
    /// The checkpoint's evaluation reports in rooms a and c.
    report_a: Value,
    report_c: Value,
    scratch: Value,
    finetune: Value,
    _files: tempfile::TempDir,
    _alone: std::sync::MutexGuard<'static, ()>,
}

impl House {
    /// Runs the jobs up to both evaluations (the from-scratch run and the finetune go on).
    /// None when the browser test is skipped.
    fn start() -> Option<House> {
        let (chromium, driver) = browser_binaries()?;
        let alone = one_tour_at_a_time();
        let shots = screenshot_dir();
        let files = tempfile::tempdir().unwrap();
        let (tiny, _) = tiny_files(files.path());
        let server = Server::start(2, None);
        let a = server.upload_scene(&tiny);
        let b = server.upload_scene(&random_room_file(files.path(), 3));
        let c = server.upload_scene(&random_room_file(files.path(), 5));
        // Short episodes, so that every room reports its figures within a few hundred frames.
        let training = |steps: u64| {
            quick(
                json!({"steps": steps, "max_steps": 30, "held_out_goals": [],
            "adaptation_transitions": 200, "adaptation_updates": 10}),
            )
        };
        let pretraining = quick(json!({"steps": 300, "batch_size": 32, "held_out_goals": []}));
        let evaluating = json!({"episodes": 2, "max_steps": 20, "device": "cpu", "threads": 1});

        // Two rooms trained together, and, beside them, room c trained from scratch.
        let rooms = json!([{"scene": a, "goals": [3, 10], "held_out_goals": [20]}, {"scene": b, "goals": [0, 5]}]);
        let pretrain =
            server.submit(json!({"kind": "pretrain", "scenes": rooms, "config": pretraining}));
        let pretrain_c = server.submit(json!({"kind": "pretrain", "scenes": [{"scene": c, "goals": [0, 7]}], "config": pretraining}));
        let pretrain = server.wait_job(
            pretrain["id"].as_str().unwrap(),
            "the two-room pretrain",
            succeeded,
        );
        let two = server.submit(json!({"kind": "train", "checkpoint": pretrain["output_checkpoint"], "scenes": rooms, "config": training(640)}));
        let pretrain_c = server.wait_job(
            pretrain_c["id"].as_str().unwrap(),
            "room c's pretrain",
            succeeded,
        );
        let scratch = server.submit(
            json!({"kind": "train", "checkpoint": pretrain_c["output_checkpoint"],
            "scenes": [{"scene": c, "goals": [0, 7]}], "config": training(640)}),
        );
        let two = server.wait_job(
            two["id"].as_str().unwrap(),
            "the two-room training",
            succeeded,
        );
        let trained = two["output_checkpoint"].as_str().unwrap().to_owned();

        let in_a = server.submit(json!({"kind": "evaluate", "checkpoint": trained,
            "scenes": [{"scene": a, "goals": [3, 10, 20]}], "config": evaluating}));
        let in_c = server.submit(json!({"kind": "evaluate", "checkpoint": trained,
            "scenes": [{"scene": c, "goals": [0, 7]}], "config": evaluating}));
        let finetune = server.submit(json!({"kind": "finetune", "checkpoint": trained,
            "scenes": [{"scene": c, "goals": [0, 7]}], "config": training(640)}));
        server.wait_job(
            in_a["id"].as_str().unwrap(),
            "the evaluation in room a",
            succeeded,
        );
        server.wait_job(
            in_c["id"].as_str().unwrap(),
            "the zero-shot evaluation",
            succeeded,
        );
        let evaluations = server.get(&format!("/checkpoints/{trained}/evaluations"));
        let report_in = |room: &str| {
            evaluations["evaluations"]
                .as_array()
                .unwrap()
                .iter()
                .find(|e| e["report"]["room"] == room)
                .map(|e| e["report"].clone())
                .unwrap_or_else(|| panic!("an evaluation in room {room}: {evaluations}"))
        };
        let (report_a, report_c) = (report_in(&a), report_in(&c));

        let page = start_browser(
            &chromium,
            &driver,
            &shots,
            &server.url,
            "chromedriver-rooms.log",
        );
        Some(House {
            page,
            server,
            a,
            b,
            c,
            two,
            in_a,
            report_a,
            report_c,
            scratch,
            finetune,
            _files: files,
            _alone: alone,
        })
    }
}

#[test]
fn a_multi_room_job_page_shows_each_room_evaluated_and_a_finetune_beside_scratch() {
    let Some(mut house) = House::start() else {
        return;
    };
    a_multi_room_jobs_page_lists_its_rooms_in_a_table(&mut house);
    its_checkpoints_evaluations_show_a_row_per_room_and_per_goal(&mut house);
    an_evaluations_page_shows_the_same_rooms(&mut house);
    a_finetune_into_a_new_room_is_drawn_beside_a_from_scratch_run(&mut house);
    let House { page, server, .. } = house;
    drop(page);
    server.stop();
}

/// The two-room job's page: its rooms in a table of their own, one row each with training's
/// latest success and SPL there; the facts grid only counts them.
fn a_multi_room_jobs_page_lists_its_rooms_in_a_table(house: &mut House) {
    let (a, b, two) = (&house.a, &house.b, &house.two);
    let page = &mut house.page;
    page.open(&format!("#/jobs/{}", two["id"].as_str().unwrap()));
    page.element("table.job-rooms tr.job-room");
    let own_rooms = page.js(
        "return [...document.querySelectorAll('table.job-rooms tr.job-room')].map(r => r.dataset.room);",
        vec![],
    );
    assert_eq!(
        own_rooms,
        json!([a, b]),
        "one row per room the job trained in"
    );
    for room in [a, b] {
        let figure = |name: &str| {
            two["metrics"][format!("{name}@{room}")]
                .as_f64()
                .unwrap_or_else(|| panic!("the job reported {name} in room {room}: {two}"))
        };
        let (success, _) = job_room_cell(page, room, "success");
        assert_eq!(
            success,
            percent(&json!(figure("success_rate"))),
            "room {room}"
        );
        let (shown, spl) = job_room_cell(page, room, "spl");
        assert_eq!(spl, figure("spl"), "room {room}'s SPL: shown {shown}");
    }
    let facts = page.js(
        "return [...document.querySelectorAll('.facts dt')].find(d => d.textContent === 'Rooms').nextElementSibling.textContent;",
        vec![],
    );
    assert_eq!(
        facts, "2, in the table below",
        "the facts grid only counts them"
    );
}

/// The same page's evaluation per room: the rooms it trained in, then the one it was
/// evaluated in zero-shot, each with its report's figures, and room a's goals behind a button.
fn its_checkpoints_evaluations_show_a_row_per_room_and_per_goal(house: &mut House) {
    let (a, b, c) = (&house.a, &house.b, &house.c);
    let (report_a, report_c) = (&house.report_a, &house.report_c);
    let page = &mut house.page;
    page.element("table.rooms-table tr.room-row");
    let rows = page.js(
        "return [...document.querySelectorAll('tr.room-row')].map(r => [r.dataset.room, r.dataset.known, r.dataset.evaluated]);",
        vec![],
    );
    assert_eq!(
        rows,
        json!([
            [a, "true", "true"],
            [b, "true", "false"],
            [c, "false", "true"]
        ]),
        "the rooms it trained in, then the one it was evaluated in zero-shot"
    );
    assert_eq!(
        room_cell(page, a, "trained-success"),
        percent(&report_a["trained_mean"]["success_rate"])
    );
    assert_eq!(
        room_cell(page, a, "held-out-success"),
        percent(&report_a["unseen_mean"]["success_rate"])
    );
    assert_eq!(
        room_cell(page, a, "random-trained-success"),
        percent(&report_a["random_trained_mean"]["success_rate"])
    );
    assert_eq!(
        room_cell(page, c, "trained-success"),
        "—",
        "zero-shot: no trained goal"
    );
    assert_eq!(
        room_cell(page, c, "held-out-success"),
        percent(&report_c["unseen_mean"]["success_rate"])
    );
    assert_ne!(room_cell(page, c, "random-held-out-spl"), "—");
    // Room a's goals, one row each, behind its button.
    let hidden = "return [...document.querySelectorAll(`tr.goal-row[data-room='${arguments[0]}']`)].filter(r => !r.hidden).map(r => [r.dataset.goal, r.dataset.trained]);";
    assert_eq!(page.js(hidden, vec![json!(a)]), json!([]));
    page.click(&format!(
        "tr.room-row[data-room='{a}'] button[aria-expanded]"
    ));
    assert_eq!(
        page.js(hidden, vec![json!(a)]),
        json!([["3", "true"], ["10", "true"], ["20", "false"]])
    );
    page.shot("job-rooms");
}

/// An evaluation's page shows the same table for its checkpoint.
fn an_evaluations_page_shows_the_same_rooms(house: &mut House) {
    let page = &mut house.page;
    page.open(&format!("#/jobs/{}", house.in_a["id"].as_str().unwrap()));
    page.element("table.rooms-table tr.room-row");
    assert_eq!(
        page.js(
            "return [...document.querySelectorAll('tr.room-row')].map(r => r.dataset.room);",
            vec![]
        ),
        json!([house.a, house.b, house.c])
    );
    page.assert_no_console_errors("a multi-room job's page");
}

/// The finetune into room c: its success and SPL there beside the from-scratch run's, and its
/// page lists the three rooms its checkpoint now knows.
fn a_finetune_into_a_new_room_is_drawn_beside_a_from_scratch_run(house: &mut House) {
    let c = &house.c;
    let scratch = house.server.wait_job(
        house.scratch["id"].as_str().unwrap(),
        "the from-scratch run",
        succeeded,
    );
    let finetune_id = house.finetune["id"].as_str().unwrap().to_owned();
    house
        .server
        .wait_job(&finetune_id, "the finetune", succeeded);
    let page = &mut house.page;
    page.open(&format!("#/jobs/{finetune_id}"));
    let link = page.wait(
        "the from-scratch run named beside the finetune",
        "const a = document.querySelector(`.scratch-comparison[data-room='${arguments[0]}'] a.scratch-job`); return a && a.dataset.job;",
        vec![json!(c)],
    );
    assert_eq!(link, scratch["id"], "the newest train job in room c");
    let curves = page.wait(
        "both curves drawn",
        "const f = [...document.querySelectorAll('.scratch-comparison figure[data-metric]')]; return f.length === 2 && f.every(x => x.dataset.seriesPoints) && f.map(x => [x.dataset.metric, x.dataset.seriesPoints]);",
        vec![],
    );
    for (figure, metric) in curves
        .as_array()
        .unwrap()
        .iter()
        .zip(["success_rate", "spl"])
    {
        assert_eq!(figure[0], format!("{metric}@{c}"), "{curves}");
        let counts: Vec<u64> = figure[1]
            .as_str()
            .unwrap()
            .split(',')
            .map(|n| n.parse().unwrap())
            .collect();
        assert_eq!(
            counts.len(),
            2,
            "the finetune and the scratch run: {curves}"
        );
        assert!(counts.iter().all(|&n| n > 0), "both have points: {curves}");
    }
    // The finetune's own page lists the three rooms its checkpoint now knows.
    page.element("table.rooms-table");
    let known = page.js(
        "return [...document.querySelectorAll('tr.room-row')].map(r => r.dataset.room);",
        vec![],
    );
    assert_eq!(known, json!([house.a, house.b, c]));
    page.shot("job-finetune-beside-scratch");
    page.assert_no_console_errors("a finetune's page");
}

/// A walk-through capture as a zip: an odometry log of two 64×48 frames with no height
/// column and no `camera.json`, so that it needs `camera_height` and `capture_fov`.
fn capture_zip(dir: &Path) -> PathBuf {
    let mut frame = Vec::new();
    image::RgbImage::new(64, 48)
        .write_to(
            &mut std::io::Cursor::new(&mut frame),
            image::ImageFormat::Png,
        )
        .unwrap();
    let path = dir.join("walk.zip");
    let mut writer = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let options = zip::write::SimpleFileOptions::default();
    for (name, bytes) in [
        (
            "walk/poses.csv",
            b"image,x,y,yaw_degrees\na.png,0,0,90\nb.png,0.5,0,90\n".to_vec(),
        ),
        ("walk/a.png", frame.clone()),
        ("walk/b.png", frame),
    ] {
        writer.start_file(name, options).unwrap();
        std::io::Write::write_all(&mut writer, &bytes).unwrap();
    }
    writer.finish().unwrap();
    path
}

/// The upload form takes a capture's build options and sends them as `POST /scenes`' query
/// parameters: without them the page shows the server's refusal naming the parameters the
/// capture needs; with them the capture is queued and its job holds them.
#[test]
fn the_upload_form_sends_a_captures_build_options() {
    let Some((chromium, driver)) = browser_binaries() else {
        return;
    };
    let _alone = one_tour_at_a_time();
    let shots = screenshot_dir();
    let files = tempfile::tempdir().unwrap();
    let capture = capture_zip(files.path());
    let server = Server::start(1, None);
    let mut page = start_browser(
        &chromium,
        &driver,
        &shots,
        &server.url,
        "chromedriver-upload.log",
    );
    page.open("#/scenes");
    let file = page.element("#scene-file");
    page.browser
        .send_keys(&file, &capture.display().to_string())
        .unwrap();
    page.click("#scene-upload button[type=submit]");
    let refusal = page.wait(
        "the server's refusal of a capture without its options",
        "const box = document.querySelector('#scene-upload .error-box'); return box && box.textContent;",
        vec![],
    );
    let refusal = refusal.as_str().unwrap();
    assert!(
        refusal.contains("camera_height") && refusal.contains("capture_fov"),
        "{refusal}"
    );
    page.shot("upload-capture-refused");
    page.type_into("#capture-camera_height", "1.1");
    page.type_into("#capture-capture_fov", "90");
    page.click("#scene-upload button[type=submit]");
    let job = page.wait(
        "the capture job's page",
        "const m = /^#\\/jobs\\/([0-9a-f-]{36})$/.exec(location.hash); return m && m[1];",
        vec![],
    );
    let job = server.get(&format!("/jobs/{}", job.as_str().unwrap()));
    assert_eq!(job["kind"], "capture", "{job}");
    assert_eq!(job["config"]["camera_height"], json!(1.1), "{job}");
    assert_eq!(job["config"]["capture_fov"], json!(90.0), "{job}");
    assert_eq!(
        job["config"]["grid"],
        json!(0.5),
        "an empty field is the default"
    );
    page.collect_console(&["status of 400"]);
    page.assert_no_console_errors("the capture upload");
    drop(page);
    server.stop();
}
