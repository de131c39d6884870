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
//!
//! The parameters it steps, their gradients and their state live in three flat buffers, each
//! parameter a view of its span: a minibatch's step is a handful of operations over all of
//! them rather than a dozen per parameter, and the group's gradient exchange copies one
//! buffer. A parameter no backward pass reached has a zero gradient, as in torch's RMSprop,
//! so its mean square decays.

use tch::{Kind, Tensor};

pub struct RmsProp {
    params: Vec<(String, Tensor)>,
    square_avg: Vec<Tensor>,
    /// Each parameter's learning rate as a share of the one `step` is given.
    rate_shares: Vec<f64>,
    decay: f64,
    epsilon: f64,
    /// Built at the first use, after the rate shares are known; `None` when no parameter
    /// learns.
    flat: Option<Option<Flat>>,
}

/// The learning parameters (rate share above zero, requiring gradients), side by side.
struct Flat {
    params: Tensor,
    grads: Tensor,
    square_avg: Tensor,
    /// Per element, when the learning parameters' shares differ from 1.
    rate_shares: Option<Tensor>,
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
            flat: None,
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
        self.flat = None;
    }

    /// Moves the learning parameters, their gradients and their state into flat buffers, each
    /// tensor becoming a view of its span (`set_data` keeps the variable, so the model's
    /// store sees the same weights).
    fn flatten(&mut self) -> Option<Flat> {
        let learning: Vec<usize> = (0..self.params.len())
            .filter(|&i| self.rate_shares[i] > 0.0 && self.params[i].1.requires_grad())
            .collect();
        let first = &self.params[*learning.first()?].1;
        let options = (first.kind(), first.device());
        let total: i64 = learning
            .iter()
            .map(|&i| self.params[i].1.numel() as i64)
            .sum();
        // Every gradient must exist before it can become a view; a zero backward pass
        // creates the ones no pass has reached yet.
        tch::with_grad(|| {
            let zero = learning
                .iter()
                .map(|&i| self.params[i].1.sum(Kind::Float) * 0.0)
                .fold(Tensor::zeros([], (Kind::Float, options.1)), |a, b| a + b);
            zero.backward();
        });
        let flat = Flat {
            params: Tensor::zeros([total], options),
            grads: Tensor::zeros([total], options),
            square_avg: Tensor::zeros([total], options),
            rate_shares: learning
                .iter()
                .any(|&i| self.rate_shares[i] != 1.0)
                .then(|| Tensor::ones([total], options)),
        };
        tch::no_grad(|| {
            let mut offset = 0;
            for &i in &learning {
                let param = &mut self.params[i].1;
                let shape = param.size();
                let numel = param.numel() as i64;
                let span = |buffer: &Tensor| buffer.narrow(0, offset, numel).view(shape.as_slice());
                let mut weights = span(&flat.params);
                weights.copy_(param);
                param.set_data(&weights);
                let mut grad = span(&flat.grads);
                grad.copy_(&param.grad());
                param.grad().set_data(&grad);
                let mut state = span(&flat.square_avg);
                state.copy_(&self.square_avg[i]);
                self.square_avg[i] = state;
                if let Some(shares) = &flat.rate_shares {
                    let _ = span(shares).fill_(self.rate_shares[i]);
                }
                offset += numel;
            }
        });
        Some(flat)
    }

    fn flat(&mut self) -> Option<&Flat> {
        if self.flat.is_none() {
            self.flat = Some(self.flatten());
        }
        self.flat.as_ref().and_then(Option::as_ref)
    }

    pub fn zero_grad(&mut self) {
        if let Some(flat) = self.flat() {
            let _ = flat.grads.shallow_clone().zero_();
        }
    }

    /// Every learning parameter's gradient, side by side (a view, for the group's exchange);
    /// `None` when no parameter learns.
    pub fn gradient(&mut self) -> Option<Tensor> {
        self.flat().map(|flat| flat.grads.shallow_clone())
    }

    /// Global L2 norm of the gradients before clipping; scales them down to `max_norm` when
    /// above it (`max_norm <= 0` disables clipping).
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        let Some(flat) = self.flat() else {
            return 0.0;
        };
        let mut grads = flat.grads.shallow_clone();
        let norm = tch::no_grad(|| grads.norm().double_value(&[]));
        if max_norm > 0.0 && norm > max_norm {
            let scale = max_norm / (norm + 1e-6);
            tch::no_grad(|| {
                let _ = grads.g_mul_scalar_(scale);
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
        let decay = self.decay;
        let epsilon = self.epsilon;
        let Some(flat) = self.flat() else {
            return;
        };
        tch::no_grad(|| {
            let (mut params, grads) = (flat.params.shallow_clone(), &flat.grads);
            let mut ms = flat.square_avg.shallow_clone();
            let _ = ms.g_mul_scalar_(decay);
            let _ = ms.addcmul_(grads, &grads.g_mul_scalar(1.0 - decay));
            // p + g / (−sqrt(ms + ε) / lr) = p − lr·g / sqrt(ms + ε)
            let mut denominator = ms.g_add_scalar(epsilon);
            let _ = denominator.sqrt_();
            let _ = denominator.g_mul_scalar_(-1.0 / learning_rate);
            if let Some(shares) = &flat.rate_shares {
                let _ = denominator.g_div_(shares);
            }
            let _ = params.addcdiv_(grads, &denominator);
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
            // In place: the learning parameters' state is a view of the flat buffer.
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

    /// The flat buffers give the formula's step for every parameter, step after step: the
    /// backward passes accumulate into the views, and the store's variables are the views.
    #[test]
    fn flat_steps_follow_the_formula_for_every_parameter() {
        let (decay, epsilon, rate) = (0.9, 1e-3, 0.05);
        let a = Tensor::from_slice(&[1.0f32, -2.0, 0.5, 3.0])
            .view([2, 2])
            .set_requires_grad(true);
        let b = Tensor::from_slice(&[0.25f32, 4.0, -1.0]).set_requires_grad(true);
        let mut opt = RmsProp::new(
            vec![
                ("a".into(), a.shallow_clone()),
                ("b".into(), b.shallow_clone()),
            ],
            decay,
            epsilon,
        );
        let values = |t: &Tensor| Vec::<f64>::try_from(t.view([-1]).to_kind(Kind::Double)).unwrap();
        let (mut pa, mut pb) = (values(&a), values(&b));
        let (mut ma, mut mb) = (vec![0.0; 4], vec![0.0; 3]);
        for _ in 0..3 {
            opt.zero_grad();
            // d/da of sum(a²) is 2a; d/db of sum(b³) is 3b².
            (a.square().sum(Kind::Float) + b.pow_tensor_scalar(3).sum(Kind::Float)).backward();
            let step = |p: &mut [f64], m: &mut [f64], grad: &dyn Fn(f64) -> f64| {
                for (p, m) in p.iter_mut().zip(m.iter_mut()) {
                    let g = grad(*p);
                    *m = decay * *m + (1.0 - decay) * g * g;
                    *p -= rate * g / (*m + epsilon).sqrt();
                }
            };
            step(&mut pa, &mut ma, &|p| 2.0 * p);
            step(&mut pb, &mut mb, &|p| 3.0 * p * p);
            opt.step(rate);
        }
        for (got, want) in values(&a)
            .iter()
            .chain(&values(&b))
            .zip(pa.iter().chain(&pb))
        {
            assert!((got - want).abs() < 1e-4, "{got} against {want}");
        }
        let state = opt.state();
        assert_eq!(values(&state[1].1).len(), 3);
        assert!((values(&state[1].1)[2] - mb[2]).abs() < 1e-3 * mb[2].max(1.0));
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
