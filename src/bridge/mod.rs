//! `navbridge fly`: the companion-computer bridge. It follows one vehicle
//! over any MAVLink transport, builds the controller's observation from
//! LOCAL_POSITION_NED, ATTITUDE and the range messages through the same
//! observation code the env uses, and flies velocity + yaw setpoints in
//! OFFBOARD (PX4) or GUIDED (ArduPilot), under the rules of [`safety`].
//!
//! Tasks, as in mini-redis: a receive task (telemetry cache, acks, inbound
//! commands), a heartbeat task, one setpoint sender ([`offboard`]), and the
//! flight logic here, which owns the one current setpoint. Shutdown is a
//! parameter; the clock is tokio's.

pub mod link;
pub mod offboard;
pub mod safety;
pub mod telemetry;

use std::future::Future;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Point3;
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use crate::controller::Controller;
use crate::env::EnvConfig;
use crate::error::InputError;
use crate::link::dialect::{self, MavCmd, MavResult, MavSeverity};
use crate::link::tlog::Tlog;
use crate::link::{global_to_local, Address, Flavour, LinkError, Mode, Msg};
use crate::observation::{GoalVector, Normalisation, ObservationError, RangeScan};
use crate::vehicle::{sanitize, VehicleConfig, VehicleState};
use link::{InboundCommand, Link};
use offboard::Setpoint;
pub use safety::{Geofence, Outcome, SafetyConfig};
use safety::{Hazard, Monitor, Verdict};
use telemetry::Telemetry;

/// How often a command is sent before giving up (each waits 1 s for its
/// ack): enough for a 20 %-loss link in both directions.
const COMMAND_TRIES: u8 = 6;

/// Where to fly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Goal {
    /// Local frame: north, east (m from the local origin), altitude (m above it).
    Local(Point3<f32>),
    /// Latitude, longitude (deg), altitude above home (m).
    Global {
        /// Latitude, deg.
        lat: f64,
        /// Longitude, deg.
        lon: f64,
        /// Altitude above home, m.
        alt: f32,
    },
}

/// Everything `fly` needs.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// The autopilot link.
    pub connect: Address,
    /// The goal.
    pub goal: Goal,
    /// Arm and take off to this altitude first.
    pub takeoff_alt_m: Option<f32>,
    /// Land on arrival instead of holding.
    pub land: bool,
    /// Record a .tlog here.
    pub record: Option<PathBuf>,
    /// Env constants: dt, vehicle limits, normalisation, goal radius.
    pub env: EnvConfig,
    /// Safety rules.
    pub safety: SafetyConfig,
    /// Setpoint stream rate, Hz (at least 10).
    pub setpoint_hz: f32,
    /// Simulation only: the vehicle's time runs this many times faster than
    /// the wall clock (a SITL with `--speed`); every period and timeout is
    /// divided by it. 1 on a real vehicle.
    pub time_scale: f32,
    /// How long to wait for the first heartbeat.
    pub connect_timeout: Duration,
    /// Our system id (the vehicle's, as companions use).
    pub system_id: u8,
    /// Our component id (MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
}

impl BridgeConfig {
    /// Defaults for `connect` and `goal`.
    pub fn new(connect: Address, goal: Goal) -> Self {
        BridgeConfig {
            connect,
            goal,
            takeoff_alt_m: None,
            land: false,
            record: None,
            env: EnvConfig::default(),
            safety: SafetyConfig::default(),
            setpoint_hz: 20.0,
            time_scale: 1.0,
            connect_timeout: Duration::from_secs(30),
            system_id: 1,
            component_id: 191,
        }
    }

