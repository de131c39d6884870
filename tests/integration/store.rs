//! The store's guarantees on every database and object store there is to test on: SQLite and,
//! under `tests/cluster.sh`, a database of its own on the test PostgreSQL server; a `file://`
//! object store and, under the script, a prefix of its own in the test S3 bucket. One claimant
//! per job under concurrency, one fresh claim per idempotency key, leases that run out and fence the old run, scene deletion
//! guarded by active jobs, and checkpoints published by version, so that a reader gets one
//! complete version or nothing.
//!
//! What holds on SQLite alone (its connection settings, its migrations) is tested beside the
//! code, in `src/store/tests.rs`.

use crate::common;

use std::collections::HashSet;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use futures::StreamExt;
use hausr::domain::{JobConfig, JobKind, ProgressReport};
use hausr::store::idempotency::{Claim, StoredAnswer};
use hausr::store::jobs::{JobEnd, JobStatus, NewJob};
use hausr::store::objects::{checkpoint_files, Objects, MANIFEST, VERSION_MARKER};
use hausr::store::scenes::SceneSource;
use hausr::store::{Id, Store, StoreError};
use object_store::ObjectStore;

/// A store with the tiny scene on each database there is: SQLite always, PostgreSQL under
/// the script. Each comes with its data dir and the scene's id.
async fn stores_with_scene() -> Vec<(tempfile::TempDir, Store, Id)> {
    let mut stores = Vec::new();
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).await.unwrap();
    stores.push((dir, store));
    if let Some(url) = common::servers::postgres().await {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open_postgres(&url, dir.path()).await.unwrap();
        stores.push((dir, store));
    }
    let mut with_scene = Vec::new();
    for (dir, store) in stores {
        let scene = add_scene(&store).await;
        with_scene.push((dir, store, scene));
    }
    with_scene
}

async fn add_scene(store: &Store) -> Id {
    let scene = common::tiny_scene();
    let added = store.add_scene(scene, SceneSource::Generated).await;
    added.unwrap().id
}

