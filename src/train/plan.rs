//! What a training run is, resolved and checked before any network is built: the rooms and
//! goals of its house, where its weights start, how its agents divide between the job's goals,
//! rehearsal and auxiliary goals, and how many learners share it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::bail;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tch::Device;

use super::checkpoint::Checkpoint;
use super::progress::Progress;
use super::rooms::{known_rooms, House, Room};
use crate::domain::{CheckpointMeta, JobConfig, JobKind, Method, SceneRecord};
use crate::env::{EnvConfig, NavEnv, SceneFrames};
use crate::nets::room_branch_name;
use crate::nets::ACTOR_CRITIC;
use crate::scene::Scene;

/// Where a run's networks come from.
pub(super) enum Start {
    /// Fresh weights.
    Fresh,
    /// This job's own unfinished checkpoint in `out`: weights, optimizer state, step count.
    Resume(Checkpoint),
    /// A pretrain checkpoint: its representation and reward networks, its encoder copied into
    /// the siamese tower.
    Pretrained(Checkpoint),
    /// A trained checkpoint (fine-tuning): all of its weights and optimizer state.
    Trained(Checkpoint),
}

/// What a run is, resolved and checked before any network is built: where it starts, the goals
/// of its lineage, which states it may draw as auxiliary goals.
pub(super) struct Plan {
    pub(super) house: House,
    pub(super) scene: Arc<Scene>,
    /// The goals of the rooms the job named, then of the rooms it rehearses (house numbering).
    pub(super) goals: Vec<usize>,
    pub(super) rehearsal_goals: Vec<usize>,
    pub(super) method: Method,
    pub(super) kind: JobKind,
    pub(super) config: JobConfig,
    pub(super) out: PathBuf,
    pub(super) start: Start,
    pub(super) parent: Option<String>,
    /// Goals of this checkpoint's lineage, newest last.
    pub(super) lineage_goals: Vec<usize>,
    pub(super) auxiliary_agents: usize,
    pub(super) rehearsal_agents: usize,
    pub(super) auxiliary_pool: Vec<usize>,
    pub(super) device: Device,
    /// One per core the job uses on a CPU; one on a GPU.
    pub(super) learners: usize,
    /// The house's views at the job's resolution, shared by the learners.
    pub(super) frames: SceneFrames,
    /// The metadata of the checkpoint the run continues (resumed or fine-tuned).
    pub(super) inherited: Option<CheckpointMeta>,
    /// What adapting to new rooms measured, kept in every checkpoint's metrics.
    pub(super) adaptation: BTreeMap<String, f64>,
    /// Variable-name prefixes of the branches of rooms new to the trained checkpoint the job
    /// fine-tunes (also when it resumes); empty for any other job.
    pub(super) new_branches: Vec<String>,
    /// The weights of the trained checkpoint whose policy teaches the rehearsal agents'
    /// samples (see `distill`), when the job rehearses and distils.
    pub(super) teacher_weights: Option<PathBuf>,
}

/// Where a run starts, read from its `init` checkpoint and its own unfinished one.
struct Origin {
    kind: JobKind,
    start: Start,
    /// The rooms of the trained checkpoint a fine-tune starts from, also when it resumes.
    init_known: Option<Vec<SceneRecord>>,
    /// That checkpoint's weights, which may teach the rehearsal agents.
    init_weights: Option<PathBuf>,
}

/// How the job's agents divide: the auxiliary ones chase drawn goals, the rehearsal ones the
/// rehearsed rooms' goals.
struct AgentSplit {
    auxiliary: usize,
    rehearsal: usize,
}

