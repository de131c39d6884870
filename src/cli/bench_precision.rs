//! `hausr bench precision`'s flags: a checkpoint's bf16 policy against its f32 one
//! ([`crate::bench::precision`] runs it).

use std::path::PathBuf;

use clap::Args;

use crate::bench::precision;
use crate::domain::DeviceChoice;

#[derive(Args)]
pub struct PrecisionBenchArgs {
    /// The checkpoint directory to read (a train, baseline or finetune checkpoint).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The scene to read it on (HDF5, .zip or .tar.gz), normally the one it was trained on.
    #[arg(long)]
    pub scene: PathBuf,
    #[arg(long, default_value = "cpu")]
    pub device: DeviceChoice,
    /// Write the report as JSON here too.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn run(args: PrecisionBenchArgs) -> anyhow::Result<()> {
    precision::print_run(
        &args.checkpoint,
        &args.scene,
        args.device,
        args.json.as_deref(),
    )
}
