//! Frame augmentation (RAD, Laskin et al.; DrQ, Kostrikov et al.): the frames an update trains
//! the actor-critic on, the rollout's states and its goal images, are shifted by a few pixels
//! and jittered in brightness and contrast, one draw per sample, so that the policy cannot key
//! on one room's exact pixels. Acting in the rollout and evaluation see the frames as they are.
//! The draws come from a stream of their own, so a run with augmentation off draws nothing
//! more and a run with it on is reproducible under its seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use crate::domain::AidsConfig;

/// Draws and applies one augmentation per sample.
pub(super) struct Augment {
    shift: i64,
    brightness: f64,
    contrast: f64,
    rng: ChaCha8Rng,
}

impl Augment {
    /// The aid as `aids` configures it, drawing from `seed`; `None` when it is off.
    pub(super) fn new(aids: &AidsConfig, seed: u64) -> Option<Augment> {
        aids.augments().then(|| Augment {
            shift: i64::from(aids.augment_shift),
            brightness: aids.augment_brightness,
            contrast: aids.augment_contrast,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// `frames` `[B, C, R, R]` (floats in [0, 1]) each shifted by up to `augment_shift` pixels
    /// in each direction (edges replicated), its contrast scaled by 1 ± `augment_contrast`
    /// about its mean and `augment_brightness` added or taken away, clamped to [0, 1]. The C
    /// frames of a sample (a stack, or a goal image repeated) share its draw.
    pub(super) fn apply(&mut self, frames: &Tensor) -> Tensor {
        let size = frames.size();
        let (batch, channels, rows, cols) = (size[0], size[1], size[2], size[3]);
        let device = frames.device();
        let n = batch as usize;
        let mut out = frames.shallow_clone();
        if self.shift > 0 {
            let s = self.shift;
            let dy: Vec<i64> = (0..n).map(|_| self.rng.gen_range(0..=2 * s)).collect();
            let dx: Vec<i64> = (0..n).map(|_| self.rng.gen_range(0..=2 * s)).collect();
            let offsets = |d: &[i64], length: i64| {
                Tensor::from_slice(d).to_device(device).view([batch, 1])
                    + Tensor::arange(length, (Kind::Int64, device)).view([1, length])
            };
            let padded = out.pad([s, s, s, s], "replicate", None);
            let row_index = offsets(&dy, rows)
                .view([batch, 1, rows, 1])
                .expand([batch, channels, rows, cols + 2 * s], false);
            let cropped_rows = padded.gather(2, &row_index, false);
            let col_index = offsets(&dx, cols)
                .view([batch, 1, 1, cols])
                .expand([batch, channels, rows, cols], false);
            out = cropped_rows.gather(3, &col_index, false);
        }
        if self.contrast > 0.0 {
            let c = self.contrast;
            let scale: Vec<f32> = (0..n)
                .map(|_| self.rng.gen_range(1.0 - c..=1.0 + c) as f32)
                .collect();
            let scale = Tensor::from_slice(&scale)
                .to_device(device)
                .view([batch, 1, 1, 1]);
            let mean = out.mean_dim([1i64, 2, 3].as_slice(), true, Kind::Float);
            out = (&out - &mean) * scale + mean;
        }
        if self.brightness > 0.0 {
            let b = self.brightness;
            let offset: Vec<f32> = (0..n).map(|_| self.rng.gen_range(-b..=b) as f32).collect();
            let offset = Tensor::from_slice(&offset)
                .to_device(device)
                .view([batch, 1, 1, 1]);
            // Not `+=`: `out` may still share the caller's (possibly expanded) frames.
            out = out.g_add(&offset);
        }
        if self.contrast > 0.0 || self.brightness > 0.0 {
            out = out.clamp(0.0, 1.0);
        }
        out
    }
}

/// `frames` through `augment`, or unchanged when there is none.
pub(super) fn frames(augment: Option<&mut Augment>, frames: Tensor) -> Tensor {
    match augment {
        Some(augment) => augment.apply(&frames),
        None => frames,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn aids(shift: u32, brightness: f64, contrast: f64) -> AidsConfig {
        AidsConfig {
            augment_shift: shift,
            augment_brightness: brightness,
            augment_contrast: contrast,
            ..AidsConfig::default()
        }
    }

    /// Eight distinct 2-frame stacks of 12 px with structure in them (a ramp plus a square).
    fn stacks() -> Tensor {
        let ramp = Tensor::arange(12 * 12, (Kind::Float, tch::Device::Cpu)).view([1, 1, 12, 12])
            / (12.0 * 12.0);
        let shifts = Tensor::arange(16, (Kind::Float, tch::Device::Cpu)).view([8, 2, 1, 1]) / 32.0;
        (ramp + shifts).clamp(0.0, 1.0)
    }

    #[test]
    fn off_is_no_aid_and_the_default() {
        assert!(Augment::new(&AidsConfig::default(), 1).is_none());
        assert!(Augment::new(&aids(0, 0.0, 0.0), 1).is_none());
        let x = stacks();
        assert!(frames(None, x.shallow_clone()).equal(&x));
    }

    #[test]
    fn the_same_seed_augments_alike_and_another_seed_otherwise() {
        let x = stacks();
        let config = aids(3, 0.2, 0.3);
        let run = |seed: u64| {
            let mut augment = Augment::new(&config, seed).unwrap();
            // Two calls: the stream moves on between minibatches.
            (augment.apply(&x), augment.apply(&x))
        };
        let (a1, a2) = run(7);
        let (b1, b2) = run(7);
        assert!(a1.equal(&b1) && a2.equal(&b2), "same seed, same frames");
        assert!(!a1.equal(&a2), "the next minibatch draws anew");
        let (c1, _) = run(8);
        assert!(!a1.equal(&c1), "another seed, other frames");
        assert_eq!(a1.size(), x.size());
        let (low, high) = (a1.min().double_value(&[]), a1.max().double_value(&[]));
        assert!((0.0..=1.0).contains(&low) && (0.0..=1.0).contains(&high));
        assert!(!a1.equal(&x), "augmented frames differ from the input");
    }

    #[test]
    fn a_shift_moves_every_frame_of_a_sample_by_the_same_whole_pixels() {
        let x = stacks();
        let mut augment = Augment::new(&aids(2, 0.0, 0.0), 3).unwrap();
        let y = augment.apply(&x);
        // The inside of a shifted frame is the input's, displaced: find each sample's shift.
        for b in 0..8 {
            let found = (-2i64..=2)
                .flat_map(|dy| (-2i64..=2).map(move |dx| (dy, dx)))
                .find(|&(dy, dx)| {
                    let inside = |t: &Tensor, oy: i64, ox: i64| {
                        t.get(b).narrow(1, 2 + oy, 8).narrow(2, 2 + ox, 8)
                    };
                    inside(&y, 0, 0).equal(&inside(&x, dy, dx))
                });
            assert!(
                found.is_some(),
                "sample {b} is a whole-pixel shift of its input"
            );
        }
        // Pixel values are only moved, never changed, by a shift alone.
        let (low, high) = (y.min().double_value(&[]), y.max().double_value(&[]));
        assert!(low >= x.min().double_value(&[]) && high <= x.max().double_value(&[]));
    }
}