impl Plan {
    pub(super) fn new(
        rooms: &[Room],
        rehearsal: &[Room],
        method: Method,
        config: &JobConfig,
        init: Option<&Path>,
        out: &Path,
        progress: &mut dyn Progress,
    ) -> anyhow::Result<Plan> {
        let rooms = checked_rooms(rooms, config)?;
        let Origin {
            kind,
            start,
            init_known,
            init_weights,
        } = Origin::read(method, init, out)?;
        let trained_meta = match &start {
            Start::Resume(c) | Start::Trained(c) => Some(&c.meta),
            _ => None,
        };
        let house = House::new(&rooms, rehearsal, trained_meta)?;
        let scene = house.scene.clone();
        let (lineage_goals, inherited) = lineage(&start, config, &scene, &rooms)?;
        let parent = match &start {
            Start::Resume(c) => c.meta.parent.clone(),
            _ => init.map(|p| p.display().to_string()),
        };
        let goals = house.goals(false);
        let rehearsal_goals = house.goals(true);
        let lineage_goals = with_goals(lineage_goals, &goals);
        let new_branches = new_branches(&house, init_known.as_deref());
        let agents = AgentSplit::new(config, &goals, &rehearsal_goals, &new_branches);
        let auxiliary_pool = auxiliary_pool(&house, agents.auxiliary)?;
        let device = config.run.device.resolve()?;
        let learners = if device == Device::Cpu {
            config.cores().clamp(1, config.run.agents)
        } else {
            1
        };
        let frames =
            SceneFrames::at_version(&scene, config.run.resolution, config.run.preprocessing);
        let (start, adaptation) =
            adapt_to_new_rooms(start, &house, &frames, config, out, progress)?;
        let distils = agents.rehearsal > 0 && config.rooms.rehearsal_distillation > 0.0;
        Ok(Plan {
            adaptation,
            new_branches,
            teacher_weights: init_weights.filter(|_| distils),
            house,
            scene,
            goals,
            rehearsal_goals,
            method,
            kind,
            config: config.clone(),
            out: out.to_path_buf(),
            start,
            parent,
            lineage_goals,
            auxiliary_agents: agents.auxiliary,
            rehearsal_agents: agents.rehearsal,
            auxiliary_pool,
            device,
            learners,
            frames,
            inherited,
        })
    }

    /// Sets the calling learner's libtorch threads: one on a CPU, so that each op runs on the
    /// learner's own thread (libtorch keeps the count per thread); the job's cores on a GPU.
    pub(super) fn use_threads(&self) {
        if self.device == Device::Cpu {
            crate::device::set_torch_threads(1);
        } else {
            crate::device::set_torch_threads(self.config.cores());
        }
    }

    /// How many agents learner `rank` steps.
    pub(super) fn agent_count(&self, rank: usize) -> usize {
        self.config
            .run
            .agents
            .saturating_sub(rank)
            .div_ceil(self.learners)
    }

    /// The agents (global indices) learner `rank` steps: every `learners`-th from `rank`, so
    /// the job's agents and the auxiliary ones are spread over the learners alike.
    pub(super) fn agents_of(&self, rank: usize) -> Vec<usize> {
        (rank..self.config.run.agents)
            .step_by(self.learners)
            .collect()
    }

    pub(super) fn uses_psi(&self) -> bool {
        self.method == Method::Hausr
    }

    pub(super) fn uses_pose(&self) -> bool {
        self.config.aids.pose_weight > 0.0 || self.config.aids.relative_pose_weight > 0.0
    }

    /// Whether agent `agent` (a global index) chases the job's goals (or, among the last of
    /// them, a rehearsed room's); the rest chase auxiliary goals.
    pub(super) fn is_job_agent(&self, agent: usize) -> bool {
        agent < self.config.run.agents - self.auxiliary_agents
    }

    /// Whether the job has more goals than agents to chase them, so that no agent can keep
    /// one goal for the whole run.
    pub(super) fn goals_outnumber_agents(&self) -> bool {
        let job_agents = self.config.run.agents - self.auxiliary_agents;
        self.goals.len() > job_agents - self.rehearsal_agents
    }

    /// Whether agent `agent` (a global index) chases the rehearsed rooms' goals.
    pub(super) fn is_rehearsal_agent(&self, agent: usize) -> bool {
        let job_agents = self.config.run.agents - self.auxiliary_agents;
        (job_agents - self.rehearsal_agents..job_agents).contains(&agent)
    }

    /// The goal agent `agent` starts with: the job's goals round-robin, the rehearsed rooms'
    /// for the rehearsal agents, else an auxiliary draw.
    pub(super) fn first_goal(&self, agent: usize, rng: &mut ChaCha8Rng) -> usize {
        let job_agents = self.config.run.agents - self.auxiliary_agents;
        let focus = job_agents - self.rehearsal_agents;
        if agent < focus {
            self.goals[agent % self.goals.len()]
        } else if agent < job_agents {
            self.rehearsal_goals[(agent - focus) % self.rehearsal_goals.len()]
        } else {
            draw(rng, &self.auxiliary_pool)
        }
    }

