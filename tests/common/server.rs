//! The in-process test server: the real app on port 0 with a fresh data dir, and a reqwest
//! client for it. Each test file adds its own defaults and requests as a trait on it.

use std::path::Path;
use std::sync::Arc;

use hausr::jobs::JobRunner;
use hausr::server::{self, RunningServer, ServeConfig};

pub struct TestServer {
    server: Option<RunningServer>,
    data: tempfile::TempDir,
    config: ServeConfig,
    runner: Option<Arc<dyn JobRunner>>,
    pub http: reqwest::Client,
    pub url: String,
    pub token: Option<String>,
}

impl TestServer {
    /// Starts the server with `configure`'s changes to the test defaults (port 0, a fresh data
    /// dir, no workers, no demo scene, no static files), running jobs with `runner` (the
    /// training library when `None`).
    pub async fn launch(
        configure: impl FnOnce(&mut ServeConfig),
        runner: Option<Arc<dyn JobRunner>>,
    ) -> TestServer {
        let data = tempfile::tempdir().unwrap();
        let mut config = ServeConfig {
            addr: "127.0.0.1:0".parse().unwrap(),
            data_dir: data.path().to_path_buf(),
            workers: 0,
            demo_scene: false,
            static_dir: None,
            ..ServeConfig::default()
        };
        configure(&mut config);
        let server = start(&config, runner.clone()).await;
        TestServer {
            url: server.url(),
            server: Some(server),
            token: config.api_token.clone(),
            data,
            config,
            runner,
            http: reqwest::Client::new(),
        }
    }

    /// Shuts the server down and starts a new one on the same data dir.
    pub async fn restart(mut self) -> TestServer {
        self.server
            .take()
            .unwrap()
            .shutdown()
            .await
            .expect("the server shuts down cleanly");
        let server = start(&self.config, self.runner.clone()).await;
        self.url = server.url();
        self.server = Some(server);
        // The new server may get the old one's port: a kept-alive connection to the old one
        // would be reused and fail mid-request.
        self.http = reqwest::Client::new();
        self
    }

    pub fn request(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let builder = self.http.request(method, format!("{}{path}", self.url));
        match &self.token {
            Some(token) => builder.bearer_auth(token),
            None => builder,
        }
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.request(reqwest::Method::GET, path)
            .send()
            .await
            .unwrap()
    }

    pub async fn delete(&self, path: &str) -> reqwest::Response {
        self.request(reqwest::Method::DELETE, path)
            .send()
            .await
            .unwrap()
    }

    pub async fn post_json(&self, path: &str, body: &serde_json::Value) -> reqwest::Response {
        self.request(reqwest::Method::POST, path)
            .json(body)
            .send()
            .await
            .unwrap()
    }

    pub async fn post_bytes(
        &self,
        path: &str,
        content_type: &str,
        body: Vec<u8>,
    ) -> reqwest::Response {
        self.request(reqwest::Method::POST, path)
            .header("content-type", content_type)
            .body(body)
            .send()
            .await
            .unwrap()
    }

    pub async fn healthy(&self) -> bool {
        self.http
            .get(format!("{}/healthz", self.url))
            .send()
            .await
            .is_ok_and(|r| r.status() == reqwest::StatusCode::OK)
    }

    /// `/metrics` as text.
    pub async fn metrics(&self) -> String {
        self.get("/metrics").await.text().await.unwrap()
    }

    pub fn data_dir(&self) -> &Path {
        self.data.path()
    }

    pub async fn stop(mut self) {
        if let Some(server) = self.server.take() {
            server
                .shutdown()
                .await
                .expect("the server shuts down cleanly");
        }
    }
}

async fn start(config: &ServeConfig, runner: Option<Arc<dyn JobRunner>>) -> RunningServer {
    match runner {
        Some(runner) => server::start_with_runner(config.clone(), runner).await,
        None => server::start(config.clone()).await,
    }
    .expect("the server starts")
}
