//! Frame augmentation (RAD, Laskin et al.; DrQ, Kostrikov et al.): the frames an update trains
//! the actor-critic on, the rollout's states and its goal images, are turned by a few degrees
//! of yaw and pitch (the rotation-only homography of the view's pinhole, as a camera held a
//! little off turns its view), shifted by a few pixels and jittered in brightness and
//! contrast, one draw per sample, so that the policy cannot key
//! on one room's exact pixels. Acting in the rollout and evaluation see the frames as they are.
//! The draws come from a stream of their own, so a run with augmentation off draws nothing
//! more and a run with it on is reproducible under its seed.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use super::aid::{Aid, Setup};
use crate::domain::AidsConfig;
use crate::scene::Scene;

/// Mixed into the seed of the augmentation draws, so they leave the other streams as they are.
const AUGMENT_STREAM: u64 = 0x3c6e_f372_fe94_f82b;

/// The pinhole a scene's frames came from, as the square frames have it: the tangents of half
/// its horizontal and vertical fields of view (the frame is squashed, not cropped, to square).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Lens {
    tan_x: f64,
    tan_y: f64,
}

impl Lens {
    /// The lens of `scene`'s views (90° wide when the scene does not record its camera).
    pub(super) fn of(scene: &Scene) -> Lens {
        let fov = scene.camera().map_or(90.0, |c| f64::from(c.fov_degrees));
        let (width, height) = scene.view_size();
        let tan_x = (fov.to_radians() / 2.0).tan();
        Lens {
            tan_x,
            tan_y: tan_x * f64::from(height) / f64::from(width),
        }
    }

    /// Where each output pixel of a frame turned by `yaw` and `pitch` (radians) reads its
    /// input: `[size, size, 2]` grid coordinates in [-1, 1] (x right, y down, pixel centres, as
    /// `grid_sampler` takes them with `align_corners` off), row-major.
    fn turned_grid(&self, yaw: f64, pitch: f64, size: i64, out: &mut Vec<f32>) {
        let (sy, cy) = yaw.sin_cos();
        let (sp, cp) = pitch.sin_cos();
        // The input ray of an output ray d is Rᵀ d, R = R_yaw · R_pitch (camera x right, y
        // down, z forward).
        let rows = [
            [cy, sy * sp, sy * cp],
            [0.0, cp, -sp],
            [-sy, cy * sp, cy * cp],
        ];
        for i in 0..size {
            let v = (2 * i + 1) as f64 / size as f64 - 1.0;
            for j in 0..size {
                let u = (2 * j + 1) as f64 / size as f64 - 1.0;
                let d = [u * self.tan_x, v * self.tan_y, 1.0];
                let r = |k: usize| rows[0][k] * d[0] + rows[1][k] * d[1] + rows[2][k] * d[2];
                let (x, y, z) = (r(0), r(1), r(2).max(1e-6));
                out.push((x / z / self.tan_x) as f32);
                out.push((y / z / self.tan_y) as f32);
            }
        }
    }
}

/// Draws and applies one augmentation per sample.
pub(super) struct Augment {
    /// Largest yaw and pitch a frame is turned by, radians, and the lens it turns with.
    rotation: f64,
    lens: Lens,
    shift: i64,
    brightness: f64,
    contrast: f64,
    rng: ChaCha8Rng,
}

