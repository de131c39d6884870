//! Job configuration: one flat set of keys shared by the CLI flags and the service's `config`
//! object, with the paper's values as defaults. Unknown keys are errors, so a typo never
//! silently trains with a default.

use serde::{Deserialize, Serialize};

use crate::device::DeviceChoice;
use crate::nets::NetConfig;

/// What a job does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobKind {
    Pretrain,
    Train,
    Baseline,
    Finetune,
    Evaluate,
}

impl JobKind {
    pub const ALL: [JobKind; 5] = [
        JobKind::Pretrain,
        JobKind::Train,
        JobKind::Baseline,
        JobKind::Finetune,
        JobKind::Evaluate,
    ];

    pub fn name(self) -> &'static str {
        match self {
            JobKind::Pretrain => "pretrain",
            JobKind::Train => "train",
            JobKind::Baseline => "baseline",
            JobKind::Finetune => "finetune",
            JobKind::Evaluate => "evaluate",
        }
    }

    pub fn parse(name: &str) -> Option<JobKind> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the job needs a checkpoint to start from.
    pub fn needs_checkpoint(self) -> bool {
        matches!(self, JobKind::Finetune | JobKind::Evaluate)
    }

    /// Whether the job writes a checkpoint.
    pub fn writes_checkpoint(self) -> bool {
        !matches!(self, JobKind::Evaluate)
    }
}

/// The actor-critic's advantage.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// λ·Âψ + ÂV with the ψ TD loss: the paper's method.
    Hausr,
    /// λ = 0 and no ψ head in the loss: the siamese A3C of Zhu et al.
    Baseline,
}

/// Every tunable of every job. Keys are snake_case and equal the CLI's long flags with `-`
/// for `_`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JobConfig {
    /// Environment-step budget of a training job; transitions collected by a pretrain job.
    pub steps: u64,
    /// Parallel agents (environments), spread round-robin over the goals.
    pub agents: usize,
    /// Side of the square grayscale input.
    pub resolution: u32,
    pub seed: u64,
    pub device: DeviceChoice,
    /// libtorch intra-op threads for this job; `None` = all cores.
    pub threads: Option<usize>,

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
    pub grad_clip: f64,
    /// Passes over each rollout (1 = the paper's single-pass actor-critic update).
    pub epochs: usize,
    /// Minibatches per pass when `epochs > 1`.
    pub minibatches: usize,
    /// PPO-style ratio clip used when `epochs > 1` (0 disables it).
    pub clip_ratio: f64,
    /// Normalise advantages within a batch.
    pub normalize_advantages: bool,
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
    /// Coefficient c of the potential-based shaping −c × (shortest-path steps to the goal)
    /// added to the rewards the value is trained on (0 = the paper's sparse reward). The scene's
    /// graph is known in training, as in Habitat's geodesic-distance reward; acting never uses
    /// it.
    pub reward_shaping: f64,
    /// States never drawn as auxiliary goals, so that they stay unseen and measure
    /// generalisation honestly.
    pub held_out_goals: Vec<usize>,
    /// Keep the actor-critic's siamese tower at the pretrained encoder's weights (the paper
    /// trains it): goal images then embed as the autoencoder learned them from every state's
    /// view, not as reinforcement learning reshaped them for the goals it trained on.
    pub freeze_siamese: bool,
    /// Weight of the absolute-pose loss on the siamese tower's features of states and goals
    /// (0 = off: the paper has no such loss). The scene's poses are known in training; see
    /// `train::pose`.
    pub pose_weight: f64,
    /// Weight of the relative-pose loss (where the goal lies from the agent) on the fused
    /// features the policy reads (0 = off).
    pub relative_pose_weight: f64,

    /// Episode step limit (5,000 in training, 500 in evaluation when unset).
    pub max_steps: Option<u32>,
    /// Evaluation episodes per goal.
    pub episodes: usize,
    /// Evaluate with the most probable action instead of sampling.
    pub greedy: bool,
    /// Environment steps between periodic checkpoints.
    pub checkpoint_every: u64,
    /// Environment steps between progress reports.
    pub report_every: u64,

    /// Pretraining minibatch size.
    pub batch_size: usize,
    /// Pretraining gradient steps (`None`: one pass worth of the collected transitions).
    pub pretrain_updates: Option<u64>,
    pub pretrain_learning_rate: f64,

    /// Network sizes.
    pub net: NetConfig,
}

