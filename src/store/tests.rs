//! What holds on SQLite: connection settings in force, URLs of unusual data dirs, migrations
//! that keep what references the rows they rebuild. The guarantees every database must keep
//! (claims, leases, deletion) are tested on SQLite and PostgreSQL alike in
//! `tests/integration/store.rs`.

use std::sync::Arc;

use image::RgbImage;

use super::jobs::JobStatus;
use super::scenes::SceneSource;
use super::*;
use crate::domain::JobKind;
use crate::scene::{Pose, Scene};

async fn store_with_scene() -> (tempfile::TempDir, Store, Id) {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).await.unwrap();
    let id = add_test_scene(&store).await;
    (dir, store, id)
}

async fn add_test_scene(store: &Store) -> Id {
    let poses = vec![Pose {
        x: 0.0,
        z: 0.0,
        heading: 0,
    }];
    let views = vec![RgbImage::from_pixel(4, 3, image::Rgb([1, 2, 3]))];
    let scene = Scene::new("test", "one-state", poses, vec![[None; 4]], views).unwrap();
    store
        .add_scene(Arc::new(scene), SceneSource::Generated)
        .await
        .unwrap()
        .id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_connection_has_wal_foreign_keys_and_the_busy_timeout() {
    let (_dir, store, _) = store_with_scene().await;
    let mut connections = Vec::new();
    for _ in 0..3 {
        connections.push(store.pool().acquire().await.unwrap());
    }
    for connection in &mut connections {
        let (mode,): (String,) = sqlx::query_as("PRAGMA journal_mode")
            .fetch_one(&mut **connection)
            .await
            .unwrap();
        let (keys,): (i64,) = sqlx::query_as("PRAGMA foreign_keys")
            .fetch_one(&mut **connection)
            .await
            .unwrap();
        let (busy,): (i64,) = sqlx::query_as("PRAGMA busy_timeout")
            .fetch_one(&mut **connection)
            .await
            .unwrap();
        assert_eq!(
            (mode.as_str(), keys, busy),
            ("wal", 1, BUSY_TIMEOUT.as_millis() as i64)
        );
    }
    // Foreign keys are enforced: a goal of no scene is refused.
    let orphan = sqlx::query(
        "INSERT INTO goals (id, scene_id, state, source, has_image, created_at) VALUES ($1, $2, 0, 'state', 0, '')",
    )
    .bind(Id::new())
    .bind(Id::new())
    .execute(store.pool())
    .await;
    assert!(orphan.is_err());
}

#[tokio::test]
async fn an_unreachable_database_is_named_without_its_password() {
    // Port 9 (discard) on the loopback: nothing listens, the connection is refused at once.
    let dir = tempfile::tempdir().unwrap();
    let error = Store::connect(
        Some("postgres://hausr:s3cret@127.0.0.1:9/hausr"),
        dir.path(),
    )
    .await
    .unwrap_err()
    .to_string();
    assert!(error.contains("PostgreSQL"), "{error}");
    assert!(
        error.contains("postgres://hausr:***@127.0.0.1:9/hausr"),
        "{error}"
    );
    assert!(!error.contains("s3cret"), "{error}");
    let error = Store::connect(Some("mysql://u:pw@h/db"), dir.path())
        .await
        .unwrap_err()
        .to_string();
    assert!(
        error.contains("mysql://u:***@h/db") && !error.contains("pw"),
        "{error}"
    );
    assert_eq!(redact_url("postgres://h/db"), "postgres://h/db");
    assert_eq!(redact_url("postgres://u@h/db"), "postgres://u@h/db");
}

#[tokio::test]
async fn a_data_dir_whose_path_reads_as_url_syntax_opens_where_it_says() {
    // The SQLite database is opened by URL: a path with a space, `?`, `#` or `%` must still
    // name the same file, not a truncated one.
    let parent = tempfile::tempdir().unwrap();
    let dir = parent.path().join("a b?c#d%20e");
    let store = Store::open(&dir).await.unwrap();
    add_test_scene(&store).await;
    store.close().await;
    assert!(dir.join(files::DATABASE_FILE).is_file());
    assert_eq!(
        std::fs::read_dir(parent.path()).unwrap().count(),
        1,
        "nothing created beside it"
    );
    let reopened = Store::open(&dir).await.unwrap();
    assert_eq!(reopened.scene_count().await.unwrap(), 1);
}

/// Migration 0004 rebuilds `scenes` and `jobs` on SQLite (to change their CHECKs): a database
/// made by the earlier migrations keeps every row, and the rows of other tables that reference
/// them (goals, checkpoints, job metrics, evaluations) keep pointing at them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_capture_migration_keeps_jobs_and_what_references_them() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, job) = database_before_captures(dir.path()).await;
    let store = Store::open(dir.path()).await.unwrap();
    check_migrated(&store, scene, job).await;
}

