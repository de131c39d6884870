//! The real servers some tests need, as `tests/cluster.sh` starts them (`tests/scripts/`): a
//! fresh database on its PostgreSQL server, a key prefix of its own in its S3 bucket, and
//! outages of either (the server taken down, and up again when the [`Outage`] is dropped, so a
//! failing test leaves it running for the next one).
//!
//! Without the script's variables a test that needs a server says so and passes, unless
//! `HAUSR_REQUIRE_SERVERS` is set (the script sets it), where it fails.

use std::time::Duration;

/// The variable `name` when it is set and not empty; `None`, with a note naming `what`, when
/// it is not (a failure under `HAUSR_REQUIRE_SERVERS`).
pub fn required(name: &str, what: &str) -> Option<String> {
    if let Some(value) = std::env::var(name).ok().filter(|v| !v.is_empty()) {
        return Some(value);
    }
    assert!(
        std::env::var("HAUSR_REQUIRE_SERVERS").is_err(),
        "HAUSR_REQUIRE_SERVERS is set but {name} is not"
    );
    eprintln!("skipped: no {what} (run tests/cluster.sh)");
    None
}

/// The URL of a new, empty database on the test PostgreSQL server.
pub async fn postgres() -> Option<String> {
    let base = required("HAUSR_TEST_DATABASE_URL", "PostgreSQL")?;
    let name = format!("hausr_test_{}", uuid::Uuid::new_v4().simple());
    sqlx::any::install_default_drivers();
    let admin = sqlx::AnyPool::connect(&base)
        .await
        .expect("HAUSR_TEST_DATABASE_URL is set but unreachable");
    sqlx::query(&format!("CREATE DATABASE {name}"))
        .execute(&admin)
        .await
        .unwrap();
    admin.close().await;
    let (server, _) = base.rsplit_once('/').expect("a URL with a database name");
    Some(format!("{server}/{name}"))
}

/// [`postgres`] for a test without a runtime of its own.
pub fn postgres_blocking() -> Option<String> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
        .block_on(postgres())
}

/// `s3://BUCKET/PREFIX`: a new key prefix in the test S3 bucket (the AWS variables say where
/// the server is).
pub fn s3() -> Option<String> {
    let base = required("HAUSR_TEST_S3_URL", "S3 server")?;
    Some(format!("{base}/test-{}", uuid::Uuid::new_v4().simple()))
}

/// Which server an [`Outage`] takes down: the function pairs of `tests/scripts/*.sh`.
#[derive(Debug, Clone, Copy)]
pub enum Server {
    /// `pg_pause` / `pg_resume`: PostgreSQL stops, ending every session.
    Postgres,
    /// `s3_pause` / `s3_resume`: the S3 endpoint refuses connections and drops open ones; the
    /// bucket's contents survive (moto keeps them in memory, so its process stays up behind
    /// the endpoint).
    S3,
}

impl Server {
    fn script(self) -> (&'static str, &'static str, &'static str) {
        match self {
            Server::Postgres => ("postgres.sh", "pg_pause", "pg_resume"),
            Server::S3 => ("s3.sh", "s3_pause", "s3_resume"),
        }
    }

    /// The variable the script exports when it started the server, so that it can stop it.
    fn started_by_script(self) -> &'static str {
        match self {
            Server::Postgres => "PG_DIR",
            Server::S3 => "S3_PROXY_PORT",
        }
    }
}

/// A server taken down by its script, and up again by [`Outage::end`] or on drop.
pub struct Outage {
    server: Server,
    /// Since when it is down.
    down: Option<std::time::Instant>,
}

impl Outage {
    /// Whether the test's `server` was started by `tests/cluster.sh` (and may be stopped).
    pub fn available(server: Server) -> bool {
        required(
            server.started_by_script(),
            &format!("{server:?} server of ours to stop"),
        )
        .is_some()
    }

    fn call(server: Server, function: &str) {
        let (file, _, _) = server.script();
        let script = format!("{}/tests/scripts/{file}", env!("CARGO_MANIFEST_DIR"));
        let status = std::process::Command::new("bash")
            .args(["-c", &format!("source \"$0\" && {function}"), &script])
            .status()
            .expect("bash runs");
        assert!(status.success(), "{function} failed");
    }

    pub fn start(server: Server) -> Outage {
        Outage::call(server, server.script().1);
        eprintln!("{server:?} server down");
        Outage {
            server,
            down: Some(std::time::Instant::now()),
        }
    }

    /// When the server went down.
    pub fn since(&self) -> std::time::Instant {
        self.down.expect("the server is down")
    }

    pub fn end(&mut self) {
        if let Some(since) = self.down.take() {
            Outage::call(self.server, self.server.script().2);
            eprintln!(
                "{:?} server up again after {:?}",
                self.server,
                since.elapsed()
            );
        }
    }
}

impl Drop for Outage {
    fn drop(&mut self) {
        self.end();
    }
}

/// Sleeps until `since` is `at_least` ago.
pub fn wait_until_elapsed(since: std::time::Instant, at_least: Duration) {
    while since.elapsed() < at_least {
        std::thread::sleep(Duration::from_millis(100));
    }
}
