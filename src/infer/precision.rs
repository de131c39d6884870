//! The numeric precision `/act` serves a model in, and the frames of one request prepared for
//! that precision before they are queued.
//!
//! bfloat16 is the default where the CPU computes it natively (AVX-512 BF16, and AMX on the
//! Xeons that have it), because there it is what lets many robots share few cores (measured
//! in docs/serving.md). Elsewhere, and on GPUs (fast enough in f32), the served policy is the
//! trained one to float rounding.

use std::sync::LazyLock;

use half::bf16;
use tch::{Device, Tensor};

use crate::nets::STACK;

/// The precision a model is served in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    F32,
    Bf16,
}

impl Precision {
    pub fn kind(self) -> tch::Kind {
        match self {
            Precision::F32 => tch::Kind::Float,
            Precision::Bf16 => tch::Kind::BFloat16,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }
}

/// The precision asked for (`--act-precision`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PrecisionChoice {
    /// bf16 on a CPU with native bfloat16 arithmetic (AVX-512 BF16 / AMX), f32 otherwise.
    #[default]
    Auto,
    /// The trained weights as they are: the served policy equals the trained one to float
    /// rounding.
    F32,
    /// Weights and activations in bfloat16 (π and V still come back as f32): π moves a little
    /// (`docs/serving.md` measures how much), so a greedy action can differ from the trained
    /// policy's where two actions are nearly tied.
    Bf16,
}

impl std::str::FromStr for PrecisionChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(PrecisionChoice::Auto),
            "f32" => Ok(PrecisionChoice::F32),
            "bf16" => Ok(PrecisionChoice::Bf16),
            other => Err(format!(
                "unknown precision '{other}': expected auto, f32 or bf16"
            )),
        }
    }
}

impl PrecisionChoice {
    pub fn resolve(self, device: Device) -> Precision {
        match self {
            PrecisionChoice::F32 => Precision::F32,
            PrecisionChoice::Bf16 => Precision::Bf16,
            PrecisionChoice::Auto if device == Device::Cpu && cpu_has_bf16() => Precision::Bf16,
            PrecisionChoice::Auto => Precision::F32,
        }
    }
}

/// Whether this CPU has native bfloat16 dot products (oneDNN then runs bf16 convolutions and
/// matrix products several times faster than f32; without them bf16 is emulated and slower).
pub fn cpu_has_bf16() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512bf16")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// One request's four frames as the model takes them: a host tensor `[R, R, 4]` (channels-last,
/// see [`crate::nets::channels_last`]), scaled to [0, 1] exactly as
/// [`crate::nets::frames_to_float`] scales, in the served precision. The request's own thread
/// prepares it before queueing, so the inference thread only stacks a batch of them: done
/// there, this conversion took a third of a bf16 batch's time.
#[derive(Debug)]
pub struct ModelFrames {
    tensor: Tensor,
    precision: Precision,
}

/// `x / 255` as `frames_to_float` computes it (an f32 product with the f32 of 1/255), per byte.
static UNIT_F32: LazyLock<[f32; 256]> = LazyLock::new(|| {
    let scale = (1.0f64 / 255.0) as f32;
    std::array::from_fn(|x| x as f32 * scale)
});
/// The same values rounded to bfloat16, as casting the f32 frames would round them.
static UNIT_BF16: LazyLock<[bf16; 256]> =
    LazyLock::new(|| std::array::from_fn(|x| bf16::from_f32(UNIT_F32[x])));

