//! The n-step quantities of Algorithm 2, as plain functions over a rollout of `T` steps of `M`
//! agents laid out `[T, M]` (time-major), so they can be checked against hand-computed values.

use tch::{Kind, Tensor};

/// Preallocated host buffers of one rollout, written in place step by step.
pub struct RolloutBuffers {
    pub steps: usize,
    pub agents: usize,
    /// `[T, M, 4]` frame-stack indices of s_t.
    pub stacks: Vec<i64>,
    /// `[T, M, 4]` frame-stack indices of the state each step arrived at (terminal included).
    pub next_stacks: Vec<i64>,
    /// `[T, M]`
    pub actions: Vec<i64>,
    pub rewards: Vec<f32>,
    /// 1.0 where the episode ended at that step.
    pub dones: Vec<f32>,
    /// `[T, M]` the goal state each step was taken towards.
    pub goals: Vec<usize>,
}

impl RolloutBuffers {
    pub fn new(steps: usize, agents: usize) -> RolloutBuffers {
        let stack = crate::env::STACK;
        RolloutBuffers {
            steps,
            agents,
            stacks: vec![0; steps * agents * stack],
            next_stacks: vec![0; steps * agents * stack],
            actions: vec![0; steps * agents],
            rewards: vec![0.0; steps * agents],
            dones: vec![0.0; steps * agents],
            goals: vec![0; steps * agents],
        }
    }
}

/// n-step discounted returns R_t = r_t + γ(1 − d_t)R_{t+1}, bootstrapped with V(s_T).
/// `rewards`, `dones`: `[T, M]`; `bootstrap`: `[M]`. Returns `[T, M]`.
pub fn n_step_returns(rewards: &[f32], dones: &[f32], bootstrap: &[f32], gamma: f32) -> Vec<f32> {
    let agents = bootstrap.len();
    let steps = rewards.len() / agents;
    let mut returns = vec![0.0; rewards.len()];
    let mut running = bootstrap.to_vec();
    for t in (0..steps).rev() {
        for (m, running) in running.iter_mut().enumerate() {
            let i = t * agents + m;
            *running = rewards[i] + gamma * (1.0 - dones[i]) * *running;
            returns[i] = *running;
        }
    }
    returns
}

/// n-step successor-feature targets, the ψ analogue of [`n_step_returns`]:
/// Ψ_t = φ(s_{t+1}) + γ(1 − d_t)Ψ_{t+1}, bootstrapped with ψ(s_T).
/// `phi_next`: `[T, M, d]`; `dones`: `[T, M]`; `bootstrap`: `[M, d]`. Returns `[T, M, d]`.
pub fn psi_targets(phi_next: &Tensor, dones: &Tensor, bootstrap: &Tensor, gamma: f64) -> Tensor {
    let steps = phi_next.size()[0];
    let mut running = bootstrap.shallow_clone();
    let mut targets = Vec::with_capacity(steps as usize);
    for t in (0..steps).rev() {
        let keep = (dones.get(t).neg() + 1.0).unsqueeze(-1) * gamma;
        running = phi_next.get(t) + keep * running;
        targets.push(running.shallow_clone());
    }
    targets.reverse();
    Tensor::stack(&targets, 0)
}

/// The successor-feature advantage of the paper,
/// Âψ_t = [φ(s_{t+1}) + γ(1 − d_t)ψ(s_{t+1}) − ψ(s_t)]ᵀ ω_g.
/// (The paper writes φ(s_t) for the transition feature φ(s_t, a_t, s_{t+1}), which its
/// Equation 3 approximates by φ(s_{t+1}); rewards are predicted from the arrival state.)
/// `phi_next`, `psi`, `psi_next`, `omega`: `[N, d]`; `dones`: `[N]`. Returns `[N]`.
pub fn psi_advantage(
    phi_next: &Tensor,
    psi: &Tensor,
    psi_next: &Tensor,
    dones: &Tensor,
    omega: &Tensor,
    gamma: f64,
) -> Tensor {
    let keep = (dones.neg() + 1.0).unsqueeze(-1) * gamma;
    let td = phi_next + keep * psi_next - psi;
    (td * omega).sum_dim_intlist([-1].as_slice(), false, Kind::Float)
}

/// The n-step form of Âψ, built like ÂV: (Ψ_t − ψ(s_t))ᵀ ω_g with Ψ_t the
/// [`psi_targets`] of the rollout, so φ along the whole rest of the rollout enters, and ψ only
/// at its end. With one step it is [`psi_advantage`]. Not the paper's (a `psi_advantage_n_step`
/// experiment). `targets`, `psi`, `omega`: `[N, d]`. Returns `[N]`.
pub fn psi_advantage_n_step(targets: &Tensor, psi: &Tensor, omega: &Tensor) -> Tensor {
    ((targets - psi) * omega).sum_dim_intlist([-1].as_slice(), false, Kind::Float)
}

