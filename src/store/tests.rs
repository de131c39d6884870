//! The store's guarantees: connection settings in force, one claimant per job under
//! concurrency, scene deletion guarded by active jobs, orphan files swept.

use std::collections::HashSet;
use std::sync::Arc;

use image::RgbImage;

use super::jobs::{JobStatus, NewJob};
use super::scenes::SceneSource;
use super::*;
use crate::scene::{Pose, Scene};
use crate::spec::{JobConfig, JobKind};

async fn store_with_scene() -> (tempfile::TempDir, Store, Id) {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).await.unwrap();
    let poses = vec![Pose {
        x: 0.0,
        z: 0.0,
        heading: 0,
    }];
    let views = vec![RgbImage::from_pixel(4, 3, image::Rgb([1, 2, 3]))];
    let scene = Scene::new("test", "one-state", poses, vec![[None; 4]], views).unwrap();
    let id = store
        .add_scene(Arc::new(scene), SceneSource::Generated)
        .await
        .unwrap()
        .id;
    (dir, store, id)
}

fn pretrain(scene: Id) -> NewJob {
    NewJob {
        kind: JobKind::Pretrain,
        scene,
        goals: vec![0],
        checkpoint: None,
        config: JobConfig::default(),
    }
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
        "INSERT INTO goals (id, scene_id, state, source, has_image, created_at) VALUES (?, ?, 0, 'state', 0, '')",
    )
    .bind(Id::new())
    .bind(Id::new())
    .execute(store.pool())
    .await;
    assert!(orphan.is_err());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_claims_take_each_job_once_oldest_first() {
    let (_dir, store, scene) = store_with_scene().await;
    let mut submitted = Vec::new();
    for _ in 0..24 {
        submitted.push(store.insert_job(pretrain(scene)).await.unwrap().id);
    }
    let claimants: Vec<_> = (0..6)
        .map(|worker| {
            let store = store.clone();
            tokio::spawn(async move {
                let mut claimed = Vec::new();
                while let Some(job) = store.claim_next_job(&format!("w{worker}")).await.unwrap() {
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
    assert!(counts.contains(&(JobStatus::Running, 24)) && counts.contains(&(JobStatus::Queued, 0)));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_scene_in_use_cannot_be_deleted_and_orphans_are_swept() {
    let (_dir, store, scene) = store_with_scene().await;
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
    let (_dir2, store, live) = store_with_scene().await;
    let orphan_scene = store.dir().scene_file(Id::new());
    std::fs::write(&orphan_scene, b"zip?").unwrap();
    let temp = store.dir().goals_dir().join(".tmp-123-goal.png");
    std::fs::write(&temp, b"half").unwrap();
    let stray_checkpoint = store.dir().checkpoint_dir(Id::new());
    std::fs::create_dir_all(&stray_checkpoint).unwrap();
    let kept_checkpoint = store.dir().checkpoint_dir(
        store
            .insert_job(pretrain(live))
            .await
            .unwrap()
            .output_checkpoint
            .unwrap(),
    );
    std::fs::create_dir_all(&kept_checkpoint).unwrap();
    assert_eq!(store.sweep_orphan_files().await.unwrap(), 3);
    assert!(!orphan_scene.exists() && !temp.exists() && !stray_checkpoint.exists());
    assert!(store.dir().scene_file(live).exists() && kept_checkpoint.exists());
}
