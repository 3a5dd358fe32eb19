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
//! flight), [`control`] (the loop), [`end`] (how it ended, in the env's
//! words), [`report`] (how it went).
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
mod flight;
pub mod obstacles;
pub mod offboard;
pub mod pilot;
pub mod report;
pub mod safety;
pub mod sanity;
pub mod shutdown;
pub mod streams;
pub mod telemetry;
pub mod trust;

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;

use crate::controller::Controller;
use crate::link::tlog::Tlog;
use crate::link::SysComp;
pub use config::{BridgeConfig, Goal};
use connection::Connection;
pub use end::FlightEnd;
pub use error::BridgeError;
use flight::Flight;
pub use pilot::Pilot;
use report::FlightLog;
pub use report::FlightReport;
pub use safety::{Geofence, SafetyConfig};
pub use shutdown::Shutdown;
pub use trust::Trust;

/// Flies one mission with `controller` until it ends or `shutdown` completes.
pub async fn fly(
    cfg: BridgeConfig,
    controller: Box<dyn Controller>,
    shutdown: impl Future<Output = ()>,
) -> Result<FlightReport, BridgeError> {
    let cfg = cfg.validated()?;
    let tlog = cfg.record.as_deref().map(Tlog::create).transpose()?;
    let scale = cfg.time_scale;
    tokio::pin!(shutdown);
    let me = SysComp::new(cfg.system_id, cfg.component_id);
    // Opening can wait (tcpin waits for its client): interruptible too.
    let conn = tokio::select! {
        c = Connection::open(&cfg.connect, me, tlog, &cfg.trust) => c?,
        _ = &mut shutdown => {
            let why = format!("interrupted while opening {}", cfg.connect);
            return Ok(FlightReport::new(FlightEnd::Interrupted, why, FlightLog::default(), 0, scale));
        }
    };
    let (trigger, stop) = shutdown::channel();
    let (inbound_tx, inbound_rx) = mpsc::channel(16);
    let (sp_tx, sp_rx) = watch::channel::<Option<offboard::Setpoint>>(None);
    let (mode_tx, mode_rx) = watch::channel(0u32);
    let sent = Arc::new(AtomicU64::new(0));
    let mut tasks = JoinSet::new();
    tasks.spawn(Arc::clone(&conn).receive(inbound_tx, stop.clone()));
    let period = Duration::from_secs_f32(1.0 / cfg.setpoint_hz / scale);
    let sender = offboard::sender(
        Arc::clone(&conn),
        sp_rx,
        period,
        stop.clone(),
        Arc::clone(&sent),
    );
    tasks.spawn(sender);
    let beat = Duration::from_secs_f32(1.0 / scale);
    tasks.spawn(Arc::clone(&conn).heartbeat(beat, stop.clone()));
    let obstacles_sent = Arc::new(AtomicU64::new(0));
    if cfg.forward_obstacles {
        tasks.spawn(obstacles::sender(
            Arc::clone(&conn),
            Duration::from_secs_f32(1.0 / obstacles::RATE_HZ / scale),
            cfg.safety.stale_ranges.div_f32(scale),
            cfg.env.sensor.range_m,
            stop.clone(),
            Arc::clone(&obstacles_sent),
        ));
    }
    tasks.spawn(telemetry::watch_mode(conn.telemetry(), mode_tx, stop));
    let mut flight = Flight::new(cfg, Arc::clone(&conn), controller, sp_tx, inbound_rx);
    let report = match run(&mut flight, mode_rx, shutdown).await {
        Ok((outcome, why)) => {
            flight.finish(&outcome, &why).await;
            let log = std::mem::take(&mut flight.log);
            Ok(FlightReport::new(
                outcome,
                why,
                log,
                sent.load(Ordering::Relaxed),
                scale,
            ))
        }
        Err(e) => {
            flight.setpoint.send_replace(None);
            Err(e)
        }
    };
    let report = report.map(|mut r| {
        r.rejected = conn.rejections();
        r
    });
    // Give the sender a moment to notice `None`, then stop everyone.
    tokio::time::sleep(Duration::from_millis(20)).await;
    trigger.fire();
    let _ = tokio::time::timeout(Duration::from_secs(2), async {
        while tasks.join_next().await.is_some() {}
    })
    .await;
    tasks.abort_all();
    conn.flush();
    // Counted once the sender has stopped: everything it ever sent.
    report.map(|mut r| {
        r.obstacle_messages_sent = obstacles_sent.load(Ordering::Relaxed);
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
            r = flight.control(mode_changes) => r,
            _ = shutdown.as_mut() => (FlightEnd::Interrupted, "interrupted: holding".to_string()),
        }),
    }
}
