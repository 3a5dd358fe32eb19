//! The `navbridge` command line: `world` and `eval` (the simulation core),
//! `train` (learning), `sitl`, `fly` and `demo` (the MAVLink edge); see docs/
//! and README.md.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use navbridge::bridge::{BridgeConfig, FlightReport, Geofence, Goal, Outcome};
use navbridge::controller::Controller;
use navbridge::demo::{self, DemoConfig};
use navbridge::env::EnvConfig;
use navbridge::error::InputError;
use navbridge::eval::{self, EvalConfig};
use navbridge::learn::train::LearnError;
use navbridge::learn::{Algo, TrainConfig};
use navbridge::link::{Address, Flavour};
use navbridge::plot::{view_around, MapPlot, Track};
use navbridge::policy::file::{self as policy_file, EvaluationCard};
use navbridge::policy::{Execution, Policy, PolicyError};
use navbridge::reactive::{Reactive, ReactiveConfig};
use navbridge::sitl::autopilot::Response;
use navbridge::sitl::{LinkFaults, SensorFaults, Sitl, SitlConfig};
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
    Eval(EvalArgs),
    /// The SITL emulator: a MAVLink vehicle (PX4 or ArduPilot flavour) flying in a generated world.
    Sitl(SitlArgs),
    /// The bridge: fly a vehicle to a goal over MAVLink with a controller.
    Fly(FlyArgs),
    /// SITL + bridge over loopback UDP: one mission, a picture, exit 0 on success.
    Demo(DemoArgs),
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

#[derive(clap::Args, Debug, Clone)]
struct SitlArgs {
    #[command(flatten)]
    world: WorldArgs,
    /// Episode seed (world, start, goal as the env draws them).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Autopilot flavour: px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    autopilot: String,
    /// Endpoint (repeatable): udpout:HOST:PORT or udpin:HOST:PORT.
    #[arg(long = "mavlink", default_values_t = ["udpout:127.0.0.1:14540".to_string(), "udpout:127.0.0.1:14550".to_string()])]
    mavlink: Vec<String>,
    /// Vehicle response: ideal (eq. 7) or lag (first order, acceleration limits).
    #[arg(long, default_value = "ideal")]
    response: String,
    /// Simulated seconds per wall-clock second (tests and demos run faster).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    speed: f32,
    /// Home position LAT,LON,ALT (deg, deg, m AMSL).
    #[arg(long, default_value = "47.397742,8.545594,488.0")]
    home: String,
    /// Fault: probability of dropping a datagram (each direction).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    loss: f32,
    /// Fault: added one-way latency, ms (each direction).
    #[arg(long, default_value_t = 0)]
    latency_ms: u64,
    /// Fault: probability of duplicating a datagram.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    duplicate: f32,
    /// Fault: Gaussian range noise, standard deviation in m.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    range_noise: f32,
    /// Fault: probability that a beam's DISTANCE_SENSOR is skipped.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    beam_dropout: f32,
    /// Environment constants (TOML with the fields of `EnvConfig`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Stop after this many wall-clock seconds (default: run until SIGINT/SIGTERM).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f32>,
}

