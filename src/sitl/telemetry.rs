//! What the SITL puts on the wire, and at what rates.

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};

use super::autopilot::{Autopilot, Landed, VelocityTarget};
use crate::link::dialect::{self, *};
use crate::link::{Flavour, Mode, Msg};

/// Message ids the SITL can send: the dialect's `MessageData::ID`s, the
/// same ones the bridge asks for (bridge/streams.rs). Each is named after
/// its message, which documents it.
#[allow(missing_docs)]
pub mod ids {
    use crate::link::dialect::*;
    use mavlink::MessageData;

    pub const HEARTBEAT: u32 = HEARTBEAT_DATA::ID;
    pub const SYS_STATUS: u32 = SYS_STATUS_DATA::ID;
    pub const ATTITUDE: u32 = ATTITUDE_DATA::ID;
    pub const LOCAL_POSITION_NED: u32 = LOCAL_POSITION_NED_DATA::ID;
    pub const GLOBAL_POSITION_INT: u32 = GLOBAL_POSITION_INT_DATA::ID;
    /// Stands for all 35 beams, one DISTANCE_SENSOR each.
    pub const DISTANCE_SENSOR: u32 = DISTANCE_SENSOR_DATA::ID;
    pub const BATTERY_STATUS: u32 = BATTERY_STATUS_DATA::ID;
    pub const AUTOPILOT_VERSION: u32 = AUTOPILOT_VERSION_DATA::ID;
    pub const EXTENDED_SYS_STATE: u32 = EXTENDED_SYS_STATE_DATA::ID;
    pub const HOME_POSITION: u32 = HOME_POSITION_DATA::ID;
    pub const OBSTACLE_DISTANCE: u32 = OBSTACLE_DISTANCE_DATA::ID;
    /// PX4's estimator report.
    pub const ESTIMATOR_STATUS: u32 = ESTIMATOR_STATUS_DATA::ID;
    /// ArduPilot's estimator report.
    pub const EKF_STATUS_REPORT: u32 = EKF_STATUS_REPORT_DATA::ID;

    /// Every message the SITL can produce on request.
    pub const ALL: [u32; 13] = [
        HEARTBEAT,
        SYS_STATUS,
        ATTITUDE,
        LOCAL_POSITION_NED,
        GLOBAL_POSITION_INT,
        DISTANCE_SENSOR,
        BATTERY_STATUS,
        AUTOPILOT_VERSION,
        EXTENDED_SYS_STATE,
        HOME_POSITION,
        OBSTACLE_DISTANCE,
        ESTIMATOR_STATUS,
        EKF_STATUS_REPORT,
    ];

    /// Whether `id` is one of them.
    pub fn can_send(id: u32) -> bool {
        ALL.contains(&id)
    }

    /// Whether the SITL sends `id` as `flavour`: each autopilot has its own
    /// estimator report.
    pub fn serves(id: u32, flavour: crate::link::Flavour) -> bool {
        use crate::link::Flavour;
        can_send(id)
            && match id {
                ESTIMATOR_STATUS => flavour == Flavour::Px4,
                EKF_STATUS_REPORT => flavour == Flavour::ArduPilot,
                _ => true,
            }
    }
}

/// Per-message intervals (simulated seconds) and when each is next due.
#[derive(Debug, Clone)]
pub struct Streams {
    flavour: Flavour,
    streams: BTreeMap<u32, (f64, f64)>,
}

impl Streams {
    /// The default streams of `flavour`.
    pub fn for_flavour(flavour: Flavour) -> Self {
        let mut s = BTreeMap::new();
        for (id, hz) in Self::DEFAULT_HZ {
            if ids::serves(id, flavour) {
                s.insert(id, (1.0 / hz, 0.0));
            }
        }
        Streams {
            flavour,
            streams: s,
        }
    }

    /// Default rates, Hz (each flavour streams its own estimator report).
    pub const DEFAULT_HZ: [(u32, f64); 12] = [
        (ids::HEARTBEAT, 1.0),
        (ids::SYS_STATUS, 1.0),
        (ids::EXTENDED_SYS_STATE, 2.0),
        (ids::ATTITUDE, 20.0),
        (ids::LOCAL_POSITION_NED, 20.0),
        (ids::GLOBAL_POSITION_INT, 5.0),
        (ids::HOME_POSITION, 0.5),
        (ids::BATTERY_STATUS, 1.0),
        (ids::DISTANCE_SENSOR, 10.0),
        (ids::OBSTACLE_DISTANCE, 10.0),
        (ids::ESTIMATOR_STATUS, 1.0),
        (ids::EKF_STATUS_REPORT, 1.0),
    ];

