//! `hausr bench precision`: a checkpoint's bf16 policy against its f32 one (see
//! [`crate::bench::precision`]).

use std::path::PathBuf;

use clap::Args;

use crate::bench::precision;
use crate::domain::DeviceChoice;
use crate::infer::Precision;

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
    let scene = crate::scene::Scene::load(&args.scene)?;
    let report = precision::run(
        &args.checkpoint,
        &scene,
        Precision::Bf16,
        args.device.resolve()?,
    )?;
    print!("{}", report.table());
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)?;
    }
    Ok(())
}
