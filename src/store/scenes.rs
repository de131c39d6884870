//! Scene rows and their archives. An uploaded scene, whatever its format, is stored as a native
//! zip written by [`Scene::save`], so everything downstream reads one format.

use std::sync::Arc;

use serde::Serialize;
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

use super::{files, now, objects, parsed_column, Id, Store, StoreError};
use crate::scene::{Scene, SceneFormat};

/// What a scene arrived as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum SceneSource {
    #[serde(rename = "zip")]
    Zip,
    #[serde(rename = "tar.gz")]
    TarGz,
    #[serde(rename = "hdf5")]
    Hdf5,
    /// Rendered by hausr (the demo scene).
    #[serde(rename = "generated")]
    Generated,
    /// Built by a capture job from a walk-through capture.
    #[serde(rename = "capture")]
    Capture,
}

impl SceneSource {
    pub fn name(self) -> &'static str {
        match self {
            SceneSource::Zip => "zip",
            SceneSource::TarGz => "tar.gz",
            SceneSource::Hdf5 => "hdf5",
            SceneSource::Generated => "generated",
            SceneSource::Capture => "capture",
        }
    }

    fn parse(name: &str) -> Option<SceneSource> {
        [
            SceneSource::Zip,
            SceneSource::TarGz,
            SceneSource::Hdf5,
            SceneSource::Generated,
            SceneSource::Capture,
        ]
        .into_iter()
        .find(|s| s.name() == name)
    }
}

impl From<SceneFormat> for SceneSource {
    fn from(format: SceneFormat) -> SceneSource {
        match format {
            SceneFormat::Zip => SceneSource::Zip,
            SceneFormat::TarGz => SceneSource::TarGz,
            SceneFormat::Hdf5 => SceneSource::Hdf5,
        }
    }
}

/// A stored scene's summary; the views and graph are in its archive.
#[derive(Debug, Clone, Serialize)]
pub struct SceneRecord {
    pub id: Id,
    pub name: String,
    pub states: u32,
    pub view_width: u32,
    pub view_height: u32,
    /// Ordered (from, to) pairs with no path between them.
    pub unreachable_pairs: u64,
    /// (state, action) pairs whose move is blocked.
    pub blocked_moves: u64,
    pub source_format: SceneSource,
    /// Size of the stored zip.
    pub file_bytes: u64,
    pub created_at: String,
}

impl FromRow<'_, AnyRow> for SceneRecord {
    fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error> {
        let source: String = row.try_get("source_format")?;
        Ok(SceneRecord {
            id: row.try_get("id")?,
            name: row.try_get("name")?,
            states: super::int_column(row, "states")?,
            view_width: super::int_column(row, "view_width")?,
            view_height: super::int_column(row, "view_height")?,
            unreachable_pairs: row.try_get::<i64, _>("unreachable_pairs")? as u64,
            blocked_moves: row.try_get::<i64, _>("blocked_moves")? as u64,
            source_format: parsed_column("source_format", &source, SceneSource::parse)
                .map_err(|e| sqlx::Error::Decode(e.into()))?,
            file_bytes: row.try_get::<i64, _>("file_bytes")? as u64,
            created_at: row.try_get("created_at")?,
        })
    }
}

impl Store {
    /// Saves `scene` as `scenes/<id>.zip` and registers it.
    pub async fn add_scene(
        &self,
        scene: Arc<Scene>,
        source: SceneSource,
    ) -> Result<SceneRecord, StoreError> {
        let saved = self.save_scene_file(scene).await?;
        let mut connection = self.pool().acquire().await?;
        let inserted = insert_scene_row(&mut connection, &saved, source).await;
        if inserted.is_err() {
            self.discard_scene_file(saved.id).await;
        }
        inserted
    }

    /// Writes a new scene's archive under a fresh id (and uploads it to the object store), for
    /// [`insert_scene_row`] to register. Nothing is left behind when it fails.
    pub(crate) async fn save_scene_file(
        &self,
        scene: Arc<Scene>,
    ) -> Result<SavedScene, StoreError> {
        let id = Id::new();
        let path = self.dir().scene_file(id);
        let saved_path = path.clone();
        let file_bytes = tokio::task::spawn_blocking(move || {
            scene.save(&saved_path)?;
            let bytes = std::fs::metadata(&saved_path)
                .map_err(|e| StoreError::io(&saved_path, e))?
                .len();
            Ok::<_, StoreError>((bytes, scene))
        })
        .await
        .map_err(|e| StoreError::corrupt(format!("saving the scene panicked: {e}")))?;
        let (file_bytes, scene) = match file_bytes {
            Ok(saved) => saved,
            Err(e) => {
                let _ = files::remove_path(&path);
                return Err(e);
            }
        };
        // Other machines read it from the object store once the row says it exists.
        if let Err(e) = self.upload_scene(id).await {
            let _ = files::remove_path(&path);
            return Err(e);
        }
        Ok(SavedScene {
            id,
            scene,
            file_bytes,
        })
    }