#[derive(clap::Args, Debug, Clone)]
struct FlyArgs {
    /// MAVLink connection: udpin:, udpout:, tcpin:, tcpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long, default_value = "udpin:0.0.0.0:14540")]
    connect: String,
    /// Goal N,E,ALT: metres from the vehicle's local origin, altitude above it.
    #[arg(long, allow_hyphen_values = true)]
    goal: Option<String>,
    /// Goal LAT,LON,ALT: degrees, altitude in m above home.
    #[arg(long, allow_hyphen_values = true)]
    goal_global: Option<String>,
    /// Controller: reactive or policy.
    #[arg(long)]
    controller: Option<String>,
    /// Policy file (safetensors + JSON card); implies --controller policy.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Arm and take off to this altitude (m) first.
    #[arg(long, allow_negative_numbers = true)]
    takeoff_alt: Option<f32>,
    /// Land on arrival (default: hold).
    #[arg(long)]
    land: bool,
    /// Record everything sent and received to this .tlog.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Hold and report "trapped" after this many seconds without progress.
    #[arg(long, default_value_t = 60.0, allow_negative_numbers = true)]
    trapped_after: f32,
    /// Brake when no range message came for this long, ms.
    #[arg(long, default_value_t = 500)]
    stale_ranges_ms: u64,
    /// Stop commanding after this long without a heartbeat, s.
    #[arg(long, default_value_t = 3.0, allow_negative_numbers = true)]
    heartbeat_timeout: f32,
    /// Geofence: lowest altitude, m above home.
    #[arg(long, default_value_t = 0.3, allow_negative_numbers = true)]
    fence_min_alt: f32,
    /// Geofence: highest altitude, m above home.
    #[arg(long, default_value_t = 120.0, allow_negative_numbers = true)]
    fence_max_alt: f32,
    /// Geofence: largest distance from home, m.
    #[arg(long, default_value_t = 2000.0, allow_negative_numbers = true)]
    fence_radius: f32,
    /// Setpoint stream rate, Hz.
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    setpoint_hz: f32,
    /// Simulation only: vehicle seconds per wall second (match the SITL's --speed).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    time_scale: f32,
    /// Seconds to wait for the autopilot's first heartbeat.
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    connect_timeout: f32,
    /// Environment constants (TOML with the fields of `EnvConfig`): dt, vehicle limits, normalisation.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Write the flight report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

#[derive(clap::Args, Debug, Clone)]
struct DemoArgs {
    /// Environment I, II, III or IV.
    #[arg(long, default_value = DEMO_ENV)]
    env: String,
    /// Episode seed.
    #[arg(long, default_value_t = DEMO_SEED)]
    seed: u64,
    /// Policy file (default: policies/frsvg0.safetensors if present).
    #[arg(long)]
    policy: Option<PathBuf>,
    /// Controller: reactive or policy.
    #[arg(long)]
    controller: Option<String>,
    /// Autopilot flavour of the SITL: px4 or ardupilot.
    #[arg(long, default_value = "px4")]
    autopilot: String,
    /// Vehicle response: ideal or lag.
    #[arg(long, default_value = "ideal")]
    response: String,
    /// Simulated seconds per wall second.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    speed: f32,
    /// Where to write the trajectory picture.
    #[arg(long, default_value = "out/demo.png")]
    png: PathBuf,
}

/// The demo's default mission (the reactive controller reaches it).
const DEMO_ENV: &str = "I";
const DEMO_SEED: u64 = 0;
/// `navbridge eval`: what flies, on what, how many times, and where the report goes.
#[derive(clap::Args, Debug)]
struct EvalArgs {
    /// Which controller flies: `reactive` (ignored with --policy).
    #[arg(long, default_value = "reactive")]
    pub controller: String,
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
    /// How a policy acts: `mean` (tanh(mu), the default) or `sample`
    /// (tanh(mu + sigma * nu), noise seeded per episode).
    #[arg(long, default_value_t = Execution::Mean)]
    execution: Execution,
}

/// The bundled policy the demo flies when present.
const BUNDLED_POLICY: &str = "policies/frsvg0.safetensors";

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

fn cmd_eval(args: EvalArgs) -> Result<()> {
    let EvalArgs {
        controller,
        policy,
        record_in_card,
        envs,
        scenario: scenario_files,
        episodes,
        seed,
        density,
        scale,
        config,
        json,
        plot_dir,
        plots,
        threads,
        execution,
    } = args;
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
        Some(p) => Some(load_policy_checked(p, &env_cfg)?.with_execution(execution)),
        None if controller != "reactive" => {
            return Err(InputError::invalid("--controller", format!("unknown controller {controller:?}: expected `reactive` (or give --policy FILE)")).into());
        }
        None => None,
    };
    if record_in_card && policy.is_none() {
        return Err(InputError::invalid("--record-in-card", "needs --policy").into());
    }
    if execution != Execution::Mean && policy.is_none() {
        return Err(InputError::invalid(
            "--execution",
            format!("`{execution}` needs --policy (the reactive controller has no distribution)"),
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

/// Loads a policy file and checks that its card was made for the
/// environment it is about to fly in (time step, normalisation, action
/// scales); a mismatch is bad input (exit 2), not a silent misfit.
fn load_policy_checked(path: &Path, env: &EnvConfig) -> Result<Policy> {
    let policy = Policy::load(path)?;
    let card = policy.card();
    let mismatch = |what: &str, card_v: String, env_v: String| -> anyhow::Error {
        InputError::invalid(
            "--policy",
            format!(
                "{}: trained with {what} = {card_v}, but this run uses {env_v}",
                path.display()
            ),
        )
        .into()
    };
    if (card.dt_s - env.dt_s).abs() > 1e-6 {
        return Err(mismatch(
            "dt_s",
            card.dt_s.to_string(),
            env.dt_s.to_string(),
        ));
    }
    if card.observation.normalisation != env.normalisation {
        return Err(mismatch(
            "observation normalisation",
            format!("{:?}", card.observation.normalisation),
            format!("{:?}", env.normalisation),
        ));
    }
    let scales = policy_file::ActionScales::from(&env.vehicle);
    if card.action_scales != scales {
        return Err(mismatch(
            "action scales",
            format!("{:?}", card.action_scales),
            format!("{scales:?}"),
        ));
    }
    Ok(policy)
}

/// Loads a policy file as a controller (see [`load_policy_checked`]).
fn load_policy(path: &Path, env: &EnvConfig) -> Result<Box<dyn Controller>> {
    Ok(Box::new(load_policy_checked(path, env)?))
}

/// The controller a command asked for.
fn make_controller(
    controller: Option<&str>,
    policy: Option<&Path>,
    env: &EnvConfig,
) -> Result<Box<dyn Controller>> {
    match (controller, policy) {
        (Some("reactive"), None) | (None, None) => Ok(Box::new(Reactive::new(
            ReactiveConfig::default(),
            env.normalisation.clone(),
            env.vehicle.clone(),
            env.dt_s,
        ))),
        (Some("policy") | None, Some(p)) => load_policy(p, env),
        (Some("policy"), None) => {
            Err(InputError::invalid("--controller", "`policy` needs --policy FILE").into())
        }
        (Some("reactive"), Some(_)) => {
            Err(InputError::invalid("--policy", "given with --controller reactive").into())
        }
        (Some(other), _) => Err(InputError::invalid(
            "--controller",
            format!("unknown controller {other:?}: expected `reactive` or `policy`"),
        )
        .into()),
    }
}

fn parse_floats<const N: usize>(what: &str, s: &str) -> Result<[f64; N], InputError> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(InputError::invalid(
            what,
            format!("{s:?}: expected {N} comma-separated numbers"),
        ));
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| {
                InputError::invalid(what, format!("{s:?}: {p:?} is not a finite number"))
            })?;
    }
    Ok(out)
}

fn parse_flavour(s: &str) -> Result<Flavour, InputError> {
    match s.to_ascii_lowercase().as_str() {
        "px4" => Ok(Flavour::Px4),
        "ardupilot" | "apm" | "arducopter" => Ok(Flavour::ArduPilot),
        _ => Err(InputError::invalid(
            "--autopilot",
            format!("{s:?}: expected px4 or ardupilot"),
        )),
    }
}

fn parse_response(s: &str) -> Result<Response, InputError> {
    match s {
        "ideal" => Ok(Response::Ideal),
        "lag" => Ok(Response::lag()),
        _ => Err(InputError::invalid(
            "--response",
            format!("{s:?}: expected ideal or lag"),
        )),
    }
}

fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// Completes on SIGINT or SIGTERM.
async fn signals() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {},
                    _ = term.recv() => {},
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

fn sitl_config(a: &SitlArgs) -> Result<SitlConfig, InputError> {
    let scenario = load_scenario(&a.world)?;
    let mut cfg = SitlConfig::new(scenario, a.seed);
    cfg.knobs = knobs(a.world.density, a.world.scale)?;
    cfg.env = load_env_config(a.config.as_deref())?;
    cfg.flavour = parse_flavour(&a.autopilot)?;
    cfg.endpoints = a
        .mavlink
        .iter()
        .map(|s| s.parse())
        .collect::<Result<_, _>>()?;
    cfg.response = parse_response(&a.response)?;
    cfg.speed = a.speed;
    cfg.home_global = parse_floats::<3>("--home", &a.home)?;
    cfg.link_faults = LinkFaults {
        loss: a.loss,
        latency: std::time::Duration::from_millis(a.latency_ms),
        duplicate: a.duplicate,
    };
    cfg.sensor_faults = SensorFaults {
        range_noise_m: a.range_noise,
        beam_dropout: a.beam_dropout,
    };
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0) {
            return Err(InputError::invalid(
                "--duration",
                "must be a positive number of seconds",
            ));
        }
    }
    cfg.validated()
}

