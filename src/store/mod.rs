//! Persistent state: one SQLite database under the data dir, plus files named by row ids
//! ([`files`] has the layout). Rows are the truth: a file is written (to a temporary name, then
//! renamed) before the transaction that adds its row commits, and removed after the one that
//! deletes its row, so a row never points at a missing or half-written file; files without rows
//! are swept at start-up.
//!
//! Each change is one transaction or one statement. The connection settings the rest relies on
//! (WAL, foreign keys, busy timeout) are read back on every new connection, and a connection
//! where one did not take effect is refused.

pub mod cache;
pub mod checkpoints;
mod error;
pub mod files;
pub mod goals;
mod id;
pub mod jobs;
pub mod scenes;

use std::path::Path;
use std::time::Duration;

use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Connection, SqliteConnection, SqlitePool};

pub use error::StoreError;
pub use files::DataDir;
pub use id::Id;

/// How long a statement waits for another connection's write lock before failing.
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(10);
const MAX_CONNECTIONS: u32 = 8;

/// The database and the data dir. Cheap to clone.
#[derive(Debug, Clone)]
pub struct Store {
    pool: SqlitePool,
    dir: DataDir,
}

impl Store {
    /// Opens (creating if needed) the data dir and its database, checks the connection
    /// settings and runs the migrations.
    pub async fn open(data_dir: &Path) -> Result<Store, StoreError> {
        let dir = DataDir::create(data_dir)?;
        let options = SqliteConnectOptions::new()
            .filename(dir.database())
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            // With WAL, NORMAL loses no committed transaction on a process crash, only on
            // power loss; FULL would sync on every progress report.
            .synchronous(SqliteSynchronous::Normal)
            .foreign_keys(true)
            .busy_timeout(BUSY_TIMEOUT);
        let pool = SqlitePoolOptions::new()
            .max_connections(MAX_CONNECTIONS)
            .after_connect(|connection, _| {
                Box::pin(async move { check_settings(connection).await })
            })
            .connect_with(options)
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Store { pool, dir })
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    pub fn dir(&self) -> &DataDir {
        &self.dir
    }

    /// A round trip to the database (health checks).
    pub async fn ping(&self) -> Result<(), StoreError> {
        self.pool.acquire().await?.ping().await?;
        Ok(())
    }

    /// Closes the pool, waiting for connections in use to be returned.
    pub async fn close(&self) {
        self.pool.close().await;
    }

    /// Removes files that no row owns (see [`DataDir::orphans`]). Run at start-up, before any
    /// request can be writing one.
    pub async fn sweep_orphan_files(&self) -> Result<usize, StoreError> {
        use std::collections::HashSet;
        let ids = |sql: &'static str| async move {
            let rows: Vec<(Id,)> = sqlx::query_as(sql).fetch_all(&self.pool).await?;
            Ok::<_, StoreError>(rows.into_iter().map(|(id,)| id).collect::<HashSet<Id>>())
        };
        let scenes = ids("SELECT id FROM scenes").await?;
        let goals = ids("SELECT id FROM goals WHERE has_image = 1").await?;
        // A checkpoint directory is live once registered, and before that while any job
        // writes (or has written) into it: a failed job's partial checkpoint is kept for
        // inspection.
        let checkpoints = ids("SELECT id FROM checkpoints
             UNION SELECT output_checkpoint_id FROM jobs WHERE output_checkpoint_id IS NOT NULL")
        .await?;
        let dir = self.dir.clone();
        let removed = tokio::task::spawn_blocking(move || {
            let mut orphans = dir.orphans(&dir.scenes_dir(), |id| scenes.contains(&id))?;
            orphans.extend(dir.orphans(&dir.goals_dir(), |id| goals.contains(&id))?);
            orphans.extend(dir.orphans(&dir.checkpoints_dir(), |id| checkpoints.contains(&id))?);
            for orphan in &orphans {
                tracing::info!(path = %orphan.display(), "removing a file no row owns");
                files::remove_path(orphan)?;
            }
            Ok::<_, StoreError>(orphans.len())
        })
        .await
        .map_err(|e| StoreError::corrupt(format!("orphan sweep panicked: {e}")))??;
        Ok(removed)
    }
}

/// Reads back the settings hausr depends on; a mismatch refuses the connection.
async fn check_settings(connection: &mut SqliteConnection) -> Result<(), sqlx::Error> {
    let refuse = |what: String| Err(sqlx::Error::Configuration(what.into()));
    let (journal_mode,): (String,) = sqlx::query_as("PRAGMA journal_mode")
        .fetch_one(&mut *connection)
        .await?;
    if !journal_mode.eq_ignore_ascii_case("wal") {
        return refuse(format!("journal_mode is '{journal_mode}', expected 'wal'"));
    }
    let (foreign_keys,): (i64,) = sqlx::query_as("PRAGMA foreign_keys")
        .fetch_one(&mut *connection)
        .await?;
    if foreign_keys != 1 {
        return refuse(format!("foreign_keys is {foreign_keys}, expected 1"));
    }
    let (busy_timeout,): (i64,) = sqlx::query_as("PRAGMA busy_timeout")
        .fetch_one(&mut *connection)
        .await?;
    if busy_timeout != BUSY_TIMEOUT.as_millis() as i64 {
        return refuse(format!(
            "busy_timeout is {busy_timeout} ms, expected {} ms",
            BUSY_TIMEOUT.as_millis()
        ));
    }
    Ok(())
}

/// Now as RFC 3339 UTC with milliseconds, the one timestamp format in the database.
pub fn now() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true)
}

/// Parses a JSON column, naming it when it does not parse.
pub(crate) fn json_column<T: serde::de::DeserializeOwned>(
    column: &str,
    text: &str,
) -> Result<T, StoreError> {
    serde_json::from_str(text).map_err(|e| StoreError::corrupt(format!("column {column}: {e}")))
}

/// Parses a text column into a type with `FromStr`-like parsing.
pub(crate) fn parsed_column<T>(
    column: &str,
    text: &str,
    parse: impl Fn(&str) -> Option<T>,
) -> Result<T, StoreError> {
    parse(text)
        .ok_or_else(|| StoreError::corrupt(format!("column {column}: unexpected value '{text}'")))
}

#[cfg(test)]
mod tests;
