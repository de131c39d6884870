//! The object store (`--object-store s3://bucket/prefix` or `file:///path`): scene archives,
//! goal images and checkpoints shared by processes on many machines, through the
//! `object_store` crate. Without one, the data dir holds everything, as it always has.
//!
//! With one, the data dir is each process's local cache: the training library reads and writes
//! checkpoints on disk, and what it needs that another machine wrote is fetched first (to a
//! temporary name, then renamed). Keys, under the URL's prefix:
//!
//! ```text
//! scenes/<id>.zip                          written once, before the scene's row commits
//! goals/<id>.png                           written once, before the goal's row commits
//! checkpoints/<id>/<version>/<file>        one upload of a checkpoint directory, never rewritten
//! checkpoints/<id>/manifest.json           names the published version and its files
//! ```
//!
//! A checkpoint is rewritten while its job trains, so it is published by version: every file
//! of a snapshot goes to a fresh `<version>/` prefix, and only then does one PUT replace the
//! manifest. Readers start from the manifest and fetch only the files it names, so they get one
//! complete version or nothing; a publish interrupted before its manifest leaves the previous
//! version in force (and objects under a prefix no manifest names, removed by the checkpoint's
//! next publish).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures::StreamExt;
use object_store::aws::AmazonS3Builder;
use object_store::buffered::BufWriter;
use object_store::local::LocalFileSystem;
use object_store::path::Path as Key;
use object_store::prefix::PrefixStore;
use object_store::RetryConfig;
use object_store::{ObjectStore, ObjectStoreExt, PutPayload};
use serde::{Deserialize, Serialize};
use tokio::io::AsyncWriteExt;

use super::files::{self, TEMP_PREFIX};
use super::{redact_url, Id, Store, StoreError};
use crate::domain::META_FILE;

/// How long the start-up check may wait for the store's first answer.
const PROBE_TIMEOUT: Duration = Duration::from_secs(10);

/// The manifest's key under a checkpoint's prefix.
pub const MANIFEST: &str = "manifest.json";

/// In a fetched checkpoint directory: the version it holds. Written only by a fetch, into the
/// temporary directory before it is renamed into place.
pub const VERSION_MARKER: &str = ".published";

/// How often a reader starts over from the manifest when the version it was fetching was
/// replaced (and removed) by a newer publish meanwhile.
const FETCH_TRIES: usize = 3;

/// A connected object store. Cheap to clone.
#[derive(Clone)]
pub struct Objects {
    store: Arc<dyn ObjectStore>,
    /// The same store through a client that does not retry, for [`Objects::answers`].
    probe: Arc<dyn ObjectStore>,
    /// The URL it was opened with, without a password.
    url: String,
    /// One fetch at a time per checkpoint in this process, so two readers do not both download
    /// it and swap directories under each other.
    fetching: Arc<Mutex<HashMap<Id, Arc<tokio::sync::Mutex<()>>>>>,
}

impl std::fmt::Debug for Objects {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Objects").field("url", &self.url).finish()
    }
}

/// What a published checkpoint version holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    pub version: String,
    pub files: Vec<ManifestFile>,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ManifestFile {
    /// Relative to the checkpoint directory, `/`-separated.
    pub path: String,
    pub bytes: u64,
}

impl Manifest {
    /// Refuses a manifest a reader could not use safely: paths that leave the directory, or
    /// no `meta.json`.
    fn check(&self) -> Result<(), String> {
        if self.version.is_empty() || self.version.contains('/') {
            return Err(format!("bad version '{}'", self.version));
        }
        for file in &self.files {
            let bad = file.path.is_empty()
                || file.path.starts_with('/')
                || file
                    .path
                    .split('/')
                    .any(|part| part.is_empty() || part == "." || part == "..");
            if bad {
                return Err(format!("bad file path '{}'", file.path));
            }
        }
        if !self.files.iter().any(|f| f.path == META_FILE) {
            return Err(format!("no {META_FILE}"));
        }
        Ok(())
    }
}

/// A checkpoint version whose files are all uploaded, not yet published: dropping it
/// publishes nothing, and readers go on seeing the previous version.
#[must_use = "a checkpoint is published only by commit()"]
pub struct PendingPublish {
    objects: Objects,
    id: Id,
    manifest: Manifest,
}

