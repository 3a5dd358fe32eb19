//! How the vehicle follows a velocity command: the one response model the
//! simulator (`env`, sub-stepped) and the SITL (20 ms ticks) share, beside
//! eq. 7 (`super`). `Ideal` is eq. 7's "the commanded velocity and heading
//! at once"; `Lag` is a first-order velocity loop with acceleration and
//! yaw-rate limits, PX4's multicopter velocity controller in its simplest
//! form (docs/realism.md says where each default comes from).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::wrap_angle;

/// How the vehicle follows velocity commands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum Response {
    /// Eq. 7-ideal: the commanded velocity and heading at once.
    Ideal,
    /// A first-order lag with acceleration and yaw-rate limits.
    Lag {
        /// Time constant, s.
        tau_s: f32,
        /// Acceleration limit, m/s².
        max_accel_mps2: f32,
        /// Yaw rate limit, rad/s.
        max_yaw_rate_rps: f32,
    },
}

impl Response {
    /// The lag model's defaults (the SITL's `--response lag`): τ 0.5 s
    /// (≈ 1 / PX4's MPC_XY_VEL_P_ACC 1.8), 3 m/s² (PX4's MPC_ACC_HOR), 90 °/s.
    pub fn lag() -> Self {
        Response::Lag {
            tau_s: 0.5,
            max_accel_mps2: 3.0,
            max_yaw_rate_rps: std::f32::consts::FRAC_PI_2,
        }
    }

    /// Whether this is eq. 7's ideal response.
    pub fn is_ideal(&self) -> bool {
        matches!(self, Response::Ideal)
    }
}

/// What the vehicle is asked to do: a world-frame velocity (north, east,
/// up) and a yaw to hold, or a yaw rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Velocity, m/s.
    pub velocity: Vector3<f32>,
    /// Yaw to hold, rad (takes precedence over `yaw_rate` when finite).
    pub yaw: Option<f32>,
    /// Yaw rate, rad/s.
    pub yaw_rate: f32,
}

/// How the vehicle moves: the velocity its loop achieves, heading, yaw rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// Velocity, world frame, m/s.
    pub velocity: Vector3<f32>,
    /// Heading, rad.
    pub heading: f32,
    /// Yaw rate, rad/s.
    pub yaw_rate: f32,
}

impl Response {
    /// The motion after `h` seconds of following `cmd` from `m`.
    pub fn track(&self, m: &Motion, cmd: &Command, h: f32) -> Motion {
        match *self {
            Response::Ideal => {
                let (heading, yaw_rate) = match cmd.yaw {
                    Some(y) if y.is_finite() => {
                        (wrap_angle(y), wrap_angle(y - m.heading) / h.max(1e-3))
                    }
                    _ => (wrap_angle(m.heading + cmd.yaw_rate * h), cmd.yaw_rate),
                };
                Motion {
                    velocity: cmd.velocity,
                    heading,
                    yaw_rate,
                }
            }
            Response::Lag {
                tau_s,
                max_accel_mps2,
                max_yaw_rate_rps,
            } => {
                let want = (cmd.velocity - m.velocity) * (h / tau_s.max(h)).min(1.0);
                let max_dv = max_accel_mps2 * h;
                let dv = if want.norm() > max_dv {
                    want.normalize() * max_dv
                } else {
                    want
                };
                let rate = match cmd.yaw {
                    Some(y) if y.is_finite() => (wrap_angle(y - m.heading) / tau_s.max(h))
                        .clamp(-max_yaw_rate_rps, max_yaw_rate_rps),
                    _ => cmd.yaw_rate.clamp(-max_yaw_rate_rps, max_yaw_rate_rps),
                };
                Motion {
                    velocity: m.velocity + dv,
                    heading: wrap_angle(m.heading + rate * h),
                    yaw_rate: rate,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_is_at_once_and_lag_approaches_with_limits() {
        let m = Motion {
            velocity: Vector3::zeros(),
            heading: 0.0,
            yaw_rate: 0.0,
        };
        let cmd = Command {
            velocity: Vector3::new(3.0, 0.0, 0.0),
            yaw: Some(1.0),
            yaw_rate: 0.0,
        };
        let i = Response::Ideal.track(&m, &cmd, 0.02);
        assert_eq!(i.velocity, cmd.velocity);
        assert!((i.heading - 1.0).abs() < 1e-6);
        let mut l = m;
        let lag = Response::lag();
        l = lag.track(&l, &cmd, 0.02);
        // The acceleration limit binds first: 3 m/s² * 0.02 s.
        assert!((l.velocity.x - 0.06).abs() < 1e-6, "{}", l.velocity.x);
        for _ in 0..200 {
            l = lag.track(&l, &cmd, 0.02);
        }
        assert!((l.velocity.x - 3.0).abs() < 0.01);
        assert!((l.heading - 1.0).abs() < 0.01);
    }
}
