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
use crate::domain::{Fusion, NetConfig, ENCODER_FEATURES};

#[derive(Debug)]
pub struct ActorCritic {
    fusion_kind: Fusion,
    /// The shape of one frame as the tower takes it: `[R, R]`, or `[1280]` encoder features.
    frame_shape: Vec<i64>,
    embedding_width: i64,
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
            frame_shape: if config.encoder.is_pretrained() {
                vec![ENCODER_FEATURES]
            } else {
                vec![resolution, resolution]
            },
            embedding_width: config.embedding_width(resolution as u32, STACK),
            siamese: ConvTower::new(
                &path / "siamese",
                config.fusion.tower_frames(STACK),
                resolution,
                config,
            ),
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
    /// With early fusion nothing is embedded apart: the frames themselves, flattened, are what
    /// [`ActorCritic::heads`] joins in the tower.
    pub fn embed(&self, frames: &Tensor) -> Tensor {
        match self.fusion_kind {
            Fusion::Early => frames.flatten(1, -1),
            Fusion::Concat | Fusion::Interaction => self.siamese.forward(frames).relu(),
        }
    }

    /// Width of [`ActorCritic::embed`]'s features of one state or goal
    /// ([`NetConfig::embedding_width`]).
    pub fn embedding_width(&self) -> i64 {
        self.embedding_width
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
            Fusion::Early => {
                // Back to frames: the state's four, then one of the goal's four copies.
                let mut shape = vec![state_features.size()[0], STACK];
                shape.extend(&self.frame_shape);
                let states = state_features.reshape(shape.as_slice());
                let goal = goal_features.reshape(shape.as_slice()).narrow(1, 0, 1);
                self.siamese
                    .forward(&Tensor::cat(&[states, goal], 1))
                    .relu()
            }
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

#[cfg(test)]
mod tests {
    use tch::{nn, Device, Kind, Tensor};

    use super::*;
    use crate::domain::Encoder;

    fn network(fusion: Fusion, encoder: Encoder, resolution: i64) -> (nn::VarStore, ActorCritic) {
        tch::manual_seed(7);
        let config = NetConfig {
            channels: [4, 8, 8],
            feature_dim: 16,
            fusion_dim: 24,
            hidden_dim: 12,
            fusion,
            encoder,
        };
        let vs = nn::VarStore::new(Device::Cpu);
        let ac = ActorCritic::new(vs.root() / "ac", resolution, &config);
        (vs, ac)
    }

    fn shape(vs: &nn::VarStore, name: &str) -> Vec<i64> {
        vs.variables()[name].size()
    }

    #[test]
    fn early_fusion_puts_the_goal_beside_the_state_at_the_towers_input() {
        let r = 36;
        let (vs, ac) = network(Fusion::Early, Encoder::Tower, r);
        assert_eq!(shape(&vs, "ac.siamese.conv1.weight"), [4, 5, 8, 8]);
        assert_eq!(shape(&vs, "ac.fusion.weight"), [24, 16], "one tower output");
        let states = Tensor::rand([3, 4, r, r], (Kind::Float, Device::Cpu));
        let goals = Tensor::rand([3, 4, r, r], (Kind::Float, Device::Cpu));
        let embedded = ac.embed(&states);
        assert_eq!(embedded.size(), [3, 4 * r * r]);
        assert_eq!(ac.embedding_width(), 4 * r * r);
        let out = ac.forward(&states, &goals);
        assert_eq!(out.logits.size(), [3, 4]);
        assert_eq!(out.value.size(), [3]);
        assert_eq!(out.psi.size(), [3, 16]);
        // The goal reaches the policy through the tower: another goal, other logits.
        let other = ac.forward(&states, &goals.flip([0]));
        assert!(f64::try_from((out.logits - other.logits).abs().max()).unwrap() > 0.0);
        // The goal's first copy of four is the one the tower sees.
        let same_first = goals.copy();
        let _ = same_first.narrow(1, 1, 3).fill_(0.5);
        let again = ac.forward(&states, &same_first);
        assert!(out_equal(
            &ac.forward(&states, &goals).logits,
            &again.logits
        ));
    }

    fn out_equal(a: &Tensor, b: &Tensor) -> bool {
        f64::try_from((a - b).abs().max()).unwrap() == 0.0
    }

    #[test]
    fn early_fusion_behind_the_encoder_takes_five_frames_of_features() {
        let (vs, ac) = network(Fusion::Early, Encoder::EfficientNetLite0, 96);
        assert_eq!(shape(&vs, "ac.siamese.fc.weight"), [16, 5 * 1280]);
        let features = Tensor::rand([2, 4, 1280], (Kind::Float, Device::Cpu));
        assert_eq!(ac.embed(&features).size(), [2, 4 * 1280]);
        let out = ac.forward(&features, &features.flip([0]));
        assert_eq!(out.logits.size(), [2, 4]);
    }

    #[test]
    fn late_fusion_keeps_the_siamese_tower_of_four_frames() {
        let (vs, ac) = network(Fusion::Concat, Encoder::Tower, 36);
        assert_eq!(shape(&vs, "ac.siamese.conv1.weight"), [4, 4, 8, 8]);
        assert_eq!(ac.embedding_width(), 16);
    }
}
