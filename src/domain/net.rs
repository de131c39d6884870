//! Network sizes and input resolutions: what a job asks of the networks in `crate::nets`.

use serde::{Deserialize, Serialize};

/// Network sizes. The defaults are the paper's; tests shrink them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetConfig {
    /// Output channels of the three convolutions (kernels 8/4/3, strides 4/2/1).
    pub channels: [i64; 3],
    /// Width of φ, ω, ψ and of each CNN's output (512 in the paper).
    pub feature_dim: i64,
    /// Width of the layer after concatenating state and goal features (FC-1024).
    pub fusion_dim: i64,
    /// Width of the FC-512 layers (shared trunk, scene branch, V and ψ heads).
    pub hidden_dim: i64,
    /// How state and goal features meet before FC-1024.
    pub fusion: Fusion,
    /// What turns a frame into features before every network's first fully connected layer.
    pub encoder: Encoder,
}

/// What the networks see a frame through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Encoder {
    /// The paper's convolutions (8/4/3), learnt with the rest, on grey frames.
    #[default]
    #[serde(rename = "tower")]
    Tower,
    /// EfficientNet-Lite0 with its ImageNet weights, frozen, on colour frames of
    /// [`ENCODER_RESOLUTION`]² (preprocessing version 4): each view's [`ENCODER_FEATURES`]
    /// pooled features are computed once and every network learns from them.
    #[serde(rename = "efficientnet-lite0")]
    EfficientNetLite0,
}

/// The side of the pretrained encoder's colour input.
pub const ENCODER_RESOLUTION: u32 = 96;
/// Width of the pretrained encoder's features of one frame (its last 1×1 conv, pooled).
pub const ENCODER_FEATURES: i64 = 1280;

impl Encoder {
    /// Whether frames go through a frozen pretrained network (colour frames, cached features).
    pub fn is_pretrained(self) -> bool {
        self != Encoder::Tower
    }

    /// The name of the value, as the config key `net.encoder` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Encoder::Tower => "tower",
            Encoder::EfficientNetLite0 => "efficientnet-lite0",
        }
    }
}

/// How the siamese tower's state and goal features are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fusion {
    /// s ⊕ g, as in the paper.
    #[default]
    Concat,
    /// s ⊕ g ⊕ (s ⊙ g) ⊕ (s − g): comparisons the policy would otherwise have to learn per
    /// goal, given to it for every goal, seen or not.
    Interaction,
    /// The goal's frame enters the tower as a fifth channel beside the four of the state (or
    /// its encoder features beside theirs), so the first layer compares them (Monaci et al.,
    /// 2025). There is no per-goal embedding left to cache.
    Early,
}

impl Fusion {
    /// Input width of the fusion layer for features of width `d`.
    pub fn width(self, d: i64) -> i64 {
        match self {
            Fusion::Concat => 2 * d,
            Fusion::Interaction => 4 * d,
            Fusion::Early => d,
        }
    }

    /// Frames the tower takes at once: the state's four, and the goal's with early fusion.
    pub fn tower_frames(self, stack: i64) -> i64 {
        match self {
            Fusion::Early => stack + 1,
            Fusion::Concat | Fusion::Interaction => stack,
        }
    }
}

impl Default for NetConfig {
    fn default() -> Self {
        NetConfig {
            channels: [32, 64, 64],
            feature_dim: 512,
            fusion_dim: 1024,
            hidden_dim: 512,
            fusion: Fusion::Concat,
            encoder: Encoder::Tower,
        }
    }
}

impl NetConfig {
    /// Width of what a state or a goal (`stack` frames at `resolution`) is embedded to before
    /// the fusion layer: `feature_dim`, or with early fusion the frames themselves (`R²`
    /// pixels, or the pretrained encoder's features, each).
    pub fn embedding_width(&self, resolution: u32, stack: i64) -> i64 {
        match self.fusion {
            Fusion::Early if self.encoder.is_pretrained() => stack * ENCODER_FEATURES,
            Fusion::Early => stack * i64::from(resolution).pow(2),
            Fusion::Concat | Fusion::Interaction => self.feature_dim,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        for (name, value) in [
            (
                "net.channels",
                self.channels.iter().copied().min().unwrap_or(0),
            ),
            ("net.feature_dim", self.feature_dim),
            ("net.fusion_dim", self.fusion_dim),
            ("net.hidden_dim", self.hidden_dim),
        ] {
            if !(1..=8192).contains(&value) {
                return Err(format!("config key '{name}' must be between 1 and 8192"));
            }
        }
        Ok(())
    }
}

/// Smallest input side the 8/4/3 convolution stack accepts.
pub const MIN_RESOLUTION: u32 = 36;

/// The paper's input side.
pub const DEFAULT_RESOLUTION: u32 = 110;