    /// SET_MESSAGE_INTERVAL: `interval_us` -1 stops, 0 restores the default.
    /// Returns false for a message the SITL cannot stream or a bad interval.
    pub fn set_interval(&mut self, id: u32, interval_us: f32, now: f64) -> bool {
        if !ids::serves(id, self.flavour)
            || id == ids::AUTOPILOT_VERSION
            || !interval_us.is_finite()
        {
            return false;
        }
        if interval_us < -0.5 {
            self.streams.remove(&id);
            return true;
        }
        let period = if interval_us.abs() < 0.5 {
            match Self::DEFAULT_HZ.iter().find(|(i, _)| *i == id) {
                Some((_, hz)) => 1.0 / hz,
                None => return false,
            }
        } else {
            // No faster than 200 Hz.
            (f64::from(interval_us) * 1e-6).max(0.005)
        };
        self.streams.insert(id, (period, now));
        true
    }

    /// The interval of `id`, s, if streamed.
    pub fn interval(&self, id: u32) -> Option<f64> {
        self.streams.get(&id).map(|(p, _)| *p)
    }

    /// Ids due at `now`; each is rescheduled.
    pub fn due(&mut self, now: f64) -> Vec<u32> {
        let mut out = Vec::new();
        for (id, (period, next)) in self.streams.iter_mut() {
            if now + 1e-9 >= *next {
                out.push(*id);
                *next += *period;
                if *next < now {
                    *next = now + *period;
                }
            }
        }
        out
    }
}

/// The estimator report `id` (ESTIMATOR_STATUS or EKF_STATUS_REPORT) at
/// `usec`: 1-σ accuracies `horiz_m` and `vert_m`; `owned`: the horizontal
/// position and velocity are valid (else only attitude and height are, as
/// after a GNSS loss without optical flow).
pub fn estimator_status(id: u32, usec: u64, horiz_m: f32, vert_m: f32, owned: bool) -> Msg {
    use dialect::EstimatorStatusFlags as S;
    let mut flags = S::ESTIMATOR_ATTITUDE | S::ESTIMATOR_VELOCITY_VERT | S::ESTIMATOR_POS_VERT_ABS;
    if owned {
        flags |= S::ESTIMATOR_VELOCITY_HORIZ
            | S::ESTIMATOR_POS_HORIZ_REL
            | S::ESTIMATOR_POS_HORIZ_ABS
            | S::ESTIMATOR_PRED_POS_HORIZ_REL
            | S::ESTIMATOR_PRED_POS_HORIZ_ABS;
    }
    if id == ids::EKF_STATUS_REPORT {
        // ArduPilot's EKF_STATUS_FLAGS share these bits' layout.
        return Msg::EKF_STATUS_REPORT(dialect::EKF_STATUS_REPORT_DATA {
            flags: dialect::EkfStatusFlags::from_bits_truncate(flags.bits()),
            ..Default::default()
        });
    }
    Msg::ESTIMATOR_STATUS(dialect::ESTIMATOR_STATUS_DATA {
        time_usec: usec,
        pos_horiz_accuracy: horiz_m,
        pos_vert_accuracy: vert_m,
        flags,
        ..Default::default()
    })
}

/// Builds telemetry messages from the autopilot's state.
#[derive(Debug, Clone)]
pub struct Emitter {
    flavour: Flavour,
    origin: Point3<f32>,
    home_global: [f64; 3],
}

impl Emitter {
    /// For a vehicle whose local origin is `origin` (world frame) at
    /// `home_global` = [lat, lon, alt AMSL].
    pub fn new(flavour: Flavour, origin: Point3<f32>, home_global: [f64; 3]) -> Self {
        Emitter {
            flavour,
            origin,
            home_global,
        }
    }

    fn local(&self, p: &Point3<f32>) -> Vector3<f32> {
        p - self.origin
    }

