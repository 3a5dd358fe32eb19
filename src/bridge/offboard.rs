//! The one setpoint owner and its sender: the flight logic publishes the
//! current [`Setpoint`] (or `None`: not commanding) into a `watch`; one
//! task sends it at a steady rate, and at once when it changes.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Vector3;
use tokio::sync::watch;
use tokio::time::Instant;

use super::connection::Connection;
use super::shutdown::Shutdown;
use crate::link::dialect::{self, MavFrame, PositionTargetTypemask as T};
use crate::link::{Msg, SysComp};

/// How long (vehicle time) the hold setpoint streams before OFFBOARD /
/// GUIDED is asked for. PX4 "enables offboard control only after receiving
/// the signal for more than a second" (PX4-Autopilot
/// `docs/en/flight_modes/offboard.md`); half a second more covers a link's
/// jitter. ArduPilot's GUIDED needs none, and gets the same.
pub const ENGAGE_LEAD: Duration = Duration::from_millis(1500);

/// A velocity + yaw command in the local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// Velocity, m/s (north, east, up).
    pub velocity: Vector3<f32>,
    /// Heading to hold, rad.
    pub yaw: f32,
}

impl Setpoint {
    /// Stop where you are, facing `yaw`.
    pub fn hold(yaw: f32) -> Self {
        Setpoint {
            velocity: Vector3::zeros(),
            yaw,
        }
    }
}

/// The type mask of a velocity + yaw setpoint: position, acceleration and
/// yaw rate ignored.
pub fn velocity_yaw_mask() -> T {
    T::POSITION_TARGET_TYPEMASK_X_IGNORE
        | T::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | T::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | T::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | T::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | T::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | T::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
}

/// SET_POSITION_TARGET_LOCAL_NED for `sp`, every field set.
pub fn message(sp: &Setpoint, target: SysComp, time_boot_ms: u32) -> Msg {
    Msg::SET_POSITION_TARGET_LOCAL_NED(dialect::SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        target_system: target.system,
        target_component: target.component,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        type_mask: velocity_yaw_mask(),
        x: 0.0,
        y: 0.0,
        z: 0.0,
        vx: sp.velocity.x,
        vy: sp.velocity.y,
        vz: -sp.velocity.z,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: sp.yaw,
        yaw_rate: 0.0,
    })
}

/// Sends the current setpoint every `period` and whenever it changes, until
/// `shutdown`. Counts what it sent in `sent`.
pub async fn sender(
    link: Arc<Connection>,
    mut setpoint: watch::Receiver<Option<Setpoint>>,
    period: Duration,
    mut shutdown: Shutdown,
    sent: Arc<AtomicU64>,
) {
    let started = Instant::now();
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = shutdown.wait() => return,
            r = setpoint.changed() => {
                if r.is_err() {
                    return;
                }
                tick.reset();
            }
            _ = tick.tick() => {}
        }
        let current = *setpoint.borrow_and_update();
        if let Some(sp) = current {
            let msg = message(&sp, link.vehicle(), crate::link::boot_ms(started));
            link.send(&msg).await;
            sent.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn setpoints_lead_the_mode_request_by_more_than_a_second() {
        assert!(ENGAGE_LEAD > Duration::from_secs(1));
    }

    #[test]
    fn mask_keeps_velocity_and_yaw() {
        let m = velocity_yaw_mask();
        assert_eq!(m.bits(), 0b1001_1100_0111);
        let Msg::SET_POSITION_TARGET_LOCAL_NED(d) = message(
            &Setpoint {
                velocity: Vector3::new(1.0, 2.0, 3.0),
                yaw: 0.5,
            },
            SysComp::new(1, 1),
            0,
        ) else {
            unreachable!()
        };
        assert_eq!((d.vx, d.vy, d.vz, d.yaw), (1.0, 2.0, -3.0, 0.5));
        assert_eq!(d.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        // The SITL reads it back as the same command.
        let t = crate::sitl::telemetry::velocity_target(&d, 0.0).unwrap();
        assert_eq!(t.velocity, Vector3::new(1.0, 2.0, 3.0));
        assert_eq!(t.yaw, Some(0.5));
    }
}
