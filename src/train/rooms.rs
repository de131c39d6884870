//! The rooms of a job side by side ([`Scene::side_by_side`]): one scene, one numbering of
//! states, so frames, goals, distances and episodes work over many rooms as over one. A house
//! also says, for every state, which room it is in, and so which branch of the actor-critic an
//! agent chasing a goal there acts through.

use std::sync::Arc;

use anyhow::bail;

use super::goals::lineage_held_out;
use crate::domain::{CheckpointMeta, SceneRecord};
use crate::nets::room_branch_name;
use crate::scene::Scene;

/// One room of a job: its key (the store's scene id, or the file's name), the scene, the goals
/// the job trains on there, and the states never to draw there as auxiliary goals.
#[derive(Clone)]
pub struct Room {
    pub key: String,
    pub scene: Arc<Scene>,
    pub goals: Vec<usize>,
    pub held_out_goals: Vec<usize>,
}

impl Room {
    /// A room with no held-out states.
    pub fn new(key: impl Into<String>, scene: Arc<Scene>, goals: Vec<usize>) -> Room {
        Room {
            key: key.into(),
            scene,
            goals,
            held_out_goals: Vec::new(),
        }
    }
}

/// A room placed in the house: where its states begin, and what the job does there.
pub(crate) struct Placed {
    pub room: Room,
    pub offset: usize,
    /// A room of the checkpoint the job did not name: trained on its old goals by a share of
    /// the agents, so that what was learned there is kept.
    pub rehearsed: bool,
    /// Whether the checkpoint the job starts from knew this room.
    pub known: bool,
}

impl Placed {
    pub fn global(&self, state: usize) -> usize {
        self.offset + state
    }

    pub fn contains(&self, state: usize) -> bool {
        (self.offset..self.offset + self.room.scene.len()).contains(&state)
    }
}

pub(crate) struct House {
    pub scene: Arc<Scene>,
    pub rooms: Vec<Placed>,
    /// Whether the actor-critic has a branch per room (more than one room).
    pub branches: bool,
    room_of: Vec<u16>,
}

impl House {
    /// Places the job's rooms after the rooms of `checkpoint` (whose order fixes their state
    /// numbers), checking every room the checkpoint knows is given with the same state count.
    /// A checkpoint's room the job does not name must still be among `rehearsal`, the scenes the
    /// caller could load for it.
    pub fn new(
        rooms: &[Room],
        rehearsal: &[Room],
        checkpoint: Option<&CheckpointMeta>,
    ) -> anyhow::Result<House> {
        check_rooms(rooms)?;
        let known = checkpoint.map(known_rooms).unwrap_or_default();
        let mut placed = place_known_rooms(rooms, rehearsal, &known)?;
        place_new_rooms(rooms, &known, &mut placed)?;
        check_branch_names(&placed)?;
        let scene = if placed.len() == 1 {
            placed[0].room.scene.clone()
        } else {
            let scenes: Vec<&Scene> = placed.iter().map(|p| &*p.room.scene).collect();
            let name = placed
                .iter()
                .map(|p| p.room.scene.name())
                .collect::<Vec<_>>()
                .join(" + ");
            Arc::new(Scene::side_by_side(name, &scenes))
        };
        let mut room_of = Vec::with_capacity(scene.len());
        for (index, p) in placed.iter().enumerate() {
            room_of.extend(std::iter::repeat_n(index as u16, p.room.scene.len()));
        }
        Ok(House {
            branches: placed.len() > 1,
            scene,
            rooms: placed,
            room_of,
        })
    }

    /// The room a state (of the house's numbering) is in.
    pub fn room_of(&self, state: usize) -> usize {
        usize::from(self.room_of[state])
    }

    /// The branch an agent chasing `goal` acts through: its room's, or the scene-independent
    /// one when `independent` (or when there is one room, whose branch that is).
    pub fn route(&self, goal: usize, independent: bool) -> i64 {
        if self.branches && !independent {
            self.room_of(goal) as i64 + 1
        } else {
            0
        }
    }

    pub fn keys(&self) -> Vec<String> {
        self.rooms.iter().map(|p| p.room.key.clone()).collect()
    }

