//! `navbridge fly`: the companion-computer bridge. It follows one vehicle
//! over any MAVLink transport, builds the controller's observation from
//! LOCAL_POSITION_NED, ATTITUDE and the range messages through the same
//! observation code the env uses, and flies velocity + yaw setpoints in
//! OFFBOARD (PX4) or GUIDED (ArduPilot), under the rules of [`safety`].
//!
//! Split as MAVSDK splits its plugins: [`config`] (what to do), [`connection`]
//! (the socket, our heartbeat, the receive task), [`telemetry`] (the cache
//! it publishes in a `watch`), [`streams`] (which messages at what rates),
//! [`action`] (a command and its ack), [`offboard`] (the one setpoint and its
//! sender), [`obstacles`] (OBSTACLE_DISTANCE out), [`pilot`] (telemetry → setpoint), [`flight`] (preparing a
//! flight), [`control`] (the loop), [`mission`] (a mission's legs),
//! [`end`] (how it ended, in the env's words), [`report`] (how it went),
//! [`estimator`] (the autopilot's word on its position estimate),
//! [`session`] (one open link and its tasks, for one flight or many).
//!
//! Tasks, as in mini-redis: receive, heartbeat, mode watcher and setpoint
//! sender run beside the flight logic, which owns the one current setpoint.
//! The caller's shutdown is a parameter; the tasks stop on one [`Shutdown`].
//! The clock is tokio's.

pub mod action;
pub mod config;
pub mod connection;
mod control;
pub mod end;
pub mod error;
pub mod estimator;
mod flight;
pub mod mission;
pub mod obstacles;
pub mod offboard;
pub mod pilot;
pub mod report;
pub mod safety;
pub mod sanity;
pub mod session;
pub mod shutdown;
pub mod streams;
pub mod telemetry;
pub mod trust;

use std::future::Future;
use std::pin::Pin;

use tokio::sync::watch;

use crate::controller::Controller;
pub use config::{BridgeConfig, Goal};
pub use end::FlightEnd;
pub use error::BridgeError;
use flight::Flight;
pub use pilot::Pilot;
pub use report::FlightReport;
pub use safety::{Geofence, SafetyConfig};
pub use session::Session;
pub use shutdown::Shutdown;
pub use trust::Trust;

/// Flies one mission with `controller` until it ends or `shutdown` completes.
pub async fn fly(
    cfg: BridgeConfig,
    controller: Box<dyn Controller>,
    shutdown: impl Future<Output = ()>,
) -> Result<FlightReport, BridgeError> {
    let cfg = cfg.validated()?;
    tokio::pin!(shutdown);
    // Opening can wait (tcpin waits for its client): interruptible too.
    let mut session = tokio::select! {
        s = Session::open(&cfg) => s?,
        _ = &mut shutdown => {
            let why = format!("interrupted while opening {}", cfg.connect);
            return Ok(Session::interrupted_report(why, cfg.time_scale));
        }
    };
    let report = session.fly(cfg, controller, shutdown).await;
    let obstacles_sent = session.close().await;
    report.map(|mut r| {
        r.obstacle_messages_sent = obstacles_sent;
        r
    })
}

/// Prepares and flies `flight` until it ends or `shutdown` completes.
async fn run(
    flight: &mut Flight,
    mode_changes: watch::Receiver<u32>,
    mut shutdown: Pin<&mut impl Future<Output = ()>>,
) -> Result<(FlightEnd, String), BridgeError> {
    let prepared = tokio::select! {
        r = flight.prepare() => r,
        _ = shutdown.as_mut() => {
            return Ok((FlightEnd::Interrupted, "interrupted before the flight began".into()));
        }
    };
    match prepared {
        Err(BridgeError::TakenOver(why)) => Ok((FlightEnd::Released, why)),
        Err(e) => Err(e),
        Ok(()) => Ok(tokio::select! {
            r = flight.fly_plan(mode_changes) => r,
            _ = shutdown.as_mut() => (FlightEnd::Interrupted, "interrupted: holding".to_string()),
        }),
    }
}