impl PendingPublish {
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// Publishes the version with one PUT of the manifest, then removes the checkpoint's
    /// other versions (older ones, and leftovers of interrupted publishes).
    pub async fn commit(self) -> Result<Manifest, StoreError> {
        let objects = &self.objects;
        let text = serde_json::to_vec_pretty(&self.manifest).map_err(StoreError::corrupt)?;
        objects
            .store
            .put(&manifest_key(self.id), PutPayload::from(text))
            .await
            .map_err(|e| objects.error(format!("publishing checkpoint {}", self.id), e))?;
        let keep = format!("{}/", self.manifest.version);
        let prefix = checkpoint_prefix(self.id);
        let mut listing = objects.store.list(Some(&prefix));
        let mut stale = Vec::new();
        while let Some(meta) = listing.next().await {
            match meta {
                Ok(meta) => {
                    let relative = meta
                        .location
                        .as_ref()
                        .strip_prefix(prefix.as_ref())
                        .unwrap_or_default()
                        .trim_start_matches('/')
                        .to_owned();
                    if relative != MANIFEST && !relative.starts_with(&keep) {
                        stale.push(meta.location);
                    }
                }
                Err(e) => {
                    tracing::warn!(checkpoint = %self.id, error = %e, "could not list old checkpoint versions");
                    break;
                }
            }
        }
        for key in stale {
            // A reader still fetching the old version starts over from the manifest.
            if let Err(e) = objects.store.delete(&key).await {
                tracing::warn!(key = %key, error = %e, "could not remove an old checkpoint version");
            }
        }
        Ok(self.manifest)
    }
}

impl Objects {
    /// Opens the store at `url` (`s3://bucket[/prefix]`, credentials and endpoint from the AWS
    /// variables; or `file:///path`) and checks that it answers. Errors name the URL without a
    /// password.
    pub async fn connect(url: &str) -> Result<Objects, StoreError> {
        let shown = redact_url(url);
        let refused =
            |reason: String| StoreError::Unreachable(format!("object store {shown} {reason}"));
        // The probe's client does not retry: at start-up a refusal is the answer.
        let (store, probe): (Arc<dyn ObjectStore>, Arc<dyn ObjectStore>) =
            if let Some(rest) = url.strip_prefix("s3://") {
                let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
                if bucket.is_empty() {
                    return Err(refused(
                        "names no bucket (expected s3://BUCKET/PREFIX)".into(),
                    ));
                }
                let prefix = prefix.trim_matches('/').to_owned();
                let builder = AmazonS3Builder::from_env().with_bucket_name(bucket);
                let no_retries = RetryConfig {
                    max_retries: 0,
                    ..RetryConfig::default()
                };
                let build = |builder: AmazonS3Builder| -> Result<Arc<dyn ObjectStore>, StoreError> {
                    let s3 = builder
                        .build()
                        .map_err(|e| refused(format!("cannot be configured: {e}")))?;
                    Ok(if prefix.is_empty() {
                        Arc::new(s3)
                    } else {
                        Arc::new(PrefixStore::new(s3, prefix.as_str()))
                    })
                };
                (
                    build(builder.clone())?,
                    build(builder.with_retry(no_retries))?,
                )
            } else if let Some(path) = url.strip_prefix("file://") {
                if !path.starts_with('/') {
                    return Err(refused(
                        "is not an absolute path (expected file:///PATH)".into(),
                    ));
                }
                std::fs::create_dir_all(path)
                    .map_err(|e| refused(format!("cannot be created: {e}")))?;
                let local: Arc<dyn ObjectStore> = Arc::new(
                    LocalFileSystem::new_with_prefix(path)
                        .map_err(|e| refused(format!("cannot be opened: {e}")))?,
                );
                (local.clone(), local)
            } else {
                return Err(StoreError::Unreachable(format!(
                "unsupported object store URL {shown} (expected s3://BUCKET/PREFIX or file:///PATH)"
            )));
            };
        let objects = Objects {
            store,
            probe,
            url: shown.clone(),
            fetching: Arc::default(),
        };
        objects
            .check()
            .await
            .map_err(|e| refused(format!("is unreachable: {e}")))?;
        Ok(objects)
    }