    /// The rooms new to the checkpoint a job starts from (every room without one).
    pub fn new_rooms(&self) -> impl Iterator<Item = &Placed> {
        self.rooms.iter().filter(|p| !p.known)
    }

    /// Goals of the rooms the job named, then of the rehearsed rooms, in house numbering.
    pub fn goals(&self, rehearsed: bool) -> Vec<usize> {
        self.rooms
            .iter()
            .filter(|p| p.rehearsed == rehearsed)
            .flat_map(|p| p.room.goals.iter().map(|&g| p.global(g)))
            .collect()
    }

    /// Held-out states of the rooms the job named, in house numbering.
    pub fn held_out(&self) -> Vec<usize> {
        self.rooms
            .iter()
            .filter(|p| !p.rehearsed)
            .flat_map(|p| p.room.held_out_goals.iter().map(|&g| p.global(g)))
            .collect()
    }

    /// The checkpoint's record of each room: its lineage's goals there and, where auxiliary
    /// goals were ever drawn, the states never trained towards. `lineage_goals` are in house
    /// numbering; `inherited` is the checkpoint's own record; `auxiliary` says this job drew
    /// auxiliary goals in the rooms it named.
    pub fn records(
        &self,
        lineage_goals: &[usize],
        inherited: Option<&CheckpointMeta>,
        auxiliary: bool,
    ) -> Vec<SceneRecord> {
        let before = inherited.map(known_rooms).unwrap_or_default();
        self.rooms
            .iter()
            .map(|p| {
                let goals: Vec<usize> = lineage_goals
                    .iter()
                    .filter(|&&g| p.contains(g))
                    .map(|&g| g - p.offset)
                    .collect();
                let old = before
                    .iter()
                    .find(|r| r.key == p.room.key || r.key.is_empty())
                    .and_then(|r| r.held_out_goals.clone());
                let drawn = (auxiliary && !p.rehearsed).then_some(p.room.held_out_goals.as_slice());
                SceneRecord {
                    key: p.room.key.clone(),
                    name: p.room.scene.name().to_string(),
                    states: p.room.scene.len(),
                    held_out_goals: lineage_held_out(old, drawn, &goals),
                    goals,
                }
            })
            .collect()
    }

    /// Every state of the house never trained towards, given the rooms' records: a room's
    /// held-out list where auxiliary goals were drawn there, else its states not among its goals.
    /// `None` for one room without auxiliary goals, as before rooms were recorded.
    pub fn held_out_of(&self, records: &[SceneRecord]) -> Option<Vec<usize>> {
        if records.len() == 1 {
            return records[0].held_out_goals.clone();
        }
        let mut states = Vec::new();
        for (p, record) in self.rooms.iter().zip(records) {
            match &record.held_out_goals {
                Some(list) => states.extend(list.iter().map(|&g| p.global(g))),
                None => states.extend(
                    (0..record.states)
                        .filter(|g| !record.goals.contains(g))
                        .map(|g| p.global(g)),
                ),
            }
        }
        Some(states)
    }
}

/// The job's rooms: at least one, each key once, every goal and held-out state in its scene.
fn check_rooms(rooms: &[Room]) -> anyhow::Result<()> {
    if rooms.is_empty() {
        bail!("a job needs at least one room");
    }
    for (i, room) in rooms.iter().enumerate() {
        if rooms[..i].iter().any(|other| other.key == room.key) {
            bail!("room '{}' is listed twice", room.key);
        }
        if let Some(&bad) = room.goals.iter().find(|&&g| g >= room.scene.len()) {
            bail!(
                "room '{}': goal state {bad} is not in the scene (states 0..{})",
                room.key,
                room.scene.len() - 1
            );
        }
        if let Some(&bad) = room.held_out_goals.iter().find(|&&g| g >= room.scene.len()) {
            bail!(
                "room '{}': held-out state {bad} is not in the scene (states 0..{})",
                room.key,
                room.scene.len() - 1
            );
        }
    }
    Ok(())
}

