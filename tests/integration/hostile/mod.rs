//! Hostile but well-formed frames of every message type `fly` reads, for
//! tests/integration/fuzz.rs and benches/bridge.rs: proptest draws a [`Spec`] per frame
//! (kind, sender, field, extreme value, time step); [`Builder`] turns specs
//! into messages in order, keeping each stream's clock so that "time going
//! backwards" really steps back, and says whether the frame must be
//! rejected (an oracle written from docs/security.md, not from the code).

#![allow(dead_code)]

use std::collections::HashMap;

use navbridge::link::dialect::{self, MavAutopilot, MavModeFlag, MavState, MavType};
use navbridge::link::{Flavour, Mode, Msg, SysComp};
use proptest::prelude::*;

/// The followed autopilot.
pub const VEHICLE: SysComp = SysComp::new(1, 1);

/// Who sends: the vehicle, another component of its system (a sensor), a
/// spoofer's system, a ground station.
pub const SENDERS: [SysComp; 4] = [
    VEHICLE,
    SysComp::new(1, 158),
    SysComp::new(2, 1),
    SysComp::new(255, 190),
];

/// An extreme value: one that must be rejected, or one that is odd but valid.
#[derive(Debug, Clone, Copy)]
pub enum Value {
    /// NaN, ±inf, ±max, or beyond every limit (|v| ≥ 1e6).
    Bad(f32),
    /// 0, -0, or small.
    Edge(f32),
}

/// One frame to build.
#[derive(Debug, Clone)]
pub struct Spec {
    /// Message kind, 0..8.
    pub kind: u8,
    /// Index into [`SENDERS`].
    pub sender: usize,
    /// Which field gets the value (per kind).
    pub field: u8,
    /// The value.
    pub value: Value,
    /// Time steps back this far when > 0 (ms); else forward 20 ms.
    pub back_ms: u32,
}

/// NaN, ±inf, ±f32::MAX, or huge.
pub fn bad_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(f32::MAX),
        Just(f32::MIN),
        (1.0e6f32..1.0e30),
        (-1.0e30f32..-1.0e6),
    ]
}

/// A frame spec; about one frame in three carries a bad value, one in ten
/// steps back in time.
pub fn spec() -> impl Strategy<Value = Spec> {
    let value = prop_oneof![
        1 => bad_f32().prop_map(Value::Bad),
        2 => prop_oneof![Just(0.0f32), Just(-0.0f32), -1.0f32..1.0].prop_map(Value::Edge),
    ];
    let back = prop_oneof![9 => Just(0u32), 1 => 1u32..=10_000];
    (0u8..8, 0usize..4, 0u8..8, value, back).prop_map(|(kind, sender, field, value, back_ms)| {
        Spec {
            kind,
            sender,
            field,
            value,
            back_ms,
        }
    })
}

/// A frame and whether it must be rejected if its sender is believed.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Sender.
    pub from: SysComp,
    /// The message.
    pub msg: Msg,
    /// Must be rejected (bad value or time stepping back).
    pub bad: bool,
}