    /// Checks what a user can get wrong.
    pub fn validated(self) -> Result<Self, InputError> {
        if let Goal::Local(p) = self.goal {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(InputError::invalid(
                    "--goal",
                    "must be three finite numbers N,E,ALT",
                ));
            }
        }
        if let Goal::Global { lat, lon, alt } = self.goal {
            if !(lat.abs() <= 90.0 && lon.abs() <= 180.0 && alt.is_finite()) {
                return Err(InputError::invalid(
                    "--goal-global",
                    "latitude within ±90°, longitude within ±180°, finite altitude",
                ));
            }
        }
        if let Some(a) = self.takeoff_alt_m {
            if !(a.is_finite() && (1.0..=500.0).contains(&a)) {
                return Err(InputError::invalid(
                    "--takeoff-alt",
                    format!("{a} m is outside [1, 500]"),
                ));
            }
        }
        if !(self.setpoint_hz.is_finite() && (10.0..=100.0).contains(&self.setpoint_hz)) {
            return Err(InputError::invalid(
                "--setpoint-hz",
                "must be within [10, 100]",
            ));
        }
        if !(self.time_scale.is_finite() && (0.1..=50.0).contains(&self.time_scale)) {
            return Err(InputError::invalid(
                "--time-scale",
                "must be within [0.1, 50]",
            ));
        }
        let f = &self.safety.geofence;
        if !(f.min_alt_m < f.max_alt_m && f.max_radius_m > 0.0) {
            return Err(InputError::invalid(
                "geofence",
                "needs min < max altitude and a positive radius",
            ));
        }
        self.env.clone().validated()?;
        Ok(self)
    }
}

/// How a flight went.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FlightReport {
    /// How it ended.
    pub outcome: Outcome,
    /// Why, in words.
    pub message: String,
    /// The autopilot ("px4" / "ardupilot").
    pub autopilot: String,
    /// Distance flown while the bridge was in control, m.
    pub path_length_m: f32,
    /// Local positions while in control, every control step.
    #[serde(skip)]
    pub trajectory: Vec<Point3<f32>>,
    /// Seconds in control (vehicle time).
    pub duration_s: f32,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// Controller steps.
    pub controller_steps: u64,
    /// Safety and flow events, in order.
    pub events: Vec<String>,
}

/// Errors that stop `fly` before or outside a flight.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// Bad input.
    #[error(transparent)]
    Input(#[from] InputError),
    /// Nothing heard.
    #[error("no autopilot heartbeat on {address} within {secs:.0} s")]
    NoHeartbeat {
        /// The address.
        address: String,
        /// Seconds waited.
        secs: f32,
    },
    /// Position, attitude or home never came.
    #[error("the vehicle sends no {what}; the bridge needs it")]
    NoTelemetry {
        /// What is missing.
        what: &'static str,
    },
    /// The vehicle refused a step of the flow.
    #[error("the vehicle refused to {what}: {result}")]
    Refused {
        /// What was asked.
        what: String,
        /// The result, or "no answer".
        result: String,
    },
    /// Disarmed and no take-off asked for.
    #[error("the vehicle is disarmed; pass --takeoff-alt M to arm and take off")]
    Disarmed,
}

/// The pure part of a control step: telemetry → observation → controller →
/// setpoint. Benchmarked on its own (benches/bridge.rs).
pub struct Pilot {
    controller: Box<dyn Controller>,
    normalisation: Normalisation,
    vehicle: VehicleConfig,
    dt_s: f32,
    range_max_m: f32,
}

impl Pilot {
    /// A pilot flying `controller` with the env's constants.
    pub fn new(controller: Box<dyn Controller>, env: &EnvConfig) -> Self {
        Pilot {
            controller,
            normalisation: env.normalisation.clone(),
            vehicle: env.vehicle.clone(),
            dt_s: env.dt_s,
            range_max_m: env.sensor.range_m,
        }
    }

    /// Starts the controller afresh (after the bridge overrode it: the
    /// vehicle was braked, so whatever the controller remembers of its
    /// motion is wrong).
    pub fn reset(&mut self) {
        self.controller.reset();
    }

    /// The controller's name.
    pub fn name(&self) -> String {
        self.controller.name()
    }

