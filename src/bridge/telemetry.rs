//! The telemetry cache: every message from the autopilot decoded once into a
//! typed latest value with the time it arrived (tokio's clock, so tests can
//! drive it), and the range fusion that turns DISTANCE_SENSOR and
//! OBSTACLE_DISTANCE into the 35 beams. The receive task publishes the cache
//! in a `watch` channel: readers borrow the latest, waiters `wait_for` it.

use nalgebra::{Point3, Vector3};
use tokio::sync::watch;
use tokio::time::Instant;

use super::estimator::EstimatorReport;
use super::sanity::{self, Bad, Clocks};
use super::shutdown::Shutdown;
use crate::link::dialect::{self, MavAutopilot, MavType};
use crate::link::flavour::is_armed;
use crate::link::ranges::{decode_distance_sensor, decode_obstacle_distance, BeamReading};
use crate::link::{Flavour, Mode, Msg, SysComp};
use crate::observation::NUM_BEAMS;

/// A value and when it arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped<T> {
    /// The decoded content.
    pub value: T,
    /// When it arrived (tokio's clock).
    pub at: Instant,
}

/// The autopilot's HEARTBEAT, decoded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heartbeat {
    /// PX4 or ArduPilot.
    pub flavour: Flavour,
    /// Raw custom mode.
    pub custom_mode: u32,
    /// Decoded mode.
    pub mode: Mode,
    /// Whether the motors are armed.
    pub armed: bool,
    /// MAV_STATE: PX4 sends FLIGHT_TERMINATION after a lockdown or flight
    /// termination, EMERGENCY when it lost control (see [`Alarm`]).
    pub system_status: dialect::MavState,
}

/// The autopilot's latest STATUSTEXT of severity EMERGENCY: how
/// PX4 ("Critical failure detected: ...", EMERGENCY) and ArduPilot ("Crash:
/// Disarming", EMERGENCY) announce a crash before they take the vehicle
/// (docs/deploy.md, "When the vehicle crashes").
#[derive(Debug, Clone, PartialEq)]
pub struct Alarm {
    /// MAV_SEVERITY_EMERGENCY (kept for what a caller may check).
    pub severity: dialect::MavSeverity,
    /// The text.
    pub text: String,
}

/// Position and velocity in the local frame (north, east, up).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Position, m (north, east, altitude above the local origin).
    pub position: Point3<f32>,
    /// Velocity, m/s (north, east, up).
    pub velocity: Vector3<f32>,
}

/// The 35 beams as last heard, m (`f32::INFINITY`: nothing in range or
/// never heard, see docs/deploy.md).
#[derive(Debug, Clone, PartialEq)]
pub struct RangeFusion {
    /// Latest range per beam.
    pub ranges_m: [f32; NUM_BEAMS],
    /// When each beam was last updated.
    pub updated: [Option<Instant>; NUM_BEAMS],
    /// When any beam was last updated.
    pub latest: Option<Instant>,
    scratch: Vec<BeamReading>,
}

impl Default for RangeFusion {
    fn default() -> Self {
        RangeFusion {
            ranges_m: [f32::INFINITY; NUM_BEAMS],
            updated: [None; NUM_BEAMS],
            latest: None,
            scratch: Vec::with_capacity(NUM_BEAMS),
        }
    }
}

impl RangeFusion {
    fn apply(&mut self, now: Instant) {
        for b in self.scratch.drain(..) {
            self.ranges_m[b.beam] = b.range_m;
            self.updated[b.beam] = Some(now);
            self.latest = Some(now);
        }
    }

    /// Folds one DISTANCE_SENSOR in.
    pub fn distance_sensor(&mut self, d: &dialect::DISTANCE_SENSOR_DATA, now: Instant) {
        decode_distance_sensor(d, &mut self.scratch);
        self.apply(now);
    }

    /// Folds one OBSTACLE_DISTANCE in; a north-aligned one is turned by
    /// `heading_rad`, the vehicle's yaw.
    pub fn obstacle_distance(
        &mut self,
        d: &dialect::OBSTACLE_DISTANCE_DATA,
        heading_rad: Option<f32>,
        now: Instant,
    ) {
        decode_obstacle_distance(d, heading_rad, &mut self.scratch);
        self.apply(now);
    }

    /// The ranges clipped to `max_range_m` (what `RangeScan` takes).
    pub fn clipped(&self, max_range_m: f32) -> [f32; NUM_BEAMS] {
        self.ranges_m
            .map(|r| if r.is_infinite() { max_range_m } else { r })
    }
}