    /// Whether agent `agent` acts through the scene-independent branch: an even spread of
    /// `scene_independent_share` of the agents, when the network has room branches.
    pub(super) fn is_independent(&self, agent: usize) -> bool {
        let share = self.config.rooms.scene_independent_share;
        self.house.branches && ((agent + 1) as f64 * share).floor() > (agent as f64 * share).floor()
    }

    /// A job agent's environment for `goal`. A rehearsal episode ends at
    /// `auxiliary_max_steps`: it keeps what the checkpoint learned, and a goal the checkpoint
    /// never learned would otherwise hold a rehearsal agent for a whole episode limit.
    pub(super) fn job_env(&self, goal: usize, rehearsal: bool, env_config: EnvConfig) -> NavEnv {
        let config = if rehearsal {
            EnvConfig {
                max_steps: self.config.goals.auxiliary_max_steps,
                ..env_config
            }
        } else {
            env_config
        };
        NavEnv::new(self.scene.clone(), goal, config)
            .expect("the job's goals are states of the house")
    }

    /// An auxiliary agent's environment for `goal`.
    pub(super) fn auxiliary_env(&self, goal: usize, env_config: EnvConfig) -> NavEnv {
        let radius = self.config.goals.auxiliary_start_radius;
        let scene = &self.scene;
        NavEnv::with_starts(
            scene.clone(),
            goal,
            EnvConfig {
                max_steps: self.config.goals.auxiliary_max_steps,
                ..env_config
            },
            |start| radius == 0 || scene.distance(start, goal).is_some_and(|d| d <= radius),
        )
        .expect("auxiliary goals are reachable states")
    }

    /// The checkpoint metadata at `steps`, with `metrics`.
    pub(super) fn meta(
        &self,
        steps: u64,
        updates: u64,
        metrics: BTreeMap<String, f64>,
    ) -> CheckpointMeta {
        let scenes = self.house.records(
            &self.lineage_goals,
            self.inherited.as_ref(),
            self.auxiliary_agents > 0,
        );
        let mut metrics = metrics;
        metrics.extend(self.adaptation.clone());
        CheckpointMeta {
            method: Some(self.method),
            goals: self.lineage_goals.clone(),
            steps,
            updates,
            metrics,
            parent: self.parent.clone(),
            held_out_goals: self.house.held_out_of(&scenes),
            scenes,
            // Fitted at every write (views × goal photos frame distances, milliseconds), so the
            // final checkpoint's is fitted at the end of training.
            arrival: crate::env::arrival::calibrate(
                &self.scene,
                &self.frames,
                self.config.run.preprocessing,
                &self.lineage_goals,
            ),
            ..CheckpointMeta::new(self.kind, &self.config, self.scene.name(), self.scene.len())
        }
    }

    /// The keys of the rooms whose branches the networks have.
    pub(super) fn branch_keys(&self) -> Vec<String> {
        if self.house.branches {
            self.house.keys()
        } else {
            Vec::new()
        }
    }
}

/// The job's rooms, checked, with the config's `held_out_goals` (states of a one-room job's
/// room) added to its room's.
fn checked_rooms(rooms: &[Room], config: &JobConfig) -> anyhow::Result<Vec<Room>> {
    config.validate().map_err(anyhow::Error::msg)?;
    if rooms.iter().all(|room| room.goals.is_empty()) {
        bail!("training needs at least one goal");
    }
    let held_out = &config.goals.held_out_goals;
    let mut rooms = rooms.to_vec();
    if let ([room], false) = (rooms.as_mut_slice(), held_out.is_empty()) {
        if let Some(&bad) = held_out.iter().find(|&&g| g >= room.scene.len()) {
            bail!(
                "config key 'held_out_goals' names state {bad}, but the scene has {} states",
                room.scene.len()
            );
        }
        for &state in held_out {
            if !room.held_out_goals.contains(&state) {
                room.held_out_goals.push(state);
            }
        }
    } else if !held_out.is_empty() {
        bail!("config key 'held_out_goals' names states of one scene: with several rooms, give each room its held-out goals");
    }
    Ok(rooms)
}

