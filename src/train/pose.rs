//! Pose supervision, an auxiliary task of training only: small linear heads that read, from the
//! actor-critic's features, where a view was taken (absolute pose, from the siamese tower's
//! features of states and goals) and where the goal lies from the agent (relative pose, from
//! the fused features the policy reads).
//!
//! Why: trained on a few hundred goal images, the policy learns those images, not where they
//! were taken, and walks confidently to the wrong place when shown a view it never had as a
//! goal (docs/training.md). Every view of the scene is *visited* as a state, though, so a tower
//! that must say where each view is has a place for goal images it was never shown as goals.
//! The scene's poses are known in training, as its graph is for the reward shaping; acting
//! never uses them, and the heads are not part of the checkpoint's networks.

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use super::aid::{Aid, Minibatch, Setup, Term};
use crate::domain::AidsConfig;
use crate::nets::STACK;
use crate::scene::Scene;

/// Pose components a head predicts: two coordinates, cos and sin of a heading.
const POSE_DIM: i64 = 4;

/// What the pose aids read of one minibatch.
pub(crate) struct PoseMinibatch<'t> {
    /// `[b]` the state each of the minibatch's stacks stands for (its newest frame's).
    pub states: &'t Tensor,
    /// `[b, d]` their tower features.
    pub state_features: &'t Tensor,
    /// `[g, d]` tower features of the rollout's distinct goals, taken at `goal_states`.
    pub goal_features: &'t Tensor,
    pub goal_states: &'t Tensor,
    /// `[b, h]` fused (state, goal) features.
    pub shared: &'t Tensor,
    /// `[B]` every sample's goal state, and the minibatch's samples among them.
    pub agent_goals: &'t Tensor,
    pub index: &'t Tensor,
}

pub struct PoseHeads {
    vs: nn::VarStore,
    absolute: nn::Linear,
    relative: nn::Linear,
    /// Per state: x and z centred and scaled to unit RMS, heading in radians. `[N, 3]`
    poses: Tensor,
}

impl PoseHeads {
    /// `feature_dim` wide tower features, `hidden_dim` wide fused features.
    pub fn new(scene: &Scene, feature_dim: i64, hidden_dim: i64, device: Device) -> PoseHeads {
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let absolute = nn::linear(
            &root / "absolute",
            feature_dim,
            POSE_DIM,
            Default::default(),
        );
        let relative = nn::linear(&root / "relative", hidden_dim, POSE_DIM, Default::default());
        PoseHeads {
            absolute,
            relative,
            poses: normalised_poses(scene).to_device(device),
            vs,
        }
    }

    /// Parameters under `pose.`, for an optimizer of their own.
    pub fn parameters(&self) -> Vec<(String, Tensor)> {
        let mut vars: Vec<(String, Tensor)> = self
            .vs
            .variables()
            .into_iter()
            .map(|(name, t)| (format!("pose.{name}"), t))
            .collect();
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        vars
    }

    /// Restores weights saved under the names [`parameters`](Self::parameters) gives, where
    /// present with the same shape (a checkpoint trained without the heads has none).
    pub fn load(&self, saved: &[(String, Tensor)]) {
        let lookup: std::collections::HashMap<&str, &Tensor> =
            saved.iter().map(|(n, t)| (n.as_str(), t)).collect();
        tch::no_grad(|| {
            for (name, mut variable) in self.parameters() {
                if let Some(source) = lookup.get(name.as_str()) {
                    if source.size() == variable.size() {
                        variable.copy_(&source.to_device(variable.device()));
                    }
                }
            }
        });
    }