impl Augment {
    /// The aid as `aids` configures it for frames of `lens`, drawing from `seed`; `None` when
    /// it is off.
    pub(super) fn new(aids: &AidsConfig, lens: Lens, seed: u64) -> Option<Augment> {
        aids.augments().then(|| Augment {
            rotation: aids.augment_rotation.to_radians(),
            lens,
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
        if self.rotation > 0.0 {
            let a = self.rotation;
            let mut grid = Vec::with_capacity(n * (rows * cols * 2) as usize);
            for _ in 0..n {
                let (yaw, pitch) = (self.rng.gen_range(-a..=a), self.rng.gen_range(-a..=a));
                self.lens.turned_grid(yaw, pitch, rows, &mut grid);
            }
            let grid = Tensor::from_slice(&grid)
                .view([batch, rows, cols, 2])
                .to_device(device);
            // Edges replicated, as the shift does: a turned view shows no black border.
            out = out.contiguous().grid_sampler(&grid, 0, 1, false);
        }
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

/// The augmentation aid, when the job augments (`AidsConfig::augments`), drawing from the
/// learner's seed mixed with a stream of its own.
pub(super) fn aid(setup: &Setup) -> anyhow::Result<Option<Box<dyn Aid>>> {
    let plan = setup.plan;
    let lens = Lens::of(&plan.house.rooms[0].room.scene);
    let augment = Augment::new(&plan.config.aids, lens, setup.seed ^ AUGMENT_STREAM);
    Ok(augment.map(|augment| Box::new(augment) as Box<dyn Aid>))
}

impl Aid for Augment {
    fn frames(&mut self, frames: Tensor) -> Tensor {
        self.apply(&frames)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LENS: Lens = Lens {
        tan_x: 1.0,
        tan_y: 0.75,
    };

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
        assert!(Augment::new(&AidsConfig::default(), LENS, 1).is_none());
        assert!(Augment::new(&aids(0, 0.0, 0.0), LENS, 1).is_none());
    }

    #[test]
    fn the_same_seed_augments_alike_and_another_seed_otherwise() {
        let x = stacks();
        let config = aids(3, 0.2, 0.3);
        let run = |seed: u64| {
            let mut augment = Augment::new(&config, LENS, seed).unwrap();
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
        let mut augment = Augment::new(&aids(2, 0.0, 0.0), LENS, 3).unwrap();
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

    #[test]
    fn a_turn_reads_the_view_where_the_pinhole_says() {
        // No turn reads every pixel at its own centre.
        let mut grid = Vec::new();
        LENS.turned_grid(0.0, 0.0, 4, &mut grid);
        let centres = [-0.75f32, -0.25, 0.25, 0.75];
        for (k, xy) in grid.chunks(2).enumerate() {
            assert_eq!([xy[0], xy[1]], [centres[k % 4], centres[k / 4]]);
        }
        // A yaw of 10° reads the centre ray from tan 10° / tan 45° to the side (0.176 of the
        // half width), and rows stay level at the centre row; pitch moves rows alike.
        let (yaw, pitch) = (10f64.to_radians(), 4f64.to_radians());
        for (turn, axis, half) in [((yaw, 0.0), 0, LENS.tan_x), ((0.0, pitch), 1, LENS.tan_y)] {
            let mut grid = Vec::new();
            LENS.turned_grid(turn.0, turn.1, 101, &mut grid);
            let centre = &grid[(50 * 101 + 50) * 2..][..2];
            let angle = if axis == 0 { yaw } else { pitch };
            let expected = (angle.tan() / half) as f32;
            assert!(
                (centre[axis].abs() - expected).abs() < 1e-4,
                "{centre:?} {expected}"
            );
            assert!(centre[1 - axis].abs() < 1e-6, "{centre:?}");
        }
    }

    #[test]
    fn turned_frames_keep_their_range_and_draw_per_sample() {
        // Eight 2-frame stacks whose second frame is the first plus 0.1, nowhere clamped.
        let ramp = Tensor::arange(12 * 12, (Kind::Float, tch::Device::Cpu)).view([1, 1, 12, 12])
            / (2.0 * 12.0 * 12.0);
        let offsets = Tensor::arange(16, (Kind::Float, tch::Device::Cpu)).view([8, 2, 1, 1]);
        let x = ramp + (offsets.remainder(2) * 0.1) + offsets.floor_divide_scalar(2) * 0.03;
        let config = AidsConfig {
            augment_rotation: 5.0,
            ..AidsConfig::default()
        };
        let mut augment = Augment::new(&config, LENS, 4).expect("a turn is an augmentation");
        let y = augment.apply(&x);
        assert_eq!(y.size(), x.size());
        let (low, high) = (y.min().double_value(&[]), y.max().double_value(&[]));
        assert!(
            low >= x.min().double_value(&[]) - 1e-6 && high <= x.max().double_value(&[]) + 1e-6
        );
        assert!(!y.equal(&x));
        // The two frames of a sample turn alike: their difference, a constant in the input,
        // stays that constant (border reads included).
        let difference = y.select(1, 1) - y.select(1, 0);
        assert!(difference.allclose(&(difference.ones_like() * 0.1), 1e-5, 1e-5, false));
        // A flat frame stays flat.
        let flat = Tensor::full([2, 1, 12, 12], 0.4, (Kind::Float, tch::Device::Cpu));
        assert!(augment.apply(&flat).allclose(&flat, 1e-6, 1e-6, false));
    }
}