impl ModelFrames {
    /// `frames`: four `R×R` frames, oldest first (`4×R×R`, channel-major); callers check the
    /// length first (`InferenceService::act` answers a wrong one with a problem).
    pub fn prepare(frames: &[u8], resolution: u32, precision: Precision) -> ModelFrames {
        let side = i64::from(resolution);
        assert_eq!(
            frames.len() as i64,
            STACK * side * side,
            "four {resolution}×{resolution} frames"
        );
        let tensor = match precision {
            Precision::F32 => {
                let table = &*UNIT_F32;
                Tensor::from_slice(&interleave(frames, |x| table[x as usize]))
            }
            Precision::Bf16 => {
                let table = &*UNIT_BF16;
                // tch 0.26 tags `half::bf16` slices as Half (its `Element` impl says so); the
                // bits are bfloat16's, so reinterpret them (a no-op once tch tags them right).
                Tensor::from_slice(&interleave(frames, |x| table[x as usize]))
                    .view_dtype(precision.kind())
            }
        };
        ModelFrames {
            tensor: tensor.view([side, side, STACK]),
            precision,
        }
    }

    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// `[R, R, 4]`
    pub fn tensor(&self) -> &Tensor {
        &self.tensor
    }

    /// Values held (`4·R·R`).
    pub fn len(&self) -> usize {
        self.tensor.numel()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// `4×P` channel-major bytes → `P×4` pixel-major values. Written as zipped iterators over
/// the four channels so the loop has no bounds checks: an indexed version of it took a sixth of
/// the CPU of a server answering 64 clients.
fn interleave<T: Copy + Default>(frames: &[u8], convert: impl Fn(u8) -> T) -> Vec<T> {
    debug_assert_eq!(STACK, 4, "the interleave is written for four frames");
    let pixels = frames.len() / 4;
    let (c0, rest) = frames.split_at(pixels);
    let (c1, rest) = rest.split_at(pixels);
    let (c2, c3) = rest.split_at(pixels);
    let mut out = vec![T::default(); pixels * 4];
    for ((((pixel, a), b), c), d) in out
        .chunks_exact_mut(4)
        .zip(c0)
        .zip(c1)
        .zip(c2)
        .zip(&c3[..pixels])
    {
        pixel[0] = convert(*a);
        pixel[1] = convert(*b);
        pixel[2] = convert(*c);
        pixel[3] = convert(*d);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prepared_frames_equal_the_training_conversion_in_channels_last_order() {
        let r = 5i64;
        let bytes: Vec<u8> = (0..(STACK * r * r)).map(|i| (i * 37 % 256) as u8).collect();
        // Channels-last storage is NHWC order.
        let expected_storage: Vec<f32> = Vec::try_from(
            crate::nets::frames_from_u8(&bytes, 1, r, Device::Cpu)
                .permute([0, 2, 3, 1])
                .contiguous()
                .view([-1]),
        )
        .unwrap();
        let prepared = ModelFrames::prepare(&bytes, r as u32, Precision::F32);
        assert_eq!(prepared.tensor().size(), [r, r, STACK]);
        let values: Vec<f32> = Vec::try_from(prepared.tensor().view([-1])).unwrap();
        assert_eq!(values, expected_storage, "bitwise equal to frames_to_float");
        let half = ModelFrames::prepare(&bytes, r as u32, Precision::Bf16);
        assert_eq!(half.tensor().kind(), tch::Kind::BFloat16);
        let rounded: Vec<f32> =
            Vec::try_from(half.tensor().to_kind(tch::Kind::Float).view([-1])).unwrap();
        for (h, f) in rounded.iter().zip(&values) {
            assert_eq!(*h, bf16::from_f32(*f).to_f32());
        }
    }

    #[test]
    fn auto_is_f32_on_a_gpu_and_follows_the_cpu_otherwise() {
        assert_eq!(
            PrecisionChoice::Auto.resolve(Device::Cuda(0)),
            Precision::F32
        );
        let cpu = PrecisionChoice::Auto.resolve(Device::Cpu);
        assert_eq!(cpu == Precision::Bf16, cpu_has_bf16());
        assert_eq!(PrecisionChoice::F32.resolve(Device::Cpu), Precision::F32);
        assert_eq!(PrecisionChoice::Bf16.resolve(Device::Cpu), Precision::Bf16);
    }
}
