//! The reinforcement-learning network (Fig. 2b): a siamese CNN shared by the state and the goal,
//! concatenated → FC-1024 → FC-512 → a per-scene FC-512 branch → π (4 actions), V (through
//! FC-512) and ψ (through FC-512, `feature_dim` wide).

use tch::nn::{self, Module};
use tch::Tensor;

use super::conv::ConvTower;
use super::{Fusion, NetConfig, ACTIONS, STACK};

#[derive(Debug)]
pub struct ActorCritic {
    fusion_kind: Fusion,
    siamese: ConvTower,
    fusion: nn::Linear,
    trunk: nn::Linear,
    scene_branch: nn::Linear,
    policy: nn::Linear,
    value_hidden: nn::Linear,
    value: nn::Linear,
    psi_hidden: nn::Linear,
    psi: nn::Linear,
}

pub struct ActorCriticOutput {
    /// Unnormalised action scores `[B, 4]`.
    pub logits: Tensor,
    /// `[B]`
    pub value: Tensor,
    /// Successor features `[B, feature_dim]`.
    pub psi: Tensor,
    /// The fused features every head reads `[B, hidden_dim]` (training's pose supervision
    /// reads them too).
    pub shared: Tensor,
}

impl ActorCritic {
    pub fn new(path: nn::Path, resolution: i64, config: &NetConfig) -> ActorCritic {
        let d = config.feature_dim;
        let h = config.hidden_dim;
        let small = nn::LinearConfig {
            ws_init: nn::Init::Randn {
                mean: 0.0,
                stdev: 0.01,
            },
            ..Default::default()
        };
        ActorCritic {
            fusion_kind: config.fusion,
            siamese: ConvTower::new(&path / "siamese", STACK, resolution, config),
            fusion: nn::linear(
                &path / "fusion",
                config.fusion.width(d),
                config.fusion_dim,
                Default::default(),
            ),
            trunk: nn::linear(&path / "trunk", config.fusion_dim, h, Default::default()),
            scene_branch: nn::linear(&path / "scene", h, h, Default::default()),
            // A near-uniform initial policy, as is usual for actor-critics.
            policy: nn::linear(&path / "policy", h, ACTIONS, small),
            value_hidden: nn::linear(&path / "value_fc", h, h, Default::default()),
            value: nn::linear(&path / "value", h, 1, Default::default()),
            psi_hidden: nn::linear(&path / "psi_fc", h, h, Default::default()),
            psi: nn::linear(&path / "psi", h, d, Default::default()),
        }
    }

    /// Siamese features of float frames `[B, 4, R, R]` (states, or goals stacked four times).
    pub fn embed(&self, frames: &Tensor) -> Tensor {
        self.siamese.forward(frames).relu()
    }

    /// Heads from state features `[B, d]` and goal features `[B, d]`. Goal features are
    /// computed once per distinct goal and gathered, which halves the convolution work.
    pub fn heads(&self, state_features: &Tensor, goal_features: &Tensor) -> ActorCriticOutput {
        let x = self.shared(state_features, goal_features);
        let (logits, value) = self.policy_value_from(&x);
        ActorCriticOutput {
            logits,
            value,
            psi: self.psi.forward(&self.psi_hidden.forward(&x).relu()),
            shared: x,
        }
    }

    /// π's logits and V only: what acting needs, without the ψ head's work.
    pub fn policy_value(
        &self,
        state_features: &Tensor,
        goal_features: &Tensor,
    ) -> (Tensor, Tensor) {
        self.policy_value_from(&self.shared(state_features, goal_features))
    }

    fn policy_value_from(&self, x: &Tensor) -> (Tensor, Tensor) {
        (
            self.policy.forward(x),
            self.value
                .forward(&self.value_hidden.forward(x).relu())
                .squeeze_dim(-1),
        )
    }

    /// The layers every head shares: fusion, trunk and the scene branch.
    fn shared(&self, state_features: &Tensor, goal_features: &Tensor) -> Tensor {
        let joint = match self.fusion_kind {
            Fusion::Concat => Tensor::cat(&[state_features, goal_features], 1),
            Fusion::Interaction => Tensor::cat(
                &[
                    state_features,
                    goal_features,
                    &(state_features * goal_features),
                    &(state_features - goal_features),
                ],
                1,
            ),
        };
        let x = self.fusion.forward(&joint).relu();
        let x = self.trunk.forward(&x).relu();
        self.scene_branch.forward(&x).relu()
    }

    pub fn forward(&self, states: &Tensor, goals: &Tensor) -> ActorCriticOutput {
        self.heads(&self.embed(states), &self.embed(goals))
    }
}
