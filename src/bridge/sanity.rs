//! The check of every value the bridge reads from the autopilot, before it
//! reaches the telemetry cache: well-formed frames can still carry NaN,
//! infinities, impossible ranges, zero-norm quaternions or time going
//! backwards. A frame with one bad value is rejected whole (the cache keeps
//! its last good value, which ages into the safety rules' stale-state
//! brake); the reason is counted, and the connection says so in a
//! rate-limited STATUSTEXT ([`RateLimit`]). Limits: docs/security.md.

use std::time::Duration;

use tokio::time::Instant;

use crate::link::dialect::{self, MavSensorOrientation};
use crate::link::Msg;

/// Farther from the local origin than this is not a position, m.
pub const MAX_POSITION_M: f32 = 1.0e5;
/// Faster than this (any axis) is not a multirotor's velocity, m/s.
pub const MAX_SPEED_MPS: f32 = 100.0;
/// Higher or lower than this (AMSL) is not a home altitude, m.
pub const MAX_HOME_ALT_M: f32 = 10_000.0;
/// A stream whose time steps back by at most this is out of order (a
/// replay or reordering) and rejected; a larger step back is an autopilot
/// reboot and accepted, ms.
pub const MAX_BACKSTEP_MS: u64 = 10_000;

/// Why a frame was rejected: message, field, reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bad {
    /// The message name.
    pub message: &'static str,
    /// The field.
    pub field: &'static str,
    /// What is wrong with it.
    pub why: &'static str,
}

impl Bad {
    /// The counter's name: `MESSAGE.field: why`.
    pub fn key(&self) -> String {
        format!("{}.{}: {}", self.message, self.field, self.why)
    }
}

/// The latest time stamp of each stream, for "time going backwards".
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Clocks {
    local_position_ms: Option<u64>,
    attitude_ms: Option<u64>,
    /// Per (component, sensor id): sensors publish on their own clocks.
    distance_ms: std::collections::BTreeMap<(u8, u8), u64>,
    /// Per component.
    obstacle_us: std::collections::BTreeMap<u8, u64>,
}

fn bad(message: &'static str, field: &'static str, why: &'static str) -> Result<(), Bad> {
    Err(Bad {
        message,
        field,
        why,
    })
}

fn finite(message: &'static str, fields: &[(&'static str, f32)], limit: f32) -> Result<(), Bad> {
    for &(field, v) in fields {
        if !v.is_finite() {
            return bad(message, field, "not finite");
        }
        if v.abs() > limit {
            return bad(message, field, "out of range");
        }
    }
    Ok(())
}

/// Moves `last` to `t` unless `t` steps back by at most `max_back` (then
/// rejected). `t` is widened by the caller; u32 wrap-around (49 days) is a
/// large step back, accepted as a reboot.
fn forward(
    message: &'static str,
    field: &'static str,
    last: &mut Option<u64>,
    t: u64,
    max_back: u64,
) -> Result<(), Bad> {
    if let Some(l) = *last {
        if t < l && l - t <= max_back {
            return bad(message, field, "time went backwards");
        }
    }
    *last = Some(t);
    Ok(())
}

