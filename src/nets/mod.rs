//! The networks of HAUSR (Siriwardhana et al., Figure 2), in tch.
//!
//! - [`StateRepresentation`] (Fig. 2a): a 3-layer CNN gives φ(s_t) from the 4-frame state,
//!   trained by an autoencoder, a forward-dynamics and an inverse-dynamics head.
//! - [`RewardNet`] (Fig. 2a): a 3-layer CNN gives ω_g from the goal image, r ≈ φ(s_{t+1})·ω_g.
//! - [`ActorCritic`] (Fig. 2b): a siamese CNN over state and goal → FC-1024 → FC-512 → a
//!   per-scene FC-512 branch → π, V and ψ.
//!
//! All three live in one [`HausrModel`] with one `VarStore`; the `nn::Path` names below
//! (`repr.*`, `reward.*`, `ac.*`) are the checkpoint schema and must stay stable.

pub mod actor_critic;
pub mod conv;
pub mod model;
pub mod reward;
pub mod state_repr;

pub use actor_critic::{ActorCritic, ActorCriticOutput};
pub use model::HausrModel;
pub use reward::RewardNet;
pub use state_repr::{RepresentationLosses, StateRepresentation};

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
}

impl Fusion {
    /// Input width of the fusion layer for features of width `d`.
    pub fn width(self, d: i64) -> i64 {
        match self {
            Fusion::Concat => 2 * d,
            Fusion::Interaction => 4 * d,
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
        }
    }
}

impl NetConfig {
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

/// Frames per state (the paper stacks four).
pub const STACK: i64 = crate::env::nav::STACK as i64;
/// Actions of the policy.
pub const ACTIONS: i64 = crate::scene::Action::COUNT as i64;

/// Smallest input side the 8/4/3 convolution stack accepts.
pub const MIN_RESOLUTION: u32 = 36;

/// The same `[B, C, H, W]` values laid out channels-last (NHWC strides). oneDNN's convolutions
/// take a faster path for such inputs, most of all in bfloat16 with AMX (measured on the
/// 2-core development machine at 110×110, batch 64: 9.3 k samples/s against 6.5 k in NCHW;
/// in f32 2.5 k against 2.2 k). Values are unchanged; only the strides differ.
pub fn channels_last(frames: &tch::Tensor) -> tch::Tensor {
    frames
        .permute([0, 2, 3, 1])
        .contiguous()
        .permute([0, 3, 1, 2])
}

/// Turns 8-bit frames (any integer or float kind) into floats in [0, 1].
pub fn frames_to_float(frames: &tch::Tensor) -> tch::Tensor {
    frames.to_kind(tch::Kind::Float) * (1.0 / 255.0)
}