    /// The pose aids' loss on a minibatch, each term at its weight in `aids`: the absolute
    /// pose of its states and of the rollout's goals from their tower features, and the goal's
    /// pose relative to the agent from the fused features.
    pub(crate) fn aid_loss(&self, aids: &AidsConfig, minibatch: &PoseMinibatch) -> Tensor {
        let device = self.poses.device();
        let states = minibatch.states.to_device(device);
        let mut pose = Tensor::zeros([], (Kind::Float, device));
        if aids.pose_weight > 0.0 {
            pose += (self.absolute_loss(minibatch.state_features, &states)
                + self.absolute_loss(minibatch.goal_features, minibatch.goal_states))
                * aids.pose_weight;
        }
        if aids.relative_pose_weight > 0.0 {
            let goals = minibatch.agent_goals.index_select(0, minibatch.index);
            pose +=
                self.relative_loss(minibatch.shared, &states, &goals) * aids.relative_pose_weight;
        }
        pose
    }

    /// Mean squared error of the absolute pose read from tower features `[B, d]` of views
    /// taken at `states` (i64 `[B]`).
    pub fn absolute_loss(&self, features: &Tensor, states: &Tensor) -> Tensor {
        let pose = self.poses.index_select(0, states);
        let target = Tensor::stack(
            &[
                pose.select(1, 0),
                pose.select(1, 1),
                pose.select(1, 2).cos(),
                pose.select(1, 2).sin(),
            ],
            1,
        );
        (self.absolute.forward(features) - target)
            .square()
            .mean(Kind::Float)
    }

    /// Mean squared error of the goal's position in the agent's frame and of the heading turn
    /// to it, read from fused features `[B, h]` of (state, goal) pairs.
    pub fn relative_loss(&self, shared: &Tensor, states: &Tensor, goals: &Tensor) -> Tensor {
        let from = self.poses.index_select(0, states);
        let to = self.poses.index_select(0, goals);
        let dx = to.select(1, 0) - from.select(1, 0);
        let dz = to.select(1, 1) - from.select(1, 1);
        let heading = from.select(1, 2);
        let (cos, sin) = (heading.cos(), heading.sin());
        let turn = to.select(1, 2) - &heading;
        let target = Tensor::stack(
            &[
                &cos * &dx - &sin * &dz,
                &sin * &dx + &cos * &dz,
                turn.cos(),
                turn.sin(),
            ],
            1,
        );
        (self.relative.forward(shared) - target)
            .square()
            .mean(Kind::Float)
    }
}

/// The pose aid: its heads, trained at the job's weights.
struct Pose {
    heads: PoseHeads,
    aids: AidsConfig,
}

/// The pose aid, when the job weighs either of its terms.
pub(super) fn aid(setup: &Setup) -> anyhow::Result<Option<Box<dyn Aid>>> {
    let plan = setup.plan;
    if !plan.uses_pose() {
        return Ok(None);
    }
    let net = &plan.config.net;
    let heads = PoseHeads::new(&plan.scene, net.feature_dim, net.hidden_dim, setup.device);
    let mut aids = plan.config.aids.clone();
    if net.fusion == crate::domain::Fusion::Early {
        // The absolute term reads the tower's features of a view alone, and with early fusion
        // the tower only ever sees a view beside its goal.
        aids.pose_weight = 0.0;
    }
    Ok(Some(Box::new(Pose { heads, aids })))
}

impl Aid for Pose {
    fn parameters(&self) -> Vec<(String, Tensor)> {
        self.heads.parameters()
    }

    fn load(&self, saved: &[(String, Tensor)]) {
        self.heads.load(saved);
    }

    /// `pose_loss`: both terms, each already at its weight.
    fn terms(&self, minibatch: &Minibatch) -> Vec<Term> {
        let states = minibatch
            .bank
            .state_of(&minibatch.stacks.select(1, STACK - 1));
        let pose = PoseMinibatch {
            states: &states,
            state_features: minibatch.state_features,
            goal_features: minibatch.goal_features,
            goal_states: minibatch.goal_states,
            shared: minibatch.shared,
            agent_goals: minibatch.agent_goals,
            index: minibatch.index,
        };
        let value = self.heads.aid_loss(&self.aids, &pose);
        vec![Term {
            name: "pose_loss",
            value,
            weight: 1.0,
        }]
    }
}

