//! What several subcommands share: argument groups, typed flag values, and
//! the async runtime with its shutdown signal.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};

use navbridge::bridge::{BridgeConfig, FlightEnd, FlightReport};
use navbridge::controller::{Aids, Choice, Controller, Kind};
use navbridge::env::EnvConfig;
use navbridge::error::InputError;
use navbridge::link::Flavour;
use navbridge::prior::PriorError;
use navbridge::realism::Preset;
use navbridge::vehicle::Response;
use navbridge::world::generate::Knobs;
use navbridge::world::{EnvKind, Scenario};

/// The watchdogs that `fly` and `serve` share, all in vehicle time
/// (docs/safety.md), and their arrival rule.
#[derive(clap::Args, Debug, Clone)]
pub struct WatchdogArgs {
    /// Hold and report "no_progress" after this many seconds (vehicle time)
    /// without coming 1 m closer to the goal (default 60, 120 with
    /// `--escape`; `--trapped-after` is the old name).
    #[arg(
        long = "no-progress-after",
        alias = "trapped-after",
        allow_negative_numbers = true
    )]
    no_progress_after: Option<f32>,
    /// Stop commanding after this long without a heartbeat, s (vehicle
    /// time): five missed 1 Hz heartbeats, as MAVLink counts on RF links.
    #[arg(long, default_value_t = navbridge::bridge::safety::HEARTBEAT_TIMEOUT_S as f32, allow_negative_numbers = true)]
    heartbeat_timeout: f32,
    /// Brake when no range message came for this long, ms (vehicle time).
    #[arg(long, default_value_t = 500)]
    stale_ranges_ms: u64,
    /// Say "success" only when the position estimate is this far inside
    /// the goal radius, m: the harness judges arrival on the true position,
    /// the bridge on the estimate, whose error this covers (docs/deploy.md).
    #[arg(long, default_value_t = navbridge::bridge::safety::ARRIVAL_MARGIN_M, allow_negative_numbers = true)]
    arrival_margin: f32,
    /// Simulation only: vehicle seconds per wall second (match the SITL's --speed).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    time_scale: f32,
}

impl WatchdogArgs {
    /// Writes the watchdogs, the arrival margin and the time scale into
    /// `b`, checked (the margin against the goal radius in
    /// `BridgeConfig::validated`, which knows the env); the give-up time
    /// by default is the one for `aids`.
    pub fn apply(&self, b: &mut BridgeConfig, aids: Aids) -> Result<(), InputError> {
        let no_progress = self
            .no_progress_after
            .unwrap_or_else(|| aids.no_progress_after_s());
        b.safety.no_progress_after = secs("--no-progress-after", no_progress)?;
        b.safety.heartbeat_timeout = secs("--heartbeat-timeout", self.heartbeat_timeout)?;
        if self.stale_ranges_ms == 0 {
            return Err(InputError::invalid("--stale-ranges-ms", "must be positive"));
        }
        b.safety.stale_ranges = std::time::Duration::from_millis(self.stale_ranges_ms);
        b.safety.arrival_margin_m = self.arrival_margin;
        b.time_scale = self.time_scale;
        Ok(())
    }
}

/// A positive, finite number of seconds given to flag `what`.
pub fn secs(what: &str, v: f32) -> Result<std::time::Duration, InputError> {
    if v.is_finite() && v > 0.0 && v < 1e6 {
        Ok(std::time::Duration::from_secs_f32(v))
    } else {
        Err(InputError::invalid(
            what,
            format!("{v} is not a positive number of seconds"),
        ))
    }
}

/// Which world to fly in.
#[derive(clap::Args, Debug, Clone)]
pub struct WorldArgs {
    /// Environment I, II, III or IV.
    #[arg(long, default_value = "I")]
    pub env: String,
    /// A scenario file (TOML, see sitl/) instead of a built-in environment.
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Obstacle density multiplier (paper Fig. 10).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub density: f32,
    /// Area multiplier (paper Fig. 11); mission distances and, above 1, the
    /// time limit grow by its square root.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub scale: f32,
}

impl WorldArgs {
    /// The scenario file, or the built-in environment's scenario.
    pub fn scenario(&self) -> Result<Scenario, InputError> {
        match &self.scenario {
            Some(path) => Scenario::load(path),
            None => Ok(self.env.parse::<EnvKind>()?.scenario()),
        }
    }

    /// The density and scale multipliers, checked.
    pub fn knobs(&self) -> Result<Knobs, InputError> {
        knobs(self.density, self.scale)
    }
}

/// Checked density and scale multipliers.
pub fn knobs(density: f32, scale: f32) -> Result<Knobs, InputError> {
    Knobs { density, scale }.validated()
}

/// The environment constants: `--env-config FILE` (once `--config`).
#[derive(clap::Args, Debug, Clone)]
pub struct EnvConfigArg {
    /// Environment constants (TOML with the fields of `EnvConfig`): dt, vehicle limits, normalisation.
    #[arg(long = "env-config", alias = "config", value_name = "FILE")]
    pub env_config: Option<PathBuf>,
}