    /// One request, not retried, that the store must answer within [`PROBE_TIMEOUT`].
    async fn check(&self) -> Result<(), String> {
        match tokio::time::timeout(PROBE_TIMEOUT, self.probe.list_with_delimiter(None)).await {
            Ok(Ok(_)) => Ok(()),
            Ok(Err(e)) => Err(e.to_string()),
            Err(_) => Err(format!("no answer within {} s", PROBE_TIMEOUT.as_secs())),
        }
    }

    /// Whether the store answers now (one request, not retried); a failure is logged.
    pub async fn answers(&self) -> bool {
        match self.check().await {
            Ok(()) => true,
            Err(error) => {
                tracing::warn!(object_store = %self.url, %error, "the object store does not answer");
                false
            }
        }
    }

    /// The URL it was opened with, without a password.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The URL's scheme (`s3`, `file`), for `/metrics`.
    pub fn scheme(&self) -> &str {
        self.url.split("://").next().unwrap_or_default()
    }

    fn error(&self, doing: String, error: object_store::Error) -> StoreError {
        StoreError::Objects(format!("{doing} in the object store {}: {error}", self.url))
    }

    /// Uploads the local file `path` as `key` (multipart when large). The object appears whole
    /// or not at all.
    pub async fn put_file(&self, key: &str, path: &Path) -> Result<u64, StoreError> {
        let key = Key::from(key);
        let mut file = tokio::fs::File::open(path)
            .await
            .map_err(|e| StoreError::io(path, e))?;
        let mut writer = BufWriter::new(self.store.clone(), key.clone());
        let copied = tokio::io::copy(&mut file, &mut writer).await;
        let bytes = match copied {
            Ok(bytes) => bytes,
            Err(e) => {
                let _ = writer.abort().await;
                return Err(StoreError::Objects(format!(
                    "uploading {} as {key} to the object store {}: {e}",
                    path.display(),
                    self.url
                )));
            }
        };
        writer.shutdown().await.map_err(|e| {
            StoreError::Objects(format!(
                "uploading {} as {key} to the object store {}: {e}",
                path.display(),
                self.url
            ))
        })?;
        Ok(bytes)
    }

    /// Downloads `key` to the local file `dest` through a temporary file beside it; `None`
    /// when there is no such object. Returns the bytes written.
    pub async fn fetch_file(&self, key: &str, dest: &Path) -> Result<Option<u64>, StoreError> {
        let key = Key::from(key);
        let got = match self.store.get(&key).await {
            Ok(got) => got,
            Err(object_store::Error::NotFound { .. }) => return Ok(None),
            Err(e) => return Err(self.error(format!("reading {key}"), e)),
        };
        let dir = dest.parent().unwrap_or(Path::new("."));
        tokio::fs::create_dir_all(dir)
            .await
            .map_err(|e| StoreError::io(dir, e))?;
        let name = dest
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let temp = dir.join(format!("{TEMP_PREFIX}{}-{name}", Id::new()));
        let written = async {
            let mut file = tokio::fs::File::create(&temp)
                .await
                .map_err(|e| StoreError::io(&temp, e))?;
            let mut stream = got.into_stream();
            let mut bytes = 0u64;
            while let Some(chunk) = stream.next().await {
                let chunk = chunk.map_err(|e| self.error(format!("reading {key}"), e))?;
                bytes += chunk.len() as u64;
                file.write_all(&chunk)
                    .await
                    .map_err(|e| StoreError::io(&temp, e))?;
            }
            file.sync_all()
                .await
                .map_err(|e| StoreError::io(&temp, e))?;
            tokio::fs::rename(&temp, dest)
                .await
                .map_err(|e| StoreError::io(dest, e))?;
            Ok::<_, StoreError>(bytes)
        }
        .await;
        if written.is_err() {
            let _ = tokio::fs::remove_file(&temp).await;
        }
        written.map(Some)
    }

    /// Removes `key`; a missing one is not an error.
    pub async fn delete(&self, key: &str) -> Result<(), StoreError> {
        match self.store.delete(&Key::from(key)).await {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
            Err(e) => Err(self.error(format!("removing {key}"), e)),
        }
    }

