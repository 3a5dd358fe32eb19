//! One flight's state and its preparation: wait for the autopilot, ask for
//! the streams, resolve the goal, take off, and engage OFFBOARD / GUIDED
//! with setpoints already flowing. The control loop is in
//! [`control`](super::control).

use std::sync::Arc;
use std::time::Duration;

use nalgebra::Point3;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use super::action::Action;
use super::config::{BridgeConfig, Goal};
use super::connection::{Connection, InboundCommand};
use super::error::BridgeError;
use super::offboard::Setpoint;
use super::pilot::Pilot;
use super::report::FlightLog;
use super::safety::{Monitor, SafetyConfig};
use super::streams;
use super::telemetry::TelemetryCache;
use crate::controller::Controller;
use crate::link::dialect::MavSeverity;
use crate::link::{Flavour, Mode};

/// Everything one flight owns; the tasks share only the connection.
pub(super) struct Flight {
    pub(super) cfg: BridgeConfig,
    pub(super) conn: Arc<Connection>,
    pub(super) action: Action,
    pub(super) telemetry: watch::Receiver<TelemetryCache>,
    // In a mutex only so that the flight future is Send (controllers are
    // Send, not Sync); there is no contention.
    pub(super) pilot: std::sync::Mutex<Pilot>,
    /// The one current setpoint (`None`: not commanding).
    pub(super) setpoint: watch::Sender<Option<Setpoint>>,
    pub(super) inbound: mpsc::Receiver<InboundCommand>,
    pub(super) monitor: Monitor,
    /// Local frame; resolved from a global goal in `prepare`.
    pub(super) goal: Point3<f32>,
    pub(super) log: FlightLog,
    /// The heading held when braking.
    pub(super) last_yaw: f32,
    /// A mission's legs (empty: fly to `goal`).
    pub(super) legs: Vec<super::mission::Leg>,
}

impl Flight {
    /// A flight of `controller` over `conn`, publishing setpoints in
    /// `setpoint` and taking ground-station commands from `inbound`.
    pub(super) fn new(
        cfg: BridgeConfig,
        conn: Arc<Connection>,
        controller: Box<dyn Controller>,
        setpoint: watch::Sender<Option<Setpoint>>,
        inbound: mpsc::Receiver<InboundCommand>,
    ) -> Self {
        let rules = SafetyConfig {
            goal_radius_m: cfg.env.goal_radius_m,
            max_time: cfg
                .safety
                .max_time
                .or(Some(Duration::from_secs_f32(cfg.env.max_time_s))),
            ..cfg.safety.clone()
        };
        let goal = match cfg.goal {
            Goal::Local(p) => p,
            Goal::Global { .. } => Point3::origin(),
        };
        Flight {
            monitor: Monitor::at_time_scale(rules, cfg.time_scale),
            pilot: std::sync::Mutex::new(
                Pilot::new(controller, &cfg.env).with_ceiling(cfg.safety.geofence.max_alt_m),
            ),
            action: Action::new(Arc::clone(&conn), cfg.time_scale),
            telemetry: conn.telemetry(),
            cfg,
            conn,
            setpoint,
            inbound,
            goal,
            log: FlightLog::default(),
            last_yaw: 0.0,
            legs: Vec::new(),
        }
    }

    /// `d` of vehicle time in wall time.
    pub(super) fn scaled(&self, d: Duration) -> Duration {
        d.div_f32(self.cfg.time_scale)
    }

    /// A copy of the latest telemetry.
    pub(super) fn tel(&self) -> TelemetryCache {
        self.telemetry.borrow().clone()
    }

    /// Logs `text`, sends it as STATUSTEXT and records it in the report.
    pub(super) async fn event(&mut self, severity: MavSeverity, text: String) {
        self.conn.say(severity, &text).await;
        self.log.events.push(text);
    }

    /// The first `Some` of `ready` on the published telemetry, checked on
    /// every update, or `None` after `timeout`.
    pub(super) async fn wait_for<T>(
        &self,
        timeout: Duration,
        mut ready: impl FnMut(&TelemetryCache) -> Option<T>,
    ) -> Option<T> {
        let mut rx = self.telemetry.clone();
        let mut found = None;
        let _ = tokio::time::timeout(
            timeout,
            rx.wait_for(|t| {
                found = ready(t);
                found.is_some()
            }),
        )
        .await;
        found
    }