fn pretrain(scene: Id) -> NewJob {
    NewJob {
        kind: JobKind::Pretrain,
        scene,
        goals: vec![0],
        rooms: Vec::new(),
        checkpoint: None,
        config: JobConfig::default(),
        expected_seconds: Some(12.5),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_claims_take_each_job_once_oldest_first() {
    for (_dir, store, scene) in stores_with_scene().await {
        let mut submitted = Vec::new();
        for _ in 0..24 {
            submitted.push(store.insert_job(pretrain(scene)).await.unwrap().id);
        }
        let claimants: Vec<_> = (0..6)
            .map(|worker| {
                let store = store.clone();
                tokio::spawn(async move {
                    let mut claimed = Vec::new();
                    while let Some(job) = store
                        .claim_next_job(&format!("w{worker}"), &[])
                        .await
                        .unwrap()
                    {
                        claimed.push(job.id);
                    }
                    claimed
                })
            })
            .collect();
        let mut all = Vec::new();
        for claimant in claimants {
            let claimed = claimant.await.unwrap();
            // Each claimant sees the queue in submission order.
            let positions: Vec<_> = claimed
                .iter()
                .map(|id| submitted.iter().position(|s| s == id).unwrap())
                .collect();
            assert!(positions.windows(2).all(|w| w[0] < w[1]), "{positions:?}");
            all.extend(claimed);
        }
        assert_eq!(all.len(), submitted.len(), "every job claimed exactly once");
        assert_eq!(all.iter().collect::<HashSet<_>>().len(), submitted.len());
        let counts = store.job_counts().await.unwrap();
        assert!(
            counts.contains(&(JobStatus::Running, 24)) && counts.contains(&(JobStatus::Queued, 0)),
            "{:?}: {counts:?}",
            store.backend()
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_idempotency_key_is_claimed_once_answered_once_and_replayed() {
    let answer = StoredAnswer {
        status: 201,
        location: Some("/scenes/1".into()),
        content_type: Some("application/json".into()),
        body: "{\"id\":1}".into(),
    };
    for (_dir, store, _) in stores_with_scene().await {
        // Eight claims of one new key at once: one is fresh, the others see it in progress.
        let claims: Vec<_> = (0..8)
            .map(|_| {
                let store = store.clone();
                tokio::spawn(async move {
                    store
                        .claim_idempotency_key("k1", "POST /scenes", "d1")
                        .await
                        .unwrap()
                })
            })
            .collect();
        let mut claims: Vec<Claim> = futures::future::join_all(claims)
            .await
            .into_iter()
            .map(Result::unwrap)
            .collect();
        claims.sort_by_key(|c| c != &Claim::Fresh);
        assert_eq!(claims[0], Claim::Fresh);
        assert!(
            claims[1..].iter().all(|c| c == &Claim::InProgress),
            "{claims:?}"
        );

        let other = store
            .claim_idempotency_key("k1", "POST /jobs", "d1")
            .await
            .unwrap();
        assert_eq!(
            other,
            Claim::OtherRequest {
                route: "POST /scenes".into()
            }
        );
        let other_body = store
            .claim_idempotency_key("k1", "POST /scenes", "d2")
            .await;
        assert_eq!(
            other_body.unwrap(),
            Claim::OtherRequest {
                route: "POST /scenes".into()
            }
        );

        store.answer_idempotency_key("k1", &answer).await.unwrap();
        // Answered, the key is no longer released by a failing request.
        store.release_idempotency_key("k1").await.unwrap();
        let again = store
            .claim_idempotency_key("k1", "POST /scenes", "d1")
            .await
            .unwrap();
        assert_eq!(again, Claim::Answered(answer.clone()));

        // A released claim (its request failed) is fresh again.
        let first = store
            .claim_idempotency_key("k2", "POST /jobs", "d3")
            .await
            .unwrap();
        assert_eq!(first, Claim::Fresh);
        store.release_idempotency_key("k2").await.unwrap();
        let retried = store
            .claim_idempotency_key("k2", "POST /jobs", "d4")
            .await
            .unwrap();
        assert_eq!(retried, Claim::Fresh);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_takes_only_its_kinds() {
    for (_dir, store, scene) in stores_with_scene().await {
        let pretrain_job = store.insert_job(pretrain(scene)).await.unwrap();
        assert_eq!(
            pretrain_job.expected_seconds,
            Some(12.5),
            "{:?}",
            store.backend()
        );
        assert_eq!(store.active_job_count().await.unwrap(), 1);
        let train_job = store
            .insert_job(NewJob {
                kind: JobKind::Train,
                ..pretrain(scene)
            })
            .await
            .unwrap();
        let only = [JobKind::Train, JobKind::Finetune];
        let claimed = store.claim_next_job("gpu", &only).await.unwrap().unwrap();
        assert_eq!(claimed.id, train_job.id, "{:?}", store.backend());
        assert!(store.claim_next_job("gpu", &only).await.unwrap().is_none());
        let rest = store.claim_next_job("any", &[]).await.unwrap().unwrap();
        assert_eq!(rest.id, pretrain_job.id);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_expired_lease_requeues_the_job_and_fences_the_old_run() {
    for (_dir, store, scene) in stores_with_scene().await {
        let backend = store.backend();
        let job = store.insert_job(pretrain(scene)).await.unwrap();
        let first = store.claim_next_job("dies", &[]).await.unwrap().unwrap();
        let report = |step| ProgressReport {
            step,
            total: 100,
            frames_per_second: 1.0,
            metrics: Default::default(),
        };
        store
            .record_progress(job.id, first.attempts, &report(10))
            .await
            .unwrap();
        store
            .record_checkpoint_written(job.id, first.attempts, 10)
            .await
            .unwrap();
        store
            .record_progress(job.id, first.attempts, &report(15))
            .await
            .unwrap();
        // A fresh heartbeat holds the lease.
        assert_eq!(
            store.heartbeat(job.id, first.attempts).await.unwrap(),
            Some(false)
        );
        assert!(store
            .requeue_expired_leases(Duration::from_secs(60))
            .await
            .unwrap()
            .is_empty());
        // Its worker goes quiet past the lease: the job is queued again, wound back to its
        // checkpoint, and the next claim is a new attempt that resumes there.
        tokio::time::sleep(Duration::from_millis(50)).await;
        let requeued = store
            .requeue_expired_leases(Duration::from_millis(20))
            .await
            .unwrap();
        assert_eq!(requeued, vec![job.id], "{backend:?}");
        let queued = store.job(job.id).await.unwrap();
        assert_eq!((queued.status, queued.step), (JobStatus::Queued, 10));
        let steps: Vec<u64> = store
            .job_metrics(job.id)
            .await
            .unwrap()
            .iter()
            .map(|p| p.step)
            .collect();
        assert_eq!(steps, vec![10]);
        let second = store.claim_next_job("lives", &[]).await.unwrap().unwrap();
        assert_eq!((second.id, second.attempts, second.step), (job.id, 2, 10));
        // The old run, if it still runs somewhere, can no longer write or end the job.
        assert_eq!(store.heartbeat(job.id, first.attempts).await.unwrap(), None);
        assert!(matches!(
            store
                .record_progress(job.id, first.attempts, &report(20))
                .await,
            Err(StoreError::Conflict(_))
        ));
        let late = JobEnd::Failed {
            error: "late".into(),
        };
        assert!(matches!(
            store.end_job(job.id, first.attempts, late).await,
            Err(StoreError::Conflict(_))
        ));
        let done = JobEnd::Failed {
            error: "done".into(),
        };
        let ended = store.end_job(job.id, second.attempts, done).await.unwrap();
        assert_eq!(
            (ended.status, ended.error.as_deref(), ended.attempts),
            (JobStatus::Failed, Some("done"), 2)
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scene_in_use_cannot_be_deleted_and_orphans_are_swept() {
    for (_dir, store, scene) in stores_with_scene().await {
        let job = store.insert_job(pretrain(scene)).await.unwrap();
        assert!(matches!(
            store.delete_scene(scene).await,
            Err(StoreError::Conflict(_))
        ));
        store.request_cancel(job.id).await.unwrap();
        store.delete_scene(scene).await.unwrap();
        assert!(!store.dir().scene_file(scene).exists());
        assert_eq!(store.job(job.id).await.unwrap().scene, None);
        assert!(matches!(
            store.delete_scene(scene).await,
            Err(StoreError::NotFound { .. })
        ));

        // Leftovers of interrupted writes and deletions go; live files stay.
        let live = add_scene(&store).await;
        let orphan_scene = store.dir().scene_file(Id::new());
        std::fs::write(&orphan_scene, b"zip?").unwrap();
        let temp = store.dir().goals_dir().join(".tmp-123-goal.png");
        std::fs::write(&temp, b"half").unwrap();
        let stray_checkpoint = store.dir().checkpoint_dir(Id::new());
        std::fs::create_dir_all(&stray_checkpoint).unwrap();
        let kept = store.insert_job(pretrain(live)).await.unwrap();
        let kept_checkpoint = store.dir().checkpoint_dir(kept.output_checkpoint.unwrap());
        std::fs::create_dir_all(&kept_checkpoint).unwrap();
        assert_eq!(store.sweep_orphan_files().await.unwrap(), 3);
        assert!(!orphan_scene.exists() && !temp.exists() && !stray_checkpoint.exists());
        assert!(store.dir().scene_file(live).exists() && kept_checkpoint.exists());
    }
}

/// An object store to test on, and a listing of its keys that goes around hausr.
struct TestObjects {
    objects: Objects,
    raw: Arc<dyn ObjectStore>,
}

/// The object stores there are: a `file://` one always, and a prefix of the test S3 bucket
/// under the script.
async fn object_stores(scratch: &Path) -> Vec<TestObjects> {
    let local = scratch.join("objects");
    let mut stores = vec![TestObjects {
        objects: Objects::connect(&format!("file://{}", local.display()))
            .await
            .unwrap(),
        raw: Arc::new(object_store::local::LocalFileSystem::new_with_prefix(&local).unwrap()),
    }];
    if let Some(url) = common::servers::s3() {
        let (bucket, prefix) = url["s3://".len()..].split_once('/').unwrap();
        let s3 = object_store::aws::AmazonS3Builder::from_env()
            .with_bucket_name(bucket)
            .build()
            .unwrap();
        stores.push(TestObjects {
            objects: Objects::connect(&url)
                .await
                .expect("the test S3 server answers"),
            raw: Arc::new(object_store::prefix::PrefixStore::new(s3, prefix)),
        });
    }
    stores
}

impl TestObjects {
    /// Every key under checkpoint `id`'s prefix, sorted.
    async fn keys(&self, id: Id) -> Vec<String> {
        let prefix = object_store::path::Path::from(format!("checkpoints/{id}"));
        let mut keys: Vec<String> = self
            .raw
            .list(Some(&prefix))
            .map(|m| m.unwrap().location.to_string())
            .collect()
            .await;
        keys.sort();
        keys
    }
}

/// A checkpoint directory whose every file says which version it is.
fn write_checkpoint(dir: &Path, version: &str) {
    std::fs::create_dir_all(dir.join("reconstructions")).unwrap();
    std::fs::write(
        dir.join("weights.safetensors"),
        format!("weights {version}"),
    )
    .unwrap();
    std::fs::write(dir.join("reconstructions/0.png"), format!("png {version}")).unwrap();
    std::fs::write(
        dir.join("meta.json"),
        format!("{{\"version\": \"{version}\"}}"),
    )
    .unwrap();
}

/// The files of a fetched directory and their contents, marker aside.
fn contents(dir: &Path) -> Vec<(String, String)> {
    checkpoint_files(dir)
        .unwrap()
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(dir.join(&p)).unwrap();
            (p, text)
        })
        .collect()
}

fn expected(version: &str) -> Vec<(String, String)> {
    vec![
        (
            "meta.json".into(),
            format!("{{\"version\": \"{version}\"}}"),
        ),
        ("reconstructions/0.png".into(), format!("png {version}")),
        ("weights.safetensors".into(), format!("weights {version}")),
    ]
}

/// The names in `dir`, sorted.
fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

#[tokio::test]
async fn a_publish_interrupted_before_its_manifest_leaves_readers_the_previous_version_or_nothing()
{
    let scratch = tempfile::tempdir().unwrap();
    for store in object_stores(scratch.path()).await {
        let objects = &store.objects;
        let id = Id::new();
        let writer = scratch.path().join(format!("writer-{id}"));
        let reader = |name: &str| {
            scratch
                .path()
                .join(format!("{name}-{id}"))
                .join(id.to_string())
        };
        let (first, second) = (reader("first"), reader("second"));

        // Interrupted before anything was ever published: every file is in the store under
        // its version, and a reader accepts none of it.
        write_checkpoint(&writer, "v0");
        let pending = objects.upload_checkpoint(id, &writer).await.unwrap();
        let uploaded = store.keys(id).await;
        assert_eq!(uploaded.len(), 3, "{uploaded:?}");
        drop(pending);
        assert_eq!(objects.fetch_checkpoint(id, &first).await.unwrap(), None);
        assert!(!first.exists());
        assert_eq!(entries(first.parent().unwrap()), Vec::<String>::new());

        // Published: a reader gets that version whole, marked.
        write_checkpoint(&writer, "v1");
        let v1 = objects.publish_checkpoint(id, &writer).await.unwrap();
        let fetched = objects.fetch_checkpoint(id, &first).await.unwrap();
        assert_eq!(fetched.as_ref(), Some(&v1));
        assert_eq!(contents(&first), expected("v1"));
        assert_eq!(
            std::fs::read_to_string(first.join(VERSION_MARKER)).unwrap(),
            v1.version
        );

        // A second version uploaded but not published: readers old and new see v1.
        write_checkpoint(&writer, "v2");
        let pending = objects.upload_checkpoint(id, &writer).await.unwrap();
        let unpublished = pending.manifest().version.clone();
        drop(pending);
        assert!(store
            .keys(id)
            .await
            .iter()
            .any(|k| k.contains(&unpublished)));
        for dir in [&first, &second] {
            let fetched = objects.fetch_checkpoint(id, dir).await.unwrap();
            assert_eq!(fetched.as_ref(), Some(&v1));
            assert_eq!(contents(dir), expected("v1"));
        }

        // The next publish replaces v1 for a reader holding it, and leaves only itself and
        // its manifest in the store (the interrupted uploads' objects are gone).
        write_checkpoint(&writer, "v3");
        let v3 = objects.publish_checkpoint(id, &writer).await.unwrap();
        let fetched = objects.fetch_checkpoint(id, &first).await.unwrap();
        assert_eq!(fetched.as_ref(), Some(&v3));
        assert_eq!(contents(&first), expected("v3"));
        let mut left: Vec<String> = expected("v3")
            .into_iter()
            .map(|(p, _)| format!("checkpoints/{id}/{}/{p}", v3.version))
            .collect();
        left.push(format!("checkpoints/{id}/{MANIFEST}"));
        left.sort();
        assert_eq!(store.keys(id).await, left, "{}", objects.url());
        // No temporary directory is left beside the reader's.
        assert_eq!(entries(first.parent().unwrap()), vec![id.to_string()]);
    }
}

#[tokio::test]
async fn a_fetch_that_cannot_complete_leaves_the_reader_what_it_had() {
    let scratch = tempfile::tempdir().unwrap();
    for store in object_stores(scratch.path()).await {
        let objects = &store.objects;
        let id = Id::new();
        let writer = scratch.path().join(format!("writer-{id}"));
        let reader = scratch
            .path()
            .join(format!("reader-{id}"))
            .join(id.to_string());
        write_checkpoint(&writer, "v1");
        objects.publish_checkpoint(id, &writer).await.unwrap();
        objects.fetch_checkpoint(id, &reader).await.unwrap();

        // v2 is published, then loses a file: the reader's fetch fails, and it still holds v1
        // whole, with nothing half-downloaded beside it.
        write_checkpoint(&writer, "v2");
        let v2 = objects.publish_checkpoint(id, &writer).await.unwrap();
        objects
            .delete(&format!(
                "checkpoints/{id}/{}/weights.safetensors",
                v2.version
            ))
            .await
            .unwrap();
        let error = objects.fetch_checkpoint(id, &reader).await.unwrap_err();
        assert!(error.to_string().contains("missing"), "{error}");
        assert_eq!(contents(&reader), expected("v1"));
        assert_eq!(entries(reader.parent().unwrap()), vec![id.to_string()]);
    }
}
