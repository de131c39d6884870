//! A small W3C WebDriver client over blocking reqwest, for Debian's `chromium` driven by
//! `chromedriver` (package `chromium-driver`). Just what the end-to-end test needs: sessions,
//! navigation, scripts, elements, keys, window size, screenshots and the browser's console log.

use std::io::Read;
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine;
use serde_json::{json, Value};

/// WebDriver's key for an element reference.
const ELEMENT_KEY: &str = "element-6066-11e4-a52e-4f735466cecf";

/// `Enter` in WebDriver's key codes.
pub const ENTER: &str = "\u{E007}";

/// Finds an executable: the environment variable `var` if set, else the first candidate that
/// exists (absolute paths, or names looked up on PATH).
pub fn find_executable(var: &str, candidates: &[&str]) -> Option<PathBuf> {
    if let Some(path) = std::env::var_os(var) {
        let path = PathBuf::from(path);
        return path.is_file().then_some(path);
    }
    for candidate in candidates {
        let path = Path::new(candidate);
        if path.is_absolute() {
            if path.is_file() {
                return Some(path.to_path_buf());
            }
            continue;
        }
        if let Some(dirs) = std::env::var_os("PATH") {
            for dir in std::env::split_paths(&dirs) {
                let full = dir.join(candidate);
                if full.is_file() {
                    return Some(full);
                }
            }
        }
    }
    None
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free local port")
}

pub struct Browser {
    http: reqwest::blocking::Client,
    session: String,
    driver: Child,
    _profile: tempfile::TempDir,
}

pub type WdResult<T> = Result<T, String>;

