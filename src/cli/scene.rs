//! `hausr scene inspect|convert|generate|walk`.

use std::ops::RangeInclusive;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand};

use crate::scene::render::{self, rooms, Plan, RenderOptions};
use crate::scene::{inspect, Scene};

#[derive(Subcommand)]
pub enum SceneCommand {
    /// Print a scene's states, grid extent, view size, unreachable pairs and blocked moves.
    Inspect {
        file: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Convert a scene (HDF5, .zip, .tar.gz) to another of these formats (by the output's
    /// extension: .zip, .tar.gz, .h5).
    Convert { input: PathBuf, output: PathBuf },
    /// Render a scene from a floor plan with the built-in ray caster.
    ///
    /// `--layout random --seed K` draws a random room: its shape and size, walls, windows and
    /// doors, furniture, textures and lighting all come from the seed, so seeds 0..20 give
    /// twenty rooms to train on. Every random room has all its free cells connected and a
    /// free-cell count in `--cells` (four states per cell); the same seed and `--cells` give the
    /// same room and pixels. Its plan is printed, to read or to edit and pass as `--plan`.
    Generate(GenerateArgs),
    /// Build a scene from a walk-through capture (nerfstudio transforms.json, a COLMAP model,
    /// or a robot's poses.csv) and print how: frames used, cells, pose errors, links.
    FromCapture(super::capture::FromCaptureArgs),
    /// Render a capture of a generated room as a person with a phone would walk it: a
    /// depth-first walk over the free cells (a few left out), a slow turn in place at each,
    /// frames while walking between them, some exposure changes and motion blur, and tracked
    /// poses a little off the true ones. Written in the three capture layouts (nerfstudio,
    /// COLMAP in a random gauge, odometry) under DIR, with DIR/walk.json holding the truth.
    Walk(WalkArgs),
}

/// Capture layouts `scene walk` writes.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WalkFormat {
    All,
    Nerfstudio,
    Colmap,
    Odometry,
}

#[derive(Args)]
pub struct WalkArgs {
    /// Built-in floor plan (bathroom, kitchen, flat, tiny), or `random` for a room drawn from
    /// the seed.
    #[arg(long, default_value = render::DEFAULT_LAYOUT)]
    pub layout: String,
    /// Free cells of a random room, `MIN..MAX` (inclusive) or one number; only with
    /// `--layout random`. [default: 30..60]
    #[arg(long, value_parser = rooms::parse_free_cells)]
    pub cells: Option<RangeInclusive<usize>>,
    /// Draws the walk, its noise and COLMAP's gauge, and (as for `generate`) the palette and a
    /// random room.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 400)]
    pub width: u32,
    #[arg(long, default_value_t = 300)]
    pub height: u32,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = 90.0)]
    pub fov: f32,
    /// Degrees turned between frames of a turn in place (1 to 90).
    #[arg(long, default_value_t = 10.0)]
    pub yaw_step: f64,
    #[arg(long, value_enum, default_value_t = WalkFormat::All)]
    pub format: WalkFormat,
    /// Write COLMAP's model as .bin instead of .txt.
    #[arg(long)]
    pub colmap_binary: bool,
    /// The folder to write (must not exist, or be empty).
    #[arg(short, long)]
    pub output: PathBuf,
}

#[derive(Args)]
pub struct GenerateArgs {
    /// Built-in floor plan (bathroom, kitchen, flat, tiny), or `random` for a room drawn from
    /// the seed.
    #[arg(long, default_value = render::DEFAULT_LAYOUT, conflicts_with = "plan")]
    pub layout: String,
    /// Free cells of a random room, `MIN..MAX` (inclusive) or one number; only with
    /// `--layout random`. [default: 30..60, that is 120 to 240 states]
    #[arg(long, value_parser = rooms::parse_free_cells)]
    pub cells: Option<RangeInclusive<usize>>,
    /// An ASCII floor plan file, one character per 0.5 m cell (see docs/scene-format.md).
    #[arg(long)]
    pub plan: Option<PathBuf>,
    /// Picks colours, textures and lighting; for `--layout random` also the room itself.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value_t = 400)]
    pub width: u32,
    #[arg(long, default_value_t = 300)]
    pub height: u32,
    /// Where to write the scene (.zip, .tar.gz or .h5).
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn run(command: SceneCommand) -> anyhow::Result<()> {
    match command {
        SceneCommand::FromCapture(args) => super::capture::from_capture(&args)?,
        SceneCommand::Inspect { file, json } => {
            let scene = load_reporting(&file)?;
            let summary = inspect::summarize(&scene);
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                println!("{summary}");
            }
        }
        SceneCommand::Convert { input, output } => {
            let scene = load_reporting(&input)?;
            scene.save(&output)?;
            println!("wrote {} ({} states)", output.display(), scene.len());
        }
        SceneCommand::Generate(args) => {
            let started = std::time::Instant::now();
            let scene = generate(&args)?;
            scene.save(&args.output)?;
            if args.plan.is_none() && args.layout == render::rooms::RANDOM_LAYOUT {
                let cells = args.cells.clone().unwrap_or(rooms::DEFAULT_FREE_CELLS);
                print!("{}", render::rooms::random_plan(args.seed, cells)?);
            }
            println!(
                "wrote {} ({} states, {}×{} views, rendered in {:.1} s)",
                args.output.display(),
                scene.len(),
                args.width,
                args.height,
                started.elapsed().as_secs_f64()
            );
        }
        SceneCommand::Walk(args) => walk(&args)?,
    }
    Ok(())
}

