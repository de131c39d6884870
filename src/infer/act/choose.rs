//! Which checkpoint answers a request: the one it names by id or alias, or its room's newest.

use super::error::{refused, ActError};
use crate::infer::InferenceService;
use crate::store::Id;

/// The checkpoint a request names (by id or alias) or its room's newest, why it was chosen,
/// and the alias that named it.
pub(super) async fn checkpoint(
    service: &InferenceService,
    checkpoint: Option<String>,
    scene: Option<Id>,
) -> Result<(Id, String, Option<String>), ActError> {
    Ok(match (checkpoint, scene) {
        (Some(text), _) => match text.parse::<Id>() {
            Ok(id) => (id, "checkpoint".to_owned(), None),
            Err(_) => {
                let id = service.resolve_alias(&text).await?;
                (id, format!("alias '{text}'"), Some(text))
            }
        },
        (None, Some(scene)) => (
            service.newest_for_scene(scene).await?,
            format!("scene: the newest checkpoint holding a policy trained in scene {scene} (finished ones first); name \"checkpoint\" or an alias to pin one"),
            None,
        ),
        (None, None) => {
            return Err(refused(
                "\"checkpoint\" (a checkpoint id or an alias) or \"scene\" (a scene id, for its newest trained checkpoint) is required",
            ))
        }
    })
}