    /// The message `id` now, if it is one this builder makes.
    pub fn message(&self, id: u32, ap: &Autopilot, now: f64) -> Option<Msg> {
        let ms = (now * 1000.0) as u32;
        let usec = (now * 1e6) as u64;
        let l = self.local(&ap.position);
        let v = ap.velocity;
        Some(match id {
            ids::HEARTBEAT => {
                let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
                if ap.armed {
                    base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
                }
                if matches!(
                    ap.mode,
                    Mode::External | Mode::Hold | Mode::Takeoff | Mode::Land | Mode::Rtl
                ) {
                    base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
                }
                // After a crash PX4 is in lockdown / termination
                // (`src/modules/mavlink/streams/HEARTBEAT.hpp`); ArduPilot
                // has disarmed (see `Runner::announce_crash`).
                let status = if ap.crashed.is_some() && self.flavour == Flavour::Px4 {
                    MavState::MAV_STATE_FLIGHT_TERMINATION
                } else if ap.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                };
                Msg::HEARTBEAT(dialect::HEARTBEAT_DATA {
                    custom_mode: self.flavour.encode(ap.mode),
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: self.flavour.autopilot(),
                    base_mode: base,
                    system_status: status,
                    mavlink_version: 3,
                })
            }
            ids::SYS_STATUS => {
                let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_LASER_POSITION
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                    | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
                    | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY;
                Msg::SYS_STATUS(dialect::SYS_STATUS_DATA {
                    onboard_control_sensors_present: sensors,
                    onboard_control_sensors_enabled: sensors,
                    onboard_control_sensors_health: sensors,
                    load: 200,
                    voltage_battery: 16_000,
                    current_battery: 1_000,
                    drop_rate_comm: 0,
                    errors_comm: 0,
                    errors_count1: 0,
                    errors_count2: 0,
                    errors_count3: 0,
                    errors_count4: 0,
                    battery_remaining: 80,
                    onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
                })
            }
            ids::EXTENDED_SYS_STATE => Msg::EXTENDED_SYS_STATE(dialect::EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: match ap.landed {
                    Landed::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                    Landed::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                    Landed::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                    Landed::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
                },
            }),
            ids::ATTITUDE => Msg::ATTITUDE(dialect::ATTITUDE_DATA {
                time_boot_ms: ms,
                roll: 0.0,
                pitch: 0.0,
                yaw: ap.heading,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: ap.yaw_rate,
            }),
            ids::LOCAL_POSITION_NED => Msg::LOCAL_POSITION_NED(dialect::LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: l.x,
                y: l.y,
                z: -l.z,
                vx: v.x,
                vy: v.y,
                vz: -v.z,
            }),
            ids::GLOBAL_POSITION_INT => {
                let (lat, lon) =
                    self.flavour
                        .local_to_global(self.home_global, f64::from(l.x), f64::from(l.y));
                let hdg =
                    (ap.heading.to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36000;
                Msg::GLOBAL_POSITION_INT(dialect::GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat: (lat * 1e7).round() as i32,
                    lon: (lon * 1e7).round() as i32,
                    alt: ((self.home_global[2] + f64::from(l.z)) * 1000.0).round() as i32,
                    relative_alt: (l.z * 1000.0).round() as i32,
                    vx: (v.x * 100.0).round() as i16,
                    vy: (v.y * 100.0).round() as i16,
                    vz: (-v.z * 100.0).round() as i16,
                    hdg,
                })
            }
            ids::HOME_POSITION => Msg::HOME_POSITION(dialect::HOME_POSITION_DATA {
                latitude: (self.home_global[0] * 1e7).round() as i32,
                longitude: (self.home_global[1] * 1e7).round() as i32,
                altitude: (self.home_global[2] * 1000.0).round() as i32,
                x: 0.0,
                y: 0.0,
                z: 0.0,
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: 0.0,
                approach_y: 0.0,
                approach_z: 0.0,
                time_usec: usec,
            }),
            ids::BATTERY_STATUS => {
                let mut voltages = [u16::MAX; 10];
                voltages[0] = 16_000;
                Msg::BATTERY_STATUS(dialect::BATTERY_STATUS_DATA {
                    current_consumed: -1,
                    energy_consumed: -1,
                    temperature: i16::MAX,
                    voltages,
                    current_battery: 100,
                    id: 0,
                    battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                    mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                    battery_remaining: 80,
                    time_remaining: 0,
                    charge_state: MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
                    voltages_ext: [0; 4],
                    mode: MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
                    fault_bitmask: MavBatteryFault::empty(),
                })
            }
            ids::AUTOPILOT_VERSION => Msg::AUTOPILOT_VERSION(dialect::AUTOPILOT_VERSION_DATA {
                capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    // How PARAM_VALUE carries integers (sitl/params.rs).
                    | match self.flavour {
                        Flavour::Px4 => MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                        Flavour::ArduPilot => MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
                    }
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                uid: 0x6e61_7662_7269_6467,
                flight_sw_version: match self.flavour {
                    Flavour::Px4 => 0x010F_0000,
                    Flavour::ArduPilot => 0x0406_0000,
                },
                middleware_sw_version: 0,
                os_sw_version: 0,
                board_version: 0,
                vendor_id: 0,
                product_id: 0,
                flight_custom_version: [0; 8],
                middleware_custom_version: [0; 8],
                os_custom_version: [0; 8],
                uid2: [0; 18],
            }),
            _ => return None,
        })
    }
}

