//! Idempotency keys: a request sent again with the same `Idempotency-Key` gets the first one's
//! answer instead of doing its work twice. A key is claimed before the request is handled,
//! answered once it succeeded, and released when it failed, so that a retry runs it again.

use chrono::{Duration, SecondsFormat, Utc};
use sqlx::Row;

use super::{int_column, now, Store, StoreError};

/// How long a key's answer is kept.
const KEPT_FOR: Duration = Duration::hours(24);
/// A claim not answered within this long belongs to a request that never finished (a server
/// stopped mid-request); the next request with its key takes it over.
const ABANDONED_AFTER: Duration = Duration::minutes(10);

/// A successful answer, as it is replayed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredAnswer {
    pub status: u16,
    pub location: Option<String>,
    pub content_type: Option<String>,
    pub body: String,
}

/// What claiming a key found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Claim {
    /// The key is new: handle the request, then answer or release it.
    Fresh,
    /// The same request was answered before: this is its answer.
    Answered(StoredAnswer),
    /// The same request is being handled now.
    InProgress,
    /// The key was used for another request (`route`, or the same route with another body).
    OtherRequest { route: String },
}

fn ago(duration: Duration) -> String {
    (Utc::now() - duration).to_rfc3339_opts(SecondsFormat::Millis, true)
}

impl Store {
    /// Claims `key` for the request `route` whose query, content type and body hash to
    /// `digest`, in one transaction (keys past [`KEPT_FOR`] are deleted in it).
    pub async fn claim_idempotency_key(
        &self,
        key: &str,
        route: &str,
        digest: &str,
    ) -> Result<Claim, StoreError> {
        let mut tx = self.begin_write().await?;
        sqlx::query("DELETE FROM idempotency_keys WHERE created_at < $1 OR (status IS NULL AND created_at < $2)")
            .bind(ago(KEPT_FOR))
            .bind(ago(ABANDONED_AFTER))
            .execute(&mut *tx)
            .await?;
        let inserted = sqlx::query("INSERT INTO idempotency_keys (request_key, route, digest, created_at) VALUES ($1, $2, $3, $4) ON CONFLICT (request_key) DO NOTHING")
            .bind(key)
            .bind(route)
            .bind(digest)
            .bind(now())
            .execute(&mut *tx)
            .await?
            .rows_affected()
            == 1;
        let claim = if inserted {
            Claim::Fresh
        } else {
            let row = sqlx::query("SELECT route, digest, status, location, content_type, body FROM idempotency_keys WHERE request_key = $1")
                .bind(key)
                .fetch_one(&mut *tx)
                .await?;
            let (first_route, first_digest): (String, String) =
                (row.try_get("route")?, row.try_get("digest")?);
            let status: Option<i64> = row.try_get("status")?;
            if first_route != route || first_digest != digest {
                Claim::OtherRequest { route: first_route }
            } else if status.is_none() {
                Claim::InProgress
            } else {
                Claim::Answered(StoredAnswer {
                    status: int_column(&row, "status")?,
                    location: row.try_get("location")?,
                    content_type: row.try_get("content_type")?,
                    body: row
                        .try_get::<Option<String>, _>("body")?
                        .unwrap_or_default(),
                })
            }
        };
        tx.commit().await?;
        Ok(claim)
    }

    /// Keeps `answer` as the answer of the request that claimed `key`.
    pub async fn answer_idempotency_key(
        &self,
        key: &str,
        answer: &StoredAnswer,
    ) -> Result<(), StoreError> {
        sqlx::query("UPDATE idempotency_keys SET status = $1, location = $2, content_type = $3, body = $4 WHERE request_key = $5")
            .bind(i64::from(answer.status))
            .bind(answer.location.as_deref())
            .bind(answer.content_type.as_deref())
            .bind(&answer.body)
            .bind(key)
            .execute(self.pool())
            .await?;
        Ok(())
    }

    /// Releases an unanswered claim on `key` (the request failed), so that a retry runs again.
    pub async fn release_idempotency_key(&self, key: &str) -> Result<(), StoreError> {
        sqlx::query("DELETE FROM idempotency_keys WHERE request_key = $1 AND status IS NULL")
            .bind(key)
            .execute(self.pool())
            .await?;
        Ok(())
    }
}
