//! Job configuration, grouped by concern, with the paper's values as defaults. In JSON (the
//! API's `config` object, `--set KEY=VALUE`, stored rows and `meta.json`) the groups are
//! flattened: every key is a top-level snake_case key as before, and `net` is the one nested
//! object. Unknown keys are errors, so a typo never silently trains with a default.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

use super::kind::{DeviceChoice, Preset};
use super::net::{NetConfig, DEFAULT_RESOLUTION, MIN_RESOLUTION};

/// Every tunable of every job.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct JobConfig {
    /// The preset these settings started from (`None`: the paper's defaults, as
    /// [`JobConfig::default`] and [`JobConfig::from_json`] give).
    pub preset: Option<Preset>,
    #[serde(flatten)]
    pub run: RunConfig,
    #[serde(flatten)]
    pub update: UpdateConfig,
    #[serde(flatten)]
    pub successor: SuccessorConfig,
    #[serde(flatten)]
    pub goals: GoalsConfig,
    #[serde(flatten)]
    pub aids: AidsConfig,
    #[serde(flatten)]
    pub evaluation: EvaluationConfig,
    #[serde(flatten)]
    pub pretrain: PretrainConfig,
    #[serde(flatten)]
    pub rooms: RoomsConfig,
    #[serde(flatten)]
    pub planner: PlannerConfig,
    /// Network sizes.
    pub net: NetConfig,
}

/// How big a job is, where it runs and how often it reports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunConfig {
    /// Environment-step budget of a training job; transitions collected by a pretrain job.
    pub steps: u64,
    /// Parallel agents (environments), spread round-robin over the goals.
    pub agents: usize,
    /// Side of the square grayscale input.
    pub resolution: u32,
    /// The preprocessing version of the frames it trains on (2, or 3: each frame normalised
    /// in brightness and contrast), recorded in its checkpoints and applied when served.
    pub preprocessing: u32,
    pub seed: u64,
    pub device: DeviceChoice,
    /// Cores the job uses: on a CPU, a training job runs this many learners of one libtorch
    /// thread each (`None` = every core of the process).
    pub threads: Option<usize>,
    /// Episode step limit (5,000 in training, 500 in evaluation when unset).
    pub max_steps: Option<u32>,
    /// Environment steps between periodic checkpoints.
    pub checkpoint_every: u64,
    /// Environment steps between progress reports.
    pub report_every: u64,
}

/// The actor-critic's update: rollouts, returns, optimiser, passes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UpdateConfig {
    /// n-step rollout length.
    pub t_max: usize,
    pub gamma: f64,
    pub learning_rate: f64,
    /// Anneal the learning rate linearly to zero over the budget.
    pub anneal_learning_rate: bool,
    pub rmsprop_decay: f64,
    /// TensorFlow-form ε: inside the square root.
    pub rmsprop_epsilon: f64,
    pub entropy_beta: f64,
    pub value_weight: f64,
    pub grad_clip: f64,
    /// Passes over each rollout (1 = the paper's single-pass actor-critic update).
    pub epochs: usize,
    /// Minibatches per pass when `epochs > 1`.
    pub minibatches: usize,
    /// PPO-style ratio clip used when `epochs > 1` (0 disables it).
    pub clip_ratio: f64,
    /// Normalise advantages within a batch.
    pub normalize_advantages: bool,
}

/// The successor-feature part of Async-USR: ψ's loss and the hybrid advantage's λ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SuccessorConfig {
    pub psi_weight: f64,
    /// The ψ head predicts the discounted *average* (1 − γ)ψ of φ instead of the sum ψ: on
    /// φ's scale, so that L_ψ's gradients do not swamp the policy's in the shared layers.
    pub psi_as_average: bool,
    /// Âψ as (Ψ_t − ψ(s_t))ᵀω with the rollout's n-step ψ targets Ψ_t, built like ÂV, instead
    /// of the paper's one-step [φ(s_{t+1}) + γψ(s_{t+1}) − ψ(s_t)]ᵀω (false).
    pub psi_advantage_n_step: bool,
    /// λ after the warm-up.
    pub lambda: f64,
    /// λ during the warm-up ("a very low value").
    pub lambda_initial: f64,
    /// A3C iterations (one agent's `t_max`-step rollout each) before λ is raised: the paper's
    /// "after 5k iterations with 32 agents". One batched update is `agents` iterations.
    pub lambda_warmup_iterations: u64,
}

