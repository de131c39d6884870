//! The state representation network (Fig. 2a): φ(s_t) and the three heads that shape it.

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use super::conv::{ConvTower, Decoder};
use super::{ACTIONS, STACK};
use crate::domain::NetConfig;

#[derive(Debug)]
pub struct StateRepresentation {
    encoder: ConvTower,
    /// Autoencoder: φ(s_t) → s_t.
    decoder: Decoder,
    /// FC-512 of the one-hot action, concatenated with φ(s_t) for the forward model.
    action_embedding: nn::Linear,
    /// Forward dynamics: φ(s_t) ⊕ FC(a_t) → s_{t+1}.
    forward_decoder: Decoder,
    /// Inverse dynamics: φ(s_t) ⊕ φ(s_{t+1}) → FC-512 → a_t.
    inverse_hidden: nn::Linear,
    inverse_out: nn::Linear,
}

/// The three losses of Algorithm 1, line 7.
pub struct RepresentationLosses {
    pub autoencoder: Tensor,
    pub forward: Tensor,
    pub inverse: Tensor,
}

impl RepresentationLosses {
    pub fn total(&self) -> Tensor {
        &self.autoencoder + &self.forward + &self.inverse
    }
}

impl StateRepresentation {
    pub fn new(path: nn::Path, resolution: i64, config: &NetConfig) -> StateRepresentation {
        let d = config.feature_dim;
        StateRepresentation {
            encoder: ConvTower::new(&path / "encoder", STACK, resolution, config),
            decoder: Decoder::new(&path / "decoder", d, STACK, resolution, config),
            action_embedding: nn::linear(&path / "action_fc", ACTIONS, d, Default::default()),
            forward_decoder: Decoder::new(
                &path / "forward_decoder",
                2 * d,
                STACK,
                resolution,
                config,
            ),
            inverse_hidden: nn::linear(
                &path / "inverse_fc",
                2 * d,
                config.hidden_dim,
                Default::default(),
            ),
            inverse_out: nn::linear(
                &path / "inverse_out",
                config.hidden_dim,
                ACTIONS,
                Default::default(),
            ),
        }
    }

    /// Raw φ(s) for float frames `[B, 4, R, R]`.
    pub fn phi_raw(&self, states: &Tensor) -> Tensor {
        self.encoder.forward(states)
    }

    /// φ as the reinforcement-learning side uses it: scaled to unit length, so that ψ (a
    /// discounted sum of φ) and Âψ stay on a known scale whatever the pretraining produced.
    pub fn phi(&self, states: &Tensor) -> Tensor {
        normalize(&self.phi_raw(states))
    }

    /// Autoencoder, forward and inverse losses on a batch of transitions (float frames).
    pub fn losses(
        &self,
        states: &Tensor,
        actions: &Tensor,
        next_states: &Tensor,
    ) -> RepresentationLosses {
        let phi = self.phi_raw(states);
        let phi_next = self.phi_raw(next_states);
        let reconstruction = self.decoder.forward(&phi);
        let one_hot = actions.one_hot(ACTIONS).to_kind(Kind::Float);
        let action_features = self.action_embedding.forward(&one_hot).relu();
        let predicted_next = self
            .forward_decoder
            .forward(&Tensor::cat(&[&phi, &action_features], 1));
        let action_logits = self.inverse_out.forward(
            &self
                .inverse_hidden
                .forward(&Tensor::cat(&[&phi, &phi_next], 1))
                .relu(),
        );
        RepresentationLosses {
            autoencoder: reconstruction.mse_loss(states, tch::Reduction::Mean),
            forward: predicted_next.mse_loss(next_states, tch::Reduction::Mean),
            inverse: action_logits.cross_entropy_for_logits(actions),
        }
    }

    /// The autoencoder's reconstruction of `states` (for the reconstruction figure).
    pub fn reconstruct(&self, states: &Tensor) -> Tensor {
        self.decoder.forward(&self.phi_raw(states))
    }

    /// The encoder, so the actor-critic's siamese tower can start from it.
    pub fn encoder(&self) -> &ConvTower {
        &self.encoder
    }
}

/// Scales rows to unit L2 norm.
pub fn normalize(x: &Tensor) -> Tensor {
    x / x.norm_scalaropt_dim(2.0, [-1], true).clamp_min(1e-6)
}
