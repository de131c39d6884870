//! Image goals of `/act` matched against the checkpoint's rooms by the one goal-matching rule
//! ([`crate::env::goal_match`]), as `POST /scenes/{id}/goals` matches them: a photo of a place
//! the walk missed, or one that two places fit, is told apart from a photo of a place.
//!
//! A match costs a pass over every view of the room, so each (room, image) is matched once
//! and remembered; a window request or an episode start with a known image costs a lookup,
//! and an episode's steps none.

use std::sync::{Arc, Mutex};

use lru::LruCache;

use super::{InferError, InferenceService};
use crate::env::decode::decode_rgb;
use crate::env::goal_match::{max_distance_in, GoalMatch, Refusal};
use crate::store::{Id, StoreError};

/// What an image goal matched, over the rooms it was matched in.
#[derive(Debug, Clone, PartialEq)]
pub struct GoalCheck {
    /// The room of the nearest view and the match there; `None` when no room could be
    /// matched in (every one of them is deleted).
    pub matched: Option<(Id, GoalMatch)>,
    /// The largest distance at which the image still matches that room.
    pub max_distance: f32,
    /// Why the rule names no place, if it does not.
    pub refusal: Option<GoalRefusal>,
}

/// Why an image goal names no place of the checkpoint's rooms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalRefusal {
    /// No view of any room is near enough: none of them has the place.
    NoRoomHasIt,
    /// Two states of the nearest room fit about as well.
    Ambiguous,
    /// None of the rooms is stored any more, so nothing could be matched.
    NoRoomStored,
}

impl GoalCheck {
    /// The refusal in words, naming the rooms' distances.
    pub fn explain(&self) -> Option<String> {
        let refusal = self.refusal?;
        Some(match (refusal, self.matched) {
            (GoalRefusal::NoRoomStored, _) | (_, None) => {
                "the image goal could not be matched: none of the checkpoint's rooms is stored any more".to_owned()
            }
            (GoalRefusal::NoRoomHasIt, Some((scene, m))) => format!(
                "the image goal matches no view of the checkpoint's rooms closely enough: the nearest is state {} of scene {scene} at a mean difference of {:.1}/255, and at most {:.1} is accepted; the robot would be steered towards a place it never saw",
                m.best.state, m.best.distance, self.max_distance
            ),
            (GoalRefusal::Ambiguous, Some((scene, m))) => {
                let runner_up = m.runner_up.expect("an ambiguous match has a runner-up");
                format!(
                    "the image goal matches two states of scene {scene} about as well: state {} at {:.1}/255 and state {} at {:.1}/255; take a photo that shows more of the place",
                    m.best.state, m.best.distance, runner_up.state, runner_up.distance
                )
            }
        })
    }
}

/// Matches remembered per (room, image as sent), with the room's largest distance; `None`:
/// the room is not stored.
pub(super) type GoalChecks = Mutex<LruCache<(Id, Arc<str>), Option<(GoalMatch, f32)>>>;

impl InferenceService {
    /// Matches image goal `image` (base64 as sent; `bytes` its decoded file) in each of
    /// `rooms`, and keeps the nearest: the goal is refused when no room has a view near
    /// enough (`max_distance` for rendered rooms, more for captured ones), when the nearest
    /// room's two best states are about as near, or when no room is stored.
    pub async fn check_image_goal(
        &self,
        rooms: &[Id],
        image: &Arc<str>,
        bytes: impl Fn() -> Result<Vec<u8>, InferError>,
        max_distance: f32,
    ) -> Result<GoalCheck, InferError> {
        let mut nearest: Option<(Id, GoalMatch, f32)> = None;
        for &room in rooms {
            let Some((matched, limit)) = self.match_in(room, image, &bytes, max_distance).await?
            else {
                continue;
            };
            let nearer = nearest
                .as_ref()
                .is_none_or(|(_, m, _)| matched.best.distance < m.best.distance);
            if nearer {
                nearest = Some((room, matched, limit));
            }
        }
        let Some((room, matched, limit)) = nearest else {
            return Ok(GoalCheck {
                matched: None,
                max_distance,
                refusal: Some(GoalRefusal::NoRoomStored),
            });
        };
        let refusal = matched.refusal(limit).map(|r| match r {
            Refusal::TooFar => GoalRefusal::NoRoomHasIt,
            Refusal::Ambiguous => GoalRefusal::Ambiguous,
        });
        Ok(GoalCheck {
            matched: Some((room, matched)),
            max_distance: limit,
            refusal,
        })
    }

    /// The match in one room (remembered), with that room's largest distance.
    async fn match_in(
        &self,
        room: Id,
        image: &Arc<str>,
        bytes: &impl Fn() -> Result<Vec<u8>, InferError>,
        max_distance: f32,
    ) -> Result<Option<(GoalMatch, f32)>, InferError> {
        let key = (room, image.clone());
        if let Some(remembered) = self.goal_checks.lock().expect("goal checks lock").get(&key) {
            return Ok(*remembered);
        }
        let matched = match self.store.scene(room).await {
            Ok(_) => {
                let loaded = self.scenes.get(room).await?;
                let limit = max_distance_in(&loaded.scene, max_distance);
                let file = bytes()?;
                let matched = self
                    .decode(move || {
                        decode_rgb(&file).map(|image| loaded.goal_views().match_image(&image))
                    })
                    .await
                    .map_err(|e| InferError::Internal(e.to_string()))?
                    .map_err(|e| InferError::Invalid(format!("goal: {e}")))?;
                Some((matched, limit))
            }
            Err(StoreError::NotFound { .. }) => None,
            Err(other) => return Err(other.into()),
        };
        self.goal_checks
            .lock()
            .expect("goal checks lock")
            .put(key, matched);
        Ok(matched)
    }
}