/// Checks one message from component `component` of the vehicle; on
/// success records its time stamp in `clocks`.
pub fn check(msg: &Msg, component: u8, clocks: &mut Clocks) -> Result<(), Bad> {
    match msg {
        Msg::LOCAL_POSITION_NED(p) => {
            const M: &str = "LOCAL_POSITION_NED";
            finite(M, &[("x", p.x), ("y", p.y), ("z", p.z)], MAX_POSITION_M)?;
            finite(
                M,
                &[("vx", p.vx), ("vy", p.vy), ("vz", p.vz)],
                MAX_SPEED_MPS,
            )?;
            let t = u64::from(p.time_boot_ms);
            forward(
                M,
                "time_boot_ms",
                &mut clocks.local_position_ms,
                t,
                MAX_BACKSTEP_MS,
            )
        }
        Msg::ATTITUDE(a) => {
            const M: &str = "ATTITUDE";
            let angles = [("roll", a.roll), ("pitch", a.pitch), ("yaw", a.yaw)];
            finite(M, &angles, 2.0 * std::f32::consts::PI + 0.01)?;
            let rates = [
                ("rollspeed", a.rollspeed),
                ("pitchspeed", a.pitchspeed),
                ("yawspeed", a.yawspeed),
            ];
            finite(M, &rates, 100.0)?;
            let t = u64::from(a.time_boot_ms);
            forward(
                M,
                "time_boot_ms",
                &mut clocks.attitude_ms,
                t,
                MAX_BACKSTEP_MS,
            )
        }
        Msg::HOME_POSITION(h) => home(h),
        Msg::ESTIMATOR_STATUS(e) => {
            const M: &str = "ESTIMATOR_STATUS";
            let accuracy = [("pos_horiz_accuracy", e.pos_horiz_accuracy)];
            finite(M, &accuracy, MAX_POSITION_M)?;
            if e.pos_horiz_accuracy < 0.0 {
                return bad(M, "pos_horiz_accuracy", "negative");
            }
            Ok(())
        }
        Msg::DISTANCE_SENSOR(d) => {
            distance_sensor(d)?;
            let t = u64::from(d.time_boot_ms);
            let mut last = clocks.distance_ms.get(&(component, d.id)).copied();
            const M: &str = "DISTANCE_SENSOR";
            forward(M, "time_boot_ms", &mut last, t, MAX_BACKSTEP_MS)?;
            clocks.distance_ms.insert((component, d.id), t);
            Ok(())
        }
        Msg::OBSTACLE_DISTANCE(o) => {
            obstacle_distance(o)?;
            const M: &str = "OBSTACLE_DISTANCE";
            let max_back = MAX_BACKSTEP_MS * 1000;
            let mut last = clocks.obstacle_us.get(&component).copied();
            forward(M, "time_usec", &mut last, o.time_usec, max_back)?;
            clocks.obstacle_us.insert(component, o.time_usec);
            Ok(())
        }
        _ => Ok(()),
    }
}

fn home(h: &dialect::HOME_POSITION_DATA) -> Result<(), Bad> {
    const M: &str = "HOME_POSITION";
    if h.latitude.unsigned_abs() > 900_000_000 {
        return bad(M, "latitude", "out of range");
    }
    if h.longitude.unsigned_abs() > 1_800_000_000 {
        return bad(M, "longitude", "out of range");
    }
    if h.altitude.unsigned_abs() as f32 > MAX_HOME_ALT_M * 1000.0 {
        return bad(M, "altitude", "out of range");
    }
    Ok(())
}

fn distance_sensor(d: &dialect::DISTANCE_SENSOR_DATA) -> Result<(), Bad> {
    const M: &str = "DISTANCE_SENSOR";
    if d.max_distance == 0 {
        return bad(M, "max_distance", "zero");
    }
    if d.min_distance > d.max_distance {
        return bad(M, "min_distance", "above max_distance");
    }
    let fov = [
        ("horizontal_fov", d.horizontal_fov),
        ("vertical_fov", d.vertical_fov),
    ];
    for (field, v) in fov {
        if !(v.is_finite() && (0.0..=2.0 * std::f32::consts::PI).contains(&v)) {
            return bad(M, field, "not an angle in [0, 2 pi]");
        }
    }
    if d.orientation == MavSensorOrientation::MAV_SENSOR_ROTATION_CUSTOM {
        let [w, x, y, z] = d.quaternion;
        let n2 = w * w + x * x + y * y + z * z;
        // All zero with a beam id: the documented id fallback.
        let id_fallback = n2 == 0.0 && usize::from(d.id) < crate::observation::NUM_BEAMS;
        let unit = n2.is_finite() && (n2.sqrt() - 1.0).abs() <= 0.05;
        if !(id_fallback || unit) {
            return bad(M, "quaternion", "not a unit quaternion");
        }
    }
    Ok(())
}

fn obstacle_distance(o: &dialect::OBSTACLE_DISTANCE_DATA) -> Result<(), Bad> {
    const M: &str = "OBSTACLE_DISTANCE";
    if o.max_distance == 0 {
        return bad(M, "max_distance", "zero");
    }
    if o.min_distance > o.max_distance {
        return bad(M, "min_distance", "above max_distance");
    }
    if !(o.increment_f.is_finite() && o.increment_f >= 0.0 && o.increment_f <= 360.0) {
        return bad(M, "increment_f", "not an angle in [0, 360]");
    }
    if o.increment_f == 0.0 && o.increment == 0 {
        return bad(M, "increment", "zero");
    }
    if !(o.angle_offset.is_finite() && o.angle_offset.abs() <= 360.0) {
        return bad(M, "angle_offset", "not an angle in [-360, 360]");
    }
    Ok(())
}

