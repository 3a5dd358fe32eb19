//! `navbridge demo`: the SITL in-process, the bridge connected to it over
//! loopback UDP, one mission, a picture. The two sides share nothing but
//! the socket: the bridge only knows what comes over MAVLink.

use std::future::Future;
use std::path::PathBuf;
use std::time::Duration;

use crate::bridge::{self, BridgeConfig, BridgeError, FlightEnd, FlightReport, Goal};
use crate::controller::Controller;
use crate::env::Outcome;
use crate::error::InputError;
use crate::link::Address;
use crate::plot::{view_around, MapPlot, Track};
use crate::prior::{PriorFile, PriorMap};
use crate::sitl::{Mission, Sitl, SitlConfig, SitlError, SitlReport};

/// A demo run.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    /// The SITL (its endpoints are replaced by one loopback `udpin`).
    pub sitl: SitlConfig,
    /// Where to draw the trajectory.
    pub png: Option<PathBuf>,
    /// Give up after this much vehicle time, s.
    pub time_limit_s: f32,
    /// The bridge sends OBSTACLE_DISTANCE to the SITL.
    pub forward_obstacles: bool,
    /// The bridge's give-up time, vehicle seconds (as `fly
    /// --no-progress-after`: [`crate::controller::Aids::no_progress_after_s`]).
    pub no_progress_after_s: f32,
    /// Show the controller the mission's buildings before it flies, as
    /// `sitl --prior-map` + `fly --prior-map` do (`demo --known-buildings`).
    pub known_buildings: bool,
}

/// What happened.
#[derive(Debug)]
pub struct DemoReport {
    /// The mission flown.
    pub mission: Mission,
    /// The bridge's account.
    pub flight: FlightReport,
    /// The simulator's account (ground truth).
    pub sitl: SitlReport,
    /// The picture, if drawn.
    pub png: Option<PathBuf>,
}

impl DemoReport {
    /// The simulator's ground truth: collision, success (goal reached) or
    /// trapped (neither).
    pub fn truth(&self) -> Outcome {
        if self.sitl.collision.is_some() {
            Outcome::Collision
        } else if self.sitl.reached_goal {
            Outcome::Success
        } else {
            Outcome::Trapped
        }
    }

    /// The result both sides stand by: success only when the bridge says so
    /// and the simulator agrees; otherwise collision if one happened, else
    /// trapped.
    pub fn outcome(&self) -> Outcome {
        match self.truth() {
            Outcome::Success if self.flight.outcome != FlightEnd::SUCCESS => Outcome::Trapped,
            truth => truth,
        }
    }

    /// Whether the bridge and the simulator both say success.
    pub fn success(&self) -> bool {
        self.outcome() == Outcome::Success
    }
}