impl EnvConfigArg {
    /// The file's configuration (the defaults without one), checked.
    pub fn load(&self) -> Result<EnvConfig, InputError> {
        EnvConfig::load(self.env_config.as_deref())
    }
}

/// `--realism PRESET`: the vehicle and sensor model (docs/realism.md).
#[derive(clap::Args, Debug, Clone)]
pub struct RealismArg {
    /// Realism preset: ideal, px4-like or harsh (docs/realism.md). It
    /// replaces the config's `[realism]` preset; the table's other fields
    /// still override it.
    #[arg(long, value_name = "PRESET")]
    pub realism: Option<String>,
}

impl RealismArg {
    /// The preset named, checked.
    pub fn preset(&self) -> Result<Option<Preset>, InputError> {
        self.realism.as_deref().map(str::parse).transpose()
    }

    /// `env` with the preset as its realism base, checked.
    pub fn apply(&self, env: EnvConfig) -> Result<EnvConfig, InputError> {
        env.with_realism_preset(self.preset()?)
    }
}

/// `--prior-offset`, `--prior-missing`: how wrong the map of the buildings
/// that `eval --known-buildings` shows and `sitl --prior-map` writes is
/// (docs/prior-map.md, "A wrong map").
#[derive(clap::Args, Debug, Clone)]
pub struct PriorErrorArgs {
    /// The map of the buildings is this many metres off the vehicle's
    /// frame, in a direction drawn per episode.
    #[arg(
        long,
        value_name = "M",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub prior_offset: f32,
    /// Each building is missing from the map with this chance, drawn per
    /// building and episode.
    #[arg(
        long,
        value_name = "FRACTION",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    pub prior_missing: f32,
}

impl PriorErrorArgs {
    /// The error, checked; `Some` only when the map is shown (`shown`, by
    /// the flag named `shown_by`): a wrong map without one is refused.
    pub fn error(&self, shown: bool, shown_by: &str) -> Result<Option<PriorError>, InputError> {
        PriorError {
            offset_m: self.prior_offset,
            missing: self.prior_missing,
        }
        .for_map(shown, shown_by, ["--prior-offset", "--prior-missing"])
    }
}

/// Which controller flies (default: the bundled FRSVG(0) policy).
#[derive(clap::Args, Debug, Clone)]
pub struct ControllerArgs {
    /// Controller: reactive, bug, policy, oracle (`eval` only), mapper or
    /// mapper-loop (default: the bundled FRSVG(0), policies/frsvg0.safetensors
    /// as built into this binary).
    #[arg(long, value_enum)]
    pub controller: Option<Kind>,
    /// Policy file (NAME.safetensors with NAME.json next to it); implies --controller policy.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Cap the commanded speed at what PX4's default velocity loop can
    /// stop short of the beams ahead (docs/deploy.md, "The speed governor").
    #[arg(long)]
    pub governor: bool,
    /// Hand the flight to the mapper braking through the loop whenever the
    /// controller stalls for 20 s, and back after 10 m of its progress: a
    /// map of the vehicle's own ranges, placed by its pose estimate; the
    /// controller's own actions go through the mapper's dynamic window
    /// (docs/deploy.md, "The mapper's escape").
    #[arg(long)]
    pub escape: bool,
    /// With --escape: the controller flies towards the escape's planned
    /// path (its map of the ranges, and the buildings if known) instead of
    /// straight at the goal: the mapper plans, the controller flies
    /// (docs/deploy.md, "The mapper's escape").
    #[arg(long)]
    pub guide: bool,
}

impl ControllerArgs {
    /// The choice these flags make.
    pub fn choice(&self) -> Result<Choice, InputError> {
        Choice::from_flags(self.controller, self.policy.clone())
    }

    /// `controller` with the mapper's escape when `--escape` asked for
    /// it, under the speed governor when `--governor` did.
    pub fn wrap(&self, controller: Box<dyn Controller>, env: &EnvConfig) -> Box<dyn Controller> {
        self.aids().wrap(controller, env)
    }

    /// What `--escape` and `--governor` add round the controller.
    pub fn aids(&self) -> Aids {
        Aids {
            escape: self.escape,
            governor: self.governor,
            guide: self.guide,
        }
    }

    /// [`ControllerArgs::choice`], refusing a planner with `--escape`.
    pub fn checked_choice(&self) -> Result<Choice, InputError> {
        let choice = self.choice()?;
        if self.escape {
            choice.check_escapable("--escape")?;
        }
        self.aids().check("--guide", "--escape")?;
        Ok(choice)
    }

    /// [`ControllerArgs::checked_choice`] for a flight over MAVLink, where
    /// the oracle has no map to plan on.
    pub fn blind_choice(&self) -> Result<Choice, InputError> {
        let choice = self.checked_choice()?;
        choice.check_flies_blind()?;
        Ok(choice)
    }
}

