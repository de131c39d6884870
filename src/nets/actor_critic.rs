//! The reinforcement-learning network (Fig. 2b): a siamese CNN shared by the state and the goal,
//! concatenated → FC-1024 → FC-512 → a per-scene FC-512 branch → π (4 actions), V (through
//! FC-512) and ψ (through FC-512, `feature_dim` wide).
//!
//! The scene branch `scene` serves every room of a one-room network. A network trained over
//! several rooms also has one branch per room, `rooms.<key>` (Zhu et al.'s scene-specific
//! layers), and its `scene` branch is then the scene-independent one, trained on a share of
//! every room's agents, for rooms it never saw.

use tch::nn::{self, Module};
use tch::Tensor;

use super::conv::ConvTower;
use super::{ACTIONS, STACK};
use crate::domain::{Fusion, NetConfig};

#[derive(Debug)]
pub struct ActorCritic {
    fusion_kind: Fusion,
    siamese: ConvTower,
    fusion: nn::Linear,
    trunk: nn::Linear,
    scene_branch: nn::Linear,
    /// Per-room branches; route k ≥ 1 is `rooms[k − 1]`, route 0 the `scene` branch.
    rooms: Vec<nn::Linear>,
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

/// The variable-store name of room `key`'s branch under `ac.rooms`: the key with every
/// character other than ASCII letters, digits, `-` and `_` replaced by `_`.
pub fn room_branch_name(key: &str) -> String {
    key.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

impl ActorCritic {
    /// A network with only the `scene` branch.
    pub fn new(path: nn::Path, resolution: i64, config: &NetConfig) -> ActorCritic {
        ActorCritic::with_rooms(path, resolution, config, &[])
    }

    /// A network with a branch per room key beside the `scene` branch.
    pub fn with_rooms(
        path: nn::Path,
        resolution: i64,
        config: &NetConfig,
        room_keys: &[String],
    ) -> ActorCritic {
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
            rooms: room_keys
                .iter()
                .map(|key| {
                    nn::linear(
                        &path / "rooms" / room_branch_name(key),
                        h,
                        h,
                        Default::default(),
                    )
                })
                .collect(),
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
        self.heads_routed(state_features, goal_features, &[])
    }

    /// [`ActorCritic::heads`] with each sample through the branch `route` names: 0 the `scene`
    /// branch, k ≥ 1 room k − 1's. An empty `route` sends every sample through `scene`, and a
    /// route of one entry every sample through that one.
    pub fn heads_routed(
        &self,
        state_features: &Tensor,
        goal_features: &Tensor,
        route: &[i64],
    ) -> ActorCriticOutput {
        let x = self.shared(state_features, goal_features, route);
        let (logits, value) = self.policy_value_from(&x);
        ActorCriticOutput {
            logits,
            value,
            psi: self.psi.forward(&self.psi_hidden.forward(&x).relu()),
            shared: x,
        }
    }

    /// π's logits and V only: what acting needs, without the ψ head's work; `route` as in
    /// [`ActorCritic::heads_routed`].
    pub fn policy_value(
        &self,
        state_features: &Tensor,
        goal_features: &Tensor,
        route: &[i64],
    ) -> (Tensor, Tensor) {
        self.policy_value_from(&self.shared(state_features, goal_features, route))
    }

    /// How many room branches the network has.
    pub fn room_count(&self) -> usize {
        self.rooms.len()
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
    fn shared(&self, state_features: &Tensor, goal_features: &Tensor, route: &[i64]) -> Tensor {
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
        self.branches(&x, route).relu()
    }

    fn branch(&self, route: i64) -> &nn::Linear {
        match route {
            0 => &self.scene_branch,
            k => &self.rooms[k as usize - 1],
        }
    }

    /// Each sample of `x` through its route's branch; one matrix product per branch used.
    fn branches(&self, x: &Tensor, route: &[i64]) -> Tensor {
        let first = route.first().copied().unwrap_or(0);
        if route.iter().all(|&r| r == first) {
            return self.branch(first).forward(x);
        }
        assert_eq!(route.len() as i64, x.size()[0], "one route per sample");
        let mut used: Vec<i64> = route.to_vec();
        used.sort_unstable();
        used.dedup();
        let mut out = Tensor::zeros(
            [x.size()[0], self.trunk.ws.size()[0]],
            (x.kind(), x.device()),
        );
        for branch in used {
            let rows: Vec<i64> = (0..route.len() as i64)
                .filter(|&i| route[i as usize] == branch)
                .collect();
            let rows = Tensor::from_slice(&rows).to_device(x.device());
            out = out.index_copy(
                0,
                &rows,
                &self.branch(branch).forward(&x.index_select(0, &rows)),
            );
        }
        out
    }

    pub fn forward(&self, states: &Tensor, goals: &Tensor) -> ActorCriticOutput {
        self.heads(&self.embed(states), &self.embed(goals))
    }
}