/// Errors of a demo.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    /// The SITL did not start.
    #[error(transparent)]
    Sitl(#[from] SitlError),
    /// The bridge failed.
    #[error(transparent)]
    Bridge(#[from] BridgeError),
    /// Bad input (the picture path).
    #[error(transparent)]
    Input(#[from] InputError),
}

/// The bridge's side of the demo: the mission's goal and take-off, the
/// SITL's env, clock and key, and the world's operating band as the
/// geofence's top, as in the `fly` arguments `sitl` prints
/// ([`Mission::fly_args`]; layout 3's headroom is measured to it).
fn bridge_config(
    connect: Address,
    mission: &Mission,
    sitl_cfg: &SitlConfig,
    forward_obstacles: bool,
) -> BridgeConfig {
    let mut bcfg = BridgeConfig::new(connect, Goal::Local(mission.goal_local));
    bcfg.takeoff_alt_m = Some(mission.takeoff_alt_m);
    bcfg.env = sitl_cfg.env.clone();
    bcfg.time_scale = sitl_cfg.speed;
    if let Some(top) = mission.world.fence() {
        bcfg.safety.geofence.max_alt_m = top;
    }
    bcfg.connect_timeout = Duration::from_secs(10);
    // One key on both ends (the demo's --signing-key).
    bcfg.trust.signing = sitl_cfg.signing.clone();
    bcfg.forward_obstacles = forward_obstacles;
    bcfg
}

/// Runs one demo mission with `controller`, until done or `shutdown`.
pub async fn run(
    cfg: DemoConfig,
    controller: Box<dyn Controller>,
    shutdown: impl Future<Output = ()>,
) -> Result<DemoReport, DemoError> {
    let mut sitl_cfg = cfg.sitl.clone();
    sitl_cfg.endpoints = vec!["udpin:127.0.0.1:0".parse()?];
    let sitl_cfg = sitl_cfg.validated()?;
    let sitl = Sitl::bind(sitl_cfg.clone()).await?;
    let mut sim = sitl.watch();
    let port = sitl.local_addrs()[0].port();
    let mission = sitl.mission().clone();
    let (stop_sitl, sitl_stopped) = tokio::sync::oneshot::channel::<()>();
    let sitl_task = tokio::spawn(sitl.run(async move {
        let _ = sitl_stopped.await;
    }));
    let connect: Address = format!("udpout:127.0.0.1:{port}").parse()?;
    let mut bcfg = bridge_config(connect, &mission, &sitl_cfg, cfg.forward_obstacles);
    bcfg.safety.no_progress_after = Duration::from_secs_f32(cfg.no_progress_after_s);
    if cfg.known_buildings {
        let map = PriorMap::of_world(&mission.world, [mission.origin.x, mission.origin.y]);
        bcfg.prior = Some(std::sync::Arc::new(PriorFile::Local(map)));
    }
    // The limit is simulated time: a loaded machine slows the simulation
    // (it never skips ticks) and the mission gets the same vehicle seconds.
    let limit_s = f64::from(cfg.time_limit_s);
    let flight = bridge::fly(bcfg, controller, async move {
        tokio::select! {
            _ = shutdown => {},
            _ = sim.wait_for(|s| s.sim_time_s >= limit_s) => {},
        }
    })
    .await;
    // Let the vehicle settle into hold, then stop the simulator.
    tokio::time::sleep(Duration::from_millis(100)).await;
    let _ = stop_sitl.send(());
    let sitl_report = sitl_task.await.unwrap_or_default();
    let flight = flight?;
    let mut report = DemoReport {
        mission,
        flight,
        sitl: sitl_report,
        png: None,
    };
    if let Some(path) = cfg.png {
        draw(&report, &path)?;
        report.png = Some(path);
    }
    Ok(report)
}

fn draw(r: &DemoReport, path: &std::path::Path) -> Result<(), InputError> {
    let outcome = r.outcome();
    let spec = &r.mission.spec;
    let points = &r.sitl.trajectory;
    let view = view_around(points.iter().copied().chain([spec.start, spec.goal]), 30.0);
    MapPlot {
        world: &r.mission.world,
        title: format!(
            "demo {} seed {}: {} via MAVLink, {:.0} m flown",
            r.mission.world.name, spec.seed, r.flight.outcome, r.sitl.path_length_m
        ),
        start_goal: Some((spec.start, spec.goal)),
        tracks: vec![Track { points, outcome }],
        view: Some(view),
        size_px: (900, 900),
    }
    .render_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::EnvKind;

    /// The bridge's geofence tops out at the world's band where it has
    /// one (ENV-IV: 30 m), and keeps its default where it has none (ENV-I).
    #[test]
    fn the_demo_bridge_is_fenced_at_the_worlds_band() {
        let connect: Address = "udpout:127.0.0.1:14550".parse().unwrap();
        for (kind, top) in [(EnvKind::IV, Some(30.0)), (EnvKind::I, None)] {
            let cfg = SitlConfig::new(kind.scenario(), 1);
            let mission = Mission::draw(&cfg).unwrap();
            assert_eq!(mission.world.fence(), top, "{kind:?}");
            let b = bridge_config(connect.clone(), &mission, &cfg, false);
            let want = top.unwrap_or(bridge::SafetyConfig::default().geofence.max_alt_m);
            assert_eq!(b.safety.geofence.max_alt_m, want, "{kind:?}");
        }
    }
}