fn cmd_sitl(a: SitlArgs) -> Result<()> {
    let cfg = sitl_config(&a)?;
    let rt = runtime()?;
    rt.block_on(async move {
        let flavour = cfg.flavour;
        let sitl = Sitl::bind(cfg).await?;
        print!("{}", sitl.mission().describe());
        let addrs: Vec<String> = sitl.local_addrs().iter().map(|a| a.to_string()).collect();
        println!(
            "{flavour:?} SITL (system 1, component 1) on {}",
            addrs.join(", ")
        );
        use std::io::Write;
        let _ = std::io::stdout().flush();
        let duration = a.duration;
        let report = sitl
            .run(async move {
                match duration {
                    Some(d) => {
                        tokio::select! {
                            _ = signals() => {},
                            _ = tokio::time::sleep(std::time::Duration::from_secs_f32(d)) => {},
                        }
                    }
                    None => signals().await,
                }
            })
            .await;
        println!(
            "stopped after {:.1} s simulated: {:.1} m flown, goal {}, {}",
            report.sim_time_s,
            report.path_length_m,
            if report.reached_goal {
                "reached"
            } else {
                "not reached"
            },
            report
                .collision
                .as_deref()
                .map_or("no collision".to_string(), |c| format!(
                    "collision with {c}"
                )),
        );
        Ok::<(), anyhow::Error>(())
    })
}

