//! Single commands to the vehicle, each sent and retried until acked, as
//! MAVSDK's action plugin does: arm, take off, switch modes, land.

use std::sync::Arc;
use std::time::Duration;

use super::connection::Connection;
use super::error::BridgeError;
use crate::link::dialect::{MavCmd, MavResult};
use crate::link::{Flavour, Mode};

/// How often a command is sent before giving up (each waits 1 s for its
/// ack): enough for a 20 %-loss link in both directions.
const COMMAND_TRIES: u8 = 6;

/// Sends commands on one connection; waits are divided by the time scale.
pub struct Action {
    conn: Arc<Connection>,
    time_scale: f32,
}

impl Action {
    /// Commands over `conn`, for a vehicle whose time runs `time_scale`
    /// times faster than the wall clock.
    pub fn new(conn: Arc<Connection>, time_scale: f32) -> Self {
        Action { conn, time_scale }
    }

    /// Sends `cmd` until acked; anything but ACCEPTED is `Refused { what }`.
    pub async fn command(
        &self,
        what: &str,
        cmd: MavCmd,
        params: [f32; 7],
    ) -> Result<(), BridgeError> {
        let wait = Duration::from_millis(1000).div_f32(self.time_scale);
        let r = self.conn.command(cmd, params, wait, COMMAND_TRIES).await;
        match r {
            Some(MavResult::MAV_RESULT_ACCEPTED) => Ok(()),
            other => Err(BridgeError::Refused {
                what: what.into(),
                result: other.map_or("no answer".into(), |r| format!("{r:?}")),
            }),
        }
    }

    /// DO_SET_MODE to `mode` in `flavour`'s encoding.
    pub async fn set_mode(&self, flavour: Flavour, mode: Mode) -> Result<(), BridgeError> {
        let (p2, p3) = flavour.set_mode_params(mode);
        self.command(
            &format!("switch to {}", flavour.mode_name(mode)),
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, p2, p3, 0.0, 0.0, 0.0, 0.0],
        )
        .await
    }

    /// Arms the motors.
    pub async fn arm(&self) -> Result<(), BridgeError> {
        self.command(
            "arm",
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        )
        .await
    }

    /// NAV_TAKEOFF to `alt_m` above home. PX4 takes the altitude AMSL (NaN,
    /// its MIS_TAKEOFF_ALT, if `home` is unknown: the flight waits for home
    /// first); ArduPilot above home.
    pub async fn takeoff(
        &self,
        flavour: Flavour,
        alt_m: f32,
        home: Option<[f64; 3]>,
    ) -> Result<(), BridgeError> {
        let p7 = match flavour {
            Flavour::Px4 => home.map_or(f32::NAN, |h| h[2] as f32 + alt_m),
            Flavour::ArduPilot => alt_m,
        };
        self.command(
            "take off",
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, p7],
        )
        .await
    }

    /// NAV_LAND where the vehicle is.
    pub async fn land(&self) -> Result<(), BridgeError> {
        self.command(
            "land",
            MavCmd::MAV_CMD_NAV_LAND,
            [0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        )
        .await
    }
}
