//! `navbridge serve`: the companion-computer daemon (docs/serve.md).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use tokio::sync::mpsc;

use navbridge::bridge::{BridgeConfig, Goal};
use navbridge::error::InputError;
use navbridge::link::Address;
use navbridge::mission::Mission;
use navbridge::prior::PriorFile;
use navbridge::serve::status::Sink;
use navbridge::serve::{self, Notifier, ServeConfig};

use super::common::{self, secs, ControllerArgs, EnvConfigArg, WatchdogArgs};
use super::security::TrustArgs;

/// The daemon: wait for goals and mission starts from the ground station, fly them, reconnect after link loss.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// MAVLink connection: udpin:, udpout:, tcpin:, tcpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long, default_value = "udpin:0.0.0.0:14540")]
    connect: String,
    #[command(flatten)]
    controller: ControllerArgs,
    /// The mission a MISSION_START flies (.plan or QGC WPL 110); without it, the autopilot's mission is downloaded.
    #[arg(long)]
    mission: Option<PathBuf>,
    /// Signing, the followed autopilot and the allowed ground stations
    /// (`--gcs-sysid`: whose goals and mission starts are taken), as for `fly`.
    #[command(flatten)]
    trust: TrustArgs,
    /// Send OBSTACLE_DISTANCE (72 bins, body FRD) from the level beams to the autopilot at 10 Hz.
    #[arg(long)]
    forward_obstacles: bool,
    /// Take-off altitude (m) for a goal or a mission without a takeoff item, when on the ground.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    takeoff_alt: f32,
    /// Append the JSON status lines to this file instead of stdout.
    #[arg(long)]
    status_file: Option<PathBuf>,
    /// Seconds to wait for the autopilot's heartbeat on each link before reopening it.
    #[arg(long, default_value_t = 30.0, allow_negative_numbers = true)]
    connect_timeout: f32,
    /// The longest wait between two reconnection tries, s.
    #[arg(long, default_value_t = 8.0, allow_negative_numbers = true)]
    backoff_max: f32,
    #[command(flatten)]
    watchdogs: WatchdogArgs,
    #[command(flatten)]
    env_config: EnvConfigArg,
    /// Buildings known before each flight, as `fly --prior-map` (a GeoJSON
    /// map is placed about the home of each flight; docs/prior-map.md).
    #[arg(long, value_name = "FILE")]
    prior_map: Option<PathBuf>,
}

/// The daemon's configuration from the flags, checked.
fn config(a: &Args) -> Result<ServeConfig, InputError> {
    let connect: Address = a.connect.parse()?;
    let mut b = BridgeConfig::new(connect, Goal::Local(nalgebra::Point3::origin()));
    b.takeoff_alt_m = Some(a.takeoff_alt);
    b.env = a.env_config.load()?;
    a.watchdogs.apply(&mut b, a.controller.aids())?;
    // The one allowed-GCS notion (bridge/trust.rs): the link denies the
    // others in flight too; serve's idle loop checks the same list.
    b.trust = a.trust.trust()?;
    b.forward_obstacles = a.forward_obstacles;
    b.prior = a
        .prior_map
        .as_deref()
        .map(PriorFile::load)
        .transpose()?
        .map(std::sync::Arc::new);
    b.connect_timeout = secs("--connect-timeout", a.connect_timeout)?;
    if let Some(p) = &a.status_file {
        navbridge::fsutil::check_writable(p)?;
    }
    let gcs_sysids = b.trust.gcs_sysids.clone();
    Ok(ServeConfig {
        bridge: b.validated()?,
        controller: a.controller.blind_choice()?,
        mission: a.mission.as_deref().map(Mission::load).transpose()?,
        gcs_sysids,
        status: a.status_file.clone().map_or(Sink::Stdout, Sink::File),
        backoff_max: secs("--backoff-max", a.backoff_max)?,
        aids: a.controller.aids(),
    })
}

/// Serves until SIGINT / SIGTERM; SIGHUP reloads the policy. Exit 0.
pub fn run(a: Args) -> Result<ExitCode> {
    let cfg = config(&a)?;
    let flier = cfg.controller.load(&cfg.bridge.env)?;
    eprintln!(
        "controller: {}",
        cfg.aids.wrap(flier.boxed(), &cfg.bridge.env).name()
    );
    let rt = common::runtime()?;
    let summary = rt.block_on(async {
        let (tx, rx) = mpsc::channel(4);
        tokio::spawn(hangups(tx));
        serve::serve(cfg, flier, Notifier::from_env(), rx, common::signals()).await
    })?;
    tracing::info!(
        "served {} flights over {} links, {} reloads",
        summary.flights,
        summary.links,
        summary.reloads
    );
    Ok(ExitCode::SUCCESS)
}

/// One message on `tx` per SIGHUP.
async fn hangups(tx: mpsc::Sender<()>) {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        let Ok(mut hup) = signal(SignalKind::hangup()) else {
            tracing::warn!("SIGHUP cannot be caught: no policy reloads");
            return;
        };
        while hup.recv().await.is_some() {
            if tx.send(()).await.is_err() {
                return;
            }
        }
    }
    #[cfg(not(unix))]
    drop(tx);
}