    /// The published manifest of checkpoint `id`, `None` when none is.
    pub async fn manifest(&self, id: Id) -> Result<Option<Manifest>, StoreError> {
        let key = manifest_key(id);
        let bytes = match self.store.get(&key).await {
            Ok(got) => got
                .bytes()
                .await
                .map_err(|e| self.error(format!("reading {key}"), e))?,
            Err(object_store::Error::NotFound { .. }) => return Ok(None),
            Err(e) => return Err(self.error(format!("reading {key}"), e)),
        };
        let manifest: Manifest = serde_json::from_slice(&bytes)
            .map_err(|e| StoreError::corrupt(format!("{key} in {}: {e}", self.url)))?;
        manifest
            .check()
            .map_err(|e| StoreError::corrupt(format!("{key} in {}: {e}", self.url)))?;
        Ok(Some(manifest))
    }

    /// Uploads every file of the checkpoint directory `dir` under a fresh version of
    /// checkpoint `id`. Nothing is published until [`PendingPublish::commit`].
    pub async fn upload_checkpoint(
        &self,
        id: Id,
        dir: &Path,
    ) -> Result<PendingPublish, StoreError> {
        let listed = dir.to_path_buf();
        let paths = tokio::task::spawn_blocking(move || checkpoint_files(&listed))
            .await
            .map_err(|e| StoreError::corrupt(format!("listing a checkpoint panicked: {e}")))??;
        let version = Id::new().to_string();
        let mut files = Vec::with_capacity(paths.len());
        for path in paths {
            let key = version_key(id, &version, &path);
            let bytes = self.put_file(&key, &dir.join(&path)).await?;
            files.push(ManifestFile { path, bytes });
        }
        let manifest = Manifest { version, files };
        manifest.check().map_err(|e| {
            StoreError::corrupt(format!("{} is not a checkpoint: {e}", dir.display()))
        })?;
        Ok(PendingPublish {
            objects: self.clone(),
            id,
            manifest,
        })
    }

    /// Uploads the checkpoint directory `dir` as checkpoint `id` and publishes it.
    pub async fn publish_checkpoint(&self, id: Id, dir: &Path) -> Result<Manifest, StoreError> {
        self.upload_checkpoint(id, dir).await?.commit().await
    }

    /// Makes `local` hold the published version of checkpoint `id`, downloading it (into a
    /// temporary directory in `local`'s parent, renamed into place) unless `local` already
    /// holds that version. `None`, with `local` untouched, when nothing is published.
    pub async fn fetch_checkpoint(
        &self,
        id: Id,
        local: &Path,
    ) -> Result<Option<Manifest>, StoreError> {
        let lock = self
            .fetching
            .lock()
            .expect("fetch lock")
            .entry(id)
            .or_default()
            .clone();
        let _one_at_a_time = lock.lock().await;
        let parent = local.parent().unwrap_or(Path::new("."));
        let mut tries = 0;
        loop {
            tries += 1;
            let Some(manifest) = self.manifest(id).await? else {
                return Ok(None);
            };
            let held = tokio::fs::read_to_string(local.join(VERSION_MARKER))
                .await
                .ok();
            if held.as_deref() == Some(manifest.version.as_str()) {
                return Ok(Some(manifest));
            }
            let temp = parent.join(format!("{TEMP_PREFIX}{}-{id}", Id::new()));
            let fetched = self.download_version(id, &manifest, &temp).await;
            let fetched = match fetched {
                Ok(()) => {
                    let (temp, local) = (temp.clone(), local.to_path_buf());
                    tokio::task::spawn_blocking(move || replace_dir(&temp, &local))
                        .await
                        .map_err(|e| {
                            StoreError::corrupt(format!("replacing a checkpoint panicked: {e}"))
                        })?
                }
                Err(e) => Err(e),
            };
            match fetched {
                Ok(()) => return Ok(Some(manifest)),
                Err(e) => {
                    let _ = files::remove_path(&temp);
                    // A newer publish removed the version mid-fetch: its manifest is in place.
                    match e {
                        StoreError::NotFound { id: key, .. } => {
                            if tries >= FETCH_TRIES {
                                return Err(StoreError::Objects(format!(
                                    "checkpoint {id}: {key}, named by its manifest, is missing from the object store {}",
                                    self.url
                                )));
                            }
                        }
                        other => return Err(other),
                    }
                }
            }
        }
    }

