//! `hausr scene from-capture`: a scene from a walk-through capture.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, ValueEnum};

use crate::scene::archive::Limits;
use crate::scene::capture::{self, BuildOptions, Connect};
use crate::scene::SceneError;

#[derive(Clone, Copy, ValueEnum)]
pub enum ConnectArg {
    /// Walked edges, and those whose space depth or points show free.
    Free,
    /// As `free`, and also those the capture shows nothing between, wall or no wall.
    Evidence,
    /// Only the edges the walk crossed.
    Walked,
}

#[derive(Args)]
pub struct FromCaptureArgs {
    /// The capture: a folder, zip or tar.gz holding a nerfstudio `transforms.json`, a COLMAP
    /// model (`sparse/N/`, with `images/`) or a robot log `poses.csv`, with its images.
    pub path: PathBuf,
    /// Where to write the scene (.zip, .tar.gz or .h5).
    #[arg(short, long)]
    pub output: PathBuf,
    /// The scene's name [default: the capture's file or folder name].
    #[arg(long)]
    pub name: Option<String>,
    /// Cell size, metres.
    #[arg(long, default_value_t = 0.5)]
    pub grid: f64,
    /// Metres per unit of the capture (required for COLMAP unless --camera-height and floor
    /// points give it) [default: 1 for nerfstudio and odometry].
    #[arg(long)]
    pub meters_per_unit: Option<f64>,
    /// The camera's height above the floor, metres: scales a capture whose floor is measured,
    /// and places an odometry log's camera when it has no `height` column.
    #[arg(long)]
    pub camera_height: Option<f64>,
    /// Yaw of the grid's axes, degrees [default: fitted to the frames].
    #[arg(long, allow_hyphen_values = true)]
    pub grid_yaw: Option<f64>,
    /// Origin of the grid, `X,Z` metres along its axes [default: fitted].
    #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
    pub grid_origin: Option<[f64; 2]>,
    /// Horizontal field of view of the views (the robot's camera), degrees: crops the capture
    /// [default: the capture's].
    #[arg(long)]
    pub fov: Option<f64>,
    /// Downward tilt of the views, degrees [default: the capture's median].
    #[arg(long, allow_hyphen_values = true)]
    pub tilt: Option<f64>,
    #[arg(long, default_value_t = 400)]
    pub width: u32,
    #[arg(long, default_value_t = 300)]
    pub height: u32,
    /// Largest distance of a chosen frame from its cell's centre, in cells.
    #[arg(long, default_value_t = 0.3)]
    pub max_offset: f64,
    /// Largest heading error of a chosen frame, degrees.
    #[arg(long, default_value_t = 15.0)]
    pub max_heading_error: f64,
    /// Which neighbouring cells are linked.
    #[arg(long, value_enum, default_value = "free")]
    pub connect: ConnectArg,
    /// Most views a state keeps: its best and the nearest other frames of its cell and
    /// heading, which training draws from and goal matching compares with (1: the best alone).
    #[arg(long, default_value_t = 4)]
    pub max_views: usize,
    /// Horizontal field of view of an odometry log's camera, degrees, when it has no
    /// `camera.json`.
    #[arg(long)]
    pub capture_fov: Option<f64>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_pair(text: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    match parts.as_slice() {
        [x, z] => Ok([
            x.parse().map_err(|e| format!("{x:?}: {e}"))?,
            z.parse().map_err(|e| format!("{z:?}: {e}"))?,
        ]),
        _ => Err(format!("{text:?}: expected X,Z")),
    }
}

impl FromCaptureArgs {
    pub fn options(&self) -> BuildOptions {
        BuildOptions {
            name: self.name.clone(),
            grid: self.grid,
            meters_per_unit: self.meters_per_unit,
            camera_height: self.camera_height,
            grid_yaw: self.grid_yaw,
            grid_origin: self.grid_origin,
            fov: self.fov,
            tilt: self.tilt,
            width: self.width,
            height: self.height,
            max_offset: self.max_offset,
            max_heading_error: self.max_heading_error,
            connect: match self.connect {
                ConnectArg::Free => Connect::Free,
                ConnectArg::Evidence => Connect::Evidence,
                ConnectArg::Walked => Connect::Walked,
            },
            max_views: self.max_views,
            capture_fov: self.capture_fov,
        }
    }
}

pub fn from_capture(args: &FromCaptureArgs) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let source = args.path.display().to_string();
    let files = if args.path.is_dir() {
        capture::files_from_dir(&args.path)?
    } else {
        let bytes = std::fs::read(&args.path).with_context(|| format!("reading {source}"))?;
        crate::scene::archive::read_files(&source, &bytes, &Limits::default())?
    };
    let options = args.options();
    let missing = capture::missing_options(&files, &options);
    if !missing.is_empty() {
        return Err(named_by_flags(SceneError::missing(&source, missing)));
    }
    let mut last = -1.0;
    let built = capture::build(&source, &files, &options, &mut |done, what| {
        if done - last >= 0.1 || done >= 1.0 {
            eprintln!("{:3.0}% {what}", done * 100.0);
            last = done;
        }
    })
    .map_err(named_by_flags)?;
    built.scene.save(&args.output)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&built.report)?);
    } else {
        println!("{}", built.report);
        println!(
            "wrote {} ({} states, {}×{} views) in {:.1} s",
            args.output.display(),
            built.scene.len(),
            args.width,
            args.height,
            started.elapsed().as_secs_f64()
        );
    }
    Ok(())
}

/// A build's refusal with the options it lacks named as this command's flags (the library
/// names them as fields, as the HTTP API's query parameters are).
fn named_by_flags(error: SceneError) -> anyhow::Error {
    match error {
        SceneError::MissingOptions { file, missing } => {
            let said: Vec<String> = missing
                .iter()
                .map(|m| m.message(|option| option.flag().to_owned()))
                .collect();
            anyhow::anyhow!("{file}: {}", said.join("; "))
        }
        other => other.into(),
    }
}