/// Which goals the agents chase besides the job's own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GoalsConfig {
    /// Share of the agents that train on auxiliary goals: states of the scene drawn at random,
    /// a new one every episode, instead of the job's goals (0 = the paper: only the job's
    /// goals). A handful of goals teaches a network those goals; many teach it to use the
    /// goal image it is shown (docs/training.md).
    pub auxiliary_goals: f64,
    /// Auxiliary episodes start at most this many steps from their goal (0 = anywhere, as
    /// evaluation does). Near starts make arrivals frequent under the sparse reward; with
    /// `reward_shaping` every step already says whether it came closer.
    pub auxiliary_start_radius: u32,
    /// Step limit of an auxiliary episode.
    pub auxiliary_max_steps: u32,
    /// States never drawn as auxiliary goals, so that they stay unseen and measure
    /// generalisation honestly.
    pub held_out_goals: Vec<usize>,
}

/// Departures from the paper that use what is known in training (the scene's graph and poses)
/// or hold part of the network still; acting never reads them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AidsConfig {
    /// Coefficient c of the potential-based shaping −c × (shortest-path steps to the goal)
    /// added to the rewards the value is trained on (0 = the paper's sparse reward), as in
    /// Habitat's geodesic-distance reward.
    pub reward_shaping: f64,
    /// Weight of the absolute-pose loss on the siamese tower's features of states and goals
    /// (0 = off: the paper has no such loss); see `train::pose`.
    pub pose_weight: f64,
    /// Weight of the relative-pose loss (where the goal lies from the agent) on the fused
    /// features the policy reads (0 = off).
    pub relative_pose_weight: f64,
    /// Weight of the imitation loss, the cross-entropy of the policy on the rollout's states to
    /// the shortest path's actions from the true state (0 = off: the paper learns from rewards
    /// alone); see `train::imitation`.
    pub imitation_weight: f64,
    /// Keep the actor-critic's siamese tower at the pretrained encoder's weights (the paper
    /// trains it): goal images then embed as the autoencoder learned them from every state's
    /// view, not as reinforcement learning reshaped them for the goals it trained on.
    pub freeze_siamese: bool,
    /// Frame augmentation (`train::augment`, off at 0): the frames the actor-critic's update
    /// trains on (states and goal images) shift by up to this many pixels each way.
    pub augment_shift: u32,
    /// ... and have up to this much (frames in [0, 1]) added to or taken from their brightness.
    pub augment_brightness: f64,
    /// ... and have their contrast scaled by a factor within 1 ± this.
    pub augment_contrast: f64,
    /// ... and are turned by up to this many degrees of yaw and of pitch, as a camera held a
    /// little off its heading sees.
    pub augment_rotation: f64,
}

impl AidsConfig {
    /// Whether frame augmentation is on.
    pub fn augments(&self) -> bool {
        self.augment_shift > 0
            || self.augment_brightness > 0.0
            || self.augment_contrast > 0.0
            || self.augment_rotation > 0.0
    }
}