    /// One step: the setpoint that flies the controller's action from the
    /// state in `t` toward `goal`.
    pub fn decide(
        &mut self,
        t: &Telemetry,
        goal: &Point3<f32>,
    ) -> Result<Setpoint, ObservationError> {
        let (Some(k), Some(yaw)) = (t.kinematics, t.heading) else {
            return Err(ObservationError::NotFinite { what: "position" });
        };
        let scan =
            RangeScan::from_measurements(t.ranges.clipped(self.range_max_m), self.range_max_m)?;
        let p = k.value.position;
        let goal_vec = GoalVector::new(&p, yaw.value, goal)?;
        let obs = self.normalisation.observe(&scan, &goal_vec);
        let action = sanitize(self.controller.act(&obs)).unwrap_or([0.0, -1.0, 0.0]);
        let v = k.value.velocity;
        let state = VehicleState {
            position: p,
            heading: crate::vehicle::wrap_angle(yaw.value),
            speed: (v.x * v.x + v.y * v.y)
                .sqrt()
                .min(self.vehicle.max_speed_mps),
            climb: v.z,
        };
        let (velocity, heading) = self.vehicle.setpoint(&state, action, self.dt_s);
        Ok(Setpoint {
            velocity,
            yaw: heading,
        })
    }
}

struct Flight {
    cfg: BridgeConfig,
    link: Arc<Link>,
    // In a mutex only so that the flight future is Send (controllers are
    // Send, not Sync); there is no contention.
    pilot: std::sync::Mutex<Pilot>,
    setpoint: watch::Sender<Option<Setpoint>>,
    inbound: mpsc::Receiver<InboundCommand>,
    monitor: Monitor,
    goal: Point3<f32>,
    flavour: Option<Flavour>,
    events: Vec<String>,
    trajectory: Vec<Point3<f32>>,
    path_length_m: f32,
    steps: u64,
    engaged_at: Option<Instant>,
    last_yaw: f32,
}

impl Flight {
    fn scaled(&self, d: Duration) -> Duration {
        d.div_f32(self.cfg.time_scale)
    }

    fn tel(&self) -> Telemetry {
        self.link.telemetry.lock().expect("telemetry lock").clone()
    }

    async fn event(&mut self, severity: MavSeverity, text: String) {
        self.link.say(severity, &text).await;
        self.events.push(text);
    }

