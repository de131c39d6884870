//! Which branch of a checkpoint's actor-critic acts in a room: evaluation picks it for its
//! episodes and `/act` for its requests, so it lives here, below both.

use super::checkpoint::CheckpointMeta;

/// Which branch of a checkpoint serves a room, and which of its goals it was trained on.
#[derive(Debug, Clone, PartialEq)]
pub struct RoomRoute {
    /// The actor-critic's branch: 0 is the scene-independent one (or a one-room checkpoint's
    /// only one), room `i` has branch `i + 1`.
    pub route: i64,
    /// Whether the checkpoint trained in the room.
    pub known: bool,
    /// The room's index among the checkpoint's rooms, when it knows it.
    pub room: Option<usize>,
}

impl RoomRoute {
    /// The branch for room `key` (`None`: the checkpoint's only room). A room the checkpoint
    /// never saw goes through the scene-independent branch, or the only branch of a one-room
    /// checkpoint.
    pub fn of(meta: &CheckpointMeta, key: Option<&str>) -> RoomRoute {
        let known = match key {
            None if meta.has_room_branches() => None,
            None => Some(0),
            // A checkpoint that does not record its room's key stands for whichever it is shown.
            Some(_) if meta.scenes.is_empty() => Some(0),
            Some(key) => meta.room(key),
        };
        match known {
            Some(room) => RoomRoute {
                route: if meta.has_room_branches() {
                    room as i64 + 1
                } else {
                    0
                },
                known: true,
                room: Some(room),
            },
            None => RoomRoute {
                route: 0,
                known: false,
                room: None,
            },
        }
    }
}