fn fly_config(a: &FlyArgs) -> Result<BridgeConfig, InputError> {
    let connect: Address = a.connect.parse()?;
    let goal = match (&a.goal, &a.goal_global) {
        (Some(g), None) => {
            let [n, e, alt] = parse_floats::<3>("--goal", g)?;
            Goal::Local(nalgebra::Point3::new(n as f32, e as f32, alt as f32))
        }
        (None, Some(g)) => {
            let [lat, lon, alt] = parse_floats::<3>("--goal-global", g)?;
            Goal::Global {
                lat,
                lon,
                alt: alt as f32,
            }
        }
        (Some(_), Some(_)) => {
            return Err(InputError::invalid(
                "--goal",
                "give --goal or --goal-global, not both",
            ))
        }
        (None, None) => {
            return Err(InputError::invalid(
                "--goal",
                "a goal is needed: --goal N,E,ALT or --goal-global LAT,LON,ALT",
            ))
        }
    };
    let mut cfg = BridgeConfig::new(connect, goal);
    cfg.takeoff_alt_m = a.takeoff_alt;
    cfg.land = a.land;
    cfg.record = a.record.clone();
    cfg.env = load_env_config(a.config.as_deref())?;
    let secs = |what: &str, v: f32| {
        if v.is_finite() && v > 0.0 && v < 1e6 {
            Ok(std::time::Duration::from_secs_f32(v))
        } else {
            Err(InputError::invalid(
                what,
                format!("{v} is not a positive number of seconds"),
            ))
        }
    };
    cfg.safety.trapped_after = secs("--trapped-after", a.trapped_after)?;
    cfg.safety.heartbeat_timeout = secs("--heartbeat-timeout", a.heartbeat_timeout)?;
    if a.stale_ranges_ms == 0 {
        return Err(InputError::invalid("--stale-ranges-ms", "must be positive"));
    }
    cfg.safety.stale_ranges = std::time::Duration::from_millis(a.stale_ranges_ms);
    cfg.safety.geofence = Geofence {
        min_alt_m: a.fence_min_alt,
        max_alt_m: a.fence_max_alt,
        max_radius_m: a.fence_radius,
    };
    cfg.setpoint_hz = a.setpoint_hz;
    cfg.time_scale = a.time_scale;
    cfg.connect_timeout = secs("--connect-timeout", a.connect_timeout)?;
    if let Some(p) = &a.record {
        check_writable(p)?;
    }
    if let Some(p) = &a.json {
        check_writable(p)?;
    }
    cfg.validated()
}

