//! Where tensors live and how many threads libtorch may use.
//!
//! The wheel hausr links against carries CUDA; the device is picked at run time so the same
//! binary trains on a laptop CPU and on a GPU.

use crate::domain::DeviceChoice;

impl DeviceChoice {
    /// Resolves to a concrete device: `auto` takes the first GPU when there is one.
    pub fn resolve(self) -> anyhow::Result<tch::Device> {
        match self {
            DeviceChoice::Cpu => Ok(tch::Device::Cpu),
            DeviceChoice::Cuda if tch::Cuda::is_available() => Ok(tch::Device::Cuda(0)),
            DeviceChoice::Cuda => {
                anyhow::bail!("--device cuda was asked for, but no CUDA device is available")
            }
            DeviceChoice::Auto => Ok(tch::Device::cuda_if_available()),
        }
    }
}

/// Sets libtorch's intra-op thread count. Intra-op parallelism is process-wide in libtorch, so
/// whoever owns the process (CLI command, server start-up) calls this once, deliberately: on a
/// 2-core machine one training worker wants both cores, while a server sharing them with `/act`
/// wants fewer per worker.
pub fn set_torch_threads(threads: usize) {
    static INTEROP: std::sync::Once = std::sync::Once::new();
    tch::set_num_threads(threads.max(1) as i32);
    // libtorch refuses to change the inter-op pool once it has been used, so set it once; hausr
    // never runs independent ops in parallel inside one graph, so one inter-op thread suffices.
    INTEROP.call_once(|| tch::set_num_interop_threads(1));
}

/// Cores this process may use.
pub fn available_cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}
