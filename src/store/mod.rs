//! Persistent state: a database (SQLite under the data dir by default, or a shared PostgreSQL
//! server), plus files named by row ids ([`files`] has the layout), shared between machines
//! through an object store when one is given ([`objects`]). Rows are the truth: a file is
//! written (to a temporary name, then renamed, and uploaded) before the transaction that adds
//! its row commits, and removed after the one that deletes its row, so a row never points at a
//! missing or half-written file; files without rows are swept at start-up.
//!
//! Each change is one transaction or one statement. The connection settings the rest relies on
//! (WAL, foreign keys, busy timeout) are read back on every new SQLite connection, and a
//! connection where one did not take effect is refused.
//!
//! One set of store functions serves both databases through sqlx's `Any` driver: the queries
//! are written once in the SQL both speak (`$N` parameters, `||`, `CASE`, `RETURNING`), and
//! the two places where they differ (the job claim's row locking, and the SQLite pragmas) branch
//! on [`Backend`]. Two pools behind an enum, or generic code over `sqlx::Database`, would have
//! written every query and every row decoder twice (or behind trait bounds longer than the
//! query) for the same SQL; `Any` costs a narrower set of column types (integers are BIGINT,
//! flags are 0/1 integers, ids and timestamps are TEXT on both), which this schema already was.

pub mod aliases;
pub mod checkpoints;
mod error;
pub mod files;
pub mod goals;
mod id;
pub mod idempotency;
pub mod jobs;
pub mod objects;
pub mod scenes;

use std::path::Path;
use std::time::Duration;

use sqlx::any::AnyPoolOptions;
use sqlx::{AnyConnection, AnyPool, Connection, Executor};

pub use error::StoreError;
pub use id::Id;

use files::DataDir;

/// How long a statement waits for another connection's write lock before failing.
pub const BUSY_TIMEOUT: Duration = Duration::from_secs(10);
const MAX_CONNECTIONS: u32 = 8;

/// How long a PostgreSQL connection attempt may take before start-up gives up.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// Which database the store runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    /// `hausr.sqlite` in the data dir: one process.
    Sqlite,
    /// A PostgreSQL server shared by API servers and workers on any machine.
    Postgres,
}

impl Backend {
    pub fn name(self) -> &'static str {
        match self {
            Backend::Sqlite => "SQLite",
            Backend::Postgres => "PostgreSQL",
        }
    }
}

/// The database and the data dir. Cheap to clone.
#[derive(Debug, Clone)]
pub struct Store {
    pool: AnyPool,
    dir: DataDir,
    backend: Backend,
    /// Where files are shared between machines; `None`: the data dir alone ([`objects`]).
    objects: Option<objects::Objects>,
}

impl Store {
    /// Opens (creating if needed) the data dir and its SQLite database, checks the connection
    /// settings and runs the migrations.
    pub async fn open(data_dir: &Path) -> Result<Store, StoreError> {
        sqlx::any::install_default_drivers();
        let dir = DataDir::create(data_dir)?;
        let pool = AnyPoolOptions::new()
            .max_connections(MAX_CONNECTIONS)
            .after_connect(|connection, _| {
                Box::pin(async move { sqlite_settings(connection).await })
            })
            .connect(&sqlite_url(&dir.database()))
            .await?;
        sqlx::migrate!("./migrations").run(&pool).await?;
        Ok(Store {
            pool,
            dir,
            backend: Backend::Sqlite,
            objects: None,
        })
    }

    /// Connects to the PostgreSQL database at `url` and runs its migrations; files stay under
    /// `data_dir`. The error names the database and the URL without its password.
    pub async fn open_postgres(url: &str, data_dir: &Path) -> Result<Store, StoreError> {
        sqlx::any::install_default_drivers();
        let dir = DataDir::create(data_dir)?;
        let unreachable = |e: sqlx::Error| {
            StoreError::Unreachable(format!(
                "PostgreSQL at {} is unreachable: {e}",
                redact_url(url)
            ))
        };
        let pool = AnyPoolOptions::new()
            .max_connections(MAX_CONNECTIONS)
            .acquire_timeout(CONNECT_TIMEOUT)
            .connect(url)
            .await
            .map_err(unreachable)?;
        sqlx::migrate!("./migrations/postgres").run(&pool).await?;
        Ok(Store {
            pool,
            dir,
            backend: Backend::Postgres,
            objects: None,
        })
    }