/// The checkpoint's rooms, in its order, each the job's room of that key or else a rehearsed
/// one (with the checkpoint's goals), checked to have the state count it was trained with.
fn place_known_rooms(
    rooms: &[Room],
    rehearsal: &[Room],
    known: &[SceneRecord],
) -> anyhow::Result<Vec<Placed>> {
    let mut placed: Vec<Placed> = Vec::new();
    let mut offset = 0;
    for record in known {
        let named = rooms
            .iter()
            .find(|r| r.key == record.key || record.key.is_empty());
        let (room, rehearsed) = match named {
            Some(room) => (room.clone(), false),
            None => match rehearsal.iter().find(|r| r.key == record.key) {
                Some(room) => (
                    Room {
                        goals: record.goals.clone(),
                        held_out_goals: Vec::new(),
                        ..room.clone()
                    },
                    true,
                ),
                None => bail!(
                    "the checkpoint was trained in room '{}' ({}), which this job does not have: \
                     it is needed to keep what was learned there",
                    record.key,
                    record.name
                ),
            },
        };
        if room.scene.len() != record.states {
            bail!(
                "the checkpoint was trained on scene '{}' with {} states; room '{}' has {}",
                record.name,
                record.states,
                room.key,
                room.scene.len()
            );
        }
        let room = Room {
            key: if record.key.is_empty() {
                room.key
            } else {
                record.key.clone()
            },
            ..room
        };
        offset += room.scene.len();
        placed.push(Placed {
            offset: offset - room.scene.len(),
            room,
            rehearsed,
            known: true,
        });
    }
    Ok(placed)
}

/// The job's rooms the checkpoint does not know, after its own.
fn place_new_rooms(
    rooms: &[Room],
    known: &[SceneRecord],
    placed: &mut Vec<Placed>,
) -> anyhow::Result<()> {
    let mut offset: usize = placed.iter().map(|p| p.room.scene.len()).sum();
    for room in rooms {
        if placed.iter().any(|p| p.room.key == room.key) {
            continue;
        }
        if known.len() == 1 && known[0].key.is_empty() {
            bail!(
                "the checkpoint does not record which room it was trained in, so it can only \
                 continue in that room"
            );
        }
        placed.push(Placed {
            offset,
            room: room.clone(),
            rehearsed: false,
            known: false,
        });
        offset += room.scene.len();
    }
    Ok(())
}

/// Every room's branch name is its own.
fn check_branch_names(placed: &[Placed]) -> anyhow::Result<()> {
    let names: Vec<String> = placed
        .iter()
        .map(|p| room_branch_name(&p.room.key))
        .collect();
    for (i, name) in names.iter().enumerate() {
        if names[..i].contains(name) {
            bail!(
                "rooms '{}' and '{}' would share the branch name '{name}'",
                placed[names.iter().position(|n| n == name).unwrap()]
                    .room
                    .key,
                placed[i].room.key
            );
        }
    }
    Ok(())
}