fn walk(args: &WalkArgs) -> anyhow::Result<()> {
    use crate::scene::walk::{self, WalkFormats, WalkOptions};
    if !(args.yaw_step.is_finite() && (1.0..=90.0).contains(&args.yaw_step)) {
        anyhow::bail!("--yaw-step {}: it must be 1 to 90 degrees", args.yaw_step);
    }
    let plan = if args.layout == render::rooms::RANDOM_LAYOUT {
        render::rooms::random_plan(
            args.seed,
            args.cells.clone().unwrap_or(rooms::DEFAULT_FREE_CELLS),
        )?
    } else {
        if args.cells.is_some() {
            anyhow::bail!("--cells sizes a random room; it needs --layout random");
        }
        Plan::builtin(&args.layout).ok_or_else(|| render::RenderError::UnknownLayout {
            name: args.layout.clone(),
            known: render::layout_names().join(", "),
        })?
    };
    let options = WalkOptions {
        render: RenderOptions {
            width: args.width,
            height: args.height,
            seed: args.seed,
            fov_degrees: args.fov,
        },
        seed: args.seed,
        yaw_step_degrees: args.yaw_step,
    };
    let only = |f: WalkFormat| args.format == WalkFormat::All || args.format == f;
    let formats = WalkFormats {
        nerfstudio: only(WalkFormat::Nerfstudio),
        colmap: only(WalkFormat::Colmap),
        odometry: only(WalkFormat::Odometry),
        colmap_binary: args.colmap_binary,
    };
    let started = std::time::Instant::now();
    let summary = walk::write(&args.output, &args.layout, &plan, &options, formats)?;
    println!(
        "wrote {} ({}): {} frames at {}×{}, {} cells visited, {} skipped {:?}, in {:.1} s",
        args.output.display(),
        summary.formats.join(", "),
        summary.frames,
        args.width,
        args.height,
        summary.visited.len(),
        summary.skipped.len(),
        summary.skipped,
        started.elapsed().as_secs_f64()
    );
    if formats.colmap {
        println!(
            "COLMAP model in a random gauge: build it with --meters-per-unit {}",
            summary.colmap.meters_per_unit
        );
    }
    Ok(())
}

/// Loads a scene, telling the user when an HDF5 dump's stored distances disagree with its graph.
fn load_reporting(path: &std::path::Path) -> anyhow::Result<Scene> {
    let mut magic = [0u8; 8];
    let is_hdf5 = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut magic))
        .map(|n| {
            n == 8
                && crate::scene::SceneFormat::sniff(&magic) == Some(crate::scene::SceneFormat::Hdf5)
        })
        .unwrap_or(false);
    if is_hdf5 {
        let (scene, report) = crate::scene::hdf5::read_checked(path, &path.display().to_string())?;
        if let Some(warning) = report.warning() {
            eprintln!("warning: {warning}");
        }
        return Ok(scene);
    }
    Ok(Scene::load(path)?)
}

pub fn generate(args: &GenerateArgs) -> anyhow::Result<Scene> {
    let options = RenderOptions {
        width: args.width,
        height: args.height,
        seed: args.seed,
        ..RenderOptions::default()
    };
    if args.cells.is_some() && (args.plan.is_some() || args.layout != render::rooms::RANDOM_LAYOUT)
    {
        anyhow::bail!("--cells sizes a random room; it needs --layout random");
    }
    Ok(match &args.plan {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let plan = Plan::parse(&text).with_context(|| format!("{}", path.display()))?;
            let name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "plan".into());
            render::render_scene(&plan, &name, &options)?
        }
        None if args.layout == render::rooms::RANDOM_LAYOUT => render::generate_random(
            args.cells.clone().unwrap_or(rooms::DEFAULT_FREE_CELLS),
            &options,
        )?,
        None => render::generate(&args.layout, &options)?,
    })
}