fn print_flight(r: &FlightReport) {
    println!(
        "outcome: {:?} ({}); autopilot {}; {:.1} m flown in {:.1} s; {} controller steps; {} setpoints sent",
        r.outcome, r.message, r.autopilot, r.path_length_m, r.duration_s, r.controller_steps, r.setpoints_sent
    );
}

/// Exit code of a flight: 0 on arrival or an operator's interrupt.
fn flight_exit(o: &Outcome) -> ExitCode {
    match o {
        Outcome::Arrived | Outcome::Interrupted => ExitCode::SUCCESS,
        _ => ExitCode::from(1),
    }
}

fn cmd_fly(a: FlyArgs) -> Result<ExitCode> {
    let cfg = fly_config(&a)?;
    let controller = make_controller(a.controller.as_deref(), a.policy.as_deref(), &cfg.env)?;
    let rt = runtime()?;
    let report = rt.block_on(navbridge::bridge::fly(cfg, controller, signals()))?;
    print_flight(&report);
    if let Some(p) = &a.json {
        write_atomic(p, serde_json::to_string_pretty(&report)?.as_bytes())?;
    }
    Ok(flight_exit(&report.outcome))
}

fn cmd_demo(a: DemoArgs) -> Result<ExitCode> {
    let scenario = a.env.parse::<EnvKind>()?.scenario();
    let mut sitl = SitlConfig::new(scenario, a.seed);
    sitl.flavour = parse_flavour(&a.autopilot)?;
    sitl.response = parse_response(&a.response)?;
    sitl.speed = a.speed;
    let env = sitl.env.clone();
    let bundled = Path::new(BUNDLED_POLICY);
    let controller = match (a.controller.as_deref(), &a.policy) {
        (None, None) if bundled.exists() => make_controller(None, Some(bundled), &env)?,
        (None, None) => {
            println!("{BUNDLED_POLICY} not found: flying the reactive controller");
            make_controller(Some("reactive"), None, &env)?
        }
        (c, p) => make_controller(c, p.as_deref(), &env)?,
    };
    if let Some(dir) = a.png.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| InputError::Write {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    check_writable(&a.png)?;
    println!("controller: {}", controller.name());
    let cfg = DemoConfig {
        sitl,
        png: Some(a.png.clone()),
        time_limit_s: 400.0,
    };
    let rt = runtime()?;
    let r = rt.block_on(demo::run(cfg, controller, signals()))?;
    print!("{}", r.mission.describe());
    print_flight(&r.flight);
    println!(
        "simulator: {:.1} m flown in {:.0} s, goal {}, {}",
        r.sitl.path_length_m,
        r.sitl.sim_time_s,
        if r.sitl.reached_goal {
            "reached"
        } else {
            "not reached"
        },
        r.sitl
            .collision
            .as_deref()
            .map_or("no collision".to_string(), |c| format!(
                "collision with {c}"
            )),
    );
    if let Some(p) = &r.png {
        println!("wrote {}", p.display());
    }
    println!("demo: {}", if r.success() { "SUCCESS" } else { "FAILED" });
    Ok(if r.success() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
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
        } => cmd_world(world, seed, png, size).map(|()| ExitCode::SUCCESS),
        Command::Eval(args) => cmd_eval(args).map(|()| ExitCode::SUCCESS),
        Command::Train {
            algo,
            out,
            config,
            episodes,
            seed,
            preset,
            resume,
            quiet,
        } => cmd_train(algo, out, config, episodes, seed, preset, resume, quiet)
            .map(|()| ExitCode::SUCCESS),
        Command::Sitl(a) => cmd_sitl(a).map(|()| ExitCode::SUCCESS),
        Command::Fly(a) => cmd_fly(a),
        Command::Demo(a) => cmd_demo(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            // The chain, without repeating a cause that a message already
            // quotes (our errors name their source in their own text).
            let mut msg = e.to_string();
            for cause in e.chain().skip(1) {
                let c = cause.to_string();
                if !msg.contains(&c) {
                    msg.push_str(": ");
                    msg.push_str(&c);
                }
            }
            eprintln!("error: {msg}");
            if is_input_error(&e) {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