impl Default for JobConfig {
    fn default() -> Self {
        JobConfig {
            steps: 2_000_000,
            agents: 32,
            resolution: crate::env::DEFAULT_RESOLUTION,
            seed: 0,
            device: DeviceChoice::Auto,
            threads: None,
            t_max: 20,
            gamma: 0.99,
            learning_rate: 7e-4,
            anneal_learning_rate: true,
            rmsprop_decay: 0.99,
            // The paper's 0.1 (even in TF's form) stalls learning here; see docs/training.md.
            rmsprop_epsilon: 1e-5,
            entropy_beta: 0.01,
            value_weight: 0.5,
            psi_weight: 0.1,
            psi_as_average: true,
            psi_advantage_n_step: false,
            lambda: 0.001,
            lambda_initial: 0.0,
            lambda_warmup_iterations: 5_000,
            grad_clip: 40.0,
            // Sample reuse with a clipped ratio and normalised advantages: the departures that
            // made the goal-conditioned agent learn at CPU scale (docs/training.md).
            epochs: 4,
            minibatches: 4,
            clip_ratio: 0.2,
            normalize_advantages: true,
            auxiliary_goals: 0.5,
            auxiliary_start_radius: 0,
            auxiliary_max_steps: 100,
            // The departure that made unseen goals learnable in CPU-minutes (docs/training.md).
            reward_shaping: 0.1,
            held_out_goals: Vec::new(),
            freeze_siamese: false,
            // The departure that made unseen goals reachable (docs/training.md).
            pose_weight: 3.0,
            relative_pose_weight: 3.0,
            max_steps: None,
            episodes: 100,
            greedy: false,
            checkpoint_every: 100_000,
            report_every: 2_000,
            batch_size: 64,
            pretrain_updates: None,
            pretrain_learning_rate: 1e-3,
            net: NetConfig::default(),
        }
    }
}