/// The latest of everything, from the one vehicle we follow.
#[derive(Debug, Clone, Default)]
pub struct TelemetryCache {
    /// The autopilot, once heard.
    pub vehicle: Option<SysComp>,
    /// Its latest heartbeat.
    pub heartbeat: Option<Stamped<Heartbeat>>,
    /// LOCAL_POSITION_NED.
    pub kinematics: Option<Stamped<Kinematics>>,
    /// ATTITUDE yaw, rad.
    pub heading: Option<Stamped<f32>>,
    /// Home: latitude, longitude (deg), altitude AMSL (m).
    pub home: Option<[f64; 3]>,
    /// Landed state from EXTENDED_SYS_STATE.
    pub landed_state: Option<dialect::MavLandedState>,
    /// The latest EMERGENCY STATUSTEXT from the autopilot.
    pub alarm: Option<Stamped<Alarm>>,
    /// The estimator's word on its estimate (ESTIMATOR_STATUS or
    /// EKF_STATUS_REPORT).
    pub estimator: Option<Stamped<EstimatorReport>>,
    /// The 35 beams fused from the range messages.
    pub ranges: RangeFusion,
    /// Frames from the vehicle accepted.
    pub frames: u64,
    /// Follow only an autopilot of this system id (`--target-system`).
    pub target_system: Option<u8>,
    /// Every autopilot heard (for "unknown --target-system" errors).
    pub autopilots_heard: Vec<SysComp>,
    /// Frames ignored because another system or component sent them.
    pub ignored: u64,
    /// Frames from the vehicle rejected for a bad value, per reason.
    pub rejected: std::collections::BTreeMap<String, u64>,
    clocks: Clocks,
}

/// MAV_COMP_ID_AUTOPILOT1: the component the followed autopilot must be.
pub const AUTOPILOT_COMPONENT: u8 = 1;

/// Whether a HEARTBEAT comes from an autopilot (not a GCS, not a companion).
pub fn is_autopilot(h: &dialect::HEARTBEAT_DATA) -> bool {
    h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID
        && !matches!(
            h.mavtype,
            MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER
        )
}

impl TelemetryCache {
    /// An empty cache that will follow the first autopilot of system
    /// `target` (any system when `None`).
    pub fn locked_to(target: Option<u8>) -> Self {
        TelemetryCache {
            target_system: target,
            ..Default::default()
        }
    }

    /// Locks onto the first autopilot heartbeat (of the target system).
    fn meet(&mut self, from: SysComp, msg: &Msg) {
        let Msg::HEARTBEAT(h) = msg else { return };
        if !(is_autopilot(h) && Flavour::from_autopilot(h.autopilot).is_some()) {
            return;
        }
        if !self.autopilots_heard.contains(&from) && self.autopilots_heard.len() < 16 {
            self.autopilots_heard.push(from);
        }
        // The autopilot is component 1 (MAV_COMP_ID_AUTOPILOT1) on PX4 and
        // ArduPilot: another component claiming to be one is not followed.
        let wanted = self.target_system.is_none_or(|s| s == from.system);
        if self.vehicle.is_none() && wanted && from.component == AUTOPILOT_COMPONENT {
            self.vehicle = Some(from);
        }
    }

    /// Whether `msg` from `from` is the followed vehicle's to tell: state
    /// only from the autopilot's own system and component, range messages
    /// from any component of its system (sensors publish themselves).
    fn believes(vehicle: SysComp, from: SysComp, msg: &Msg) -> bool {
        match msg {
            Msg::DISTANCE_SENSOR(_) | Msg::OBSTACLE_DISTANCE(_) => from.system == vehicle.system,
            _ => from == vehicle,
        }
    }

    /// Folds in one message from `from` received at `now`. Messages from
    /// other systems or components than the followed vehicle are ignored
    /// (counted); a message with a bad value is rejected (counted) and
    /// returned as `Some(reason)`.
    pub fn update(&mut self, from: SysComp, msg: &Msg, now: Instant) -> Option<Bad> {
        self.meet(from, msg);
        let vehicle = self.vehicle?;
        if !Self::believes(vehicle, from, msg) {
            self.ignored += 1;
            return None;
        }
        if let Err(bad) = sanity::check(msg, from.component, &mut self.clocks) {
            *self.rejected.entry(bad.key()).or_default() += 1;
            return Some(bad);
        }
        self.frames += 1;
        self.fold(vehicle, from, msg, now);
        None
    }