impl Origin {
    /// The job's kind and start: its own unfinished checkpoint in `out` when there is one of
    /// that kind, else the `init` checkpoint, else fresh weights.
    fn read(method: Method, init: Option<&Path>, out: &Path) -> anyhow::Result<Origin> {
        if !method.learns() {
            bail!("the {} method has no network to train: a planner job writes its checkpoint at once", method.name());
        }
        let init_checkpoint = init.map(Checkpoint::open).transpose()?;
        let kind = match (method, &init_checkpoint) {
            (Method::Planner, _) => unreachable!("refused above"),
            (Method::Baseline, _) => JobKind::Baseline,
            (Method::Hausr, Some(c)) if c.meta.kind != JobKind::Pretrain => JobKind::Finetune,
            (Method::Hausr, _) => JobKind::Train,
        };
        let resume = Checkpoint::open_if_present(out)?
            .filter(|c| c.meta.kind == kind && !c.meta.is_finished());
        let init_trained = init_checkpoint
            .as_ref()
            .filter(|c| c.meta.kind != JobKind::Pretrain);
        let init_known = init_trained.map(|c| known_rooms(&c.meta));
        let init_weights = init_trained.map(Checkpoint::weights_path);
        let start = match (resume, init_checkpoint) {
            (Some(own), _) => Start::Resume(own),
            (None, Some(c)) if c.meta.kind == JobKind::Pretrain => Start::Pretrained(c),
            (None, Some(c)) => Start::Trained(c),
            (None, None) => Start::Fresh,
        };
        Ok(Origin {
            kind,
            start,
            init_known,
            init_weights,
        })
    }
}

/// The goals of the lineage the run continues and the metadata it inherits, once the start's
/// networks are checked against the job's.
fn lineage(
    start: &Start,
    config: &JobConfig,
    scene: &Scene,
    rooms: &[Room],
) -> anyhow::Result<(Vec<usize>, Option<CheckpointMeta>)> {
    Ok(match start {
        Start::Resume(c) | Start::Trained(c) => {
            check_compatible(&c.meta, config)?;
            (c.meta.goals.clone(), Some(c.meta.clone()))
        }
        Start::Pretrained(c) => {
            check_representation_compatible(&c.meta, config, scene, rooms)?;
            (Vec::new(), None)
        }
        Start::Fresh => (Vec::new(), None),
    })
}

/// `lineage` with the job's goals it lacks added at its end.
fn with_goals(mut lineage: Vec<usize>, goals: &[usize]) -> Vec<usize> {
    for &goal in goals {
        if !lineage.contains(&goal) {
            lineage.push(goal);
        }
    }
    lineage
}

impl AgentSplit {
    fn new(
        config: &JobConfig,
        goals: &[usize],
        rehearsal_goals: &[usize],
        new_branches: &[String],
    ) -> AgentSplit {
        // With the layers the known rooms use frozen, rehearsing them would change nothing.
        let frozen = !new_branches.is_empty() && config.rooms.shared_layers_rate == 0.0;
        // The cap keeps an agent per goal of the job's rooms; the rehearsed rooms, whose
        // agents are a share, count as one goal.
        let rehearsing = usize::from(!rehearsal_goals.is_empty());
        let auxiliary = config.auxiliary_agents(goals.len() + rehearsing);
        let job_agents = config.run.agents - auxiliary;
        // At least one agent each for the new rooms and the rehearsed ones, when there are two.
        let share = config.rooms.rehearsal_share;
        let rehearsal = if rehearsal_goals.is_empty() || job_agents < 2 || share == 0.0 || frozen {
            0
        } else {
            ((job_agents as f64 * share).round() as usize).clamp(1, job_agents - 1)
        };
        AgentSplit {
            auxiliary,
            rehearsal,
        }
    }
}

/// The states auxiliary agents may draw as goals: reachable ones, neither held out nor in a
/// rehearsed room.
fn auxiliary_pool(house: &House, auxiliary_agents: usize) -> anyhow::Result<Vec<usize>> {
    let held_out = house.held_out();
    let scene = &house.scene;
    let pool: Vec<usize> = (0..scene.len())
        .filter(|&g| !house.rooms[house.room_of(g)].rehearsed)
        .filter(|g| !held_out.contains(g) && !scene.start_states(*g).is_empty())
        .collect();
    if auxiliary_agents > 0 && pool.is_empty() {
        bail!("every reachable state is held out: no auxiliary goals are left to draw");
    }
    Ok(pool)
}

