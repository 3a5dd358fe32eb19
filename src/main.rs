//! The `navbridge` command line: `world`, `eval` and `train`; see docs/
//! and README.md.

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
use navbridge::learn::train::LearnError;
use navbridge::learn::{Algo, TrainConfig};
use navbridge::plot::{view_around, MapPlot, Track};
use navbridge::policy::file::{self as policy_file, EvaluationCard};
use navbridge::policy::{Policy, PolicyError};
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
    #[arg(long, default_value_t = 1.0)]
    density: f32,
    /// Area multiplier (paper Fig. 11).
    #[arg(long, default_value_t = 1.0)]
    scale: f32,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Generate a world and draw its top view.
    World {
        #[command(flatten)]
        world: WorldArgs,
        /// World seed.
        #[arg(long, default_value_t = 0)]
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
        /// Which controller flies: `reactive` (ignored with --policy).
        #[arg(long, default_value = "reactive")]
        controller: String,
        /// A policy file (NAME.safetensors with NAME.json next to it).
        #[arg(long)]
        policy: Option<PathBuf>,
        /// Record the result in the policy's card (with --policy).
        #[arg(long)]
        record_in_card: bool,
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
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Obstacle density multiplier.
        #[arg(long, default_value_t = 1.0)]
        density: f32,
        /// Area multiplier.
        #[arg(long, default_value_t = 1.0)]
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
    /// Train a policy (FRSVG(0), RSVG(0) or DDPG) and write it to DIR.
    Train {
        /// frsvg0, rsvg0 or ddpg.
        #[arg(long)]
        algo: String,
        /// Output directory: metrics.csv, learning_curve.png, checkpoint/, ALGO.safetensors + ALGO.json.
        #[arg(long)]
        out: PathBuf,
        /// Training configuration (TOML with the fields of `TrainConfig`).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Episodes in total (overrides the config).
        #[arg(long)]
        episodes: Option<u64>,
        /// Training seed (overrides the config).
        #[arg(long)]
        seed: Option<u64>,
        /// Network preset: default, small, paper (overrides the config).
        #[arg(long)]
        preset: Option<String>,
        /// Continue from DIR/checkpoint.
        #[arg(long)]
        resume: bool,
        /// No progress bar (logs a line per checkpoint instead).
        #[arg(long)]
        quiet: bool,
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
    policy: Option<PathBuf>,
    record_in_card: bool,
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
    let policy_path = policy.clone();
    let policy = match &policy {
        Some(p) => Some(Policy::load(p)?),
        None if controller != "reactive" => {
            return Err(InputError::invalid("--controller", format!("unknown controller {controller:?}: expected `reactive` (or give --policy FILE)")).into());
        }
        None => None,
    };
    if record_in_card && policy.is_none() {
        return Err(InputError::invalid("--record-in-card", "needs --policy").into());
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
        .num_threads(threads.unwrap_or_else(all_cores))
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
        match &policy {
            Some(p) => Box::new(p.clone()),
            None => Box::new(Reactive::new(
                ReactiveConfig::default(),
                env_cfg.normalisation.clone(),
                env_cfg.vehicle.clone(),
                env_cfg.dt_s,
            )),
        }
    };
    let records = pool.install(|| eval::evaluate(&cfg, make, &|| bar.inc(1)))?;
    bar.finish_and_clear();
    let (name, algo) = match (&policy, &policy_path) {
        (Some(p), Some(path)) => (path.display().to_string(), p.card().algorithm.clone()),
        _ => (controller.clone(), controller.clone()),
    };
    let report = eval::summarize(&cfg, &name, &algo, &records);
    if let (true, Some(p), Some(path)) = (record_in_card, &policy, &policy_path) {
        let mut card = p.card().clone();
        card.evaluation = Some(EvaluationCard {
            seed,
            envs: report.envs.clone(),
            average: report.average.clone(),
        });
        policy_file::write_card(
            &policy_file::card_path(&policy_file::weights_path(path)),
            &card,
        )?;
    }
    print!("{}", report.table());
    write_atomic(&json, serde_json::to_string_pretty(&report)?.as_bytes())?;
    println!("wrote {}", json.display());
    if let Some(dir) = plot_dir {
        let mut env = navbridge::env::Env::new(env_cfg, cfg.scenarios.clone(), knobs)?;
        for rec in records.iter().filter(|r| r.trajectory.is_some()) {
            let points = rec.trajectory.as_deref().unwrap_or_default();
            env.reset_to(rec.spec.clone());
            let world = Arc::clone(env.world());
            let view = view_around(points.iter().copied().chain([rec.spec.goal]), 40.0);
            let path = dir.join(format!("env-{}-episode-{}.png", rec.env, rec.index));
            MapPlot {
                world: &world,
                title: format!(
                    "ENV-{} episode {} ({}): {:?}, {:.0} m flown",
                    rec.env, rec.index, algo, rec.outcome, rec.path_length_m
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

fn all_cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

#[allow(clippy::too_many_arguments)]
fn cmd_train(
    algo: String,
    out: PathBuf,
    config: Option<PathBuf>,
    episodes: Option<u64>,
    seed: Option<u64>,
    preset: Option<String>,
    resume: bool,
    quiet: bool,
) -> Result<()> {
    let algo: Algo = algo.parse()?;
    let mut cfg = match &config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|source| InputError::Read {
                path: p.clone(),
                source,
            })?;
            TrainConfig::from_toml(&text, p)?
        }
        None => TrainConfig::default(),
    };
    cfg.algo = algo;
    if let Some(e) = episodes {
        cfg.episodes = e;
    }
    if let Some(s) = seed {
        cfg.seed = s;
    }
    if let Some(p) = preset {
        cfg.preset = p;
    }
    let cfg = cfg.validated()?;
    let bar = ProgressBar::new(cfg.episodes);
    if quiet {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} train [{elapsed_precise}] {bar:30} {pos}/{len} ep {msg}",
        )
        .expect("valid template"),
    );
    let mut last_log = std::time::Instant::now();
    let summary = navbridge::learn::train(cfg, &out, resume, &mut |p| {
        bar.set_position(p.episodes);
        let msg = format!(
            "| {:.0} steps/s | {} steps | success {:.0}% coll {:.0}% | return {:.1} | critic {:.3} actor {:.3} | stage {}",
            p.steps_per_s,
            p.env_steps,
            100.0 * p.success_rate,
            100.0 * p.collision_rate,
            p.mean_return,
            p.losses.critic,
            p.losses.actor,
            p.stage
        );
        if quiet || bar.is_hidden() {
            if last_log.elapsed().as_secs() >= 30 {
                tracing::info!("episode {} {msg}", p.episodes);
                last_log = std::time::Instant::now();
            }
        } else {
            bar.set_message(msg);
        }
    })?;
    bar.finish_and_clear();
    println!(
        "trained {} episodes, {} env steps, {} updates in {:.0} s; wrote {}",
        summary.card.training.episodes,
        summary.card.training.env_steps,
        summary.card.training.updates,
        summary.card.training.wall_time_s,
        summary.policy.display()
    );
    if let Some(e) = &summary.card.evaluation {
        println!(
            "evaluation: success {:.1}% collision {:.1}% trapped {:.1}%",
            100.0 * e.average.success_rate,
            100.0 * e.average.collision_rate,
            100.0 * e.average.trapped_rate
        );
    }
    Ok(())
}

/// Whether an error is the user's (exit 2) rather than a runtime failure.
fn is_input_error(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<InputError>().is_some()
            || c.downcast_ref::<PolicyError>()
                .is_some_and(PolicyError::is_input)
            || c.downcast_ref::<LearnError>().is_some_and(|l| match l {
                LearnError::Input(_) => true,
                LearnError::Policy(p) => p.is_input(),
                _ => false,
            })
    })
}

fn main() -> ExitCode {
    // Candle's matrix products follow RAYON_NUM_THREADS: one thread is
    // fastest for our small batch-1 steps and keeps results deterministic;
    // parallelism comes from episodes and environment workers instead.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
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
            policy,
            record_in_card,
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
            controller,
            policy,
            record_in_card,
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
        ),
        Command::Train {
            algo,
            out,
            config,
            episodes,
            seed,
            preset,
            resume,
            quiet,
        } => cmd_train(algo, out, config, episodes, seed, preset, resume, quiet),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if is_input_error(&e) {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