    /// Everything up to the control loop.
    pub(super) async fn prepare(&mut self) -> Result<(), BridgeError> {
        let flavour = self.meet_autopilot().await?;
        self.conn
            .hand_over_key(self.scaled(Duration::from_secs(2)))
            .await?;
        streams::request(&self.conn, self.cfg.time_scale).await;
        self.wait_for(self.scaled(Duration::from_secs(10)), |t| {
            (t.kinematics.is_some() && t.heading.is_some()).then_some(())
        })
        .await
        .ok_or(BridgeError::NoTelemetry {
            what: "LOCAL_POSITION_NED and ATTITUDE",
        })?;
        if let Goal::Global { lat, lon, alt } = self.cfg.goal {
            let home = self
                .home("HOME_POSITION (needed for --goal-global)")
                .await?;
            let (n, e) = flavour.global_to_local(home, lat, lon);
            self.goal = Point3::new(n as f32, e as f32, alt);
        }
        self.show_prior(flavour).await?;
        if let Some(source) = self.cfg.mission.clone() {
            self.plan_mission(flavour, source).await?;
        }
        self.takeoff(flavour).await?;
        // Ranges should be flowing before we take control (brake otherwise).
        if self
            .wait_for(self.scaled(Duration::from_secs(3)), |t| {
                t.ranges.latest.map(|_| ())
            })
            .await
            .is_none()
        {
            tracing::warn!("no range messages yet: the bridge will brake until they arrive");
        }
        self.engage(flavour).await
    }

    /// Shows the controller the buildings known before the flight, placed
    /// about the vehicle's home when the file is in longitude and latitude.
    async fn show_prior(&mut self, flavour: Flavour) -> Result<(), BridgeError> {
        let Some(prior) = self.cfg.prior.clone() else {
            return Ok(());
        };
        let (home, placed) = if prior.needs_home() {
            let what = "HOME_POSITION (needed for a --prior-map in longitude and latitude)";
            let home = self.home(what).await?;
            (
                home,
                format!(" placed about home ({:.7}, {:.7})", home[0], home[1]),
            )
        } else {
            ([0.0; 3], String::new())
        };
        let map = prior.in_local_frame(flavour, home)?;
        tracing::info!(
            "prior map{placed}: {} buildings, the nearest {:.2} m from the origin",
            map.buildings.len(),
            map.nearest_m()
        );
        self.pilot
            .get_mut()
            .expect("pilot lock")
            .see_prior(Arc::new(map));
        Ok(())
    }

    /// The vehicle's home (latitude, longitude, altitude AMSL), waited for
    /// 5 s of vehicle time; `what` says why it is needed when it does not come.
    pub(super) async fn home(&self, what: &'static str) -> Result<[f64; 3], BridgeError> {
        self.wait_for(self.scaled(Duration::from_secs(5)), |t| t.home)
            .await
            .ok_or(BridgeError::NoTelemetry { what })
    }

    /// Waits for the autopilot's first heartbeat and announces it.
    async fn meet_autopilot(&mut self) -> Result<Flavour, BridgeError> {
        let hb = self
            .wait_for(self.scaled(self.cfg.connect_timeout), |t| {
                t.heartbeat.map(|h| h.value)
            })
            .await
            .ok_or_else(|| self.no_heartbeat())?;
        let flavour = hb.flavour;
        self.log.flavour = Some(flavour);
        let vehicle = self.conn.vehicle();
        self.event(
            MavSeverity::MAV_SEVERITY_INFO,
            format!(
                "navbridge: {:?} autopilot {}/{} in {}",
                flavour,
                vehicle.system,
                vehicle.component,
                flavour.mode_name(hb.mode)
            ),
        )
        .await;
        Ok(flavour)
    }

    /// Why no autopilot was met: none heard, or none of `--target-system`.
    fn no_heartbeat(&self) -> BridgeError {
        let address = self.cfg.connect.to_string();
        let secs = self.cfg.connect_timeout.as_secs_f32();
        let t = self.telemetry.borrow();
        match self.cfg.trust.target_system {
            Some(target) => {
                let heard: Vec<String> = t
                    .autopilots_heard
                    .iter()
                    .map(|a| format!("{}/{}", a.system, a.component))
                    .collect();
                BridgeError::UnknownTarget {
                    target,
                    address,
                    secs,
                    heard: if heard.is_empty() {
                        "none".into()
                    } else {
                        heard.join(", ")
                    },
                }
            }
            None => BridgeError::NoHeartbeat { address, secs },
        }
    }