/// Training over several rooms and adapting to a new one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RoomsConfig {
    /// With several rooms, the share of the agents that act through the scene-independent
    /// branch instead of their room's, so that it learns what serves any room (it is the
    /// branch for rooms the checkpoint never saw).
    pub scene_independent_share: f64,
    /// When a fine-tune adds a room, the share of the agents that keep training in the
    /// checkpoint's rooms on their goals, so that the shared layers do not forget them.
    pub rehearsal_share: f64,
    /// Random-walk transitions collected in the new rooms to adapt the state representation
    /// before a fine-tune that adds rooms (0 = no adaptation pass).
    pub adaptation_transitions: u64,
    /// Gradient updates of that adaptation pass.
    pub adaptation_updates: u64,
    /// In a fine-tune that adds rooms, the learning rate of the actor-critic's layers that the
    /// known rooms use (all but the new rooms' branches and the scene-independent one), as a
    /// share of the job's rate: 1 trains them alike, 0 freezes them, so nothing the known rooms
    /// act through changes and no agent needs to rehearse them.
    pub shared_layers_rate: f64,
    /// Weight of the loss that holds the policy, on the rehearsal agents' samples, to the
    /// checkpoint's own (KL from the checkpoint's action probabilities); 0 rehearses on
    /// rewards alone.
    pub rehearsal_distillation: f64,
}

/// How an evaluate job measures a policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvaluationConfig {
    /// Evaluation episodes per goal.
    pub episodes: usize,
    /// Evaluate with the most probable action instead of sampling.
    pub greedy: bool,
}

/// How the `planner` method localises and chooses (`crate::planner`); training reads none of it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PlannerConfig {
    /// How sharply a frame's distance to a state's views tells states apart, in grey levels:
    /// a state `t` levels farther than the nearest is `e` times less likely.
    pub planner_temperature: f64,
    /// The chance that a move the robot was told to make did not happen (it stayed).
    pub planner_slip: f64,
    /// The share of the belief spread evenly over every state after each update, so that a
    /// wrong belief can always recover.
    pub planner_floor: f64,
    /// Below this belief in its most likely state, the planner moves to tell the likely
    /// states apart (least expected entropy) instead of along the shortest path.
    pub planner_confidence: f64,
    /// A frame farther than this (grey levels, normalised) from every state's views matches
    /// no state, as does a frame with no picture in it (a covered lens): it leaves the belief
    /// as it was and the answer says so.
    pub planner_far_distance: f64,
}

/// Algorithm 1's minibatch descent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PretrainConfig {
    /// Pretraining minibatch size.
    pub batch_size: usize,
    /// Pretraining gradient steps (`None`: one pass worth of the collected transitions).
    pub pretrain_updates: Option<u64>,
    pub pretrain_learning_rate: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            planner_temperature: 3.0,
            planner_slip: 0.1,
            planner_floor: 0.01,
            planner_confidence: 0.5,
            planner_far_distance: 30.0,
        }
    }
}

impl PlannerConfig {
    fn validate(&self) -> Result<(), String> {
        let ranges = [
            ("planner_temperature", self.planner_temperature, 0.01, 255.0),
            ("planner_slip", self.planner_slip, 0.0, 0.9),
            ("planner_floor", self.planner_floor, 0.0, 0.5),
            ("planner_confidence", self.planner_confidence, 0.0, 1.0),
            (
                "planner_far_distance",
                self.planner_far_distance,
                0.0,
                255.0,
            ),
        ];
        for (key, value, low, high) in ranges {
            if !(low..=high).contains(&value) {
                return Err(format!(
                    "config key '{key}' must be in [{low}, {high}], got {value}"
                ));
            }
        }
        Ok(())
    }
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            steps: 2_000_000,
            agents: 32,
            resolution: DEFAULT_RESOLUTION,
            preprocessing: super::preprocessing::PREPROCESSING_VERSION,
            seed: 0,
            device: DeviceChoice::Auto,
            threads: None,
            max_steps: None,
            checkpoint_every: 100_000,
            report_every: 2_000,
        }
    }
}

impl Default for UpdateConfig {
    fn default() -> Self {
        UpdateConfig {
            t_max: 20,
            gamma: 0.99,
            learning_rate: 7e-4,
            anneal_learning_rate: true,
            rmsprop_decay: 0.99,
            // The paper's 0.1 (even in TF's form) stalls learning here; see docs/training.md.
            rmsprop_epsilon: 1e-5,
            entropy_beta: 0.01,
            value_weight: 0.5,
            grad_clip: 40.0,
            // Sample reuse with a clipped ratio and normalised advantages: the departures that
            // made the goal-conditioned agent learn at CPU scale (docs/training.md).
            epochs: 4,
            minibatches: 4,
            clip_ratio: 0.2,
            normalize_advantages: true,
        }
    }
}

