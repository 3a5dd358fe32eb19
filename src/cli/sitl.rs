//! `navbridge sitl`: the SITL emulator, a MAVLink vehicle (PX4 or ArduPilot
//! flavour) flying in a generated world until a signal or `--duration`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Result;

use navbridge::error::InputError;
use navbridge::link::{AddressKind, Flavour};
use navbridge::prior::geo::GeoPrior;
use navbridge::prior::{PriorError, PriorMap};
use navbridge::sitl::{EstimatorOutage, LinkFaults, SensorFaults, Sitl, SitlConfig};

use super::common::{
    self, Autopilot, EnvConfigArg, PriorErrorArgs, RealismArg, ResponseArg, WorldArgs,
};
use super::security::SigningArgs;

/// The SITL emulator: a MAVLink vehicle (PX4 or ArduPilot flavour) flying in a generated world.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    #[command(flatten)]
    world: WorldArgs,
    /// Episode seed (world, start, goal as the env draws them); when that
    /// episode's take-off column is blocked, the next clear seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fly exactly this episode: an episode seed as `eval --records` lists
    /// them, so the SITL flies eval's world, start, goal and heading (exit 2
    /// when its take-off column is blocked, instead of moving on).
    #[arg(long, conflicts_with = "seed")]
    episode_seed: Option<u64>,
    /// Autopilot flavour: px4 or ardupilot.
    #[arg(long, value_enum, ignore_case = true, default_value = "px4")]
    autopilot: Autopilot,
    /// Endpoint (repeatable): udpout:HOST:PORT, udpin:HOST:PORT, tcpin:HOST:PORT,
    /// tcpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long = "mavlink", default_values_t = ["udpout:127.0.0.1:14540".to_string(), "udpout:127.0.0.1:14550".to_string()])]
    mavlink: Vec<String>,
    /// Vehicle response: ideal (eq. 7) or lag (first order, acceleration
    /// limits); default: the realism's (ideal without --realism).
    #[arg(long, value_enum)]
    response: Option<ResponseArg>,
    #[command(flatten)]
    realism: RealismArg,
    /// Simulated seconds per wall-clock second (tests and demos run faster).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    speed: f32,
    /// Home position LAT,LON,ALT (deg, deg, m AMSL).
    #[arg(long, default_value = "47.397742,8.545594,488.0")]
    home: String,
    /// Fault: probability of dropping a datagram (each direction).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    loss: f32,
    /// Fault: added one-way latency, ms (each direction), vehicle time.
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
    /// Fault: FROM,FOR: the estimator disowns its horizontal position for
    /// FOR s from FROM s after the first velocity setpoint (vehicle time),
    /// as after a GNSS loss without optical flow (docs/deploy.md).
    #[arg(long, value_name = "FROM,FOR", allow_hyphen_values = true)]
    estimator_outage: Option<String>,
    #[command(flatten)]
    env_config: EnvConfigArg,
    #[command(flatten)]
    signing: SigningArgs,
    /// Parameter file (TOML, NAME = value): read at start, rewritten after each
    /// accepted PARAM_SET; created if missing.
    #[arg(long)]
    params: Option<std::path::PathBuf>,
    /// Stop after this many wall-clock seconds (default: run until SIGINT/SIGTERM).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f32>,
    /// Write the mission's buildings' footprints here for `fly --prior-map`:
    /// in the vehicle's local frame, or as GeoJSON in longitude and
    /// latitude about the home when FILE ends in `.geojson` (docs/prior-map.md).
    #[arg(long, value_name = "FILE")]
    prior_map: Option<PathBuf>,
    #[command(flatten)]
    prior_error: PriorErrorArgs,
}