    /// Arms and climbs to the take-off altitude, unless already there.
    async fn takeoff(&mut self, flavour: Flavour) -> Result<(), BridgeError> {
        let t = self.tel();
        let armed = t.heartbeat.is_some_and(|h| h.value.armed);
        let alt = t.kinematics.map_or(0.0, |k| k.value.position.z);
        let Some(target) = self.cfg.takeoff_alt_m else {
            return if armed {
                Ok(())
            } else {
                Err(BridgeError::Disarmed)
            };
        };
        if armed && alt >= target - 1.0 {
            return Ok(());
        }
        if flavour == Flavour::ArduPilot {
            self.action.set_mode(flavour, Mode::External).await?;
        }
        // PX4 takes the altitude AMSL; without home it would be NaN, and
        // PX4 would climb to MIS_TAKEOFF_ALT instead of `target`.
        let home = match (flavour, t.home) {
            (Flavour::Px4, None) => Some(
                self.home("HOME_POSITION (PX4 takes the takeoff altitude AMSL)")
                    .await?,
            ),
            (_, home) => home,
        };
        // On the ground, arm even if the last heartbeat said armed: it may
        // predate an auto-disarm after landing (arming an armed vehicle is
        // accepted).
        if !armed || alt < 1.0 {
            self.action.arm().await?;
        }
        self.action.takeoff(flavour, target, home).await?;
        self.event(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("navbridge: taking off to {target:.1} m"),
        )
        .await;
        self.climb(flavour, target).await
    }

    /// Waits until the vehicle reaches `target` m, or someone else takes it.
    async fn climb(&mut self, flavour: Flavour, target: f32) -> Result<(), BridgeError> {
        let wait = Duration::from_secs_f32(target / 0.5 + 30.0);
        // A pilot who switches modes during the climb takes the vehicle.
        let ours = |m: Mode| match flavour {
            Flavour::Px4 => matches!(m, Mode::Takeoff | Mode::Hold | Mode::External),
            Flavour::ArduPilot => m == Mode::External,
        };
        // (A heartbeat sent before our mode change may still be the latest:
        // only leaving our mode after it was seen counts.)
        let mut seen_ours = false;
        let r = self
            .wait_for(self.scaled(wait), |t| {
                if let Some(h) = t.heartbeat {
                    if ours(h.value.mode) {
                        seen_ours = true;
                    } else if seen_ours {
                        return Some(Err(flavour.mode_name(h.value.mode)));
                    }
                }
                t.kinematics
                    .filter(|k| k.value.position.z >= target - 0.3)
                    .map(|_| Ok(()))
            })
            .await
            .ok_or_else(|| BridgeError::Refused {
                what: format!("climb to {target:.1} m"),
                result: "not reached in time".into(),
            })?;
        r.map_err(|mode| {
            BridgeError::TakenOver(format!(
                "mode changed to {mode} by someone else during the climb: released control"
            ))
        })
    }

    /// Streams a hold setpoint, then switches to the external mode until
    /// the heartbeat shows it.
    async fn engage(&mut self, flavour: Flavour) -> Result<(), BridgeError> {
        let yaw = self.tel().heading.map_or(0.0, |h| h.value);
        self.last_yaw = yaw;
        // Setpoints flow before OFFBOARD is asked for (PX4 wants more than
        // a second of them: `ENGAGE_LEAD`).
        self.setpoint.send_replace(Some(Setpoint::hold(yaw)));
        let streaming_since = Instant::now();
        tokio::time::sleep(self.scaled(super::offboard::ENGAGE_LEAD)).await;
        self.log.engage_lead = Some(streaming_since.elapsed().mul_f32(self.cfg.time_scale));
        if let Err(e) = self.switch_to_external(flavour).await {
            self.setpoint.send_replace(None);
            return Err(e);
        }
        self.monitor.engage(flavour.encode(Mode::External));
        self.pilot.get_mut().expect("pilot lock").reset();
        self.log.engaged_at = Some(Instant::now());
        let g = self.goal;
        let name = self.pilot.get_mut().expect("pilot lock").name();
        self.event(
            MavSeverity::MAV_SEVERITY_INFO,
            format!(
                "navbridge: {} engaged, {} flying to N {:.0} E {:.0} alt {:.0}",
                flavour.mode_name(Mode::External),
                name,
                g.x,
                g.y,
                g.z
            ),
        )
        .await;
        Ok(())
    }

    /// Up to three mode requests, each followed by up to 3 s (vehicle time)
    /// for the heartbeat to show the mode.
    async fn switch_to_external(&mut self, flavour: Flavour) -> Result<(), BridgeError> {
        let external = flavour.encode(Mode::External);
        let shows_external = |t: &TelemetryCache| {
            t.heartbeat
                .filter(|h| h.value.custom_mode == external)
                .map(|_| ())
        };
        let mut tries = 0;
        loop {
            if shows_external(&self.telemetry.borrow()).is_some() {
                return Ok(());
            }
            tries += 1;
            match self.action.set_mode(flavour, Mode::External).await {
                Ok(()) => {}
                Err(e) if tries >= 3 => return Err(e),
                Err(_) => continue,
            }
            let wait = self.scaled(Duration::from_secs(3));
            if self.wait_for(wait, shows_external).await.is_some() {
                return Ok(());
            }
            if tries >= 3 {
                return Err(BridgeError::Refused {
                    what: format!("switch to {}", flavour.mode_name(Mode::External)),
                    result: "accepted, but the heartbeat never showed it".into(),
                });
            }
        }
    }
}