impl Default for SuccessorConfig {
    fn default() -> Self {
        SuccessorConfig {
            psi_weight: 0.1,
            psi_as_average: true,
            psi_advantage_n_step: false,
            lambda: 0.001,
            lambda_initial: 0.0,
            lambda_warmup_iterations: 5_000,
        }
    }
}

impl Default for RoomsConfig {
    fn default() -> Self {
        RoomsConfig {
            scene_independent_share: 0.25,
            rehearsal_share: 0.25,
            adaptation_transitions: 4_000,
            adaptation_updates: 400,
            shared_layers_rate: 1.0,
            rehearsal_distillation: 1.0,
        }
    }
}

impl Default for GoalsConfig {
    fn default() -> Self {
        GoalsConfig {
            auxiliary_goals: 0.5,
            auxiliary_start_radius: 0,
            auxiliary_max_steps: 100,
            held_out_goals: Vec::new(),
        }
    }
}

impl Default for AidsConfig {
    fn default() -> Self {
        AidsConfig {
            // The departure that made unseen goals learnable in CPU-minutes (docs/training.md).
            reward_shaping: 0.1,
            // The departure that made unseen goals reachable (docs/training.md).
            pose_weight: 3.0,
            relative_pose_weight: 3.0,
            // Off until measured to help (docs/training.md, "Imitation aid").
            imitation_weight: 0.0,
            freeze_siamese: false,
            augment_shift: 0,
            augment_brightness: 0.0,
            augment_contrast: 0.0,
            augment_rotation: 0.0,
        }
    }
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        EvaluationConfig {
            episodes: 100,
            greedy: false,
        }
    }
}

impl Default for PretrainConfig {
    fn default() -> Self {
        PretrainConfig {
            batch_size: 64,
            pretrain_updates: None,
            pretrain_learning_rate: 1e-3,
        }
    }
}

/// One group of keys read out of the merged flat object; the path names the offending key in
/// type errors ("config key 'steps': invalid type: string ...").
fn group<T: DeserializeOwned>(merged: &Map<String, Value>) -> Result<T, String> {
    serde_path_to_error::deserialize(Value::Object(merged.clone()))
        .map_err(|e| format!("config key '{}': {}", e.path(), e.inner()))
}

impl JobConfig {
    /// Parses a JSON object of overrides onto the paper's defaults; unknown keys and wrong
    /// types are errors that name the key. A job's settings come from [`JobConfig::for_job`]
    /// (in `preset.rs`).
    pub fn from_json(value: &Value) -> Result<JobConfig, String> {
        if value.get("preset").is_some() {
            return Err("config key 'preset' needs the job's kind: use JobConfig::for_job".into());
        }
        JobConfig::default().overridden(value)
    }

    /// `value`'s keys (but `preset`) over these settings.
    pub(super) fn overridden(&self, value: &Value) -> Result<JobConfig, String> {
        let Value::Object(mut merged) = serde_json::to_value(self).expect("config serialises")
        else {
            unreachable!("a config serialises to an object")
        };
        let Some(overrides) = value.as_object() else {
            return Err("config must be a JSON object".into());
        };
        for (key, value) in overrides {
            if key == "preset" {
                continue;
            }
            if !merged.contains_key(key) {
                return Err(format!("unknown config key '{key}'"));
            }
            if key == "net" {
                let net = merged.get_mut("net").and_then(|n| n.as_object_mut());
                match (net, value.as_object()) {
                    (Some(net), Some(fields)) => {
                        for (field, v) in fields {
                            if !net.contains_key(field) {
                                return Err(format!("unknown config key 'net.{field}'"));
                            }
                            net.insert(field.clone(), v.clone());
                        }
                    }
                    _ => return Err("config key 'net' must be an object".into()),
                }
            } else {
                merged.insert(key.clone(), value.clone());
            }
        }
        let config = JobConfig {
            preset: self.preset,
            run: group(&merged)?,
            update: group(&merged)?,
            successor: group(&merged)?,
            goals: group(&merged)?,
            aids: group(&merged)?,
            evaluation: group(&merged)?,
            pretrain: group(&merged)?,
            rooms: group(&merged)?,
            planner: group(&merged)?,
            net: serde_path_to_error::deserialize(merged["net"].clone())
                .map_err(|e| format!("config key 'net.{}': {}", e.path(), e.inner()))?,
        };
        config.validate()?;
        Ok(config)
    }

