//! The `navbridge` command line: `world` and `eval` (the simulation core);
//! see docs/ and README.md.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use navbridge::controller::Controller;
use navbridge::env::EnvConfig;
use navbridge::error::InputError;
use navbridge::eval::{self, EvalConfig};
use navbridge::plot::{view_around, MapPlot, Track};
use navbridge::reactive::{Reactive, ReactiveConfig};
use navbridge::world::generate::Knobs;
use navbridge::world::{generate, EnvKind, Scenario};

#[derive(Parser, Debug)]
#[command(
    name = "navbridge",
    version,
    about = "Fly a drone through cluttered 3D worlds with a learned recurrent policy, over MAVLink"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Debug, Clone)]
struct WorldArgs {
    /// Environment I, II, III or IV.
    #[arg(long, default_value = "I")]
    env: String,
    /// A scenario file (TOML, see sitl/) instead of a built-in environment.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Obstacle density multiplier (paper Fig. 10).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    density: f32,
    /// Area multiplier (paper Fig. 11).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    scale: f32,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Generate a world and draw its top view.
    World {
        #[command(flatten)]
        world: WorldArgs,
        /// World seed.
        #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
        seed: u64,
        /// Where to write the PNG.
        #[arg(long)]
        png: PathBuf,
        /// Picture size in pixels (square).
        #[arg(long, default_value_t = 1200)]
        size: u32,
    },
    /// Evaluate a controller over many episodes (the paper's Table I).
    Eval {
        /// Which controller flies: `reactive`.
        #[arg(long, default_value = "reactive")]
        controller: String,
        /// Environments, comma separated.
        #[arg(long, default_value = "I,II,III,IV")]
        envs: String,
        /// Scenario files to evaluate on instead of --envs (repeatable).
        #[arg(long)]
        scenario: Vec<PathBuf>,
        /// Episodes per environment.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// Evaluation seed.
        #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
        seed: u64,
        /// Obstacle density multiplier.
        #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
        density: f32,
        /// Area multiplier.
        #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
        scale: f32,
        /// Environment constants (TOML with the fields of `EnvConfig`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where to write the JSON report.
        #[arg(long)]
        json: PathBuf,
        /// Draw the trajectories of the first few episodes per environment here.
        #[arg(long)]
        plot_dir: Option<PathBuf>,
        /// How many episodes per environment to draw with --plot-dir.
        #[arg(long, default_value_t = 3)]
        plots: usize,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
    },
}

fn load_scenario(args: &WorldArgs) -> Result<Scenario, InputError> {
    match &args.scenario {
        Some(path) => Scenario::load(path),
        None => Ok(args.env.parse::<EnvKind>()?.scenario()),
    }
}

fn knobs(density: f32, scale: f32) -> Result<Knobs, InputError> {
    Knobs { density, scale }.validated()
}

/// Fails early, before any work, if `path` cannot be written.
fn check_writable(path: &Path) -> Result<(), InputError> {
    std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .map(|_| ())
        .map_err(|source| InputError::Write {
            path: path.to_path_buf(),
            source,
        })
}

/// Writes `bytes` to `path` atomically (a temporary file, then a rename).
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), InputError> {
    let tmp = path.with_extension("tmp");
    let werr = |source| InputError::Write {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(&tmp, bytes).map_err(werr)?;
    std::fs::rename(&tmp, path).map_err(werr)
}

fn load_env_config(path: Option<&Path>) -> Result<EnvConfig, InputError> {
    let cfg = match path {
        None => EnvConfig::default(),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| InputError::Read {
                path: p.to_path_buf(),
                source,
            })?;
            toml::from_str(&text).map_err(|e| InputError::Parse {
                path: p.to_path_buf(),
                message: e.to_string().trim_end().to_string(),
            })?
        }
    };
    cfg.validated()
}