/// The rooms a checkpoint knows: its records, or for a checkpoint written before rooms were
/// recorded its one scene, with an empty key (whichever room the job names in its place).
pub(crate) fn known_rooms(meta: &CheckpointMeta) -> Vec<SceneRecord> {
    if meta.scenes.is_empty() {
        vec![SceneRecord {
            key: String::new(),
            name: meta.scene_name.clone(),
            states: meta.scene_states,
            goals: meta.goals.clone(),
            held_out_goals: meta.held_out_goals.clone(),
        }]
    } else {
        meta.scenes.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::{JobConfig, JobKind};
    use crate::scene::Pose;

    /// A corridor of `n` states, each a step forward from the one before.
    fn corridor(name: &str, n: usize) -> Arc<Scene> {
        let poses = (0..n)
            .map(|i| Pose {
                x: i as f32 * 0.5,
                z: 0.0,
                heading: 0,
            })
            .collect();
        let next = (0..n)
            .map(|i| {
                [
                    (i + 1 < n).then_some(i as u32 + 1),
                    i.checked_sub(1).map(|j| j as u32),
                    None,
                    None,
                ]
            })
            .collect();
        let views = (0..n)
            .map(|i| image::RgbImage::from_pixel(2, 2, image::Rgb([i as u8, 0, 0])))
            .collect();
        Arc::new(Scene::new("test", name, poses, next, views).unwrap())
    }

    fn meta_of(rooms: &[SceneRecord]) -> CheckpointMeta {
        CheckpointMeta {
            scenes: rooms.to_vec(),
            ..CheckpointMeta::new(JobKind::Train, &JobConfig::default(), "x", 0)
        }
    }

    #[test]
    fn rooms_side_by_side_number_their_states_in_order_and_never_meet() {
        let rooms = [
            Room::new("a", corridor("a", 3), vec![2]),
            Room::new("b", corridor("b", 4), vec![0, 3]),
        ];
        let house = House::new(&rooms, &[], None).unwrap();
        assert_eq!(house.scene.len(), 7);
        assert_eq!(house.goals(false), [2, 3, 6]);
        assert_eq!((house.room_of(2), house.room_of(3)), (0, 1));
        assert_eq!(house.scene.distance(3, 6), Some(3));
        assert_eq!(house.scene.distance(2, 3), None, "no passage between rooms");
        assert_eq!(house.scene.start_states(6), [3, 4, 5]);
        assert_eq!((house.route(6, false), house.route(6, true)), (2, 0));
        let one = House::new(&rooms[..1], &[], None).unwrap();
        assert_eq!(one.route(2, false), 0, "one room has only the one branch");
        let records = house.records(&[2, 3, 6], None, false);
        assert_eq!(records[1].goals, [0, 3]);
        assert_eq!(records[1].key, "b");
        // Every state but the goals was never trained towards.
        assert_eq!(house.held_out_of(&records), Some(vec![0, 1, 4, 5]));
    }

    #[test]
    fn a_fine_tune_keeps_the_checkpoints_rooms_first_and_rehearses_the_unnamed() {
        let (a, b, c) = (corridor("a", 3), corridor("b", 4), corridor("c", 5));
        let known = House::new(
            &[
                Room::new("a", a.clone(), vec![1]),
                Room::new("b", b.clone(), vec![2]),
            ],
            &[],
            None,
        )
        .unwrap();
        let meta = meta_of(&known.records(&[1, 5], None, false));
        let new = [Room::new("c", c.clone(), vec![4])];
        let rehearsal = [Room::new("b", b.clone(), vec![]), Room::new("a", a, vec![])];
        let house = House::new(&new, &rehearsal, Some(&meta)).unwrap();
        assert_eq!(house.keys(), ["a", "b", "c"]);
        assert_eq!(house.goals(false), [7 + 4]);
        assert_eq!(
            house.goals(true),
            [1, 5],
            "the checkpoint's goals, rehearsed"
        );
        assert_eq!(
            house
                .new_rooms()
                .map(|p| p.room.key.as_str())
                .collect::<Vec<_>>(),
            ["c"]
        );
        let missing = House::new(&new, &rehearsal[..1], Some(&meta))
            .err()
            .unwrap();
        assert!(missing.to_string().contains("room 'a'"), "{missing}");
        let resized = [Room::new("b", corridor("b", 9), vec![1])];
        let error = House::new(&resized, &rehearsal, Some(&meta)).err().unwrap();
        assert!(error.to_string().contains("with 4 states"), "{error}");
    }

    #[test]
    fn bad_room_lists_are_named() {
        let a = corridor("a", 3);
        let twice = [
            Room::new("a", a.clone(), vec![1]),
            Room::new("a", a.clone(), vec![2]),
        ];
        let error = House::new(&twice, &[], None).err().unwrap().to_string();
        assert!(error.contains("listed twice"), "{error}");
        let outside = [Room::new("a", a.clone(), vec![3])];
        let error = House::new(&outside, &[], None).err().unwrap().to_string();
        assert!(error.contains("goal state 3"), "{error}");
        let clash = [
            Room::new("a.b", a.clone(), vec![1]),
            Room::new("a_b", a, vec![1]),
        ];
        let error = House::new(&clash, &[], None).err().unwrap().to_string();
        assert!(error.contains("share the branch name"), "{error}");
        assert!(House::new(&[], &[], None).is_err());
    }
}
