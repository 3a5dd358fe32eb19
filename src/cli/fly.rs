//! `navbridge fly`: the bridge, flying a vehicle to a goal over MAVLink.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::Result;

use navbridge::bridge::mission::MissionSource;
use navbridge::bridge::{BridgeConfig, Geofence, Goal};
use navbridge::error::InputError;
use navbridge::fsutil;
use navbridge::link::Address;
use navbridge::mission::Mission;
use navbridge::prior::PriorFile;

use super::common::{self, secs, ControllerArgs, EnvConfigArg, WatchdogArgs};
use super::security::TrustArgs;

/// The bridge: fly a vehicle to a goal over MAVLink with a controller.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// MAVLink connection: udpin:, udpout:, tcpin:, tcpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long, default_value = "udpin:0.0.0.0:14540")]
    connect: String,
    /// Goal N,E,ALT: metres from the vehicle's local origin, altitude above it.
    #[arg(long, allow_hyphen_values = true)]
    goal: Option<String>,
    /// Goal LAT,LON,ALT: degrees, altitude in m above home.
    #[arg(long, allow_hyphen_values = true)]
    goal_global: Option<String>,
    /// Fly this mission instead of one goal: a QGroundControl .plan file or a "QGC WPL 110" waypoint file.
    #[arg(long, conflicts_with_all = ["goal", "goal_global", "mission_from_autopilot"])]
    mission: Option<PathBuf>,
    /// Fly the mission stored on the autopilot (downloaded over the MAVLink mission protocol).
    #[arg(long, conflicts_with_all = ["goal", "goal_global"])]
    mission_from_autopilot: bool,
    #[command(flatten)]
    controller: ControllerArgs,
    /// Arm and take off to this altitude (m) first.
    #[arg(long, allow_negative_numbers = true)]
    takeoff_alt: Option<f32>,
    /// Land on arrival (default: hold).
    #[arg(long)]
    land: bool,
    /// Record everything sent and received to this .tlog.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Hold and report "trapped" when the goal is not reached this many
    /// seconds (vehicle time) after the engage, as the harness's time limit
    /// (default: the env's `max_time_s`, 300 s).
    #[arg(long, allow_negative_numbers = true)]
    max_time: Option<f32>,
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
    /// Seconds to wait for the autopilot's first heartbeat.
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    connect_timeout: f32,
    #[command(flatten)]
    watchdogs: WatchdogArgs,
    #[command(flatten)]
    env_config: EnvConfigArg,
    #[command(flatten)]
    trust: TrustArgs,
    /// Write the flight report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Buildings known before the flight: JSON footprints in the local
    /// frame, or GeoJSON in longitude and latitude (an OpenStreetMap
    /// export), placed about HOME_POSITION; the mapper and the escape plan
    /// round them from the start (docs/prior-map.md).
    #[arg(long, value_name = "FILE")]
    prior_map: Option<PathBuf>,
    /// Send what the level beams see to the autopilot as OBSTACLE_DISTANCE
    /// (72 sectors of 5°, body FRD, 10 Hz) for its collision prevention.
    #[arg(long)]
    forward_obstacles: bool,
}

/// `--mission FILE` or `--mission-from-autopilot`, if given.
pub fn mission(
    file: Option<&std::path::Path>,
    from_autopilot: bool,
) -> Result<Option<MissionSource>, InputError> {
    Ok(match (file, from_autopilot) {
        (Some(p), _) => Some(MissionSource::Plan(Mission::load(p)?)),
        (None, true) => Some(MissionSource::Autopilot),
        (None, false) => None,
    })
}

/// `--goal` or `--goal-global`, exactly one of them (or a mission).
fn goal(a: &Args) -> Result<Goal, InputError> {
    if a.mission.is_some() || a.mission_from_autopilot {
        // The mission's waypoints are the goals.
        return Ok(Goal::Local(nalgebra::Point3::origin()));
    }
    match (&a.goal, &a.goal_global) {
        (Some(g), None) => {
            let [n, e, alt] = common::parse_floats::<3>("--goal", g)?;
            Ok(Goal::Local(nalgebra::Point3::new(
                n as f32, e as f32, alt as f32,
            )))
        }
        (None, Some(g)) => {
            let [lat, lon, alt] = common::parse_floats::<3>("--goal-global", g)?;
            Ok(Goal::Global {
                lat,
                lon,
                alt: alt as f32,
            })
        }
        (Some(_), Some(_)) => Err(InputError::invalid(
            "--goal",
            "give --goal or --goal-global, not both",
        )),
        (None, None) => Err(InputError::invalid(
            "--goal",
            "a goal is needed: --goal N,E,ALT, --goal-global LAT,LON,ALT, --mission FILE or --mission-from-autopilot",
        )),
    }
}

/// The bridge's configuration from the flags, checked (outputs included:
/// a flight must not end in a report that cannot be written).
fn config(a: &Args) -> Result<BridgeConfig, InputError> {
    let connect: Address = a.connect.parse()?;
    let mut cfg = BridgeConfig::new(connect, goal(a)?);
    cfg.mission = mission(a.mission.as_deref(), a.mission_from_autopilot)?;
    cfg.takeoff_alt_m = a.takeoff_alt;
    cfg.land = a.land;
    cfg.record = a.record.clone();
    cfg.env = a.env_config.load()?;
    a.watchdogs.apply(&mut cfg, a.controller.aids())?;
    cfg.safety.max_time = a.max_time.map(|t| secs("--max-time", t)).transpose()?;
    cfg.safety.geofence = Geofence {
        min_alt_m: a.fence_min_alt,
        max_alt_m: a.fence_max_alt,
        max_radius_m: a.fence_radius,
    };
    cfg.setpoint_hz = a.setpoint_hz;
    cfg.forward_obstacles = a.forward_obstacles;
    cfg.prior = a.prior_map.as_deref().map(load_prior).transpose()?;
    cfg.connect_timeout = secs("--connect-timeout", a.connect_timeout)?;
    cfg.trust = a.trust.trust()?;
    if let Some(p) = &a.record {
        fsutil::check_writable(p)?;
    }
    if let Some(p) = &a.json {
        fsutil::check_writable(p)?;
    }
    cfg.validated()
}

/// The `--prior-map` file, read and checked before the link opens.
fn load_prior(path: &std::path::Path) -> Result<Arc<PriorFile>, InputError> {
    let prior = PriorFile::load(path)?;
    println!("prior map: {} from {}", prior.describe(), path.display());
    Ok(Arc::new(prior))
}

/// Flies to the goal; exit 0 on success or interrupt, 1 otherwise.
pub fn run(a: Args) -> Result<ExitCode> {
    let cfg = config(&a)?;
    let controller = a.controller.blind_choice()?.build(&cfg.env)?;
    let controller = a.controller.wrap(controller, &cfg.env);
    println!("controller: {}", controller.name());
    let rt = common::runtime()?;
    let report = rt.block_on(navbridge::bridge::fly(cfg, controller, common::signals()))?;
    common::print_flight(&report);
    if let Some(p) = &a.json {
        fsutil::write_atomic(p, serde_json::to_string_pretty(&report)?.as_bytes())?;
    }
    Ok(common::flight_exit(&report.outcome))
}
