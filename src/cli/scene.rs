//! `hausr scene inspect|convert|generate`.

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
            if args.plan.is_none() && args.layout == render::RANDOM_LAYOUT {
                let cells = args.cells.clone().unwrap_or(rooms::DEFAULT_FREE_CELLS);
                print!("{}", render::random_plan(args.seed, cells)?);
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
    if args.cells.is_some() && (args.plan.is_some() || args.layout != render::RANDOM_LAYOUT) {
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
        None if args.layout == render::RANDOM_LAYOUT => render::generate_random(
            args.cells.clone().unwrap_or(rooms::DEFAULT_FREE_CELLS),
            &options,
        )?,
        None => render::generate(&args.layout, &options)?,
    })
}