    /// Polls the cache until `ready` or `timeout`.
    async fn wait_for<T>(
        &self,
        timeout: Duration,
        mut ready: impl FnMut(&Telemetry) -> Option<T>,
    ) -> Option<T> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(v) = ready(&self.link.telemetry.lock().expect("telemetry lock")) {
                return Some(v);
            }
            if Instant::now() >= deadline {
                return None;
            }
            tokio::time::sleep(self.scaled(Duration::from_millis(20))).await;
        }
    }

    async fn command(&self, what: &str, cmd: MavCmd, params: [f32; 7]) -> Result<(), BridgeError> {
        let r = self
            .link
            .command(
                cmd,
                params,
                self.scaled(Duration::from_millis(1000)),
                COMMAND_TRIES,
            )
            .await;
        match r {
            Some(MavResult::MAV_RESULT_ACCEPTED) => Ok(()),
            other => Err(BridgeError::Refused {
                what: what.into(),
                result: other.map_or("no answer".into(), |r| format!("{r:?}")),
            }),
        }
    }

    async fn set_mode(&self, flavour: Flavour, mode: Mode) -> Result<(), BridgeError> {
        let (p2, p3) = flavour.set_mode_params(mode);
        self.command(
            &format!("switch to {}", flavour.mode_name(mode)),
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, p2, p3, 0.0, 0.0, 0.0, 0.0],
        )
        .await
    }

    /// Everything up to the control loop.
    async fn prepare(&mut self) -> Result<(), BridgeError> {
        let hb = self
            .wait_for(self.scaled(self.cfg.connect_timeout), |t| {
                t.heartbeat.map(|h| h.value)
            })
            .await
            .ok_or_else(|| BridgeError::NoHeartbeat {
                address: self.cfg.connect.to_string(),
                secs: self.cfg.connect_timeout.as_secs_f32(),
            })?;
        let flavour = hb.flavour;
        self.flavour = Some(flavour);
        let vehicle = self.tel().vehicle.unwrap_or((1, 1));
        self.event(
            MavSeverity::MAV_SEVERITY_INFO,
            format!(
                "navbridge: {:?} autopilot {}/{} in {}",
                flavour,
                vehicle.0,
                vehicle.1,
                flavour.mode_name(hb.mode)
            ),
        )
        .await;
        // Streams: best effort (an autopilot may refuse a rate).
        for (id, hz) in [
            (32u32, 20.0f32),
            (30, 20.0),
            (132, 10.0),
            (330, 10.0),
            (33, 5.0),
            (242, 1.0),
            (245, 2.0),
        ] {
            // Rates are in vehicle time, whatever our time scale.
            let interval_us = 1e6 / hz;
            let r = self
                .link
                .command(
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
                    self.scaled(Duration::from_millis(500)),
                    2,
                )
                .await;
            if r != Some(MavResult::MAV_RESULT_ACCEPTED) {
                tracing::debug!("message {id} at {hz} Hz: {r:?}");
            }
        }
        let _ = self
            .link
            .command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [242.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                self.scaled(Duration::from_millis(500)),
                1,
            )
            .await;
        self.wait_for(self.scaled(Duration::from_secs(10)), |t| {
            (t.kinematics.is_some() && t.heading.is_some()).then_some(())
        })
        .await
        .ok_or(BridgeError::NoTelemetry {
            what: "LOCAL_POSITION_NED and ATTITUDE",
        })?;
        if let Goal::Global { lat, lon, alt } = self.cfg.goal {
            let home = self
                .wait_for(self.scaled(Duration::from_secs(5)), |t| t.home)
                .await
                .ok_or(BridgeError::NoTelemetry {
                    what: "HOME_POSITION (needed for --goal-global)",
                })?;
            let (n, e) = global_to_local(home, lat, lon);
            self.goal = Point3::new(n as f32, e as f32, alt);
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
            self.set_mode(flavour, Mode::External).await?;
        }
        if !armed {
            self.command(
                "arm",
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
            .await?;
        }
        let p7 = match flavour {
            // PX4 takes AMSL; NaN (its default altitude) if home is unknown.
            Flavour::Px4 => t.home.map_or(f32::NAN, |h| h[2] as f32 + target),
            Flavour::ArduPilot => target,
        };
        self.command(
            "take off",
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, p7],
        )
        .await?;
        self.event(
            MavSeverity::MAV_SEVERITY_INFO,
            format!("navbridge: taking off to {target:.1} m"),
        )
        .await;
        let wait = Duration::from_secs_f32(target / 0.5 + 30.0);
        self.wait_for(self.scaled(wait), |t| {
            t.kinematics
                .filter(|k| k.value.position.z >= target - 0.3)
                .map(|_| ())
        })
        .await
        .ok_or_else(|| BridgeError::Refused {
            what: format!("climb to {target:.1} m"),
            result: "not reached in time".into(),
        })?;
        Ok(())
    }

    async fn engage(&mut self, flavour: Flavour) -> Result<(), BridgeError> {
        let yaw = self.tel().heading.map_or(0.0, |h| h.value);
        self.last_yaw = yaw;
        // Setpoints flow before OFFBOARD is asked for.
        self.setpoint.send_replace(Some(Setpoint::hold(yaw)));
        tokio::time::sleep(self.scaled(Duration::from_millis(600))).await;
        let external = flavour.encode(Mode::External);
        let mut tries = 0;
        loop {
            let already = self
                .tel()
                .heartbeat
                .is_some_and(|h| h.value.custom_mode == external);
            if already {
                break;
            }
            tries += 1;
            match self.set_mode(flavour, Mode::External).await {
                Ok(()) => {}
                Err(e) if tries >= 3 => {
                    self.setpoint.send_replace(None);
                    return Err(e);
                }
                Err(_) => continue,
            }
            let seen = self
                .wait_for(self.scaled(Duration::from_secs(3)), |t| {
                    t.heartbeat
                        .filter(|h| h.value.custom_mode == external)
                        .map(|_| ())
                })
                .await;
            if seen.is_some() {
                break;
            }
            if tries >= 3 {
                self.setpoint.send_replace(None);
                return Err(BridgeError::Refused {
                    what: format!("switch to {}", flavour.mode_name(Mode::External)),
                    result: "accepted, but the heartbeat never showed it".into(),
                });
            }
        }
        self.monitor.engage(external);
        self.pilot.get_mut().expect("pilot lock").reset();
        self.engaged_at = Some(Instant::now());
        let g = self.goal;
        self.event(
            MavSeverity::MAV_SEVERITY_INFO,
            format!(
                "navbridge: {} engaged, {} flying to N {:.0} E {:.0} alt {:.0}",
                flavour.mode_name(Mode::External),
                self.pilot.lock().expect("pilot lock").name(),
                g.x,
                g.y,
                g.z
            ),
        )
        .await;
        Ok(())
    }

    /// The control loop: returns how the flight ended.
    async fn control(&mut self, mut mode_changes: watch::Receiver<u32>) -> (Outcome, String) {
        let period = self.scaled(Duration::from_secs_f32(self.cfg.env.dt_s));
        let mut control = tokio::time::interval(period);
        control.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut safety = tokio::time::interval(self.scaled(Duration::from_millis(50)));
        safety.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut braking: Option<Hazard> = None;
        let mut last_pos: Option<Point3<f32>> = None;
        loop {
            let control_step = tokio::select! {
                _ = control.tick() => true,
                _ = safety.tick() => false,
                r = mode_changes.changed() => { if r.is_err() { return (Outcome::LinkLost, "receive task ended".into()); } false }
                Some(cmd) = self.inbound.recv() => { self.inbound_command(cmd).await; continue; }
            };
            let t = self.tel();
            if let Some(k) = t.kinematics {
                let p = k.value.position;
                if p.iter().all(|v| v.is_finite()) {
                    if let Some(q) = last_pos {
                        self.path_length_m += (p - q).norm();
                    }
                    last_pos = Some(p);
                }
            }
            let verdict = self.monitor.check(Instant::now(), &t, &self.goal);
            match verdict {
                Verdict::End(o, why) => {
                    if !o.may_command() {
                        // Let go at once, before anything else.
                        self.setpoint.send_replace(None);
                    } else {
                        self.setpoint
                            .send_replace(Some(Setpoint::hold(self.last_yaw)));
                    }
                    return (o, why);
                }
                Verdict::Brake(h) => {
                    self.setpoint
                        .send_replace(Some(Setpoint::hold(self.last_yaw)));
                    if braking.as_ref() != Some(&h) {
                        let text = match &h {
                            Hazard::StaleRanges => {
                                "navbridge: range data stale: braking".to_string()
                            }
                            Hazard::BadTelemetry(why) => {
                                format!("navbridge: bad telemetry ({why}): braking")
                            }
                        };
                        self.event(MavSeverity::MAV_SEVERITY_WARNING, text).await;
                        braking = Some(h);
                    }
                }
                Verdict::Go => {
                    if braking.take().is_some() {
                        self.pilot.get_mut().expect("pilot lock").reset();
                        self.event(
                            MavSeverity::MAV_SEVERITY_INFO,
                            "navbridge: inputs back: resuming".into(),
                        )
                        .await;
                        // Resume on the next control step; keep holding till then.
                    } else if control_step {
                        let decided = self
                            .pilot
                            .get_mut()
                            .expect("pilot lock")
                            .decide(&t, &self.goal);
                        match decided {
                            Ok(sp) => {
                                self.steps += 1;
                                self.last_yaw = sp.yaw;
                                self.setpoint.send_replace(Some(sp));
                                if let Some(k) = t.kinematics {
                                    self.trajectory.push(k.value.position);
                                }
                            }
                            Err(e) => {
                                self.setpoint
                                    .send_replace(Some(Setpoint::hold(self.last_yaw)));
                                self.event(
                                    MavSeverity::MAV_SEVERITY_WARNING,
                                    format!("navbridge: bad observation ({e}): braking"),
                                )
                                .await;
                                braking = Some(Hazard::BadTelemetry(e.to_string()));
                            }
                        }
                    }
                }
            }
        }
    }

    async fn inbound_command(&mut self, c: InboundCommand) {
        if c.command != MavCmd::MAV_CMD_DO_REPOSITION {
            self.link
                .ack(c.from, c.command, MavResult::MAV_RESULT_UNSUPPORTED)
                .await;
            return;
        }
        let Some(home) = self.tel().home else {
            self.link
                .ack(
                    c.from,
                    c.command,
                    MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                )
                .await;
            return;
        };
        let [_, _, _, _, lat, lon, alt] = c.params;
        // COMMAND_INT in a GLOBAL (AMSL) frame: convert; otherwise the
        // altitude is above home.
        #[allow(deprecated)]
        let amsl = matches!(
            c.frame,
            Some(dialect::MavFrame::MAV_FRAME_GLOBAL)
                | Some(dialect::MavFrame::MAV_FRAME_GLOBAL_INT)
        );
        let alt = if amsl { alt - home[2] } else { alt };
        if !(lat.is_finite()
            && lon.is_finite()
            && alt.is_finite()
            && lat.abs() <= 90.0
            && lon.abs() <= 180.0)
        {
            self.link
                .ack(c.from, c.command, MavResult::MAV_RESULT_DENIED)
                .await;
            return;
        }
        let (n, e) = global_to_local(home, lat, lon);
        self.goal = Point3::new(n as f32, e as f32, alt as f32);
        self.monitor.reset_progress();
        self.link
            .ack(c.from, c.command, MavResult::MAV_RESULT_ACCEPTED)
            .await;
        let g = self.goal;
        self.event(
            MavSeverity::MAV_SEVERITY_INFO,
            format!(
                "navbridge: new goal N {:.0} E {:.0} alt {:.0}",
                g.x, g.y, g.z
            ),
        )
        .await;
    }

    /// Leaves the vehicle holding (or landing), unless someone else has it.
    async fn finish(&mut self, outcome: &Outcome, why: &str) {
        let severity = match outcome {
            Outcome::Arrived | Outcome::Interrupted => MavSeverity::MAV_SEVERITY_INFO,
            _ => MavSeverity::MAV_SEVERITY_WARNING,
        };
        if !outcome.may_command() {
            self.setpoint.send_replace(None);
            self.event(severity, format!("navbridge: {why}")).await;
            return;
        }
        self.event(severity, format!("navbridge: {why}")).await;
        let Some(flavour) = self.flavour else { return };
        if self.engaged_at.is_none() {
            self.setpoint.send_replace(None);
            return;
        }
        if *outcome == Outcome::Arrived && self.cfg.land {
            if let Err(e) = self
                .command(
                    "land",
                    MavCmd::MAV_CMD_NAV_LAND,
                    [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
                )
                .await
            {
                tracing::warn!("{e}");
            }
        } else if let Err(e) = self.set_mode(flavour, Mode::Hold).await {
            tracing::warn!("{e}");
        }
        self.setpoint.send_replace(None);
    }
}

