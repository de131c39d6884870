//! The data dir's layout and its file operations:
//!
//! ```text
//! <data dir>/hausr.sqlite          the database (plus -wal and -shm)
//! <data dir>/hausr.lock            held by the one server using this dir
//! <data dir>/scenes/<id>.zip       every scene, re-saved as a native zip whatever it came as
//! <data dir>/goals/<id>.png        the image a goal was given as
//! <data dir>/checkpoints/<id>/     a checkpoint directory (weights, optimizer, meta.json)
//! <data dir>/captures/<job id>     a capture upload (zip or tar.gz) while its capture job lives
//! ```
//!
//! Every path is derived from an [`Id`]; nothing here accepts a name from outside. With an
//! object store ([`super::objects`]) the same layout is this process's cache of it, and a
//! fetched checkpoint directory also holds `.published`, the version it was fetched as.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::{Id, StoreError};

pub const DATABASE_FILE: &str = "hausr.sqlite";
const LOCK_FILE: &str = "hausr.lock";
/// Names of files being written (and of snapshots and downloads): swept, never read.
pub(crate) const TEMP_PREFIX: &str = ".tmp-";

/// Paths inside one data dir.
#[derive(Debug, Clone)]
pub struct DataDir {
    root: PathBuf,
}

impl DataDir {
    /// Creates the directory tree if needed.
    pub fn create(root: &Path) -> Result<DataDir, StoreError> {
        let dir = DataDir {
            root: root.to_path_buf(),
        };
        for sub in [
            dir.scenes_dir(),
            dir.goals_dir(),
            dir.checkpoints_dir(),
            dir.captures_dir(),
        ] {
            std::fs::create_dir_all(&sub).map_err(|e| StoreError::io(&sub, e))?;
        }
        Ok(dir)
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn database(&self) -> PathBuf {
        self.root.join(DATABASE_FILE)
    }

    pub fn scenes_dir(&self) -> PathBuf {
        self.root.join("scenes")
    }

    pub fn goals_dir(&self) -> PathBuf {
        self.root.join("goals")
    }

    pub fn checkpoints_dir(&self) -> PathBuf {
        self.root.join("checkpoints")
    }

    pub fn captures_dir(&self) -> PathBuf {
        self.root.join("captures")
    }

    /// The upload of capture job `job`, kept until the job ends.
    pub fn capture_upload(&self, job: Id) -> PathBuf {
        self.captures_dir().join(job.to_string())
    }

    pub fn scene_file(&self, id: Id) -> PathBuf {
        self.scenes_dir().join(format!("{id}.zip"))
    }

    pub fn goal_image(&self, id: Id) -> PathBuf {
        self.goals_dir().join(format!("{id}.png"))
    }

    pub fn checkpoint_dir(&self, id: Id) -> PathBuf {
        self.checkpoints_dir().join(id.to_string())
    }

    /// Takes the data dir's lock, so two servers never run jobs from one database.
    pub fn lock(&self) -> Result<DataDirLock, StoreError> {
        let path = self.root.join(LOCK_FILE);
        let file = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| StoreError::io(&path, e))?;
        match lock_exclusive(&file) {
            Ok(true) => Ok(DataDirLock { _file: file }),
            Ok(false) => Err(StoreError::Conflict(format!(
                "{} is in use by another hausr server",
                self.root.display()
            ))),
            Err(e) => Err(StoreError::io(&path, e)),
        }
    }

    /// Files in `dir` whose stem is not the id of a live row, given by `is_live`: leftovers of
    /// writes interrupted by a crash (temporary names) and of deletions whose file removal
    /// failed. Subdirectories are included (checkpoints are directories).
    pub fn orphans(
        &self,
        dir: &Path,
        is_live: impl Fn(Id) -> bool,
    ) -> Result<Vec<PathBuf>, StoreError> {
        let mut orphans = Vec::new();
        let entries = std::fs::read_dir(dir).map_err(|e| StoreError::io(dir, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| StoreError::io(dir, e))?;
            let name = entry.file_name();
            let name = name.to_string_lossy();
            let stem = name.split('.').next().unwrap_or_default();
            let live = !name.starts_with(TEMP_PREFIX) && stem.parse::<Id>().is_ok_and(&is_live);
            if !live {
                orphans.push(entry.path());
            }
        }
        Ok(orphans)
    }
}

/// Held while a server runs; the OS releases it if the process dies.
#[derive(Debug)]
pub struct DataDirLock {
    _file: File,
}

/// Takes an exclusive advisory lock without waiting: `Ok(false)` when another process holds it.
/// (`File::try_lock` would do, but needs a newer Rust than the crate's minimum.)
#[cfg(unix)]
fn lock_exclusive(file: &File) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    // SAFETY: flock only reads the descriptor, which `file` keeps open for the call.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
        return Ok(true);
    }
    let error = std::io::Error::last_os_error();
    if error.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(error)
    }
}

/// Elsewhere no lock is taken: one server per data dir is then the operator's to ensure.
#[cfg(not(unix))]
fn lock_exclusive(_file: &File) -> std::io::Result<bool> {
    Ok(true)
}

/// Writes `bytes` to `path` durably: a temporary file in the same directory, synced, renamed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StoreError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let temp = dir.join(format!("{TEMP_PREFIX}{}-{name}", Id::new()));
    let result = (|| {
        let mut file = File::create(&temp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&temp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&temp);
        return Err(StoreError::io(path, e));
    }
    Ok(())
}

/// Removes a file or directory tree; a missing one is not an error.
pub fn remove_path(path: &Path) -> Result<(), StoreError> {
    let result = if path.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    };
    match result {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(StoreError::io(path, e)),
        _ => Ok(()),
    }
}
