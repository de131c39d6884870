//! The rooms of `hausr bench transfer`: which seeds the K trained rooms, the test rooms (the
//! first of them the new room, unless a scene file gives it), the validation rooms and the
//! pretrain-only rooms are generated from, no seed in two sets, and the rooms rendered.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Context;

use super::transfer;
use crate::scene::render;
use crate::scene::Scene;
use crate::train::Room;

/// The room flags of `hausr bench transfer`.
#[derive(Debug, Clone)]
pub struct TransferRooms {
    /// Rooms to train on (K).
    pub rooms: usize,
    pub test_rooms: usize,
    pub validation_rooms: usize,
    pub pretrain_rooms: usize,
    pub first_room_seed: u64,
    /// Seed of the first test room (default: just after the K rooms).
    pub test_room_seed: Option<u64>,
    /// The new room from a scene file instead of the first test room.
    pub new_room: Option<PathBuf>,
    /// Free cells of each generated room.
    pub cells: std::ops::RangeInclusive<usize>,
    pub goals_per_room: usize,
    /// Held-out goals of the new room.
    pub held_out: usize,
}

impl TransferRooms {
    /// The seeds of the rooms: the K trained rooms, the test rooms (at least one),
    /// the validation rooms and the pretrain-only rooms, no seed in two sets. The test and
    /// validation rooms are consecutive from `test_seed` (default: just after the K rooms); the K
    /// rooms count up from `first` around them, the pretrain rooms after every other seed.
    pub fn seeds(&self) -> [Vec<u64>; 4] {
        let first = self.first_room_seed;
        let test_seed = self.test_room_seed.unwrap_or(first + self.rooms as u64);
        let tests = self.test_rooms.max(1) as u64;
        let held = test_seed..test_seed + tests + self.validation_rooms as u64;
        let trained: Vec<u64> = (first..)
            .filter(|seed| !held.contains(seed))
            .take(self.rooms)
            .collect();
        let after = trained
            .iter()
            .copied()
            .chain(held.clone())
            .max()
            .map_or(first, |s| s + 1);
        [
            trained,
            (held.start..held.start + tests).collect(),
            (held.start + tests..held.end).collect(),
            (after..after + self.pretrain_rooms as u64).collect(),
        ]
    }

    /// The rooms of [`TransferRooms::seeds`], rendered, and the new room: the first test room,
    /// or the scene of `--new-room`.
    pub fn build(&self) -> anyhow::Result<([Vec<Room>; 4], Room)> {
        let cells = self.cells.clone();
        let with_goals = |key: String, scene: Arc<Scene>| {
            let (goals, held_out) =
                transfer::room_goals(&scene, self.goals_per_room, self.held_out);
            Room {
                held_out_goals: held_out,
                ..Room::new(key, scene, goals)
            }
        };
        let rendered = |seed: u64, width: u32, height: u32| -> anyhow::Result<Room> {
            let options = render::RenderOptions {
                seed,
                width,
                height,
                ..Default::default()
            };
            let scene = Arc::new(render::generate_random(cells.clone(), &options)?);
            Ok(with_goals(format!("random-{seed}"), scene))
        };
        let [trained, tests, validation, pretrain] = self.seeds();
        let rooms = |seeds: Vec<u64>, width: u32, height: u32| {
            seeds
                .into_iter()
                .map(|seed| rendered(seed, width, height))
                .collect::<anyhow::Result<Vec<_>>>()
        };
        let sets = [
            rooms(trained, 400, 300)?,
            rooms(tests, 400, 300)?,
            rooms(validation, 400, 300)?,
            rooms(pretrain, 160, 120)?,
        ];
        let new_room = match &self.new_room {
            Some(path) => {
                let scene =
                    Scene::load(path).with_context(|| format!("--new-room {}", path.display()))?;
                with_goals(scene.name().to_string(), Arc::new(scene))
            }
            None => sets[1][0].clone(),
        };
        Ok((sets, new_room))
    }
}
