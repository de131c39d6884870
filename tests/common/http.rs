//! Checks the HTTP tests share: problem documents and what a data dir holds.

use std::path::Path;

use reqwest::StatusCode;
use serde_json::Value;

/// Checks a response is a problem document (RFC 9457) with `status`: its content type, its
/// `status`, a `urn:hausr:problem:` type and a title; returns its `detail`.
pub async fn problem(response: reqwest::Response, status: StatusCode) -> String {
    assert_eq!(response.status(), status, "{:?}", response.url().path());
    let content_type = response.headers()["content-type"]
        .to_str()
        .unwrap()
        .to_owned();
    assert_eq!(content_type, "application/problem+json");
    let body: Value = response.json().await.unwrap();
    assert_eq!(body["status"], status.as_u16(), "{body}");
    assert!(
        body["type"]
            .as_str()
            .unwrap()
            .starts_with("urn:hausr:problem:"),
        "{body}"
    );
    assert!(body["title"].is_string(), "{body}");
    body["detail"].as_str().expect("a detail").to_owned()
}

/// The names in `dir`, sorted; none when it does not exist.
pub fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}
