//! The vehicle: the paper's eq. 7 kinematics with a climb channel.
//!
//! ```text
//! v_{t+1}   = clamp(v_t + a_throttle * max_accel * dt, 0, v_max)
//! phi_{t+1} = phi_t + a_steer * max_turn_rate * dt
//! x_{t+1}   = x_t + v_{t+1} cos(phi_{t+1}) dt
//! y_{t+1}   = y_t + v_{t+1} sin(phi_{t+1}) dt
//! z_{t+1}   = z_t + a_climb * max_climb * dt
//! ```
//! With the defaults and dt = 1 s this is eq. 7 exactly: steering up to
//! ±π/6 per step, a speed change of up to ±1 m/s per step, speed in [0, 3].

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

pub mod response;
pub use response::{Command, Motion, Response};

/// One action: `[steering, throttle, climb]`, each in [-1, 1].
pub type Action = [f32; 3];

/// Limits of the vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleConfig {
    /// Top horizontal speed, m/s (paper: 3).
    pub max_speed_mps: f32,
    /// Speed change at full throttle, m/s².
    pub max_accel_mps2: f32,
    /// Heading change at full steering, rad/s (paper: π/6 per 1 s step).
    pub max_turn_rate_rps: f32,
    /// Vertical speed at full climb, m/s.
    pub max_climb_mps: f32,
    /// Radius of the sphere that stands for the vehicle in collision tests, m.
    pub radius_m: f32,
}

impl Default for VehicleConfig {
    fn default() -> Self {
        VehicleConfig {
            max_speed_mps: 3.0,
            max_accel_mps2: 1.0,
            max_turn_rate_rps: std::f32::consts::FRAC_PI_6,
            max_climb_mps: 2.0,
            radius_m: 0.4,
        }
    }
}

/// Where the vehicle is and how it moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Position (x north, y east, z altitude), m.
    pub position: Point3<f32>,
    /// Heading, rad, clockwise from north, in (-π, π].
    pub heading: f32,
    /// Horizontal speed, m/s.
    pub speed: f32,
    /// Vertical speed (up positive), m/s.
    pub climb: f32,
}

impl VehicleState {
    /// At rest at `position`, facing `heading`.
    pub fn at_rest(position: Point3<f32>, heading: f32) -> Self {
        VehicleState {
            position,
            heading: wrap_angle(heading),
            speed: 0.0,
            climb: 0.0,
        }
    }

    /// The state a vehicle believes it is in from its estimate: at
    /// `position` facing `heading`, moving at the world-frame `velocity`
    /// (its horizontal speed capped at `max_speed_mps`, as eq. 7 knows no
    /// faster one). `fly` builds it from telemetry and the env from its
    /// estimate, the same way.
    pub fn believed(
        position: Point3<f32>,
        heading: f32,
        velocity: &nalgebra::Vector3<f32>,
        max_speed_mps: f32,
    ) -> Self {
        VehicleState {
            position,
            heading: wrap_angle(heading),
            speed: velocity.xy().norm().min(max_speed_mps),
            climb: velocity.z,
        }
    }

    /// World-frame velocity (north, east, up), m/s.
    pub fn velocity(&self) -> nalgebra::Vector3<f32> {
        nalgebra::Vector3::new(
            self.speed * self.heading.cos(),
            self.speed * self.heading.sin(),
            self.climb,
        )
    }
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let mut r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI {
        r += TAU;
    }
    r
}

/// Clamps each channel of an action to [-1, 1]; `None` if any is not finite.
pub fn sanitize(action: Action) -> Option<Action> {
    if action.iter().all(|a| a.is_finite()) {
        Some(action.map(|a| a.clamp(-1.0, 1.0)))
    } else {
        None
    }
}

impl VehicleConfig {
    /// The state after one step of `dt` seconds under `action` (already
    /// sanitised). Collisions are not this function's business.
    pub fn step(&self, s: &VehicleState, action: Action, dt: f32) -> VehicleState {
        let heading = wrap_angle(s.heading + action[0] * self.max_turn_rate_rps * dt);
        let speed = (s.speed + action[1] * self.max_accel_mps2 * dt).clamp(0.0, self.max_speed_mps);
        let climb = action[2] * self.max_climb_mps;
        let position = Point3::new(
            s.position.x + speed * heading.cos() * dt,
            s.position.y + speed * heading.sin() * dt,
            s.position.z + climb * dt,
        );
        VehicleState {
            position,
            heading,
            speed,
            climb,
        }
    }

    /// The velocity command that realises `action` from `s` over one step,
    /// as a world-frame velocity (north, east, up) and the new heading: what
    /// the bridge sends to an autopilot.
    pub fn setpoint(
        &self,
        s: &VehicleState,
        action: Action,
        dt: f32,
    ) -> (nalgebra::Vector3<f32>, f32) {
        let next = self.step(s, action, dt);
        (next.velocity(), next.heading)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq7_with_defaults() {
        let c = VehicleConfig::default();
        let s = VehicleState::at_rest(Point3::new(0.0, 0.0, 5.0), 0.0);
        let n = c.step(&s, [1.0, 1.0, 0.0], 1.0);
        assert!((n.heading - std::f32::consts::FRAC_PI_6).abs() < 1e-6);
        assert!((n.speed - 1.0).abs() < 1e-6);
        assert!((n.position.x - (std::f32::consts::FRAC_PI_6).cos()).abs() < 1e-6);
        assert!((n.position.y - (std::f32::consts::FRAC_PI_6).sin()).abs() < 1e-6);
        let mut t = n;
        for _ in 0..10 {
            t = c.step(&t, [0.0, 1.0, 1.0], 1.0);
        }
        assert_eq!(t.speed, 3.0);
        assert!((t.position.z - 25.0).abs() < 1e-4);
        let stop = c.step(&t, [0.0, -1.0, 0.0], 1.0);
        assert_eq!(stop.speed, 2.0);
    }

    #[test]
    fn wrap_and_sanitize() {
        assert!((wrap_angle(3.0 * std::f32::consts::PI) - std::f32::consts::PI).abs() < 1e-5);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-6);
        assert_eq!(sanitize([2.0, -3.0, 0.5]), Some([1.0, -1.0, 0.5]));
        assert_eq!(sanitize([f32::NAN, 0.0, 0.0]), None);
    }
}