    /// Downloads every file `manifest` names into the new directory `dir`, checks their sizes,
    /// and marks the directory with the version. `NotFound` when one of them is gone.
    async fn download_version(
        &self,
        id: Id,
        manifest: &Manifest,
        dir: &Path,
    ) -> Result<(), StoreError> {
        for file in &manifest.files {
            let key = version_key(id, &manifest.version, &file.path);
            let dest = dir.join(&file.path);
            match self.fetch_file(&key, &dest).await? {
                None => return Err(StoreError::not_found("checkpoint file", key)),
                Some(bytes) if bytes != file.bytes => {
                    return Err(StoreError::corrupt(format!(
                        "{key} in {} has {bytes} bytes, its manifest says {}",
                        self.url, file.bytes
                    )))
                }
                Some(_) => {}
            }
        }
        files::write_atomic(&dir.join(VERSION_MARKER), manifest.version.as_bytes())
    }
}

pub fn scene_key(id: Id) -> String {
    format!("scenes/{id}.zip")
}

/// The upload of capture job `job`.
pub fn capture_key(job: Id) -> String {
    format!("captures/{job}")
}

pub fn goal_key(id: Id) -> String {
    format!("goals/{id}.png")
}

fn checkpoint_prefix(id: Id) -> Key {
    Key::from(format!("checkpoints/{id}"))
}

fn manifest_key(id: Id) -> Key {
    Key::from(format!("checkpoints/{id}/{MANIFEST}"))
}

fn version_key(id: Id, version: &str, path: &str) -> String {
    format!("checkpoints/{id}/{version}/{path}")
}

