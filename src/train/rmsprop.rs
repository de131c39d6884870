//! RMSProp in TensorFlow's form, the optimizer of the authors' A3C code:
//!
//! ```text
//! ms ← decay·ms + (1 − decay)·g²
//! p  ← p − lr · g / sqrt(ms + ε)
//! ```
//!
//! ε sits *inside* the square root. torch's `RMSprop` adds ε outside (`g / (sqrt(ms) + ε)`),
//! where the paper's ε = 0.1 dwarfs gradients of the size these networks see and training
//! stalls (see `docs/training.md`). `ms` starts at zero, as in current TensorFlow.

use tch::Tensor;

pub struct RmsProp {
    params: Vec<(String, Tensor)>,
    square_avg: Vec<Tensor>,
    /// Each parameter's learning rate as a share of the one `step` is given.
    rate_shares: Vec<f64>,
    decay: f64,
    epsilon: f64,
}

impl RmsProp {
    /// Optimizes `params` (name, variable), which must require gradients.
    pub fn new(params: Vec<(String, Tensor)>, decay: f64, epsilon: f64) -> RmsProp {
        let square_avg = params.iter().map(|(_, p)| p.zeros_like()).collect();
        RmsProp {
            rate_shares: vec![1.0; params.len()],
            params,
            square_avg,
            decay,
            epsilon,
        }
    }

    /// Sets each parameter's share of the learning rate to `share(name)`. A parameter at 0
    /// stops requiring gradients (no backward pass reaches it) but keeps its state, which
    /// checkpoints still save.
    pub fn share_rates(&mut self, share: impl Fn(&str) -> f64) {
        for ((name, param), rate) in self.params.iter_mut().zip(&mut self.rate_shares) {
            *rate = share(name);
            if *rate == 0.0 {
                let _ = param.set_requires_grad(false);
            }
        }
    }

    pub fn zero_grad(&mut self) {
        for (_, param) in &mut self.params {
            param.zero_grad();
        }
    }

    /// Global L2 norm of the gradients before clipping; scales them down to `max_norm` when
    /// above it (`max_norm <= 0` disables clipping).
    pub fn clip_grad_norm(&self, max_norm: f64) -> f64 {
        let grads: Vec<Tensor> = self
            .params
            .iter()
            .map(|(_, p)| p.grad())
            .filter(Tensor::defined)
            .collect();
        if grads.is_empty() {
            return 0.0;
        }
        let norm = tch::no_grad(|| {
            // One reduction per gradient, no gradient-sized temporaries.
            let norms: Vec<Tensor> = grads.iter().map(Tensor::norm).collect();
            Tensor::stack(&norms, 0).norm().double_value(&[])
        });
        if max_norm > 0.0 && norm > max_norm {
            let scale = max_norm / (norm + 1e-6);
            tch::no_grad(|| {
                for mut g in grads {
                    let _ = g.g_mul_scalar_(scale);
                }
            });
        }
        norm
    }

    pub fn step(&mut self, learning_rate: f64) {
        // The annealed rate reaches zero on the last update: nothing moves, and the update
        // below divides by it.
        if learning_rate == 0.0 {
            return;
        }
        tch::no_grad(|| {
            let parameters = self.params.iter_mut().zip(self.square_avg.iter_mut());
            for (((_, param), ms), &share) in parameters.zip(&self.rate_shares) {
                let grad = param.grad();
                if !grad.defined() || share == 0.0 {
                    continue;
                }
                // In place where libtorch allows: this runs for every parameter at every
                // minibatch, over millions of weights at the paper's sizes.
                let _ = ms.g_mul_scalar_(self.decay);
                let _ = ms.addcmul_(&grad, &grad.g_mul_scalar(1.0 - self.decay));
                // p + g / (−sqrt(ms + ε) / lr) = p − lr·g / sqrt(ms + ε)
                let mut denominator = ms.g_add_scalar(self.epsilon);
                let _ = denominator.sqrt_();
                let _ = denominator.g_mul_scalar_(-1.0 / (learning_rate * share));
                let _ = param.addcdiv_(&grad, &denominator);
            }
        });
    }

    /// Optimizer state under `rmsprop.<param name>` names, for checkpoints.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        self.params
            .iter()
            .zip(&self.square_avg)
            .map(|((name, _), ms)| (format!("rmsprop.{name}"), ms.shallow_clone()))
            .collect()
    }

    /// Restores state saved by [`state`](Self::state). Returns false (and keeps the fresh
    /// state) unless every parameter has a saved entry of the same shape.
    pub fn load_state(&mut self, saved: &[(String, Tensor)]) -> bool {
        let lookup: std::collections::HashMap<&str, &Tensor> =
            saved.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let mut matched = Vec::with_capacity(self.params.len());
        for ((name, _), ms) in self.params.iter().zip(&self.square_avg) {
            match lookup.get(format!("rmsprop.{name}").as_str()) {
                Some(t) if t.size() == ms.size() => matched.push(*t),
                _ => return false,
            }
        }
        tch::no_grad(|| {
            for (ms, saved) in self.square_avg.iter_mut().zip(matched) {
                ms.copy_(&saved.to_device(ms.device()));
            }
        });
        true
    }

    pub fn params(&self) -> &[(String, Tensor)] {
        &self.params
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epsilon_sits_inside_the_square_root() {
        let p = Tensor::from_slice(&[1.0f32]).set_requires_grad(true);
        let mut opt = RmsProp::new(vec![("p".into(), p.shallow_clone())], 0.99, 0.1);
        let loss = (&p * 0.01).sum(tch::Kind::Float);
        loss.backward();
        opt.step(1.0);
        // ms = 0.01 * 0.0001 = 1e-6; update = 0.01 / sqrt(1e-6 + 0.1)
        let expected = 1.0 - 0.01 / (1e-6f64 + 0.1).sqrt();
        assert!((p.double_value(&[0]) - expected).abs() < 1e-6);
    }

    #[test]
    fn a_share_of_the_rate_scales_the_step_and_zero_freezes() {
        let params: Vec<(String, Tensor)> = ["full", "half", "frozen"]
            .iter()
            .map(|name| {
                let p = Tensor::from_slice(&[1.0f32]).set_requires_grad(true);
                (name.to_string(), p)
            })
            .collect();
        let shared = params
            .iter()
            .map(|(n, p)| (n.clone(), p.shallow_clone()))
            .collect();
        let mut opt = RmsProp::new(shared, 0.99, 1e-5);
        opt.share_rates(|name| match name {
            "full" => 1.0,
            "half" => 0.5,
            _ => 0.0,
        });
        assert!(!params[2].1.requires_grad());
        let loss = params
            .iter()
            .map(|(_, p)| p * 3.0)
            .fold(Tensor::zeros([1], tch::kind::FLOAT_CPU), |a, b| a + b)
            .sum(tch::Kind::Float);
        loss.backward();
        opt.step(0.01);
        let moved = |i: usize| 1.0 - params[i].1.double_value(&[0]);
        assert!(moved(0) > 0.0);
        assert!((moved(1) - moved(0) / 2.0).abs() < 1e-6);
        assert_eq!(moved(2), 0.0);
        assert_eq!(opt.state().len(), 3, "a frozen parameter keeps its state");
    }
}