/// Flies one mission with `controller` until it ends or `shutdown` completes.
pub async fn fly(
    cfg: BridgeConfig,
    controller: Box<dyn Controller>,
    shutdown: impl Future<Output = ()>,
) -> Result<FlightReport, BridgeError> {
    let cfg = cfg.validated()?;
    let tlog = cfg.record.as_deref().map(Tlog::create).transpose()?;
    let link = Link::open(&cfg.connect, cfg.system_id, cfg.component_id, tlog).await?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let (inbound_tx, inbound_rx) = mpsc::channel(16);
    let (sp_tx, sp_rx) = watch::channel::<Option<Setpoint>>(None);
    let sent = Arc::new(AtomicU64::new(0));
    let scale = cfg.time_scale;
    let mut tasks = tokio::task::JoinSet::new();
    tasks.spawn(Arc::clone(&link).receive(inbound_tx, stop_rx.clone()));
    tasks.spawn(offboard::sender(
        Arc::clone(&link),
        sp_rx,
        Duration::from_secs_f32(1.0 / cfg.setpoint_hz / scale),
        stop_rx.clone(),
        Arc::clone(&sent),
    ));
    tasks.spawn(heartbeat(
        Arc::clone(&link),
        Duration::from_secs_f32(1.0 / scale),
        stop_rx.clone(),
    ));
    // Mode changes, seen the moment a heartbeat arrives.
    let (mode_tx, mode_rx) = watch::channel(0u32);
    tasks.spawn(watch_mode(
        Arc::clone(&link),
        mode_tx,
        Duration::from_secs_f32(0.01 / scale),
        stop_rx.clone(),
    ));
    let goal = match cfg.goal {
        Goal::Local(p) => p,
        Goal::Global { .. } => Point3::origin(),
    };
    let mut flight = Flight {
        monitor: Monitor::new(
            SafetyConfig {
                goal_radius_m: cfg.env.goal_radius_m,
                ..cfg.safety.clone()
            }
            .scaled(scale),
        ),
        pilot: std::sync::Mutex::new(Pilot::new(controller, &cfg.env)),
        cfg,
        link: Arc::clone(&link),
        setpoint: sp_tx,
        inbound: inbound_rx,
        goal,
        flavour: None,
        events: Vec::new(),
        trajectory: Vec::new(),
        path_length_m: 0.0,
        steps: 0,
        engaged_at: None,
        last_yaw: 0.0,
    };
    tokio::pin!(shutdown);
    let prepared = tokio::select! {
        r = flight.prepare() => Some(r),
        _ = &mut shutdown => None,
    };
    let result = match prepared {
        Some(Err(e)) => Err(e),
        None => Ok((
            Outcome::Interrupted,
            "interrupted before the flight began".to_string(),
        )),
        Some(Ok(())) => Ok(tokio::select! {
            r = flight.control(mode_rx) => r,
            _ = &mut shutdown => (Outcome::Interrupted, "interrupted: holding".to_string()),
        }),
    };
    let report = match result {
        Ok((outcome, why)) => {
            flight.finish(&outcome, &why).await;
            Ok(FlightReport {
                message: why,
                autopilot: flight
                    .flavour
                    .map_or("unknown".into(), |f| format!("{f:?}").to_lowercase()),
                path_length_m: flight.path_length_m,
                trajectory: std::mem::take(&mut flight.trajectory),
                duration_s: flight
                    .engaged_at
                    .map_or(0.0, |t| t.elapsed().as_secs_f32() * scale),
                setpoints_sent: sent.load(Ordering::Relaxed),
                controller_steps: flight.steps,
                events: std::mem::take(&mut flight.events),
                outcome,
            })
        }
        Err(e) => {
            flight.setpoint.send_replace(None);
            Err(e)
        }
    };
    // Give the sender a moment to notice `None`, then stop everyone.
    tokio::time::sleep(Duration::from_millis(20)).await;
    let _ = stop_tx.send(true);
    let _ = tokio::time::timeout(Duration::from_secs(2), async {
        while tasks.join_next().await.is_some() {}
    })
    .await;
    tasks.abort_all();
    link.flush();
    drop(stop_rx);
    report
}

async fn heartbeat(link: Arc<Link>, period: Duration, mut stop: watch::Receiver<bool>) {
    let mut tick = tokio::time::interval(period);
    loop {
        tokio::select! {
            _ = stop.wait_for(|s| *s) => return,
            _ = tick.tick() => {}
        }
        let msg = Msg::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: dialect::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: dialect::MavModeFlag::empty(),
            system_status: dialect::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        link.send(&msg).await;
    }
}

/// Publishes the vehicle's custom mode whenever it changes.
async fn watch_mode(
    link: Arc<Link>,
    tx: watch::Sender<u32>,
    poll: Duration,
    mut stop: watch::Receiver<bool>,
) {
    let mut tick = tokio::time::interval(poll.max(Duration::from_millis(2)));
    loop {
        tokio::select! {
            _ = stop.wait_for(|s| *s) => return,
            _ = tick.tick() => {}
        }
        let mode = link
            .telemetry
            .lock()
            .expect("telemetry lock")
            .heartbeat
            .map(|h| h.value.custom_mode);
        if let Some(m) = mode {
            tx.send_if_modified(|old| {
                let changed = *old != m;
                *old = m;
                changed
            });
        }
    }
}