    /// Checks ranges that serde's types cannot.
    pub fn validate(&self) -> Result<(), String> {
        self.planner.validate()?;
        let (run, update) = (&self.run, &self.update);
        let positive = [
            ("agents", run.agents as f64),
            ("resolution", f64::from(run.resolution)),
            ("t_max", update.t_max as f64),
            ("learning_rate", update.learning_rate),
            ("episodes", self.evaluation.episodes as f64),
            ("epochs", update.epochs as f64),
            ("minibatches", update.minibatches as f64),
            ("batch_size", self.pretrain.batch_size as f64),
            ("report_every", run.report_every as f64),
        ];
        for (key, value) in positive {
            if value.is_nan() || value <= 0.0 {
                return Err(format!("config key '{key}' must be positive, got {value}"));
            }
        }
        if !(0.0..=1.0).contains(&update.gamma) {
            return Err(format!(
                "config key 'gamma' must be in [0, 1], got {}",
                update.gamma
            ));
        }
        if !super::preprocessing::SERVED_PREPROCESSING.contains(&run.preprocessing) {
            return Err(format!(
                "config key 'preprocessing' must be one of {:?}, got {}",
                super::preprocessing::SERVED_PREPROCESSING,
                run.preprocessing
            ));
        }
        self.validate_encoder()?;
        if run.resolution < MIN_RESOLUTION || run.resolution > 256 {
            return Err(format!(
                "config key 'resolution' must be between {MIN_RESOLUTION} and 256, got {}",
                run.resolution
            ));
        }
        if run.threads == Some(0) || run.threads.is_some_and(|t| t > 1024) {
            return Err(format!(
                "config key 'threads' must be between 1 and 1024, got {}",
                run.threads.unwrap_or_default()
            ));
        }
        if !(0.0..1.0).contains(&self.goals.auxiliary_goals) {
            return Err(format!(
                "config key 'auxiliary_goals' must be in [0, 1), got {}",
                self.goals.auxiliary_goals
            ));
        }
        self.validate_rooms()?;
        if !(0.0..=10.0).contains(&self.aids.reward_shaping) {
            return Err(format!(
                "config key 'reward_shaping' must be in [0, 10], got {}",
                self.aids.reward_shaping
            ));
        }
        for (key, value) in [
            ("pose_weight", self.aids.pose_weight),
            ("relative_pose_weight", self.aids.relative_pose_weight),
            ("imitation_weight", self.aids.imitation_weight),
        ] {
            if !(0.0..=100.0).contains(&value) {
                return Err(format!(
                    "config key '{key}' must be in [0, 100], got {value}"
                ));
            }
        }
        self.validate_augmentation()?;
        if self.goals.held_out_goals.len() > 100_000 {
            return Err("config key 'held_out_goals' lists more than 100000 states".into());
        }
        if self.goals.auxiliary_max_steps == 0 {
            return Err("config key 'auxiliary_max_steps' must be positive".into());
        }
        if run.max_steps == Some(0) {
            return Err("config key 'max_steps' must be positive".into());
        }
        if run.agents > 1024 {
            return Err(format!(
                "config key 'agents' must be at most 1024, got {}",
                run.agents
            ));
        }
        self.net.validate()?;
        Ok(())
    }