/// `--autopilot`: the SITL's MAVLink flavour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Autopilot {
    /// PX4 (OFFBOARD mode).
    Px4,
    /// ArduPilot (GUIDED mode).
    #[value(alias = "apm", alias = "arducopter")]
    Ardupilot,
}

impl From<Autopilot> for Flavour {
    fn from(a: Autopilot) -> Self {
        match a {
            Autopilot::Px4 => Flavour::Px4,
            Autopilot::Ardupilot => Flavour::ArduPilot,
        }
    }
}

/// `--response`: how the simulated vehicle follows setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ResponseArg {
    /// Exactly as commanded (the paper's eq. 7).
    Ideal,
    /// First-order lag with acceleration limits.
    Lag,
}

impl From<ResponseArg> for Response {
    fn from(r: ResponseArg) -> Self {
        match r {
            ResponseArg::Ideal => Response::Ideal,
            ResponseArg::Lag => Response::lag(),
        }
    }
}

/// `N` comma-separated finite numbers given to flag `what`.
pub fn parse_floats<const N: usize>(what: &str, s: &str) -> Result<[f64; N], InputError> {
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

/// Creates `dir` and its parents, as bad input when that fails.
pub fn create_dir(dir: &Path) -> Result<(), InputError> {
    std::fs::create_dir_all(dir).map_err(|source| InputError::Write {
        path: dir.to_path_buf(),
        source,
    })
}

/// The async runtime of the MAVLink commands (two workers suffice).
pub fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")
}

/// Completes on SIGINT or SIGTERM.
pub async fn signals() {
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

/// What the estimator said, on one line, if it said anything.
fn print_estimator(e: &navbridge::bridge::estimator::EstimatorSummary) {
    let Some(message) = e.message else { return };
    let metres = |a: Option<f32>| a.map_or("-".to_string(), |a| format!("{a:.2} m"));
    println!(
        "estimator ({message}): horizontal accuracy {} at the end, {} at worst; position disowned on {} controller steps",
        metres(e.horiz_accuracy_m),
        metres(e.max_horiz_accuracy_m),
        e.disowned_steps
    );
}

/// The one-line summary of a flight on stdout.
pub fn print_flight(r: &FlightReport) {
    println!(
        "outcome: {} ({}); autopilot {}; {:.1} m flown in {:.1} s; {} controller steps; {} setpoints sent",
        r.outcome, r.message, r.autopilot, r.path_length_m, r.duration_s, r.controller_steps, r.setpoints_sent
    );
    print_estimator(&r.estimator);
    if !r.rejected.is_empty() {
        let all: Vec<String> = r
            .rejected
            .iter()
            .map(|(k, v)| format!("{k}: {v}"))
            .collect();
        println!("refused or ignored input: {}", all.join("; "));
    }
    if let Some(m) = &r.mission {
        println!(
            "mission: {} of {} items reached ({:?}), {}",
            m.reached.len(),
            m.total,
            m.reached,
            if m.complete {
                "complete"
            } else {
                "not complete"
            }
        );
    }
}

/// Exit code of a flight: 0 on success or an operator's interrupt.
pub fn flight_exit(o: &FlightEnd) -> ExitCode {
    if o.is_ok() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// "collision with X" or "no collision", for the simulator's summaries.
pub fn collision_text(collision: Option<&str>) -> String {
    collision.map_or("no collision".to_string(), |c| {
        format!("collision with {c}")
    })
}

#[cfg(test)]
mod tests {
    use clap::Parser;
    use navbridge::bridge::Goal;

    use super::*;

    #[derive(clap::Parser)]
    struct Flags {
        #[command(flatten)]
        watchdogs: WatchdogArgs,
    }

    /// The give-up time that `args` and `--escape` (`escape`) give `fly`.
    fn give_up_s(args: &[&str], escape: bool) -> f32 {
        let flags = Flags::try_parse_from(["fly"].iter().chain(args)).unwrap();
        let goal = Goal::Local(nalgebra::Point3::new(10.0, 0.0, 5.0));
        let mut b = BridgeConfig::new("udpout:127.0.0.1:9".parse().unwrap(), goal);
        let aids = Aids {
            escape,
            governor: false,
            guide: false,
        };
        flags.watchdogs.apply(&mut b, aids).unwrap();
        b.safety.no_progress_after.as_secs_f32()
    }

    /// 60 s by default, 120 s with the escape, whatever the flag says when given.
    #[test]
    fn the_escape_waits_longer_before_giving_up_unless_told() {
        assert_eq!(give_up_s(&[], false), 60.0);
        assert_eq!(give_up_s(&[], true), 120.0);
        assert_eq!(give_up_s(&["--no-progress-after", "45"], true), 45.0);
        assert_eq!(give_up_s(&["--no-progress-after", "45"], false), 45.0);
    }
}
