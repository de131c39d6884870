//! Presets: named starting points for a job's settings, each backed by measured runs
//! (docs/training.md, "Presets"). A job's configuration is its preset's values for its kind plus
//! the keys the job overrides; with no preset named, a job gets the one that fits its device.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::config::JobConfig;
use super::kind::{DeviceChoice, JobKind};
use super::net::NetConfig;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The configuration measured to learn in about 20 minutes on one CPU core.
    Cpu,
    /// The paper's network sizes and 110 px input, for a GPU.
    Paper,
    /// A demo that finishes in a couple of minutes on a small room.
    Quick,
}

impl Preset {
    pub const ALL: [Preset; 3] = [Preset::Cpu, Preset::Paper, Preset::Quick];

    pub fn name(self) -> &'static str {
        match self {
            Preset::Cpu => "cpu",
            Preset::Paper => "paper",
            Preset::Quick => "quick",
        }
    }

    pub fn parse(name: &str) -> Option<Preset> {
        Self::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The known names, for error messages.
    pub fn names() -> String {
        Self::ALL.map(Preset::name).join(", ")
    }

    /// The preset a config object names with its `preset` key, if any.
    pub fn named_in(config: &serde_json::Value) -> Result<Option<Preset>, String> {
        match config.get("preset") {
            None | Some(serde_json::Value::Null) => Ok(None),
            Some(serde_json::Value::String(name)) => name.parse().map(Some),
            Some(other) => Err(format!(
                "config key 'preset' must be a preset name ({}), got {other}",
                Preset::names()
            )),
        }
    }

    /// One line saying what it is for.
    pub fn summary(self) -> &'static str {
        match self {
            Preset::Cpu => "48 px, small networks, one core per job: learns a ~190-state room in about 20 CPU-minutes",
            Preset::Paper => "the paper's network sizes at 110 px and 2 M frames: for a GPU (hours on a CPU)",
            Preset::Quick => "36 px, tiny networks, 150 k frames: a demo of a few minutes that beats a random walk",
        }
    }

    /// The preset a job gets when it names none: `paper` where its networks run on a GPU,
    /// `cpu` elsewhere.
    pub fn for_device(device: DeviceChoice, cuda_available: bool) -> Preset {
        match device {
            DeviceChoice::Cuda => Preset::Paper,
            DeviceChoice::Auto if cuda_available => Preset::Paper,
            DeviceChoice::Cpu | DeviceChoice::Auto => Preset::Cpu,
        }
    }

    /// The preset's settings for a job of `kind` (`steps` means transitions for a pretrain job,
    /// frames otherwise, so the budget depends on the kind).
    pub fn config(self, kind: JobKind) -> JobConfig {
        let mut config = JobConfig {
            preset: Some(self),
            ..JobConfig::default()
        };
        let pretrain = kind == JobKind::Pretrain;
        match self {
            Preset::Paper => {
                if pretrain {
                    config.run.steps = 100_000;
                }
            }
            Preset::Cpu => {
                config.run.resolution = 48;
                config.run.threads = Some(1);
                config.net = NetConfig {
                    channels: [16, 32, 32],
                    feature_dim: 128,
                    fusion_dim: 256,
                    hidden_dim: 128,
                    ..NetConfig::default()
                };
                config.run.steps = if pretrain { 20_000 } else { 1_500_000 };
            }
            Preset::Quick => {
                config.run.resolution = 36;
                config.run.threads = Some(1);
                config.run.agents = 16;
                config.net = NetConfig {
                    channels: [16, 32, 32],
                    feature_dim: 64,
                    fusion_dim: 128,
                    hidden_dim: 64,
                    ..NetConfig::default()
                };
                config.run.steps = if pretrain { 4_000 } else { 150_000 };
                config.run.checkpoint_every = 50_000;
            }
        }
        config
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Preset::parse(s)
            .ok_or_else(|| format!("unknown preset '{s}'; known presets: {}", Preset::names()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_follows_the_device() {
        assert_eq!(Preset::for_device(DeviceChoice::Auto, false), Preset::Cpu);
        assert_eq!(Preset::for_device(DeviceChoice::Auto, true), Preset::Paper);
        assert_eq!(Preset::for_device(DeviceChoice::Cpu, true), Preset::Cpu);
        assert_eq!(Preset::for_device(DeviceChoice::Cuda, false), Preset::Paper);
    }

    #[test]
    fn budgets_depend_on_the_kind_and_every_preset_is_valid() {
        for preset in Preset::ALL {
            for kind in JobKind::ALL {
                let config = preset.config(kind);
                config.validate().unwrap();
                assert_eq!(config.preset, Some(preset));
            }
            assert!(
                preset.config(JobKind::Pretrain).run.steps
                    < preset.config(JobKind::Train).run.steps
            );
        }
        assert_eq!(
            Preset::Paper.config(JobKind::Train).net,
            NetConfig::default()
        );
        assert_eq!(Preset::Cpu.config(JobKind::Train).run.threads, Some(1));
    }

    #[test]
    fn names_parse_and_unknown_ones_list_the_known() {
        for preset in Preset::ALL {
            assert_eq!(preset.name().parse::<Preset>().unwrap(), preset);
        }
        let err = "gpu".parse::<Preset>().unwrap_err();
        assert!(
            err.contains("'gpu'") && err.contains("cpu, paper, quick"),
            "{err}"
        );
    }
}