/// The files of a checkpoint directory, relative and `/`-separated, sorted; temporary files
/// of an unfinished write and the version marker are left out.
pub fn checkpoint_files(dir: &Path) -> Result<Vec<String>, StoreError> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<(), StoreError> {
        let entries = std::fs::read_dir(dir).map_err(|e| StoreError::io(dir, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| StoreError::io(dir, e))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with(TEMP_PREFIX) || name == VERSION_MARKER {
                continue;
            }
            let path = entry.path();
            let kind = entry.file_type().map_err(|e| StoreError::io(&path, e))?;
            if kind.is_dir() {
                walk(root, &path, out)?;
            } else if kind.is_file() {
                let relative = path.strip_prefix(root).unwrap_or(&path);
                let parts: Vec<String> = relative
                    .components()
                    .map(|c| c.as_os_str().to_string_lossy().into_owned())
                    .collect();
                out.push(parts.join("/"));
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out)?;
    out.sort();
    Ok(out)
}

/// Copies the checkpoint directory `dir` into the new directory `dest` as it is now, by hard
/// links where it can: the trainer replaces files by renaming new ones over them, so a link
/// keeps the snapshot's content while training writes the next checkpoint.
pub fn snapshot(dir: &Path, dest: &Path) -> Result<(), StoreError> {
    for path in checkpoint_files(dir)? {
        let from = dir.join(&path);
        let to = dest.join(&path);
        if let Some(parent) = to.parent() {
            std::fs::create_dir_all(parent).map_err(|e| StoreError::io(parent, e))?;
        }
        if std::fs::hard_link(&from, &to).is_err() {
            std::fs::copy(&from, &to).map_err(|e| StoreError::io(&from, e))?;
        }
    }
    Ok(())
}

/// Puts the directory `new` in place of `local` (which may not exist), keeping `local` whole
/// until `new` is renamed over.
fn replace_dir(new: &Path, local: &Path) -> Result<(), StoreError> {
    let parent = local.parent().unwrap_or(Path::new("."));
    if !local.exists() {
        return std::fs::rename(new, local).map_err(|e| StoreError::io(local, e));
    }
    let name = local
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let old = parent.join(format!("{TEMP_PREFIX}{}-old-{name}", Id::new()));
    std::fs::rename(local, &old).map_err(|e| StoreError::io(local, e))?;
    if let Err(e) = std::fs::rename(new, local) {
        let _ = std::fs::rename(&old, local);
        return Err(StoreError::io(local, e));
    }
    files::remove_path(&old)
}

impl Store {
    /// The object store, when there is one.
    pub fn objects(&self) -> Option<&Objects> {
        self.objects.as_ref()
    }

    /// The same store with files shared through `objects`.
    pub fn with_objects(mut self, objects: Objects) -> Store {
        self.objects = Some(objects);
        self
    }

    /// Uploads a new scene's archive (before its row is added).
    pub(crate) async fn upload_scene(&self, id: Id) -> Result<(), StoreError> {
        if let Some(objects) = &self.objects {
            objects
                .put_file(&scene_key(id), &self.dir().scene_file(id))
                .await?;
        }
        Ok(())
    }

    /// Keeps a capture upload for job `job` (before its row is added): written to
    /// `captures/<job>` in the data dir (a temporary file, then renamed) and, with an object
    /// store, uploaded as `captures/<job>` so any worker can fetch it. Nothing is left behind
    /// when it fails.
    pub async fn put_capture_upload(
        &self,
        job: Id,
        bytes: impl AsRef<[u8]> + Send + 'static,
    ) -> Result<(), StoreError> {
        let path = self.dir().capture_upload(job);
        let written = path.clone();
        tokio::task::spawn_blocking(move || files::write_atomic(&written, bytes.as_ref()))
            .await
            .map_err(|e| {
                StoreError::corrupt(format!("writing a capture upload panicked: {e}"))
            })??;
        if let Some(objects) = &self.objects {
            if let Err(e) = objects.put_file(&capture_key(job), &path).await {
                let _ = files::remove_path(&path);
                return Err(e);
            }
        }
        Ok(())
    }

    /// The local path of capture job `job`'s upload, fetched from the object store when this
    /// process has no copy.
    pub async fn capture_upload_path(&self, job: Id) -> Result<PathBuf, StoreError> {
        let path = self.dir().capture_upload(job);
        if let Some(objects) = &self.objects {
            if !tokio::fs::try_exists(&path).await.unwrap_or(false)
                && objects
                    .fetch_file(&capture_key(job), &path)
                    .await?
                    .is_none()
            {
                return Err(StoreError::corrupt(format!(
                    "capture job {job}'s upload {} is not in the object store {}",
                    capture_key(job),
                    objects.url()
                )));
            }
        }
        Ok(path)
    }

    /// Removes capture job `job`'s upload (its job has ended, or was never queued); a failure
    /// is logged, and the start-up sweep removes what is left.
    pub async fn remove_capture_upload(&self, job: Id) {
        let path = self.dir().capture_upload(job);
        if let Err(e) = files::remove_path(&path) {
            tracing::warn!(%job, error = %e, "could not remove a capture upload");
        }
        self.delete_objects(vec![capture_key(job)]).await;
    }

    /// The local path of scene `id`'s archive, fetched from the object store when this
    /// process has no copy. The caller has checked that the scene's row exists.
    pub async fn scene_path(&self, id: Id) -> Result<PathBuf, StoreError> {
        let path = self.dir().scene_file(id);
        if let Some(objects) = &self.objects {
            if !tokio::fs::try_exists(&path).await.unwrap_or(false)
                && objects.fetch_file(&scene_key(id), &path).await?.is_none()
            {
                return Err(StoreError::corrupt(format!(
                    "scene {id} is registered but {} is not in the object store {}",
                    scene_key(id),
                    objects.url()
                )));
            }
        }
        Ok(path)
    }

    /// The local directory of the registered checkpoint `id`, holding its published version
    /// (fetched when this process holds another or none).
    pub async fn checkpoint_path(&self, id: Id) -> Result<PathBuf, StoreError> {
        let path = self.dir().checkpoint_dir(id);
        if let Some(objects) = &self.objects {
            if objects.fetch_checkpoint(id, &path).await?.is_none() {
                return Err(StoreError::corrupt(format!(
                    "checkpoint {id} is registered but not published in the object store {}",
                    objects.url()
                )));
            }
        }
        Ok(path)
    }

    /// The local output directory of a job about to run, holding the checkpoint it resumes
    /// from: the published one (wherever it was written), or none. What this process may hold
    /// beyond the published version is dropped, as the job's recorded progress was.
    pub async fn job_checkpoint_path(&self, id: Id) -> Result<PathBuf, StoreError> {
        let path = self.dir().checkpoint_dir(id);
        if let Some(objects) = &self.objects {
            match objects.fetch_checkpoint(id, &path).await? {
                // The job writes into it from now on, so it no longer holds that version.
                Some(_) => files::remove_path(&path.join(VERSION_MARKER))?,
                None => files::remove_path(&path)?,
            }
        }
        Ok(path)
    }

    /// A snapshot of the checkpoint directory `dir` for [`Store::publish_checkpoint`], in a
    /// temporary directory beside it; `None` without an object store. Blocking, and quick.
    pub fn stage_checkpoint(&self, dir: &Path) -> Result<Option<PathBuf>, StoreError> {
        if self.objects.is_none() {
            return Ok(None);
        }
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let staged = self
            .dir()
            .checkpoints_dir()
            .join(format!("{TEMP_PREFIX}{}-stage-{name}", Id::new()));
        match snapshot(dir, &staged) {
            Ok(()) => Ok(Some(staged)),
            Err(e) => {
                let _ = files::remove_path(&staged);
                Err(e)
            }
        }
    }

    /// Publishes a staged snapshot as checkpoint `id`, then removes the snapshot.
    pub async fn publish_checkpoint(&self, id: Id, staged: &Path) -> Result<(), StoreError> {
        let published = match &self.objects {
            Some(objects) => objects.publish_checkpoint(id, staged).await.map(|_| ()),
            None => Ok(()),
        };
        let _ = files::remove_path(staged);
        published
    }

    /// Removes objects whose rows are gone; a failure is logged, as a local file's is.
    pub(crate) async fn delete_objects(&self, keys: Vec<String>) {
        if let Some(objects) = &self.objects {
            for key in keys {
                if let Err(e) = objects.delete(&key).await {
                    tracing::warn!(%key, error = %e, "could not remove a deleted row's object");
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_snapshot_keeps_its_content_when_the_trainer_renames_new_files_over_the_originals() {
        let scratch = tempfile::tempdir().unwrap();
        let dir = scratch.path().join("checkpoint");
        std::fs::create_dir_all(dir.join("reconstructions")).unwrap();
        let files = [
            (META_FILE, "meta v1"),
            ("reconstructions/0.png", "png v1"),
            ("weights.safetensors", "weights v1"),
        ];
        for (path, text) in files {
            std::fs::write(dir.join(path), text).unwrap();
        }
        std::fs::write(dir.join(".tmp-1.weights.safetensors"), "half").unwrap();
        let staged = scratch.path().join("staged");
        snapshot(&dir, &staged).unwrap();
        // What the trainer does next: write a temporary file and rename it over the old one.
        std::fs::write(dir.join("new"), "weights v2").unwrap();
        std::fs::rename(dir.join("new"), dir.join("weights.safetensors")).unwrap();
        let kept: Vec<(String, String)> = checkpoint_files(&staged)
            .unwrap()
            .into_iter()
            .map(|p| {
                let text = std::fs::read_to_string(staged.join(&p)).unwrap();
                (p, text)
            })
            .collect();
        let files: Vec<(String, String)> = files
            .iter()
            .map(|(p, t)| (p.to_string(), t.to_string()))
            .collect();
        assert_eq!(kept, files);
    }

    #[test]
    fn manifests_that_leave_the_directory_or_lack_meta_are_refused() {
        let manifest = |paths: &[&str]| Manifest {
            version: "v".into(),
            files: paths
                .iter()
                .map(|p| ManifestFile {
                    path: (*p).into(),
                    bytes: 1,
                })
                .collect(),
        };
        assert!(manifest(&[META_FILE, "weights.safetensors", "a/b.png"])
            .check()
            .is_ok());
        assert!(manifest(&["weights.safetensors"]).check().is_err());
        for bad in ["../x", "/etc/passwd", "a//b", "a/./b", ""] {
            assert!(manifest(&[META_FILE, bad]).check().is_err(), "{bad}");
        }
    }
}