    /// Removes a saved scene's archive whose row was not added.
    pub(crate) async fn discard_scene_file(&self, id: Id) {
        let _ = files::remove_path(&self.dir().scene_file(id));
        self.delete_objects(vec![objects::scene_key(id)]).await;
    }

    /// All scenes, oldest first.
    pub async fn scenes(&self) -> Result<Vec<SceneRecord>, StoreError> {
        Ok(sqlx::query_as("SELECT * FROM scenes ORDER BY seq")
            .fetch_all(self.pool())
            .await?)
    }

    pub async fn scene(&self, id: Id) -> Result<SceneRecord, StoreError> {
        sqlx::query_as("SELECT * FROM scenes WHERE id = $1")
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or_else(|| StoreError::not_found("scene", id))
    }

    pub async fn scene_count(&self) -> Result<u64, StoreError> {
        let (count,): (i64,) = sqlx::query_as("SELECT COUNT(*) FROM scenes")
            .fetch_one(self.pool())
            .await?;
        Ok(count as u64)
    }

    /// Deletes a scene with its goals, unless a queued or running job uses it (`Conflict`).
    /// Finished jobs and checkpoints keep their rows with the scene unset.
    pub async fn delete_scene(&self, id: Id) -> Result<(), StoreError> {
        let mut tx = self.begin_write().await?;
        let goal_images: Vec<(Id,)> =
            sqlx::query_as("SELECT id FROM goals WHERE scene_id = $1 AND has_image = 1")
                .bind(id)
                .fetch_all(&mut *tx)
                .await?;
        // One statement decides, so a job submitted concurrently either lands first (and
        // blocks the delete) or fails its foreign key.
        let deleted = sqlx::query(
            "DELETE FROM scenes WHERE id = $1 AND NOT EXISTS (
                 SELECT 1 FROM jobs WHERE scene_id = $1 AND status IN ('queued', 'running'))",
        )
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if deleted == 0 {
            let (active,): (i64,) = sqlx::query_as(
                "SELECT COUNT(*) FROM jobs WHERE scene_id = $1 AND status IN ('queued', 'running')",
            )
            .bind(id)
            .fetch_one(&mut *tx)
            .await?;
            return Err(if active > 0 {
                StoreError::Conflict(format!(
                    "scene {id} is used by {active} queued or running job(s); cancel them first"
                ))
            } else {
                StoreError::not_found("scene", id)
            });
        }
        tx.commit().await?;
        let dir = self.dir().clone();
        let mut paths = vec![dir.scene_file(id)];
        paths.extend(goal_images.iter().map(|(goal,)| dir.goal_image(*goal)));
        let mut keys = vec![objects::scene_key(id)];
        keys.extend(goal_images.iter().map(|(goal,)| objects::goal_key(*goal)));
        self.delete_objects(keys).await;
        for path in paths {
            // The rows are gone; a file that fails to go is swept at the next start-up.
            if let Err(e) = files::remove_path(&path) {
                tracing::warn!(error = %e, "could not remove a deleted scene's file");
            }
        }
        Ok(())
    }
}

/// A scene whose archive is written, waiting for its row.
#[derive(Debug)]
pub struct SavedScene {
    pub id: Id,
    pub scene: Arc<Scene>,
    pub file_bytes: u64,
}

/// Registers a saved scene (in the caller's transaction, when it has one).
pub(crate) async fn insert_scene_row(
    connection: &mut sqlx::AnyConnection,
    saved: &SavedScene,
    source: SceneSource,
) -> Result<SceneRecord, StoreError> {
    let scene = &saved.scene;
    let (width, height) = scene.view_size();
    Ok(sqlx::query_as::<_, SceneRecord>(
        "INSERT INTO scenes (id, name, states, view_width, view_height, unreachable_pairs,
                             blocked_moves, source_format, file_bytes, created_at)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)
         RETURNING *",
    )
    .bind(saved.id)
    .bind(scene.name())
    .bind(scene.len() as i64)
    .bind(i64::from(width))
    .bind(i64::from(height))
    .bind(scene.distances().unreachable_pairs() as i64)
    .bind(scene.blocked_moves() as i64)
    .bind(source.name())
    .bind(saved.file_bytes as i64)
    .bind(now())
    .fetch_one(&mut *connection)
    .await?)
}
