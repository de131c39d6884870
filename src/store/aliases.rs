//! Checkpoint aliases: a name pinned to a checkpoint (`prod`, `kitchen-v3`), which the API
//! accepts wherever it takes a checkpoint id. Moving an alias is one statement.

use serde::Serialize;
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

use super::{now, Id, Store, StoreError};

/// The longest alias name.
pub const MAX_ALIAS_LEN: usize = 64;

#[derive(Debug, Clone, Serialize)]
pub struct AliasRecord {
    pub name: String,
    pub checkpoint: Id,
    pub created_at: String,
    pub updated_at: String,
}

impl FromRow<'_, AnyRow> for AliasRecord {
    fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error> {
        Ok(AliasRecord {
            name: row.try_get("name")?,
            checkpoint: row.try_get("checkpoint_id")?,
            created_at: row.try_get("created_at")?,
            updated_at: row.try_get("updated_at")?,
        })
    }
}

/// Why `name` cannot be an alias, if it cannot: 1 to 64 characters of `a-z`, `0-9`, `.`, `_`,
/// `-`, starting with a letter or digit, and not a UUID (which would read as a checkpoint id).
pub fn check_alias_name(name: &str) -> Result<(), String> {
    let valid_chars = name
        .chars()
        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || matches!(c, '.' | '_' | '-'));
    let first_ok = name
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_lowercase() || c.is_ascii_digit());
    if name.is_empty() || name.len() > MAX_ALIAS_LEN || !valid_chars || !first_ok {
        return Err(format!(
            "alias '{name}' is not a valid name: 1 to {MAX_ALIAS_LEN} characters of a-z, 0-9, '.', '_' and '-', starting with a letter or digit"
        ));
    }
    if name.parse::<Id>().is_ok() {
        return Err(format!(
            "alias '{name}' is a UUID, which names a checkpoint by id; choose another name"
        ));
    }
    Ok(())
}

/// Points an existing alias at `checkpoint`; the rows it changed (0: no such alias).
async fn move_alias(
    tx: &mut sqlx::AnyConnection,
    name: &str,
    checkpoint: Id,
    at: &str,
) -> Result<u64, sqlx::Error> {
    Ok(
        sqlx::query("UPDATE aliases SET checkpoint_id = $1, updated_at = $2 WHERE name = $3")
            .bind(checkpoint)
            .bind(at)
            .bind(name)
            .execute(tx)
            .await?
            .rows_affected(),
    )
}

impl Store {
    /// Points `name` at `checkpoint` (creating the alias or moving it); `true` when created.
    pub async fn put_alias(
        &self,
        name: &str,
        checkpoint: Id,
    ) -> Result<(AliasRecord, bool), StoreError> {
        let mut tx = self.begin_write().await?;
        let exists: Option<String> = sqlx::query_scalar("SELECT id FROM checkpoints WHERE id = $1")
            .bind(checkpoint)
            .fetch_optional(&mut *tx)
            .await?;
        if exists.is_none() {
            return Err(StoreError::not_found("checkpoint", checkpoint));
        }
        let at = now();
        let mut created = false;
        if move_alias(&mut tx, name, checkpoint, &at).await? == 0 {
            created = sqlx::query("INSERT INTO aliases (name, checkpoint_id, created_at, updated_at) VALUES ($1, $2, $3, $3) ON CONFLICT (name) DO NOTHING")
                .bind(name)
                .bind(checkpoint)
                .bind(&at)
                .execute(&mut *tx)
                .await?
                .rows_affected()
                == 1;
            // Another PUT of the same new name created it meanwhile (PostgreSQL runs the two
            // side by side): this one moves it.
            if !created {
                move_alias(&mut tx, name, checkpoint, &at).await?;
            }
        }
        let record: AliasRecord = sqlx::query_as("SELECT * FROM aliases WHERE name = $1")
            .bind(name)
            .fetch_one(&mut *tx)
            .await?;
        tx.commit().await?;
        Ok((record, created))
    }

    pub async fn alias(&self, name: &str) -> Result<AliasRecord, StoreError> {
        sqlx::query_as("SELECT * FROM aliases WHERE name = $1")
            .bind(name)
            .fetch_optional(self.pool())
            .await?
            .ok_or_else(|| StoreError::not_found("alias", name))
    }

    /// Every alias, by name.
    pub async fn aliases(&self) -> Result<Vec<AliasRecord>, StoreError> {
        Ok(sqlx::query_as("SELECT * FROM aliases ORDER BY name")
            .fetch_all(self.pool())
            .await?)
    }

    pub async fn delete_alias(&self, name: &str) -> Result<(), StoreError> {
        let deleted = sqlx::query("DELETE FROM aliases WHERE name = $1")
            .bind(name)
            .execute(self.pool())
            .await?
            .rows_affected();
        if deleted == 0 {
            return Err(StoreError::not_found("alias", name));
        }
        Ok(())
    }

    /// A checkpoint named by id or by alias: the id, and the alias when it was one. An id is
    /// returned as it is (whether it exists is the caller's to check, with its own message).
    pub async fn resolve_checkpoint(&self, text: &str) -> Result<(Id, Option<String>), StoreError> {
        if let Ok(id) = text.parse::<Id>() {
            return Ok((id, None));
        }
        let alias = self.alias(text).await?;
        Ok((alias.checkpoint, Some(alias.name)))
    }
}
