//! The batch sizes a forward runs at.

/// The batch size a batch of `requests` runs at: the next of a few fixed sizes (multiples of 4
/// up to 64, of 32 beyond), the extra rows padding. oneDNN compiles kernels for each new input
/// shape, and with every size possible those compilations kept stalling every client through a
/// run (docs/serving.md); with a fixed set, the inference thread's warm-up compiles them all
/// when the model loads.
pub fn batch_bucket(requests: usize) -> usize {
    match requests {
        0..=2 => requests.max(1),
        3..=64 => requests.div_ceil(4) * 4,
        _ => requests.div_ceil(32) * 32,
    }
}