impl Browser {
    /// Starts chromedriver and a headless Chromium session with a fresh profile.
    pub fn start(chromium: &Path, chromedriver: &Path, log: &Path) -> WdResult<Browser> {
        let port = free_port();
        let log_file =
            std::fs::File::create(log).map_err(|e| format!("creating {}: {e}", log.display()))?;
        let driver = Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdin(Stdio::null())
            .stdout(log_file.try_clone().map_err(|e| e.to_string())?)
            .stderr(log_file)
            .spawn()
            .map_err(|e| format!("starting {}: {e}", chromedriver.display()))?;
        let http = reqwest::blocking::Client::builder()
            .timeout(Duration::from_secs(90))
            .build()
            .map_err(|e| e.to_string())?;
        let profile = tempfile::tempdir().map_err(|e| e.to_string())?;
        let mut browser = Browser {
            http,
            session: format!("http://127.0.0.1:{port}"),
            driver,
            _profile: profile,
        };
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let ready = browser
                .http
                .get(format!("{}/status", browser.session))
                .send()
                .ok()
                .and_then(|r| r.json::<Value>().ok())
                .is_some_and(|v| v["value"]["ready"] == true);
            if ready {
                break;
            }
            if let Ok(Some(status)) = browser.driver.try_wait() {
                return Err(format!(
                    "chromedriver exited at start ({status}); see {}",
                    log.display()
                ));
            }
            if Instant::now() > deadline {
                return Err(format!(
                    "chromedriver did not get ready in 20 s; see {}",
                    log.display()
                ));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let profile_dir = browser._profile.path().display().to_string();
        let capabilities = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": chromium.display().to_string(),
                "args": [
                    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                    "--disable-background-networking", "--disable-component-update", "--disable-sync",
                    "--disable-dev-shm-usage", "--window-size=1280,900", "--hide-scrollbars",
                    "--force-device-scale-factor=1", "--lang=en-US",
                    format!("--user-data-dir={profile_dir}"),
                ],
            },
            "goog:loggingPrefs": {"browser": "ALL"},
            "timeouts": {"script": 60000, "pageLoad": 30000, "implicit": 0},
        }}});
        let response: Value = browser
            .http
            .post(format!("{}/session", browser.session))
            .json(&capabilities)
            .send()
            .map_err(|e| format!("creating a session: {e}"))?
            .json()
            .map_err(|e| format!("creating a session: {e}"))?;
        let id = response["value"]["sessionId"]
            .as_str()
            .ok_or_else(|| format!("chromedriver refused the session: {response}"))?
            .to_owned();
        browser.session = format!("{}/session/{id}", browser.session);
        Ok(browser)
    }

    fn command(&self, method: reqwest::Method, path: &str, body: Option<Value>) -> WdResult<Value> {
        let url = format!("{}{path}", self.session);
        let mut request = self.http.request(method.clone(), &url);
        if let Some(body) = body {
            request = request.json(&body);
        } else if method == reqwest::Method::POST {
            request = request.json(&json!({}));
        }
        let response = request
            .send()
            .map_err(|e| format!("{method} {path}: {e}"))?;
        let mut text = String::new();
        response
            .take(64 << 20)
            .read_to_string(&mut text)
            .map_err(|e| format!("{method} {path}: {e}"))?;
        let value: Value = serde_json::from_str(&text)
            .map_err(|e| format!("{method} {path}: {e}: {text:.300}"))?;
        let value = value.get("value").cloned().unwrap_or(Value::Null);
        if let Some(error) = value.get("error").and_then(Value::as_str) {
            let message = value["message"].as_str().unwrap_or("");
            return Err(format!("{method} {path}: {error}: {message:.600}"));
        }
        Ok(value)
    }

    pub fn goto(&self, url: &str) -> WdResult<()> {
        self.command(reqwest::Method::POST, "/url", Some(json!({"url": url})))
            .map(|_| ())
    }

    /// Runs `script` (a function body; `arguments` holds `args`) and returns its value.
    pub fn execute(&self, script: &str, args: Vec<Value>) -> WdResult<Value> {
        self.command(
            reqwest::Method::POST,
            "/execute/sync",
            Some(json!({"script": script, "args": args})),
        )
    }

    /// Polls `script` (which should return a truthy value when done) until it does.
    pub fn wait_for(
        &self,
        what: &str,
        timeout: Duration,
        script: &str,
        args: Vec<Value>,
    ) -> WdResult<Value> {
        let deadline = Instant::now() + timeout;
        loop {
            let last = match self.execute(script, args.clone()) {
                Ok(value) if truthy(&value) => return Ok(value),
                Ok(value) => value,
                Err(e) => Value::String(e),
            };
            if Instant::now() > deadline {
                return Err(format!(
                    "timed out after {timeout:?} waiting for {what} (last: {last})"
                ));
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    pub fn find(&self, css: &str) -> WdResult<String> {
        let value = self.command(
            reqwest::Method::POST,
            "/element",
            Some(json!({"using": "css selector", "value": css})),
        )?;
        value[ELEMENT_KEY]
            .as_str()
            .map(str::to_owned)
            .ok_or_else(|| format!("no element id for {css}: {value}"))
    }

    /// Waits until `css` matches a displayed element, then returns it.
    pub fn wait_element(&self, css: &str, timeout: Duration) -> WdResult<String> {
        self.wait_for(
            &format!("element {css}"),
            timeout,
            "const e = document.querySelector(arguments[0]); return !!e && e.getClientRects().length > 0;",
            vec![json!(css)],
        )?;
        self.find(css)
    }

    pub fn click(&self, element: &str) -> WdResult<()> {
        self.command(
            reqwest::Method::POST,
            &format!("/element/{element}/click"),
            None,
        )
        .map(|_| ())
    }

    pub fn clear(&self, element: &str) -> WdResult<()> {
        self.command(
            reqwest::Method::POST,
            &format!("/element/{element}/clear"),
            None,
        )
        .map(|_| ())
    }

    pub fn send_keys(&self, element: &str, text: &str) -> WdResult<()> {
        self.command(
            reqwest::Method::POST,
            &format!("/element/{element}/value"),
            Some(json!({"text": text})),
        )
        .map(|_| ())
    }

    pub fn set_window_size(&self, width: u32, height: u32) -> WdResult<()> {
        self.command(
            reqwest::Method::POST,
            "/window/rect",
            Some(json!({"width": width, "height": height})),
        )
        .map(|_| ())
    }

    /// A PNG of the viewport.
    pub fn screenshot(&self) -> WdResult<Vec<u8>> {
        let value = self.command(reqwest::Method::GET, "/screenshot", None)?;
        let encoded = value.as_str().ok_or("the screenshot is not a string")?;
        base64::engine::general_purpose::STANDARD
            .decode(encoded)
            .map_err(|e| e.to_string())
    }

    /// A Chrome DevTools Protocol command, through chromedriver.
    pub fn cdp(&self, cmd: &str, params: Value) -> WdResult<Value> {
        self.command(
            reqwest::Method::POST,
            "/goog/cdp/execute",
            Some(json!({"cmd": cmd, "params": params})),
        )
    }

    /// A PNG of the whole page (up to `max_height` CSS pixels tall), not just the viewport.
    pub fn screenshot_page(&self, path: &Path, max_height: u32) -> WdResult<()> {
        self.execute("window.scrollTo(0, 0);", vec![])?;
        let metrics = self.cdp("Page.getLayoutMetrics", json!({}))?;
        let width = metrics["cssLayoutViewport"]["clientWidth"]
            .as_f64()
            .unwrap_or(1280.0);
        let height = metrics["cssContentSize"]["height"]
            .as_f64()
            .unwrap_or(900.0)
            .min(f64::from(max_height));
        let shot = self.cdp(
            "Page.captureScreenshot",
            json!({"format": "png", "captureBeyondViewport": true,
                   "clip": {"x": 0, "y": 0, "width": width, "height": height, "scale": 1}}),
        )?;
        let encoded = shot["data"].as_str().ok_or("the screenshot has no data")?;
        let png = base64::engine::general_purpose::STANDARD
            .decode(encoded)
            .map_err(|e| e.to_string())?;
        std::fs::write(path, png).map_err(|e| format!("writing {}: {e}", path.display()))
    }

    /// The browser's log entries since the last call (`level`, `message`, `source`).
    pub fn console_log(&self) -> WdResult<Vec<Value>> {
        let value = self.command(
            reqwest::Method::POST,
            "/se/log",
            Some(json!({"type": "browser"})),
        )?;
        Ok(value.as_array().cloned().unwrap_or_default())
    }

    pub fn quit(&mut self) {
        let _ = self.http.delete(&self.session).send();
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        self.quit();
    }
}

pub fn truthy(value: &Value) -> bool {
    match value {
        Value::Null => false,
        Value::Bool(b) => *b,
        Value::Number(n) => n.as_f64().is_some_and(|n| n != 0.0),
        Value::String(s) => !s.is_empty(),
        Value::Array(_) | Value::Object(_) => true,
    }
}