/// A SQLite database in `dir` made by migrations 1 to 3, holding a scene with a goal, and a
/// job on it with a metric point, a checkpoint and an evaluation of it. Returns (scene, job).
async fn database_before_captures(dir: &std::path::Path) -> (Id, Id) {
    let data = DataDir::create(dir).unwrap();
    sqlx::any::install_default_drivers();
    let pool = AnyPoolOptions::new()
        .max_connections(1)
        .after_connect(|connection, _| Box::pin(async move { sqlite_settings(connection).await }))
        .connect(&sqlite_url(&data.database()))
        .await
        .unwrap();
    let mut before = sqlx::migrate!("./migrations");
    let earlier: Vec<_> = before
        .migrations
        .iter()
        .filter(|m| m.version < 4)
        .cloned()
        .collect();
    assert_eq!(earlier.len(), 3);
    before.migrations = std::borrow::Cow::Owned(earlier);
    before.run(&pool).await.unwrap();
    let (scene, job, checkpoint) = (Id::new(), Id::new(), Id::new());
    let at = now();
    for (sql, binds) in [
        (
            "INSERT INTO scenes (id, name, states, view_width, view_height, unreachable_pairs,
                                 blocked_moves, source_format, file_bytes, created_at)
             VALUES ($1, 'old', 4, 8, 6, 0, 0, 'zip', 10, $2)",
            vec![scene.to_string(), at.clone()],
        ),
        (
            "INSERT INTO goals (id, scene_id, state, source, has_image, created_at)
             VALUES ($1, $2, 0, 'state', 0, $3)",
            vec![Id::new().to_string(), scene.to_string(), at.clone()],
        ),
        (
            "INSERT INTO jobs (id, kind, status, scene_id, goals, output_checkpoint_id, config,
                               step, total_steps, created_at, expected_seconds, rooms)
             VALUES ($1, 'train', 'succeeded', $2, '[0]', $3, '{}', 10, 10, $4, 12.5, NULL)",
            vec![job.to_string(), scene.to_string(), checkpoint.to_string(), at.clone()],
        ),
        (
            "INSERT INTO job_metrics (job_id, step, total_steps, frames_per_second, metrics, recorded_at)
             VALUES ($1, 10, 10, 100.0, '{\"loss\": 1.0}', $2)",
            vec![job.to_string(), at.clone()],
        ),
        (
            "INSERT INTO checkpoints (id, job_id, scene_id, kind, method, resolution, goals, steps,
                                      total_steps, finished, metrics, created_at)
             VALUES ($1, $2, $3, 'train', 'hausr', 84, '[0]', 10, 10, 1, '{}', $4)",
            vec![checkpoint.to_string(), job.to_string(), scene.to_string(), at.clone()],
        ),
        (
            "INSERT INTO evaluations (id, checkpoint_id, job_id, report, created_at)
             VALUES ($1, $2, $3, '{}', $4)",
            vec![Id::new().to_string(), checkpoint.to_string(), job.to_string(), at.clone()],
        ),
    ] {
        let mut query = sqlx::query(sql);
        for bind in binds {
            query = query.bind(bind);
        }
        query.execute(&pool).await.unwrap();
    }
    pool.close().await;
    (scene, job)
}