    /// Shares of agents and rates of the many-room training, each within its range.
    fn validate_rooms(&self) -> Result<(), String> {
        for (key, value) in [
            (
                "scene_independent_share",
                self.rooms.scene_independent_share,
            ),
            ("rehearsal_share", self.rooms.rehearsal_share),
        ] {
            if !(0.0..1.0).contains(&value) {
                return Err(format!("config key '{key}' must be in [0, 1), got {value}"));
            }
        }
        if !(0.0..=1.0).contains(&self.rooms.shared_layers_rate) {
            return Err(format!(
                "config key 'shared_layers_rate' must be in [0, 1], got {}",
                self.rooms.shared_layers_rate
            ));
        }
        if !(0.0..=100.0).contains(&self.rooms.rehearsal_distillation) {
            return Err(format!(
                "config key 'rehearsal_distillation' must be in [0, 100], got {}",
                self.rooms.rehearsal_distillation
            ));
        }
        Ok(())
    }

    /// A shift under a quarter of the frame (more would move most of the view out of it), and
    /// jitters that keep frames in a visible range.
    /// `net.encoder` and what it needs: the pretrained encoder takes colour frames
    /// (preprocessing 4) of its own size, and its features are cached per view, so frames are
    /// not augmented; the tower takes grey frames.
    fn validate_encoder(&self) -> Result<(), String> {
        use super::net::ENCODER_RESOLUTION;
        use super::preprocessing::COLOUR_PREPROCESSING;
        let encoder = self.net.encoder;
        let colour = self.run.preprocessing == COLOUR_PREPROCESSING;
        if encoder.is_pretrained() && !colour {
            return Err(format!(
                "config key 'net.encoder' is '{}', which takes colour frames: set config key 'preprocessing' to {COLOUR_PREPROCESSING}, got {}",
                encoder.name(),
                self.run.preprocessing
            ));
        }
        if !encoder.is_pretrained() && colour {
            return Err(format!(
                "config key 'preprocessing' {COLOUR_PREPROCESSING} (colour) is for a pretrained encoder: set config key 'net.encoder' to 'efficientnet-lite0', got '{}'",
                encoder.name()
            ));
        }
        if encoder.is_pretrained() && self.run.resolution != ENCODER_RESOLUTION {
            return Err(format!(
                "config key 'resolution' must be {ENCODER_RESOLUTION} with config key 'net.encoder' '{}' (its input size), got {}",
                encoder.name(),
                self.run.resolution
            ));
        }
        if self.net.fusion == super::net::Fusion::Early && self.aids.freeze_siamese {
            return Err("config key 'freeze_siamese' keeps the siamese tower at the pretrain checkpoint's state encoder, which takes a state's four frames; with config key 'net.fusion' 'early' the tower takes five (the goal's beside them): turn one of them off".into());
        }
        if encoder.is_pretrained() && self.aids.augments() {
            return Err(format!(
                "config key 'net.encoder' '{}' trains on each view's features computed once, so frame augmentation (config keys 'augment_*') is not available with it; set them to 0",
                encoder.name()
            ));
        }
        Ok(())
    }

    fn validate_augmentation(&self) -> Result<(), String> {
        let aids = &self.aids;
        let max_shift = self.run.resolution / 4;
        if aids.augment_shift > max_shift {
            return Err(format!(
                "config key 'augment_shift' must be at most a quarter of the resolution ({max_shift} px at {}), got {}",
                self.run.resolution, aids.augment_shift
            ));
        }
        if !(0.0..=10.0).contains(&aids.augment_rotation) {
            return Err(format!(
                "config key 'augment_rotation' must be in [0, 10] degrees, got {}",
                aids.augment_rotation
            ));
        }
        for (key, value) in [
            ("augment_brightness", aids.augment_brightness),
            ("augment_contrast", aids.augment_contrast),
        ] {
            if !(0.0..=0.5).contains(&value) {
                return Err(format!(
                    "config key '{key}' must be in [0, 0.5], got {value}"
                ));
            }
        }
        Ok(())
    }

