//! `Idempotency-Key` over real HTTP: an upload or a job submission sent again with its key
//! gets the first answer and creates nothing, across a restart; a key sent with another
//! request, or malformed, is refused; a request that failed is run again when it is retried.

use crate::common;

use reqwest::StatusCode;
use serde_json::{json, Value};

use crate::common::http::problem;
use crate::common::server::TestServer;

async fn upload(server: &TestServer, key: &str, query: &str) -> reqwest::Response {
    server
        .request(reqwest::Method::POST, &format!("/scenes{query}"))
        .header("content-type", "application/zip")
        .header("idempotency-key", key)
        .body(common::tiny_zip().to_vec())
        .send()
        .await
        .unwrap()
}

async fn submit(server: &TestServer, key: &str, body: &Value) -> reqwest::Response {
    server
        .request(reqwest::Method::POST, "/jobs")
        .header("idempotency-key", key)
        .json(body)
        .send()
        .await
        .unwrap()
}

async fn count(server: &TestServer, path: &str, field: &str) -> usize {
    let list: Value = server.get(path).await.json().await.unwrap();
    list[field].as_array().unwrap().len()
}

fn replayed(response: &reqwest::Response) -> bool {
    response.headers().get("idempotent-replayed").is_some()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_sent_again_with_its_key_gets_the_first_answer_and_creates_nothing() {
    let server = TestServer::launch(|_| {}, None).await;

    let first = upload(&server, "upload-1", "").await;
    assert_eq!(first.status(), StatusCode::CREATED);
    assert!(!replayed(&first));
    let location = first.headers()["location"].clone();
    let scene: Value = first.json().await.unwrap();
    let again = upload(&server, "\"upload-1\"", "").await;
    assert_eq!(again.status(), StatusCode::CREATED);
    assert!(replayed(&again));
    assert_eq!(again.headers()["location"], location);
    assert_eq!(again.headers()["content-type"], "application/json");
    assert_eq!(again.json::<Value>().await.unwrap(), scene);
    assert_eq!(count(&server, "/scenes", "scenes").await, 1);
    // Without a key, the same bytes are another scene, as before.
    let unkeyed = server
        .post_bytes("/scenes", "application/zip", common::tiny_zip().to_vec())
        .await;
    assert_eq!(unkeyed.status(), StatusCode::CREATED);
    assert_eq!(count(&server, "/scenes", "scenes").await, 2);

    let id = scene["id"].as_str().unwrap().to_owned();
    let job = json!({"kind": "pretrain", "scene": id, "goals": [3], "config": {"steps": 10}});
    let first = submit(&server, "job-1", &job).await;
    assert_eq!(first.status(), StatusCode::ACCEPTED);
    let queued: Value = first.json().await.unwrap();
    let again = submit(&server, "job-1", &job).await;
    assert!(replayed(&again));
    assert_eq!(again.json::<Value>().await.unwrap()["id"], queued["id"]);
    assert_eq!(count(&server, "/jobs", "jobs").await, 1);

    // The key outlives the server.
    let server = server.restart().await;
    let after_restart = submit(&server, "job-1", &job).await;
    assert_eq!(after_restart.status(), StatusCode::ACCEPTED);
    assert!(replayed(&after_restart));
    assert_eq!(count(&server, "/jobs", "jobs").await, 1);

    keys_of_other_requests_and_bad_keys_are_refused(&server, &job).await;
    a_failed_request_runs_again_when_retried(&server, &id).await;
}

async fn keys_of_other_requests_and_bad_keys_are_refused(server: &TestServer, job: &Value) {
    let mut other = job.clone();
    other["config"]["steps"] = json!(20);
    let detail = problem(
        submit(server, "job-1", &other).await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(
        detail.contains("job-1") && detail.contains("another request"),
        "{detail}"
    );
    let detail = problem(
        upload(server, "job-1", "").await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("POST /jobs"), "{detail}");
    // The same bytes with a query are another request too.
    let detail = problem(
        upload(server, "upload-1", "?fov=60").await,
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(detail.contains("another request"), "{detail}");
    for bad in ["", "two words", &"k".repeat(256)] {
        let detail = problem(upload(server, bad, "").await, StatusCode::BAD_REQUEST).await;
        assert!(detail.contains("Idempotency-Key"), "{bad:?}: {detail}");
    }
    assert_eq!(count(server, "/jobs", "jobs").await, 1);
    assert_eq!(count(server, "/scenes", "scenes").await, 2);
}

async fn a_failed_request_runs_again_when_retried(server: &TestServer, scene: &str) {
    let unknown_goal = json!({"kind": "pretrain", "scene": scene, "goals": [4000]});
    for _ in 0..2 {
        let response = submit(server, "job-2", &unknown_goal).await;
        assert!(!replayed(&response));
        problem(response, StatusCode::UNPROCESSABLE_ENTITY).await;
    }
    // Nothing was kept for the failure, so the key is free for the corrected request.
    let fixed = json!({"kind": "pretrain", "scene": scene, "goals": [4], "config": {"steps": 10}});
    let response = submit(server, "job-2", &fixed).await;
    assert_eq!(response.status(), StatusCode::ACCEPTED);
    assert!(!replayed(&response));
    assert_eq!(count(server, "/jobs", "jobs").await, 2);
}