impl JobConfig {
    /// Parses a JSON object of overrides onto the defaults; unknown keys and wrong types are
    /// errors that name the key.
    pub fn from_json(value: &serde_json::Value) -> Result<JobConfig, String> {
        let mut merged = serde_json::to_value(JobConfig::default()).expect("config serialises");
        let Some(overrides) = value.as_object() else {
            return Err("config must be a JSON object".into());
        };
        let target = merged.as_object_mut().expect("config is an object");
        for (key, value) in overrides {
            if !target.contains_key(key) {
                return Err(format!("unknown config key '{key}'"));
            }
            if key == "net" {
                let net = target.get_mut("net").and_then(|n| n.as_object_mut());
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
                target.insert(key.clone(), value.clone());
            }
        }
        // The path names the offending key in type errors ("steps: invalid type: string ...").
        let config: JobConfig = serde_path_to_error::deserialize(merged)
            .map_err(|e| format!("config key '{}': {}", e.path(), e.inner()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks ranges that serde's types cannot.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("agents", self.agents as f64),
            ("resolution", f64::from(self.resolution)),
            ("t_max", self.t_max as f64),
            ("learning_rate", self.learning_rate),
            ("episodes", self.episodes as f64),
            ("epochs", self.epochs as f64),
            ("minibatches", self.minibatches as f64),
            ("batch_size", self.batch_size as f64),
            ("report_every", self.report_every as f64),
        ];
        for (key, value) in positive {
            if value.is_nan() || value <= 0.0 {
                return Err(format!("config key '{key}' must be positive, got {value}"));
            }
        }
        if !(0.0..=1.0).contains(&self.gamma) {
            return Err(format!(
                "config key 'gamma' must be in [0, 1], got {}",
                self.gamma
            ));
        }
        if self.resolution < crate::nets::MIN_RESOLUTION || self.resolution > 256 {
            return Err(format!(
                "config key 'resolution' must be between 36 and 256, got {}",
                self.resolution
            ));
        }
        if !(0.0..1.0).contains(&self.auxiliary_goals) {
            return Err(format!(
                "config key 'auxiliary_goals' must be in [0, 1), got {}",
                self.auxiliary_goals
            ));
        }
        if !(0.0..=10.0).contains(&self.reward_shaping) {
            return Err(format!(
                "config key 'reward_shaping' must be in [0, 10], got {}",
                self.reward_shaping
            ));
        }
        for (key, value) in [
            ("pose_weight", self.pose_weight),
            ("relative_pose_weight", self.relative_pose_weight),
        ] {
            if !(0.0..=100.0).contains(&value) {
                return Err(format!(
                    "config key '{key}' must be in [0, 100], got {value}"
                ));
            }
        }
        if self.held_out_goals.len() > 100_000 {
            return Err("config key 'held_out_goals' lists more than 100000 states".into());
        }
        if self.auxiliary_max_steps == 0 {
            return Err("config key 'auxiliary_max_steps' must be positive".into());
        }
        if self.max_steps == Some(0) {
            return Err("config key 'max_steps' must be positive".into());
        }
        if self.agents > 1024 {
            return Err(format!(
                "config key 'agents' must be at most 1024, got {}",
                self.agents
            ));
        }
        self.net.validate()?;
        Ok(())
    }

    /// How many of the `agents` train on auxiliary goals: the configured share, leaving at
    /// least one agent for each of the job's `goals`.
    pub fn auxiliary_agents(&self, goals: usize) -> usize {
        let wanted = (self.agents as f64 * self.auxiliary_goals).round() as usize;
        wanted.min(self.agents.saturating_sub(goals))
    }

    /// ψ = `psi_scale()` × the ψ head's output.
    pub fn psi_scale(&self) -> f64 {
        if self.psi_as_average && self.gamma < 1.0 {
            1.0 / (1.0 - self.gamma)
        } else {
            1.0
        }
    }

    /// λ in effect after `updates` batched updates.
    pub fn lambda_at(&self, updates: u64) -> f64 {
        if updates * self.agents as u64 <= self.lambda_warmup_iterations {
            self.lambda_initial
        } else {
            self.lambda
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_apply_and_unknown_keys_are_named() {
        let config = JobConfig::from_json(&serde_json::json!({"steps": 10, "agents": 2})).unwrap();
        assert_eq!((config.steps, config.agents), (10, 2));
        let err = JobConfig::from_json(&serde_json::json!({"stepz": 10})).unwrap_err();
        assert!(err.contains("stepz"), "{err}");
        let err = JobConfig::from_json(&serde_json::json!({"net": {"widht": 3}})).unwrap_err();
        assert!(err.contains("net.widht"), "{err}");
        let err = JobConfig::from_json(&serde_json::json!({"agents": 0})).unwrap_err();
        assert!(err.contains("agents"), "{err}");
        let err = JobConfig::from_json(&serde_json::json!({"steps": "many"})).unwrap_err();
        assert!(err.contains("'steps'"), "{err}");
    }

    #[test]
    fn lambda_follows_the_warm_up_schedule() {
        let config = JobConfig {
            lambda_initial: 0.0,
            lambda: 0.001,
            lambda_warmup_iterations: 64,
            agents: 16,
            ..JobConfig::default()
        };
        assert_eq!(config.lambda_at(4), 0.0);
        assert_eq!(config.lambda_at(5), 0.001);
    }
}