    /// How many of the `agents` train on auxiliary goals: the configured share, leaving at
    /// least one agent for each of the job's `goals`.
    pub fn auxiliary_agents(&self, goals: usize) -> usize {
        let agents = self.run.agents;
        let wanted = (agents as f64 * self.goals.auxiliary_goals).round() as usize;
        wanted.min(agents.saturating_sub(goals))
    }

    /// Cores the job uses: `threads`, or every core of the process.
    pub fn cores(&self) -> usize {
        self.run.threads.unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        })
    }

    /// ψ = `psi_scale()` × the ψ head's output.
    pub fn psi_scale(&self) -> f64 {
        if self.successor.psi_as_average && self.update.gamma < 1.0 {
            1.0 / (1.0 - self.update.gamma)
        } else {
            1.0
        }
    }

    /// λ in effect after `updates` batched updates.
    pub fn lambda_at(&self, updates: u64) -> f64 {
        let successor = &self.successor;
        if updates * self.run.agents as u64 <= successor.lambda_warmup_iterations {
            successor.lambda_initial
        } else {
            successor.lambda
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_apply_and_unknown_keys_are_named() {
        let config = JobConfig::from_json(&serde_json::json!({"steps": 10, "agents": 2})).unwrap();
        assert_eq!((config.run.steps, config.run.agents), (10, 2));
        let err = JobConfig::from_json(&serde_json::json!({"stepz": 10})).unwrap_err();
        assert!(err.contains("stepz"), "{err}");
        let err = JobConfig::from_json(&serde_json::json!({"net": {"widht": 3}})).unwrap_err();
        assert!(err.contains("net.widht"), "{err}");
        let err = JobConfig::from_json(&serde_json::json!({"agents": 0})).unwrap_err();
        assert!(err.contains("agents"), "{err}");
        let err = JobConfig::from_json(&serde_json::json!({"steps": "many"})).unwrap_err();
        assert!(err.contains("'steps'"), "{err}");
        let err =
            JobConfig::from_json(&serde_json::json!({"net": {"feature_dim": "x"}})).unwrap_err();
        assert!(err.contains("'net.feature_dim'"), "{err}");
    }

    #[test]
    fn json_keys_stay_flat_and_round_trip() {
        let config = JobConfig::default();
        let value = serde_json::to_value(&config).unwrap();
        let object = value.as_object().unwrap();
        for key in [
            "steps",
            "t_max",
            "psi_weight",
            "auxiliary_goals",
            "pose_weight",
            "episodes",
        ] {
            assert!(object.contains_key(key), "{key} is a top-level key");
        }
        assert!(object["net"].is_object());
        assert_eq!(serde_json::from_value::<JobConfig>(value).unwrap(), config);
        let overridden = JobConfig::from_json(&serde_json::json!({
            "seed": 7, "lambda": 0.01, "greedy": true, "batch_size": 8, "net": {"hidden_dim": 16}
        }))
        .unwrap();
        assert_eq!(overridden.run.seed, 7);
        assert_eq!(overridden.successor.lambda, 0.01);
        assert!(overridden.evaluation.greedy);
        assert_eq!(overridden.pretrain.batch_size, 8);
        assert_eq!(overridden.net.hidden_dim, 16);
    }

    #[test]
    fn augmentation_is_off_by_default_and_its_ranges_are_checked() {
        assert!(!JobConfig::default().aids.augments());
        let on = JobConfig::from_json(&serde_json::json!({
            "resolution": 48, "augment_shift": 4, "augment_brightness": 0.1, "augment_contrast": 0.2
        }))
        .unwrap();
        assert!(on.aids.augments());
        assert_eq!(on.aids.augment_shift, 4);
        let err = JobConfig::from_json(&serde_json::json!({"augment_rotation": 12})).unwrap_err();
        assert!(
            err.contains("'augment_rotation'") && err.contains("[0, 10]"),
            "{err}"
        );
        let turned = JobConfig::from_json(&serde_json::json!({"augment_rotation": 3})).unwrap();
        assert!(turned.aids.augments());
        let err = JobConfig::from_json(&serde_json::json!({"preprocessing": 5})).unwrap_err();
        assert!(
            err.contains("'preprocessing'") && err.contains("[2, 3, 4]"),
            "{err}"
        );
        let err = JobConfig::from_json(&serde_json::json!({"resolution": 48, "augment_shift": 13}))
            .unwrap_err();
        assert!(
            err.contains("'augment_shift'") && err.contains("12 px"),
            "{err}"
        );
        for key in ["augment_brightness", "augment_contrast"] {
            for bad in [-0.1, 0.6] {
                let err = JobConfig::from_json(&serde_json::json!({ key: bad })).unwrap_err();
                assert!(err.contains(key) && err.contains("[0, 0.5]"), "{err}");
            }
        }
        let err = JobConfig::from_json(&serde_json::json!({"augment_shift": -1})).unwrap_err();
        assert!(err.contains("'augment_shift'"), "{err}");
    }

    #[test]
    fn imitation_is_off_by_default_and_a_bad_weight_is_refused() {
        assert_eq!(JobConfig::default().aids.imitation_weight, 0.0);
        let on = JobConfig::from_json(&serde_json::json!({"imitation_weight": 0.5})).unwrap();
        assert_eq!(on.aids.imitation_weight, 0.5);
        for bad in [-0.1, 101.0] {
            let err =
                JobConfig::from_json(&serde_json::json!({ "imitation_weight": bad })).unwrap_err();
            assert!(
                err.contains("'imitation_weight'") && err.contains("[0, 100]"),
                "{err}"
            );
        }
        let err =
            JobConfig::from_json(&serde_json::json!({"imitation_weight": "high"})).unwrap_err();
        assert!(err.contains("'imitation_weight'"), "{err}");
        // JSON has no NaN or infinity; a config built in code is checked for them too.
        for bad in [f64::NAN, f64::INFINITY] {
            let mut config = JobConfig::default();
            config.aids.imitation_weight = bad;
            let err = config.validate().unwrap_err();
            assert!(err.contains("'imitation_weight'"), "{err}");
        }
    }

    #[test]
    fn the_encoder_key_is_checked_with_what_it_needs() {
        let on = serde_json::json!({"net": {"encoder": "efficientnet-lite0"}, "preprocessing": 4, "resolution": 96});
        let config = JobConfig::from_json(&on).unwrap();
        assert!(config.net.encoder.is_pretrained());
        let err =
            JobConfig::from_json(&serde_json::json!({"net": {"encoder": "efficientnet-lite0"}}))
                .unwrap_err();
        assert!(
            err.contains("'net.encoder'") && err.contains("'preprocessing'"),
            "{err}"
        );
        let err = JobConfig::from_json(&serde_json::json!({"preprocessing": 4})).unwrap_err();
        assert!(err.contains("'net.encoder'"), "{err}");
        let mut wrong_size = on.clone();
        wrong_size["resolution"] = serde_json::json!(64);
        let err = JobConfig::from_json(&wrong_size).unwrap_err();
        assert!(err.contains("'resolution'") && err.contains("96"), "{err}");
        let mut augmented = on.clone();
        augmented["augment_shift"] = serde_json::json!(2);
        let err = JobConfig::from_json(&augmented).unwrap_err();
        assert!(err.contains("augment"), "{err}");
        let err =
            JobConfig::from_json(&serde_json::json!({"net": {"encoder": "resnet"}})).unwrap_err();
        assert!(
            err.contains("encoder") && err.contains("efficientnet-lite0"),
            "{err}"
        );
    }

    #[test]
    fn lambda_follows_the_warm_up_schedule() {
        let config = JobConfig {
            run: RunConfig {
                agents: 16,
                ..RunConfig::default()
            },
            successor: SuccessorConfig {
                lambda_initial: 0.0,
                lambda: 0.001,
                lambda_warmup_iterations: 64,
                ..SuccessorConfig::default()
            },
            ..JobConfig::default()
        };
        assert_eq!(config.lambda_at(4), 0.0);
        assert_eq!(config.lambda_at(5), 0.001);
    }
}
