//! What the command line sets for every job a learning benchmark runs: the job configs by kind
//! (`--preset`, `--set`, `--config` and the other flags of `hausr train`), the evaluation
//! episodes per goal (`--episodes`) and the goals (`--goals`).

use crate::domain::{JobConfig, JobKind};

pub struct JobFlags<'a> {
    /// The config of a job of each kind, made when a bench asks for it (so that a bad flag
    /// stops the bench where it needs the config, not before).
    pub config: &'a dyn Fn(JobKind) -> anyhow::Result<JobConfig>,
    pub episodes: Option<usize>,
    /// Goal states (empty: the bench chooses them).
    pub goals: &'a [usize],
}

impl JobFlags<'_> {
    pub fn config(&self, kind: JobKind) -> anyhow::Result<JobConfig> {
        (self.config)(kind)
    }

    /// Random-walk transitions the pretraining collects: `given`, else the pretrain preset's.
    pub fn pretrain_steps(&self, given: Option<u64>) -> anyhow::Result<u64> {
        Ok(match given {
            Some(steps) => steps,
            None => self.config(JobKind::Pretrain)?.run.steps,
        })
    }

    /// The evaluation's config: `config`'s, with `--episodes` per goal (else 100), sampled.
    pub fn evaluation(&self, config: &JobConfig) -> JobConfig {
        let mut eval_config = config.clone();
        eval_config.evaluation.episodes = self.episodes.unwrap_or(100);
        eval_config.evaluation.greedy = false;
        eval_config
    }
}