fn cmd_world(args: WorldArgs, seed: u64, png: PathBuf, size: u32) -> Result<()> {
    let scenario = load_scenario(&args)?;
    let knobs = knobs(args.density, args.scale)?;
    if !(64..=8192).contains(&size) {
        return Err(
            InputError::invalid("--size", format!("{size} px is outside [64, 8192]")).into(),
        );
    }
    let world = generate(&scenario, seed, knobs);
    let mut counts = std::collections::BTreeMap::new();
    for o in world.obstacles() {
        *counts.entry(format!("{:?}", o.family)).or_insert(0usize) += 1;
    }
    println!(
        "{}: {:.2} km², {} obstacle shapes, coverage {:.1} %",
        world.name,
        world.area_m2() / 1e6,
        world.obstacles().len(),
        100.0 * world.coverage()
    );
    for (k, v) in counts {
        println!("  {k:<10} {v}");
    }
    MapPlot {
        world: &world,
        title: format!(
            "{} seed {} density {} scale {}",
            world.name, seed, knobs.density, knobs.scale
        ),
        start_goal: None,
        tracks: vec![],
        view: None,
        size_px: (size, size),
    }
    .render_png(&png)?;
    println!("wrote {}", png.display());
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn cmd_eval(
    controller: String,
    envs: String,
    scenario_files: Vec<PathBuf>,
    episodes: usize,
    seed: u64,
    density: f32,
    scale: f32,
    config: Option<PathBuf>,
    json: PathBuf,
    plot_dir: Option<PathBuf>,
    plots: usize,
    threads: Option<usize>,
) -> Result<()> {
    let knobs = knobs(density, scale)?;
    if episodes == 0 || episodes > 1_000_000 {
        return Err(InputError::invalid(
            "--episodes",
            format!("{episodes} is outside [1, 1000000]"),
        )
        .into());
    }
    let scenarios = if scenario_files.is_empty() {
        EnvKind::parse_list(&envs)?
            .into_iter()
            .map(EnvKind::scenario)
            .collect()
    } else {
        scenario_files
            .iter()
            .map(|p| Scenario::load(p))
            .collect::<Result<Vec<_>, _>>()?
    };
    let env_cfg = load_env_config(config.as_deref())?;
    if controller != "reactive" {
        return Err(InputError::invalid(
            "--controller",
            format!("unknown controller {controller:?}: expected `reactive`"),
        )
        .into());
    }
    check_writable(&json)?;
    if let Some(dir) = &plot_dir {
        std::fs::create_dir_all(dir).map_err(|source| InputError::Write {
            path: dir.clone(),
            source,
        })?;
    }
    if let Some(t) = threads {
        if t == 0 || t > 1024 {
            return Err(
                InputError::invalid("--threads", format!("{t} is outside [1, 1024]")).into(),
            );
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.unwrap_or(0))
        .build()
        .context("building the worker pool")?;
    let cfg = EvalConfig {
        scenarios,
        episodes,
        seed,
        knobs,
        env: env_cfg.clone(),
        keep_trajectories: if plot_dir.is_some() { plots } else { 0 },
    };
    let total = (cfg.scenarios.len() * episodes) as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{spinner} eval [{elapsed_precise}] {bar:40} {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("valid template"),
    );
    let make = || -> Box<dyn Controller> {
        Box::new(Reactive::new(
            ReactiveConfig::default(),
            env_cfg.normalisation.clone(),
            env_cfg.vehicle.clone(),
            env_cfg.dt_s,
        ))
    };
    let records = pool.install(|| eval::evaluate(&cfg, make, &|| bar.inc(1)))?;
    bar.finish_and_clear();
    let report = eval::summarize(&cfg, &controller, &controller, &records);
    print!("{}", report.table());
    write_atomic(&json, serde_json::to_string_pretty(&report)?.as_bytes())?;
    println!("wrote {}", json.display());
    if let Some(dir) = plot_dir {
        for rec in records.iter().filter(|r| r.trajectory.is_some()) {
            let points = rec.trajectory.as_deref().unwrap_or_default();
            let mut env = navbridge::env::Env::new(
                env_cfg.clone(),
                vec![cfg.scenarios[rec.row].clone()],
                knobs,
            )?;
            env.reset_to(rec.spec.clone());
            let world = Arc::clone(env.world());
            let view = view_around(points.iter().copied().chain([rec.spec.goal]), 40.0);
            let path = dir.join(format!(
                "env-{}-episode-{}-{}.png",
                rec.env,
                rec.index,
                format!("{:?}", rec.outcome).to_lowercase()
            ));
            MapPlot {
                world: &world,
                title: format!(
                    "ENV-{} episode {} ({}): {:?}, {:.0} m flown",
                    rec.env, rec.index, controller, rec.outcome, rec.path_length_m
                ),
                start_goal: Some((rec.spec.start, rec.spec.goal)),
                tracks: vec![Track {
                    points,
                    outcome: rec.outcome,
                }],
                view: Some(view),
                size_px: (900, 900),
            }
            .render_png(&path)?;
        }
        println!("wrote trajectory pictures to {}", dir.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::World {
            world,
            seed,
            png,
            size,
        } => cmd_world(world, seed, png, size),
        Command::Eval {
            controller,
            envs,
            scenario,
            episodes,
            seed,
            density,
            scale,
            config,
            json,
            plot_dir,
            plots,
            threads,
        } => cmd_eval(
            controller, envs, scenario, episodes, seed, density, scale, config, json, plot_dir,
            plots, threads,
        ),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.chain().any(|c| c.downcast_ref::<InputError>().is_some()) {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
