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

mod actor_critic;
pub mod conv;
pub mod encoder;
mod model;
mod reward;
mod state_repr;

pub use actor_critic::{room_branch_name, ActorCritic, ActorCriticOutput};
pub use model::{branch_source, frames_from_u8, FrameBank, HausrModel, ACTOR_CRITIC, REPR, REWARD};
pub use reward::RewardNet;
pub use state_repr::{normalize, RepresentationLosses, StateRepresentation};

/// Frames per state (the paper stacks four).
pub const STACK: i64 = crate::env::STACK as i64;
/// Actions of the policy.
pub const ACTIONS: i64 = crate::scene::Action::COUNT as i64;

/// The same `[B, C, H, W]` values laid out channels-last (NHWC strides), because oneDNN's
/// convolutions take a faster path for such inputs, most of all in bfloat16 with AMX
/// (docs/serving.md). Values are unchanged; only the strides differ.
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