/// At most one warning per `every`; counts what it held back.
#[derive(Debug, Clone)]
pub struct RateLimit {
    every: Duration,
    last: Option<Instant>,
    held_back: u64,
}

impl RateLimit {
    /// One warning per `every`.
    pub fn new(every: Duration) -> Self {
        RateLimit {
            every,
            last: None,
            held_back: 0,
        }
    }

    /// `Some(n)` when a warning may go out at `now` (`n`: how many were
    /// held back since the last one), `None` when it must wait.
    pub fn allow(&mut self, now: Instant) -> Option<u64> {
        match self.last {
            Some(l) if now.duration_since(l) < self.every => {
                self.held_back += 1;
                None
            }
            _ => {
                self.last = Some(now);
                Some(std::mem::take(&mut self.held_back))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn position(ms: u32, x: f32) -> Msg {
        Msg::LOCAL_POSITION_NED(dialect::LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            x,
            ..Default::default()
        })
    }

    fn check1(m: &Msg, c: &mut Clocks) -> Result<(), Bad> {
        check(m, 1, c)
    }

    #[test]
    fn nan_infinite_and_far_positions_are_rejected_by_field() {
        let mut c = Clocks::default();
        assert!(check1(&position(1, 3.0), &mut c).is_ok());
        let e = check1(&position(2, f32::NAN), &mut c).unwrap_err();
        assert_eq!(e.key(), "LOCAL_POSITION_NED.x: not finite");
        let e = check1(&position(2, 2.0e5), &mut c).unwrap_err();
        assert_eq!(e.why, "out of range");
        assert!(check1(&position(2, f32::NEG_INFINITY), &mut c).is_err());
    }

    #[test]
    fn an_estimator_accuracy_that_is_not_a_length_is_rejected() {
        let status = |a: f32| {
            Msg::ESTIMATOR_STATUS(dialect::ESTIMATOR_STATUS_DATA {
                pos_horiz_accuracy: a,
                ..Default::default()
            })
        };
        let mut c = Clocks::default();
        assert!(check1(&status(0.4), &mut c).is_ok());
        let e = check1(&status(f32::NAN), &mut c).unwrap_err();
        assert_eq!(e.key(), "ESTIMATOR_STATUS.pos_horiz_accuracy: not finite");
        assert_eq!(check1(&status(-1.0), &mut c).unwrap_err().why, "negative");
    }

    #[test]
    fn time_going_backwards_is_rejected_but_a_reboot_is_not() {
        let mut c = Clocks::default();
        assert!(check1(&position(50_000, 0.0), &mut c).is_ok());
        assert!(
            check1(&position(50_000, 0.0), &mut c).is_ok(),
            "a duplicate"
        );
        let e = check1(&position(49_000, 0.0), &mut c).unwrap_err();
        assert_eq!(e.why, "time went backwards");
        // A reboot restarts time_boot_ms near 0.
        assert!(check1(&position(200, 0.0), &mut c).is_ok());
        assert!(check1(&position(100, 0.0), &mut c).is_err());
    }

    #[test]
    fn zero_norm_quaternions_and_zero_ranges_are_rejected() {
        let Msg::DISTANCE_SENSOR(mut d) = crate::link::ranges::distance_sensor(0, 3, 2.0, 10.0)
        else {
            unreachable!()
        };
        let ok = |d: &dialect::DISTANCE_SENSOR_DATA| {
            check(&Msg::DISTANCE_SENSOR(d.clone()), 1, &mut Clocks::default())
        };
        assert!(ok(&d).is_ok());
        d.quaternion = [0.0; 4];
        assert!(ok(&d).is_ok(), "id fallback");
        d.id = 200;
        assert_eq!(ok(&d).unwrap_err().field, "quaternion");
        d.quaternion = [f32::NAN, 0.0, 0.0, 0.0];
        assert!(ok(&d).is_err());
        d.quaternion = [1.0, 0.0, 0.0, 0.0];
        d.max_distance = 0;
        assert_eq!(ok(&d).unwrap_err().field, "max_distance");
    }

    #[tokio::test(start_paused = true)]
    async fn one_warning_per_period_and_the_rest_counted() {
        let mut r = RateLimit::new(Duration::from_secs(1));
        assert_eq!(r.allow(Instant::now()), Some(0));
        for _ in 0..5 {
            assert_eq!(r.allow(Instant::now()), None);
        }
        tokio::time::advance(Duration::from_millis(1001)).await;
        assert_eq!(r.allow(Instant::now()), Some(5));
    }
}