/// A fine-tune into new rooms first adapts φ and ω to their views, once, before the learners
/// copy the networks; the start it then goes on from, and what adapting measured (also kept
/// when the job resumes).
fn adapt_to_new_rooms(
    start: Start,
    house: &House,
    frames: &SceneFrames,
    config: &JobConfig,
    out: &Path,
    progress: &mut dyn Progress,
) -> anyhow::Result<(Start, BTreeMap<String, f64>)> {
    let adapted = house.new_rooms().next().is_some();
    let start = match start {
        Start::Trained(c) if adapted => Start::Trained(super::adapt::adapt(
            &c, house, frames, config, out, progress,
        )?),
        start => start,
    };
    let adaptation = match &start {
        Start::Trained(c) if adapted => adaptation_metrics(&c.meta),
        Start::Resume(c) => adaptation_metrics(&c.meta),
        _ => BTreeMap::new(),
    };
    Ok((start, adaptation))
}

/// Variable-name prefixes of the branches of the house's rooms that a trained checkpoint
/// knowing `known` lacks.
fn new_branches(house: &House, known: Option<&[SceneRecord]>) -> Vec<String> {
    match known {
        Some(known) if house.branches => house
            .rooms
            .iter()
            .filter(|p| !known.iter().any(|r| r.key == p.room.key))
            .map(|p| format!("{ACTOR_CRITIC}.rooms.{}.", room_branch_name(&p.room.key)))
            .collect(),
        _ => Vec::new(),
    }
}

/// What the adaptation pass measured, as a checkpoint's metrics keep it.
fn adaptation_metrics(meta: &CheckpointMeta) -> BTreeMap<String, f64> {
    meta.metrics
        .iter()
        .filter(|(key, _)| key.starts_with(super::adapt::ADAPTATION_PREFIX))
        .map(|(key, value)| (key.clone(), *value))
        .collect()
}

/// A checkpoint can seed this run only if its networks have the same shapes (its rooms are
/// checked by [`House::new`]).
pub(crate) fn check_compatible(meta: &CheckpointMeta, config: &JobConfig) -> anyhow::Result<()> {
    if meta.net != config.net || meta.resolution != config.run.resolution {
        bail!(
            "checkpoint networks (resolution {}, {:?}) differ from this job's (resolution {}, {:?})",
            meta.resolution,
            meta.net,
            config.run.resolution,
            config.net
        );
    }
    Ok(())
}

/// A pretrain checkpoint seeds this run if its representation and reward networks have this
/// run's shapes (its untrained actor-critic is not used), and it was made on this run's rooms:
/// on all of them, or, pretrained over several rooms, on each (the state representation of
/// many rooms is what a job in a few of them starts from).
fn check_representation_compatible(
    meta: &CheckpointMeta,
    config: &JobConfig,
    scene: &Scene,
    rooms: &[Room],
) -> anyhow::Result<()> {
    let same = meta.resolution == config.run.resolution
        && meta.net.channels == config.net.channels
        && meta.net.feature_dim == config.net.feature_dim
        && meta.net.hidden_dim == config.net.hidden_dim;
    if !same {
        bail!(
            "pretrained networks (resolution {}, {:?}) differ from this job's (resolution {}, {:?})",
            meta.resolution,
            meta.net,
            config.run.resolution,
            config.net
        );
    }
    if meta.scenes.len() > 1 {
        for room in rooms {
            let known = meta.scenes.iter().find(|r| r.key == room.key);
            if known.is_none_or(|r| r.states != room.scene.len()) {
                bail!(
                    "the pretrain checkpoint was made on {} rooms, and room '{}' ({} states) is not one of them",
                    meta.scenes.len(),
                    room.key,
                    room.scene.len()
                );
            }
        }
        return Ok(());
    }
    if meta.scene_states != scene.len() {
        bail!(
            "checkpoint was made on scene '{}' with {} states; this scene has {}",
            meta.scene_name,
            meta.scene_states,
            scene.len()
        );
    }
    Ok(())
}

/// A state drawn uniformly from `pool`.
pub(super) fn draw(rng: &mut ChaCha8Rng, pool: &[usize]) -> usize {
    pool[rng.gen_range(0..pool.len())]
}
