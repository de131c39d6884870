//! The reward prediction network (Fig. 2a): ω_g from the goal image, so that
//! r ≈ φ(s_{t+1})·ω_g for any goal, trained or not.

use tch::{nn, Tensor};

use super::conv::ConvTower;
use crate::domain::NetConfig;

#[derive(Debug)]
pub struct RewardNet {
    tower: ConvTower,
}

impl RewardNet {
    pub fn new(path: nn::Path, resolution: i64, config: &NetConfig) -> RewardNet {
        RewardNet {
            tower: ConvTower::new(&path / "tower", 1, resolution, config),
        }
    }

    /// ω for goal frames `[G, 1, R, R]` (floats): `[G, feature_dim]`.
    pub fn omega(&self, goals: &Tensor) -> Tensor {
        self.tower.forward(goals)
    }

    /// Predicted reward φ·ω, row by row.
    pub fn predict(phi: &Tensor, omega: &Tensor) -> Tensor {
        (phi * omega).sum_dim_intlist([-1].as_slice(), false, tch::Kind::Float)
    }
}
