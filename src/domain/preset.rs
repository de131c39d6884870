//! Presets: named starting points for a job's settings, each backed by measured runs
//! (docs/training.md, "Presets"). A job's configuration is its preset's values for its kind plus
//! the keys the job overrides; with no preset named, a job gets the one that fits its device.

use serde_json::{Map, Value};

use super::checkpoint::CheckpointMeta;
use super::config::JobConfig;
use super::kind::{JobKind, Preset};
use super::net::NetConfig;
use super::preprocessing::NORMALISED_PREPROCESSING;

impl Preset {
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
            Preset::Cpu | Preset::Capture => {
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
                if self == Preset::Capture {
                    // docs/scene-format.md, "Learning with the levers together".
                    config.run.preprocessing = NORMALISED_PREPROCESSING;
                    config.aids.augment_shift = 4;
                    config.aids.augment_brightness = 0.2;
                    config.aids.augment_contrast = 0.3;
                    config.aids.augment_rotation = 3.0;
                    config.aids.imitation_weight = 1.0;
                }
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

impl JobConfig {
    /// A job's settings: the preset it names (`preset`, else `default`) for its kind, plus
    /// the keys it overrides.
    pub fn for_job(kind: JobKind, value: &Value, default: Preset) -> Result<JobConfig, String> {
        let preset = Preset::named_in(value)?.unwrap_or(default);
        preset.config(kind).overridden(value)
    }

    /// A job's settings when it may start from a checkpoint. It must build the checkpoint's
    /// networks, so it inherits its resolution and network sizes and may not ask for others;
    /// naming no preset, it continues the checkpoint's (else `default`). A named preset
    /// whose networks differ from the checkpoint's is a conflict, named.
    pub fn for_job_on(
        kind: JobKind,
        overrides: &Map<String, Value>,
        default: Preset,
        checkpoint: Option<&CheckpointMeta>,
    ) -> Result<JobConfig, String> {
        let Some(meta) = checkpoint else {
            return JobConfig::for_job(kind, &Value::Object(overrides.clone()), default);
        };
        let mut overrides = overrides.clone();
        if let Some(given) = overrides.get("resolution") {
            if *given != serde_json::json!(meta.resolution) {
                return Err(format!(
                    "config key 'resolution' is {given}, but the checkpoint was trained at {}",
                    meta.resolution
                ));
            }
        }
        if let Some(named) = Preset::named_in(&Value::Object(overrides.clone()))? {
            let preset = named.config(kind);
            let leave_out = "leave 'preset' out to continue with the checkpoint's settings";
            if !overrides.contains_key("resolution") && preset.run.resolution != meta.resolution {
                return Err(format!(
                    "preset '{named}' trains at resolution {}, but the checkpoint was trained at {}: {leave_out}",
                    preset.run.resolution, meta.resolution
                ));
            }
            if !overrides.contains_key("net") && preset.net != meta.net {
                return Err(format!(
                    "preset '{named}' builds other networks than the checkpoint's (config key 'net': {} against {}): {leave_out}",
                    serde_json::json!(preset.net),
                    serde_json::json!(meta.net)
                ));
            }
        }
        let trained_on = meta.provenance.preprocessing;
        if let Some(given) = overrides.get("preprocessing") {
            if *given != serde_json::json!(trained_on) {
                return Err(format!(
                    "config key 'preprocessing' is {given}, but the checkpoint was trained on frames of preprocessing version {trained_on}"
                ));
            }
        }
        overrides.insert("preprocessing".into(), serde_json::json!(trained_on));
        overrides.insert("resolution".into(), serde_json::json!(meta.resolution));
        // A partial `net` object is compared once parsed, below.
        if !overrides.contains_key("net") {
            overrides.insert("net".into(), serde_json::json!(meta.net));
        }
        let default = meta.config.preset.unwrap_or(default);
        let config = JobConfig::for_job(kind, &Value::Object(overrides), default)?;
        if config.net != meta.net {
            return Err("config key 'net' differs from the checkpoint's network sizes".into());
        }
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::DeviceChoice;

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

    #[test]
    fn a_job_is_its_preset_for_its_kind_plus_its_overrides() {
        let none = serde_json::json!({});
        let cpu = JobConfig::for_job(JobKind::Train, &none, Preset::Cpu).unwrap();
        assert_eq!(cpu, Preset::Cpu.config(JobKind::Train));
        let pretrain = JobConfig::for_job(JobKind::Pretrain, &none, Preset::Cpu).unwrap();
        assert_eq!(
            pretrain.run.steps,
            Preset::Cpu.config(JobKind::Pretrain).run.steps
        );
        let named = serde_json::json!({"preset": "quick", "steps": 10, "net": {"hidden_dim": 16}});
        let quick = JobConfig::for_job(JobKind::Train, &named, Preset::Cpu).unwrap();
        assert_eq!(quick.preset, Some(Preset::Quick));
        assert_eq!((quick.run.steps, quick.run.resolution), (10, 36));
        assert_eq!(quick.net.hidden_dim, 16);
        assert_eq!(
            quick.net.feature_dim,
            Preset::Quick.config(JobKind::Train).net.feature_dim
        );
        let err = JobConfig::for_job(
            JobKind::Train,
            &serde_json::json!({"preset": "gpu"}),
            Preset::Cpu,
        )
        .unwrap_err();
        assert!(
            err.contains("'gpu'") && err.contains("cpu, paper, quick"),
            "{err}"
        );
        let err = JobConfig::for_job(
            JobKind::Train,
            &serde_json::json!({"preset": 1}),
            Preset::Cpu,
        )
        .unwrap_err();
        assert!(err.contains("config key 'preset'"), "{err}");
        let err = JobConfig::from_json(&serde_json::json!({"preset": "cpu"})).unwrap_err();
        assert!(err.contains("preset"), "{err}");
    }

    #[test]
    fn a_job_from_a_checkpoint_keeps_its_networks_and_preset_or_names_the_conflict() {
        let pretrained = Preset::Quick.config(JobKind::Pretrain);
        let meta = CheckpointMeta::new(JobKind::Pretrain, &pretrained, "tiny", 40);
        let none = Map::new();
        let train = JobConfig::for_job_on(JobKind::Train, &none, Preset::Cpu, Some(&meta)).unwrap();
        assert_eq!(
            train.preset,
            Some(Preset::Quick),
            "the checkpoint's preset, not the device's"
        );
        assert_eq!(
            train.run.steps,
            Preset::Quick.config(JobKind::Train).run.steps
        );
        assert_eq!((train.run.resolution, &train.net), (36, &pretrained.net));

        let overrides = |v: serde_json::Value| v.as_object().unwrap().clone();
        let err = JobConfig::for_job_on(
            JobKind::Train,
            &overrides(serde_json::json!({"preset": "paper"})),
            Preset::Cpu,
            Some(&meta),
        )
        .unwrap_err();
        assert!(
            err.contains("preset 'paper' trains at resolution 110") && err.contains("at 36"),
            "{err}"
        );
        let err = JobConfig::for_job_on(
            JobKind::Train,
            &overrides(serde_json::json!({"resolution": 48})),
            Preset::Cpu,
            Some(&meta),
        )
        .unwrap_err();
        assert!(err.contains("'resolution' is 48"), "{err}");
        // A preset with the checkpoint's networks but other budgets is no conflict.
        let mut custom = Preset::Cpu.config(JobKind::Pretrain);
        custom.preset = None;
        let meta = CheckpointMeta::new(JobKind::Pretrain, &custom, "tiny", 40);
        let cpu = JobConfig::for_job_on(
            JobKind::Train,
            &overrides(serde_json::json!({"preset": "cpu", "steps": 5})),
            Preset::Quick,
            Some(&meta),
        )
        .unwrap();
        assert_eq!((cpu.preset, cpu.run.steps), (Some(Preset::Cpu), 5));
        let fallback =
            JobConfig::for_job_on(JobKind::Train, &none, Preset::Quick, Some(&meta)).unwrap();
        assert_eq!(
            fallback.preset,
            Some(Preset::Quick),
            "no preset in the checkpoint: the default"
        );
        assert_eq!(fallback.run.resolution, 48, "on the checkpoint's networks");
    }
}