/// The emulator's configuration from the flags, checked.
fn config(a: &Args) -> Result<SitlConfig, InputError> {
    let mut cfg = SitlConfig::new(a.world.scenario()?, a.episode_seed.unwrap_or(a.seed));
    cfg.knobs = a.world.knobs()?;
    cfg.env = a.realism.apply(a.env_config.load()?)?;
    cfg.flavour = a.autopilot.into();
    cfg.endpoints = a
        .mavlink
        .iter()
        .map(|s| s.parse())
        .collect::<Result<_, _>>()?;
    cfg.response = a
        .response
        .map_or_else(|| cfg.env.realism().response(), Into::into);
    cfg.speed = a.speed;
    if let Some(p) = &a.params {
        cfg.params = navbridge::sitl::params::read_file(cfg.flavour, p)?;
        cfg.params_file = Some(p.clone());
    }
    cfg.home_global = common::parse_floats::<3>("--home", &a.home)?;
    cfg.link_faults = LinkFaults {
        loss: a.loss,
        latency: Duration::from_millis(a.latency_ms),
        duplicate: a.duplicate,
    };
    cfg.sensor_faults = SensorFaults {
        range_noise_m: a.range_noise,
        beam_dropout: a.beam_dropout,
        estimator_outage: a
            .estimator_outage
            .as_deref()
            .map(|s| common::parse_floats::<2>("--estimator-outage", s))
            .transpose()?
            .map(|[from_s, for_s]| EstimatorOutage { from_s, for_s }),
    };
    cfg.signing = a.signing.setup()?;
    if let Some(p) = &a.prior_map {
        navbridge::fsutil::check_writable(p)?;
    }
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

/// With `--episode-seed`, the drawn mission must be that episode.
fn exact_episode(a: &Args, m: &navbridge::sitl::Mission) -> Result<(), InputError> {
    match a.episode_seed {
        Some(s) if m.skipped > 0 => Err(InputError::invalid(
            "--episode-seed",
            format!(
                "episode {s}'s take-off column (straight up from the ground to its start) is blocked: the SITL cannot fly it (--seed {s} flies the next clear episode)"
            ),
        )),
        _ => Ok(()),
    }
}

/// Writes the mission's buildings to `path` (`--prior-map`), as wrong as
/// `error` says: GeoJSON about `home` as a `flavour` autopilot projects
/// when the file ends in `.geojson`.
fn write_prior(
    path: &Path,
    error: PriorError,
    m: &navbridge::sitl::Mission,
    flavour: Flavour,
    home: [f64; 3],
) -> Result<(), InputError> {
    let exact = PriorMap::of_world(&m.world, [m.origin.x, m.origin.y]);
    let prior = error.apply(exact, m.spec.seed);
    if path.extension().is_some_and(|x| x == "geojson") {
        GeoPrior::of_local(&prior, flavour, home).save(path)?;
    } else {
        prior.save(path)?;
    }
    println!(
        "  prior map: {} buildings written to {f} (fly with --prior-map {f})",
        prior.buildings.len(),
        f = path.display()
    );
    Ok(())
}

/// Serves the vehicle until a signal (or `--duration`), then summarises.
pub fn run(a: Args) -> Result<ExitCode> {
    let cfg = config(&a)?;
    // The map's error, checked before the sockets open (exit 2).
    let prior_error = a.prior_error.error(a.prior_map.is_some(), "--prior-map")?;
    let duration = a.duration;
    let signed = cfg.signing.is_some();
    let home = cfg.home_global;
    common::runtime()?.block_on(async move {
        let flavour = cfg.flavour;
        let endpoints = cfg.endpoints.clone();
        let sitl = Sitl::bind(cfg).await?;
        exact_episode(&a, sitl.mission())?;
        print!("{}", sitl.mission().describe());
        if let (Some(p), Some(error)) = (&a.prior_map, prior_error) {
            write_prior(p, error, sitl.mission(), flavour, home)?;
        }
        // UDP sockets as the bound address (what scripts read), a TCP
        // listener with the port it got, the others as given.
        let addrs: Vec<String> = endpoints
            .iter()
            .zip(sitl.local_addrs())
            .map(|(e, local)| match e.kind {
                AddressKind::UdpIn(_) | AddressKind::UdpOut(_) => local.to_string(),
                AddressKind::TcpIn(_) => format!("tcpin:{local}"),
                _ => e.to_string(),
            })
            .collect();
        println!(
            "{flavour:?} SITL (system 1, component 1) on {}",
            addrs.join(", ")
        );
        let _ = std::io::stdout().flush();
        let report = sitl
            .run(async move {
                match duration {
                    Some(d) => {
                        tokio::select! {
                            _ = common::signals() => {},
                            _ = tokio::time::sleep(Duration::from_secs_f32(d)) => {},
                        }
                    }
                    None => common::signals().await,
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
            common::collision_text(report.collision.as_deref()),
        );
        let r = report.signing_refused;
        if signed || r != Default::default() {
            println!(
                "signing: refused {} unsigned, {} bad signature, {} replayed",
                r.unsigned, r.bad_signature, r.replayed
            );
        }
        if report.obstacles.received > 0 {
            println!("{}", report.obstacles.summary());
        }
        Ok::<_, anyhow::Error>(ExitCode::SUCCESS)
    })
}