    /// SQLite by default, PostgreSQL when `database_url` is a `postgres://` URL.
    pub async fn connect(database_url: Option<&str>, data_dir: &Path) -> Result<Store, StoreError> {
        match database_url.filter(|u| !u.is_empty()) {
            None => Store::open(data_dir).await,
            Some(url) if url.starts_with("postgres://") || url.starts_with("postgresql://") => {
                Store::open_postgres(url, data_dir).await
            }
            Some(url) => Err(StoreError::Unreachable(format!(
                "unsupported database URL {} (expected postgres://…, or none for SQLite in the data dir)",
                redact_url(url)
            ))),
        }
    }

    pub fn pool(&self) -> &AnyPool {
        &self.pool
    }

    /// A transaction that will write. On SQLite it takes the write lock when it begins
    /// (`BEGIN IMMEDIATE`): a deferred one that reads first cannot upgrade its snapshot once
    /// another connection has written, and fails at once with "database is locked" instead of
    /// waiting out the busy timeout.
    pub(crate) async fn begin_write(
        &self,
    ) -> Result<sqlx::Transaction<'static, sqlx::Any>, sqlx::Error> {
        match self.backend {
            Backend::Sqlite => self.pool.begin_with("BEGIN IMMEDIATE").await,
            Backend::Postgres => self.pool.begin().await,
        }
    }

    pub fn backend(&self) -> Backend {
        self.backend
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
        // A capture upload lives while its job may still run.
        let captures =
            ids("SELECT id FROM jobs WHERE kind = 'capture' AND status IN ('queued', 'running')")
                .await?;
        let dir = self.dir.clone();
        let removed = tokio::task::spawn_blocking(move || {
            let mut orphans = dir.orphans(&dir.scenes_dir(), |id| scenes.contains(&id))?;
            orphans.extend(dir.orphans(&dir.goals_dir(), |id| goals.contains(&id))?);
            orphans.extend(dir.orphans(&dir.checkpoints_dir(), |id| checkpoints.contains(&id))?);
            orphans.extend(dir.orphans(&dir.captures_dir(), |id| captures.contains(&id))?);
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

/// `sqlite://` URL of a database file, created if missing. The path is percent-encoded where
/// a URL would read it otherwise.
fn sqlite_url(path: &Path) -> String {
    let mut url = String::from("sqlite://");
    for c in path.to_string_lossy().chars() {
        match c {
            '%' | '?' | '#' | ' ' => url.push_str(&format!("%{:02X}", c as u32)),
            c => url.push(c),
        }
    }
    url.push_str("?mode=rwc");
    url
}

/// `url` with its password replaced by `***`, for error messages and logs.
pub fn redact_url(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_owned();
    };
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _password)) => format!("{scheme}://{user}:***@{host}{path}"),
            None => format!("{scheme}://{userinfo}@{host}{path}"),
        },
        None => url.to_owned(),
    }
}

/// Sets the pragmas hausr depends on (the `Any` driver takes a URL, which cannot carry them),
/// then reads them back: a mismatch refuses the connection.
async fn sqlite_settings(connection: &mut AnyConnection) -> Result<(), sqlx::Error> {
    // With WAL, NORMAL loses no committed transaction on a process crash, only on power loss;
    // FULL would sync on every progress report.
    connection
        .execute(
            format!(
                "PRAGMA journal_mode = WAL; PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;
                 PRAGMA busy_timeout = {}",
                BUSY_TIMEOUT.as_millis()
            )
            .as_str(),
        )
        .await?;
    check_settings(connection).await
}

/// Reads back the settings hausr depends on; a mismatch refuses the connection.
async fn check_settings(connection: &mut AnyConnection) -> Result<(), sqlx::Error> {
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

/// An integer column as a narrower type (`Any` decodes integers as `i64`).
pub(crate) fn int_column<T: TryFrom<i64>>(
    row: &sqlx::any::AnyRow,
    column: &str,
) -> Result<T, sqlx::Error> {
    use sqlx::Row;
    let value: i64 = row.try_get(column)?;
    T::try_from(value).map_err(|_| {
        sqlx::Error::Decode(format!("column {column}: {value} is out of range").into())
    })
}

/// A 0/1 flag column (both databases store flags as integers).
pub(crate) fn flag_column(row: &sqlx::any::AnyRow, column: &str) -> Result<bool, sqlx::Error> {
    use sqlx::Row;
    Ok(row.try_get::<i64, _>(column)? != 0)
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