/// The heartbeat of an armed PX4 in OFFBOARD from `from`.
pub fn heartbeat() -> Msg {
    Msg::HEARTBEAT(dialect::HEARTBEAT_DATA {
        custom_mode: Flavour::Px4.encode(Mode::External),
        mavtype: MavType::MAV_TYPE_QUADROTOR,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// Builds frames in order, with each stream's clock.
#[derive(Debug, Default)]
pub struct Builder {
    clock_ms: u32,
    /// Last time accepted per stream: (kind, component, sensor id).
    last: HashMap<(u8, u8, u8), u64>,
}

impl Builder {
    /// Whether `from` is believed for `kind` (state from the vehicle only,
    /// ranges from any component of its system).
    pub fn believed(kind: u8, from: SysComp) -> bool {
        match kind {
            5 | 6 => from.system == VEHICLE.system,
            _ => from == VEHICLE,
        }
    }

    /// A time stamp for stream `key`: forward, or `back_ms` behind its last
    /// accepted one (then `true`: must be rejected).
    fn time(&mut self, key: (u8, u8, u8), back_ms: u32, scale: u64) -> (u64, bool) {
        let last = self.last.get(&key).copied();
        match last {
            Some(l) if back_ms > 0 && l >= u64::from(back_ms) * scale => {
                (l - u64::from(back_ms) * scale, true)
            }
            _ => (u64::from(self.clock_ms) * scale, false),
        }
    }

    /// The frame of `s`.
    pub fn build(&mut self, s: &Spec) -> Frame {
        self.clock_ms += 20;
        let from = SENDERS[s.sender];
        let (v, value_bad) = match s.value {
            Value::Bad(v) => (v, true),
            Value::Edge(v) => (v, false),
        };
        let key = (
            s.kind,
            from.component,
            if s.kind == 5 { s.field } else { 0 },
        );
        let (msg, bad, timed) = match s.kind {
            0 => (heartbeat(), false, false),
            1 => {
                let (t, back) = self.time(key, s.back_ms, 1);
                let mut f = [1.0f32, 2.0, -5.0, 0.5, 0.0, 0.0];
                f[usize::from(s.field) % 6] = v;
                let m = Msg::LOCAL_POSITION_NED(dialect::LOCAL_POSITION_NED_DATA {
                    time_boot_ms: t as u32,
                    x: f[0],
                    y: f[1],
                    z: f[2],
                    vx: f[3],
                    vy: f[4],
                    vz: f[5],
                });
                (m, value_bad || back, true)
            }
            2 => {
                let (t, back) = self.time(key, s.back_ms, 1);
                let mut f = [0.0f32, 0.0, 0.3, 0.0, 0.0, 0.0];
                f[usize::from(s.field) % 6] = v;
                let m = Msg::ATTITUDE(dialect::ATTITUDE_DATA {
                    time_boot_ms: t as u32,
                    roll: f[0],
                    pitch: f[1],
                    yaw: f[2],
                    rollspeed: f[3],
                    pitchspeed: f[4],
                    yawspeed: f[5],
                });
                (m, value_bad || back, true)
            }
            3 => {
                let mut h = dialect::HOME_POSITION_DATA {
                    latitude: 473_977_420,
                    longitude: 85_455_940,
                    altitude: 488_000,
                    q: [1.0, 0.0, 0.0, 0.0],
                    ..Default::default()
                };
                // Integers: out of range when bad, at the limits when edge.
                let (lat, lon, alt) = if value_bad {
                    (i32::MAX, i32::MIN, i32::MAX)
                } else {
                    (900_000_000, -1_800_000_000, -10_000_000)
                };
                match s.field % 3 {
                    0 => h.latitude = lat,
                    1 => h.longitude = lon,
                    _ => h.altitude = alt,
                }
                (Msg::HOME_POSITION(h), value_bad, false)
            }
            4 => (
                Msg::EXTENDED_SYS_STATE(dialect::EXTENDED_SYS_STATE_DATA {
                    vtol_state: dialect::MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                    landed_state: dialect::MavLandedState::MAV_LANDED_STATE_IN_AIR,
                }),
                false,
                false,
            ),
            5 => {
                let (t, back) = self.time(key, s.back_ms, 1);
                let (d, bad) = distance_sensor(t as u32, s.field, s.value);
                (Msg::DISTANCE_SENSOR(d), bad || back, true)
            }
            6 => {
                let (t, back) = self.time(key, s.back_ms, 1000);
                let (o, bad) = obstacle_distance(t, s.field, s.value);
                (Msg::OBSTACLE_DISTANCE(o), bad || back, true)
            }
            _ => (
                Msg::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
                    command: dialect::MavCmd::MAV_CMD_DO_SET_MODE,
                    result: dialect::MavResult::MAV_RESULT_ACCEPTED,
                    target_system: 1,
                    target_component: 191,
                    ..Default::default()
                }),
                false,
                false,
            ),
        };
        if timed && !bad && Self::believed(s.kind, from) {
            let t = match &msg {
                Msg::LOCAL_POSITION_NED(p) => u64::from(p.time_boot_ms),
                Msg::ATTITUDE(a) => u64::from(a.time_boot_ms),
                Msg::DISTANCE_SENSOR(d) => u64::from(d.time_boot_ms),
                Msg::OBSTACLE_DISTANCE(o) => o.time_usec,
                _ => 0,
            };
            self.last.insert(key, t);
        }
        Frame { from, msg, bad }
    }
}

/// A DISTANCE_SENSOR for beam `field` (0..8) with one extreme field.
fn distance_sensor(t: u32, field: u8, value: Value) -> (dialect::DISTANCE_SENSOR_DATA, bool) {
    let Msg::DISTANCE_SENSOR(mut d) =
        navbridge::link::ranges::distance_sensor(t, usize::from(field) * 4, 3.0, 10.0)
    else {
        unreachable!()
    };
    let bad = matches!(value, Value::Bad(_));
    let v = match value {
        Value::Bad(v) | Value::Edge(v) => v,
    };
    match (field % 4, bad) {
        (0, true) => d.max_distance = 0,
        (0, false) => d.current_distance = 0,
        (1, true) => d.min_distance = d.max_distance + 1,
        (1, false) => d.current_distance = u16::MAX,
        (2, _) => d.horizontal_fov = if bad { v } else { v.abs() },
        (_, true) => {
            // A zero-norm or non-finite quaternion without a beam id.
            d.id = 200;
            d.quaternion = if v.is_nan() {
                [v, 0.0, 0.0, 0.0]
            } else {
                [0.0; 4]
            };
        }
        (_, false) => {}
    }
    (d, bad)
}

/// An OBSTACLE_DISTANCE with one extreme field.
fn obstacle_distance(
    t_us: u64,
    field: u8,
    value: Value,
) -> (dialect::OBSTACLE_DISTANCE_DATA, bool) {
    let ranges = [4.0; navbridge::observation::NUM_BEAMS];
    let Msg::OBSTACLE_DISTANCE(mut o) =
        navbridge::link::ranges::obstacle_distance(t_us, &ranges, 10.0)
    else {
        unreachable!()
    };
    let bad = matches!(value, Value::Bad(_));
    let v = match value {
        Value::Bad(v) | Value::Edge(v) => v,
    };
    match (field % 4, bad) {
        (0, true) => o.increment_f = v,
        (0, false) => o.distances = [0; 72],
        (1, true) => o.angle_offset = v,
        (1, false) => o.angle_offset = v * 90.0,
        (2, true) => o.max_distance = 0,
        (2, false) => o.distances = [u16::MAX; 72],
        (_, true) => {
            o.increment = 0;
            o.increment_f = 0.0;
        }
        (_, false) => o.increment_f = 0.0,
    }
    (o, bad)
}