/// What [`database_before_captures`] held, after every migration.
async fn check_migrated(store: &Store, scene: Id, job: Id) {
    let record = store.job(job).await.unwrap();
    assert_eq!(
        (record.kind, record.status),
        (JobKind::Train, JobStatus::Succeeded)
    );
    assert_eq!((record.output_scene, record.result), (None, None));
    assert_eq!(record.expected_seconds, Some(12.5));
    assert_eq!(record.scene, Some(scene));
    assert_eq!(store.job_metrics(job).await.unwrap().len(), 1);
    let count = |sql: &'static str| {
        let store = store.clone();
        async move {
            let (n,): (i64,) = sqlx::query_as(sql)
                .bind(job)
                .fetch_one(store.pool())
                .await
                .unwrap();
            n
        }
    };
    assert_eq!(
        count("SELECT COUNT(*) FROM checkpoints WHERE job_id = $1").await,
        1
    );
    assert_eq!(
        count("SELECT COUNT(*) FROM checkpoints WHERE scene_id = (SELECT scene_id FROM jobs WHERE id = $1)").await,
        1
    );
    assert_eq!(
        count("SELECT COUNT(*) FROM evaluations WHERE job_id = $1").await,
        1
    );
    assert_eq!(
        count(
            "SELECT COUNT(*) FROM goals WHERE scene_id = (SELECT scene_id FROM jobs WHERE id = $1)"
        )
        .await,
        1
    );
    assert_eq!(
        store.scene(scene).await.unwrap().source_format,
        SceneSource::Zip
    );
    let broken: Vec<(String,)> = sqlx::query_as("SELECT \"table\" FROM pragma_foreign_key_check")
        .fetch_all(store.pool())
        .await
        .unwrap();
    assert!(broken.is_empty(), "{broken:?}");
    let indexes: Vec<(String,)> =
        sqlx::query_as("SELECT name FROM sqlite_master WHERE type = 'index' AND tbl_name = 'jobs' AND name LIKE 'jobs_by_%' ORDER BY name")
            .fetch_all(store.pool())
            .await
            .unwrap();
    let indexes: Vec<&str> = indexes.iter().map(|(n,)| n.as_str()).collect();
    assert_eq!(
        indexes,
        [
            "jobs_by_input_checkpoint",
            "jobs_by_scene",
            "jobs_by_status"
        ]
    );
    // Foreign keys are back on, and the new kind and columns are taken.
    let orphan = sqlx::query(
        "INSERT INTO job_metrics (job_id, step, total_steps, frames_per_second, metrics, recorded_at)
         VALUES ('no-such-job', 0, 0, 0, '{}', '')",
    )
    .execute(store.pool())
    .await;
    assert!(
        orphan.is_err(),
        "foreign keys are enforced after the migration"
    );
    let capture = store
        .insert_capture_job(Id::new(), &serde_json::json!({ "grid": 0.5 }))
        .await
        .unwrap();
    assert_eq!((capture.kind, capture.scene), (JobKind::Capture, None));
    let leftovers: Vec<(String,)> = sqlx::query_as(
        "SELECT name FROM sqlite_master WHERE name LIKE 'keep_%' OR name LIKE '%_new'",
    )
    .fetch_all(store.pool())
    .await
    .unwrap();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    // The old job's scene still cascades like before: deleting the job drops its series.
    sqlx::query("DELETE FROM jobs WHERE id = $1")
        .bind(job)
        .execute(store.pool())
        .await
        .unwrap();
    assert_eq!(store.job_metrics(job).await.unwrap().len(), 0);
    assert_eq!(
        count("SELECT COUNT(*) FROM checkpoints WHERE job_id = $1").await,
        0
    );
}