/// The velocity setpoint in a SET_POSITION_TARGET_LOCAL_NED, if it carries
/// one (velocity not ignored, finite) in a frame we honour: LOCAL_NED, or a
/// body frame rotated by the current `heading`. (The deprecated BODY_NED
/// frames are still what many ground stations send.)
#[allow(deprecated)]
pub fn velocity_target(
    sp: &dialect::SET_POSITION_TARGET_LOCAL_NED_DATA,
    heading: f32,
) -> Option<VelocityTarget> {
    let m = sp.type_mask;
    let vel_ignored = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
    if m.intersects(vel_ignored) || !(sp.vx.is_finite() && sp.vy.is_finite() && sp.vz.is_finite()) {
        return None;
    }
    let (vn, ve) = match sp.coordinate_frame {
        MavFrame::MAV_FRAME_LOCAL_NED | MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (sp.vx, sp.vy),
        MavFrame::MAV_FRAME_BODY_NED
        | MavFrame::MAV_FRAME_BODY_OFFSET_NED
        | MavFrame::MAV_FRAME_BODY_FRD => {
            let (s, c) = heading.sin_cos();
            (sp.vx * c - sp.vy * s, sp.vx * s + sp.vy * c)
        }
        _ => return None,
    };
    let yaw = (!m.contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        && sp.yaw.is_finite())
    .then_some(sp.yaw);
    let yaw_rate = (yaw.is_none()
        && !m.contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        && sp.yaw_rate.is_finite())
    .then_some(sp.yaw_rate);
    Some(VelocityTarget {
        velocity: Vector3::new(vn, ve, -sp.vz),
        yaw,
        yaw_rate,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_follow_intervals() {
        let mut s = Streams::for_flavour(Flavour::Px4);
        assert!(s.set_interval(ids::ATTITUDE, 100_000.0, 0.0));
        assert!((s.interval(ids::ATTITUDE).unwrap() - 0.1).abs() < 1e-9);
        assert!(s.set_interval(ids::ATTITUDE, -1.0, 0.0));
        assert_eq!(s.interval(ids::ATTITUDE), None);
        assert!(!s.set_interval(9999, 1e5, 0.0));
        let mut n = 0;
        let mut t = 0.0;
        while t < 10.0 {
            n += s.due(t).iter().filter(|&&i| i == ids::HEARTBEAT).count();
            t += 0.02;
        }
        assert!((10..=11).contains(&n), "{n}");
    }

    #[test]
    fn each_flavour_streams_its_own_estimator_report() {
        let px4 = Streams::for_flavour(Flavour::Px4);
        let ap = Streams::for_flavour(Flavour::ArduPilot);
        assert!(px4.interval(ids::ESTIMATOR_STATUS).is_some());
        assert!(px4.interval(ids::EKF_STATUS_REPORT).is_none());
        assert!(ap.interval(ids::EKF_STATUS_REPORT).is_some());
        assert!(ap.interval(ids::ESTIMATOR_STATUS).is_none());
        let mut px4 = px4;
        assert!(!px4.set_interval(ids::EKF_STATUS_REPORT, 5e5, 0.0));
    }

    #[test]
    fn the_estimator_report_owns_the_position_unless_told_not_to() {
        use crate::bridge::estimator::EstimatorReport;
        let report = |id, owned| match estimator_status(id, 1, 0.4, 0.3, owned) {
            Msg::ESTIMATOR_STATUS(d) => EstimatorReport::from_estimator_status(&d),
            Msg::EKF_STATUS_REPORT(d) => EstimatorReport::from_ekf_status_report(&d),
            m => panic!("{m:?}"),
        };
        for id in [ids::ESTIMATOR_STATUS, ids::EKF_STATUS_REPORT] {
            assert_eq!(report(id, true).distrust(), None, "{id}");
            assert!(report(id, false).distrust().is_some(), "{id}");
        }
        assert_eq!(
            report(ids::ESTIMATOR_STATUS, true).horiz_accuracy_m,
            Some(0.4)
        );
    }
}