/// ψ(s_{t+1}) for every step of a rollout, time-major `[T, M, d]`: the next row's ψ, and the
/// bootstrap ψ(s_T) after the last step. Where an episode ended the value is masked by
/// `1 − d_t` in every use, so the reset state standing in the next row is harmless.
pub fn shift_next(psi: &Tensor, bootstrap: &Tensor) -> Tensor {
    let steps = psi.size()[0];
    Tensor::cat(&[psi.narrow(0, 1, steps - 1), bootstrap.unsqueeze(0)], 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn n_step_returns_match_hand_computation() {
        // T = 3, M = 2; agent 1's episode ends at t = 1.
        let rewards = [-0.01, -0.01, -0.01, 1.0, -0.01, -0.01];
        let dones = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let bootstrap = [0.5, 0.2];
        let returns = n_step_returns(&rewards, &dones, &bootstrap, 0.9);
        let a0_t2 = -0.01 + 0.9 * 0.5;
        let a0_t1 = -0.01 + 0.9 * a0_t2;
        let a0_t0 = -0.01 + 0.9 * a0_t1;
        let a1_t2 = -0.01 + 0.9 * 0.2;
        let a1_t1 = 1.0;
        let a1_t0 = -0.01 + 0.9 * a1_t1;
        let expected = [a0_t0, a1_t0, a0_t1, a1_t1, a0_t2, a1_t2];
        for (got, want) in returns.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
    }

    #[test]
    fn psi_advantage_matches_hand_computation() {
        let phi_next = Tensor::from_slice(&[1.0f32, 0.0, 0.0, 1.0]).reshape([2, 2]);
        let psi = Tensor::from_slice(&[2.0f32, 1.0, 0.5, 0.5]).reshape([2, 2]);
        let psi_next = Tensor::from_slice(&[3.0f32, 1.0, 9.0, 9.0]).reshape([2, 2]);
        let dones = Tensor::from_slice(&[0.0f32, 1.0]);
        let omega = Tensor::from_slice(&[1.0f32, -1.0, 2.0, 0.5]).reshape([2, 2]);
        let adv = psi_advantage(&phi_next, &psi, &psi_next, &dones, &omega, 0.5);
        // row 0: td = [1 + 1.5 - 2, 0 + 0.5 - 1] = [0.5, -0.5]; · [1, -1] = 1.0
        // row 1: done, td = [0 - 0.5, 1 - 0.5] = [-0.5, 0.5]; · [2, 0.5] = -0.75
        let got: Vec<f32> = Vec::try_from(adv).unwrap();
        assert!(
            (got[0] - 1.0).abs() < 1e-6 && (got[1] + 0.75).abs() < 1e-6,
            "{got:?}"
        );
    }

    #[test]
    fn n_step_psi_advantage_of_one_step_is_the_one_step_advantage() {
        // T = 1, M = 2, d = 2: the targets are φ(s_1) + γ(1 − d)ψ(s_1) exactly.
        let phi_next = Tensor::from_slice(&[1.0f32, 0.0, 0.0, 1.0]).reshape([1, 2, 2]);
        let psi = Tensor::from_slice(&[2.0f32, 1.0, 0.5, 0.5]).reshape([2, 2]);
        let bootstrap = Tensor::from_slice(&[3.0f32, 1.0, 9.0, 9.0]).reshape([2, 2]);
        let dones = Tensor::from_slice(&[0.0f32, 1.0]).reshape([1, 2]);
        let omega = Tensor::from_slice(&[1.0f32, -1.0, 2.0, 0.5]).reshape([2, 2]);
        let targets = psi_targets(&phi_next, &dones, &bootstrap, 0.5).reshape([2, 2]);
        let n_step: Vec<f32> = Vec::try_from(psi_advantage_n_step(&targets, &psi, &omega)).unwrap();
        // the hand-computed values of `psi_advantage_matches_hand_computation`
        assert!(
            (n_step[0] - 1.0).abs() < 1e-6 && (n_step[1] + 0.75).abs() < 1e-6,
            "{n_step:?}"
        );
    }

    #[test]
    fn n_step_psi_advantage_sums_the_discounted_features_of_the_rollout() {
        // T = 2, M = 1, d = 1, no episode end: Ψ_0 = φ_1 + γφ_2 + γ²ψ(s_2).
        let phi_next = Tensor::from_slice(&[1.0f32, 2.0]).reshape([2, 1, 1]);
        let dones = Tensor::from_slice(&[0.0f32, 0.0]).reshape([2, 1]);
        let bootstrap = Tensor::from_slice(&[4.0f32]).reshape([1, 1]);
        let targets = psi_targets(&phi_next, &dones, &bootstrap, 0.5).reshape([2, 1]);
        let psi = Tensor::from_slice(&[1.0f32, 3.0]).reshape([2, 1]);
        let omega = Tensor::from_slice(&[2.0f32, 2.0]).reshape([2, 1]);
        let got: Vec<f32> = Vec::try_from(psi_advantage_n_step(&targets, &psi, &omega)).unwrap();
        // t=0: (1 + 0.5·2 + 0.25·4 − 1)·2 = 4; t=1: (2 + 0.5·4 − 3)·2 = 2
        assert_eq!(got, vec![4.0, 2.0]);
    }

    #[test]
    fn psi_targets_discount_and_stop_at_episode_ends() {
        // T = 2, M = 1, d = 1
        let phi_next = Tensor::from_slice(&[1.0f32, 2.0]).reshape([2, 1, 1]);
        let dones = Tensor::from_slice(&[0.0f32, 1.0]).reshape([2, 1]);
        let bootstrap = Tensor::from_slice(&[100.0f32]).reshape([1, 1]);
        let targets: Vec<f32> =
            Vec::try_from(psi_targets(&phi_next, &dones, &bootstrap, 0.5).reshape([-1])).unwrap();
        // t=1 ends: 2; t=0: 1 + 0.5 * 2 = 2
        assert_eq!(targets, vec![2.0, 2.0]);
    }
}
