//! Goal rows: a state of a scene the agent is asked to reach, registered by state number or by
//! an image matched to the scene's views (kept as `goals/<id>.png`).

use serde::Serialize;
use sqlx::any::AnyRow;
use sqlx::{FromRow, Row};

use super::{files, now, objects, parsed_column, Id, Store, StoreError};

/// How a goal was given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum GoalSource {
    State,
    Image,
}

impl GoalSource {
    pub fn name(self) -> &'static str {
        match self {
            GoalSource::State => "state",
            GoalSource::Image => "image",
        }
    }

    fn parse(name: &str) -> Option<GoalSource> {
        [GoalSource::State, GoalSource::Image]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct GoalRecord {
    pub id: Id,
    pub scene: Id,
    pub state: u32,
    pub source: GoalSource,
    /// For image goals: mean absolute difference (0..255) between the preprocessed image and
    /// the matched state's preprocessed view.
    pub match_distance: Option<f64>,
    pub has_image: bool,
    pub created_at: String,
}

impl FromRow<'_, AnyRow> for GoalRecord {
    fn from_row(row: &AnyRow) -> Result<Self, sqlx::Error> {
        let source: String = row.try_get("source")?;
        Ok(GoalRecord {
            id: row.try_get("id")?,
            scene: row.try_get("scene_id")?,
            state: super::int_column(row, "state")?,
            source: parsed_column("source", &source, GoalSource::parse)
                .map_err(|e| sqlx::Error::Decode(e.into()))?,
            match_distance: row.try_get("match_distance")?,
            has_image: super::flag_column(row, "has_image")?,
            created_at: row.try_get("created_at")?,
        })
    }
}

/// A goal to register.
#[derive(Debug, Clone)]
pub struct NewGoal {
    pub scene: Id,
    pub state: u32,
    pub source: GoalSource,
    pub match_distance: Option<f64>,
    /// The image as PNG, for image goals.
    pub image_png: Option<Vec<u8>>,
}

impl Store {
    /// Registers a goal. A state is a goal of its scene once: registering it again returns the
    /// existing goal and `false`.
    pub async fn add_goal(&self, goal: NewGoal) -> Result<(GoalRecord, bool), StoreError> {
        let id = Id::new();
        let image_path = self.dir().goal_image(id);
        if let Some(png) = goal.image_png.clone() {
            let path = image_path.clone();
            tokio::task::spawn_blocking(move || files::write_atomic(&path, &png))
                .await
                .map_err(|e| {
                    StoreError::corrupt(format!("writing a goal image panicked: {e}"))
                })??;
            if let Some(objects) = self.objects() {
                if let Err(e) = objects.put_file(&objects::goal_key(id), &image_path).await {
                    let _ = files::remove_path(&image_path);
                    return Err(e);
                }
            }
        }
        let inserted = sqlx::query_as::<_, GoalRecord>(
            "INSERT INTO goals (id, scene_id, state, source, match_distance, has_image, created_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7)
             ON CONFLICT (scene_id, state) DO NOTHING
             RETURNING *",
        )
        .bind(id)
        .bind(goal.scene)
        .bind(i64::from(goal.state))
        .bind(goal.source.name())
        .bind(goal.match_distance)
        .bind(i64::from(goal.image_png.is_some()))
        .bind(now())
        .fetch_optional(self.pool())
        .await;
        let inserted = match inserted {
            Ok(inserted) => inserted,
            Err(e) => {
                let _ = files::remove_path(&image_path);
                if goal.image_png.is_some() {
                    self.delete_objects(vec![objects::goal_key(id)]).await;
                }
                return Err(if is_foreign_key_violation(&e) {
                    StoreError::not_found("scene", goal.scene)
                } else {
                    e.into()
                });
            }
        };
        match inserted {
            Some(record) => Ok((record, true)),
            None => {
                let _ = files::remove_path(&image_path);
                if goal.image_png.is_some() {
                    self.delete_objects(vec![objects::goal_key(id)]).await;
                }
                let existing =
                    sqlx::query_as("SELECT * FROM goals WHERE scene_id = $1 AND state = $2")
                        .bind(goal.scene)
                        .bind(i64::from(goal.state))
                        .fetch_one(self.pool())
                        .await?;
                Ok((existing, false))
            }
        }
    }

    /// A scene's goals in the order they were registered.
    pub async fn goals(&self, scene: Id) -> Result<Vec<GoalRecord>, StoreError> {
        Ok(
            sqlx::query_as("SELECT * FROM goals WHERE scene_id = $1 ORDER BY seq")
                .bind(scene)
                .fetch_all(self.pool())
                .await?,
        )
    }

    pub async fn goal(&self, id: Id) -> Result<GoalRecord, StoreError> {
        sqlx::query_as("SELECT * FROM goals WHERE id = $1")
            .bind(id)
            .fetch_optional(self.pool())
            .await?
            .ok_or_else(|| StoreError::not_found("goal", id))
    }
}

/// Whether a statement failed on a foreign key (a row it points at is gone).
pub(crate) fn is_foreign_key_violation(error: &sqlx::Error) -> bool {
    matches!(error, sqlx::Error::Database(e) if e.kind() == sqlx::error::ErrorKind::ForeignKeyViolation)
}