    /// Folds a checked message of the vehicle in.
    fn fold(&mut self, vehicle: SysComp, from: SysComp, msg: &Msg, now: Instant) {
        match msg {
            Msg::HEARTBEAT(h) if from == vehicle => {
                if let Some(flavour) = Flavour::from_autopilot(h.autopilot) {
                    self.heartbeat = Some(Stamped {
                        value: Heartbeat {
                            flavour,
                            custom_mode: h.custom_mode,
                            mode: flavour.decode(h.custom_mode),
                            armed: is_armed(h.base_mode),
                            system_status: h.system_status,
                        },
                        at: now,
                    });
                }
            }
            Msg::LOCAL_POSITION_NED(p) => {
                self.kinematics = Some(Stamped {
                    value: Kinematics {
                        position: Point3::new(p.x, p.y, -p.z),
                        velocity: Vector3::new(p.vx, p.vy, -p.vz),
                    },
                    at: now,
                });
            }
            Msg::ATTITUDE(a) => {
                self.heading = Some(Stamped {
                    value: a.yaw,
                    at: now,
                })
            }
            Msg::HOME_POSITION(h) => {
                self.home = Some([
                    f64::from(h.latitude) * 1e-7,
                    f64::from(h.longitude) * 1e-7,
                    f64::from(h.altitude) * 1e-3,
                ]);
            }
            Msg::EXTENDED_SYS_STATE(e) => self.landed_state = Some(e.landed_state),
            Msg::ESTIMATOR_STATUS(e) => {
                self.estimated(EstimatorReport::from_estimator_status(e), now)
            }
            Msg::EKF_STATUS_REPORT(e) => {
                self.estimated(EstimatorReport::from_ekf_status_report(e), now)
            }
            Msg::STATUSTEXT(t) if from == vehicle => self.alarm(t, now),
            Msg::DISTANCE_SENSOR(d) => self.ranges.distance_sensor(d, now),
            Msg::OBSTACLE_DISTANCE(d) => {
                let heading = self.heading.map(|h| h.value);
                self.ranges.obstacle_distance(d, heading, now)
            }
            _ => {}
        }
    }
}

impl TelemetryCache {
    fn estimated(&mut self, value: EstimatorReport, at: Instant) {
        self.estimator = Some(Stamped { value, at });
    }

    /// Keeps a STATUSTEXT of severity EMERGENCY (a CRITICAL one after it,
    /// such as a failsafe's, must not hide it).
    fn alarm(&mut self, t: &dialect::STATUSTEXT_DATA, now: Instant) {
        if t.severity == dialect::MavSeverity::MAV_SEVERITY_EMERGENCY {
            self.alarm = Some(Stamped {
                value: Alarm {
                    severity: t.severity,
                    text: crate::link::statustext_str(t),
                },
                at: now,
            });
        }
    }
}

/// Publishes the vehicle's custom mode in `tx` the moment a heartbeat in
/// `cache` shows a new one, until `shutdown`.
pub async fn watch_mode(
    mut cache: watch::Receiver<TelemetryCache>,
    tx: watch::Sender<u32>,
    mut shutdown: Shutdown,
) {
    loop {
        tokio::select! {
            _ = shutdown.wait() => return,
            r = cache.changed() => if r.is_err() { return },
        }
        let mode = cache
            .borrow_and_update()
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

#[cfg(test)]
mod tests {
    use super::*;

    fn heartbeat() -> Msg {
        Msg::HEARTBEAT(dialect::HEARTBEAT_DATA {
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            ..Default::default()
        })
    }

    fn position(x: f32) -> Msg {
        Msg::LOCAL_POSITION_NED(dialect::LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1,
            x,
            ..Default::default()
        })
    }

    #[test]
    fn locks_onto_the_target_autopilot_and_believes_no_one_else() {
        let now = Instant::now();
        let mut t = TelemetryCache::locked_to(Some(3));
        t.update(SysComp::new(2, 1), &heartbeat(), now);
        t.update(SysComp::new(3, 42), &heartbeat(), now);
        assert_eq!(t.vehicle, None, "another system, a non-autopilot component");
        t.update(SysComp::new(3, 1), &heartbeat(), now);
        assert_eq!(t.vehicle, Some(SysComp::new(3, 1)));
        assert_eq!(t.autopilots_heard.len(), 3);
        t.update(SysComp::new(3, 42), &position(99.0), now);
        t.update(SysComp::new(2, 1), &position(99.0), now);
        assert!(t.kinematics.is_none());
        assert_eq!(t.ignored, 2);
        t.update(SysComp::new(3, 1), &position(5.0), now);
        assert_eq!(t.kinematics.unwrap().value.position.x, 5.0);
        // A rangefinder of the vehicle's own system is believed.
        let d = crate::link::ranges::distance_sensor(2, 17, 4.0, 10.0);
        t.update(SysComp::new(3, 158), &d, now);
        assert!((t.ranges.ranges_m[17] - 4.0).abs() < 0.01);
        // A bad value is returned and counted, and does not land.
        let bad = t.update(SysComp::new(3, 1), &position(f32::NAN), now);
        assert_eq!(bad.map(|b| b.field), Some("x"));
        assert_eq!(t.kinematics.unwrap().value.position.x, 5.0);
        assert_eq!(t.rejected.get("LOCAL_POSITION_NED.x: not finite"), Some(&1));
    }
}