/// `[N, 3]`: x and z centred on the scene's mean and divided by their RMS spread, heading in
/// radians. Unit scale keeps the loss weight meaningful across scene sizes.
fn normalised_poses(scene: &Scene) -> Tensor {
    let poses = scene.poses();
    let n = poses.len().max(1) as f32;
    let mean_x = poses.iter().map(|p| p.x).sum::<f32>() / n;
    let mean_z = poses.iter().map(|p| p.z).sum::<f32>() / n;
    let spread = (poses
        .iter()
        .map(|p| (p.x - mean_x).powi(2) + (p.z - mean_z).powi(2))
        .sum::<f32>()
        / n)
        .sqrt()
        .max(1e-6);
    let flat: Vec<f32> = poses
        .iter()
        .flat_map(|p| {
            [
                (p.x - mean_x) / spread,
                (p.z - mean_z) / spread,
                f32::from(p.heading).to_radians(),
            ]
        })
        .collect();
    Tensor::from_slice(&flat).reshape([poses.len() as i64, 3])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::render::{generate, RenderOptions};

    fn tiny() -> Scene {
        generate(
            "tiny",
            &RenderOptions {
                width: 64,
                height: 48,
                ..RenderOptions::default()
            },
        )
        .expect("tiny scene")
    }

    #[test]
    fn poses_are_centred_and_unit_scaled() {
        let poses = normalised_poses(&tiny());
        let mean = poses
            .narrow(1, 0, 2)
            .mean_dim([0].as_slice(), false, Kind::Float);
        assert!(mean.abs().max().double_value(&[]) < 1e-4);
        let spread =
            poses
                .narrow(1, 0, 2)
                .square()
                .sum_dim_intlist([1].as_slice(), false, Kind::Float);
        assert!((spread.mean(Kind::Float).double_value(&[]) - 1.0).abs() < 1e-4);
    }

    #[test]
    fn relative_target_rotates_into_the_agents_frame() {
        let scene = tiny();
        let heads = PoseHeads::new(&scene, 8, 8, Device::Cpu);
        // Zero weights and biases: the loss is then the mean square of the target itself.
        tch::no_grad(|| {
            for (_, mut t) in heads.parameters() {
                let _ = t.zero_();
            }
        });
        let poses = scene.poses();
        let (s, g) = (0usize, poses.len() - 1);
        let p: Vec<f32> = Vec::try_from(normalised_poses(&scene).reshape([-1])).unwrap();
        let (dx, dz) = (p[3 * g] - p[3 * s], p[3 * g + 1] - p[3 * s + 1]);
        // A rotation keeps the distance, and the turn's cos² + sin² is 1.
        let expected = f64::from(dx * dx + dz * dz + 1.0) / 4.0;
        let zeros = Tensor::zeros([1, 8], (Kind::Float, Device::Cpu));
        let loss = heads
            .relative_loss(
                &zeros,
                &Tensor::from_slice(&[s as i64]),
                &Tensor::from_slice(&[g as i64]),
            )
            .double_value(&[]);
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
    }

    #[test]
    fn heads_fit_their_targets() {
        let scene = tiny();
        let heads = PoseHeads::new(&scene, 8, 8, Device::Cpu);
        let features = Tensor::randn([6, 8], (Kind::Float, Device::Cpu));
        let states = Tensor::from_slice(&[0i64, 1, 2, 3, 4, 5]);
        let goals = Tensor::from_slice(&[5i64, 4, 3, 2, 1, 0]);
        let mut optimizer = super::super::rmsprop::RmsProp::new(heads.parameters(), 0.99, 1e-5);
        let loss = |h: &PoseHeads| {
            h.relative_loss(&features, &states, &goals) + h.absolute_loss(&features, &states)
        };
        let first = loss(&heads).double_value(&[]);
        for _ in 0..300 {
            let l = loss(&heads);
            optimizer.zero_grad();
            l.backward();
            optimizer.step(1e-2);
        }
        let last = loss(&heads).double_value(&[]);
        assert!(last < first * 0.1, "pose loss {first} → {last}");
    }
}
