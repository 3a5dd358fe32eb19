//! One open link to the autopilot and the tasks that serve it (receive,
//! heartbeat, mode watcher, setpoint sender), kept apart from any one
//! flight so that `serve` flies many flights over one link and `fly` flies
//! one. A flight borrows the setpoint and inbound-command channels and
//! gives them back when it ends.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;

use super::config::BridgeConfig;
use super::connection::{Connection, InboundCommand};
use super::end::FlightEnd;
use super::error::BridgeError;
use super::flight::Flight;
use super::obstacles;
use super::offboard::{self, Setpoint};
use super::report::{FlightLog, FlightReport};
use super::shutdown::{self, Trigger};
use super::telemetry::{self, TelemetryCache};
use crate::controller::Controller;
use crate::link::tlog::Tlog;
use crate::link::SysComp;

/// An open link and its tasks.
pub struct Session {
    conn: Arc<Connection>,
    trigger: Trigger,
    tasks: JoinSet<()>,
    setpoint: Option<watch::Sender<Option<Setpoint>>>,
    inbound: Option<mpsc::Receiver<InboundCommand>>,
    mode: watch::Receiver<u32>,
    sent: Arc<AtomicU64>,
    obstacles_sent: Arc<AtomicU64>,
}

impl Session {
    /// Opens `cfg.connect` (and its .tlog) and starts the tasks.
    pub async fn open(cfg: &BridgeConfig) -> Result<Session, BridgeError> {
        let tlog = cfg.record.as_deref().map(Tlog::create).transpose()?;
        let scale = cfg.time_scale;
        let me = SysComp::new(cfg.system_id, cfg.component_id);
        let conn = Connection::open(&cfg.connect, me, tlog, &cfg.trust).await?;
        let (trigger, stop) = shutdown::channel();
        let (inbound_tx, inbound_rx) = mpsc::channel(16);
        let (sp_tx, sp_rx) = watch::channel::<Option<Setpoint>>(None);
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
        Ok(Session {
            conn,
            trigger,
            tasks,
            setpoint: Some(sp_tx),
            inbound: Some(inbound_rx),
            mode: mode_rx,
            sent,
            obstacles_sent,
        })
    }

    /// The shared connection.
    pub fn connection(&self) -> &Arc<Connection> {
        &self.conn
    }

    /// A live view of the telemetry.
    pub fn telemetry(&self) -> watch::Receiver<TelemetryCache> {
        self.conn.telemetry()
    }

    /// The next command addressed to us while no flight runs (`None` once
    /// the receive task ended).
    pub async fn next_command(&mut self) -> Option<InboundCommand> {
        self.inbound.as_mut()?.recv().await
    }

    /// Flies one flight of `controller` as `cfg` says until it ends or
    /// `shutdown` completes; the vehicle is left holding (or landing)
    /// unless someone else has it. Poll it to the end: a flight future
    /// dropped midway leaves the session unable to fly again.
    pub async fn fly(
        &mut self,
        cfg: BridgeConfig,
        controller: Box<dyn Controller>,
        shutdown: Pin<&mut impl Future<Output = ()>>,
    ) -> Result<FlightReport, BridgeError> {
        let cfg = cfg.validated()?;
        let scale = cfg.time_scale;
        // Only a flight future dropped before it finished keeps them.
        let (Some(sp_tx), Some(inbound)) = (self.setpoint.take(), self.inbound.take()) else {
            return Err(BridgeError::Refused {
                what: "start a flight on this session".into(),
                result: "a cancelled flight kept its channels: open a new session".into(),
            });
        };
        let before = self.sent.load(Ordering::Relaxed);
        let mut flight = Flight::new(cfg, Arc::clone(&self.conn), controller, sp_tx, inbound);
        let mode = self.mode.clone();
        let report = match super::run(&mut flight, mode, shutdown).await {
            Ok((outcome, why)) => {
                flight.finish(&outcome, &why).await;
                let log = std::mem::take(&mut flight.log);
                let sent = self.sent.load(Ordering::Relaxed) - before;
                let mut r = FlightReport::new(outcome, why, log, sent, scale);
                // Counted per link: a `serve` session's flights add up.
                r.rejected = self.conn.rejections();
                Ok(r)
            }
            Err(e) => {
                flight.setpoint.send_replace(None);
                Err(e)
            }
        };
        let Flight {
            setpoint, inbound, ..
        } = flight;
        self.setpoint = Some(setpoint);
        self.inbound = Some(inbound);
        report
    }

    /// The report of a flight interrupted before the link opened.
    pub fn interrupted_report(why: String, time_scale: f32) -> FlightReport {
        FlightReport::new(
            FlightEnd::Interrupted,
            why,
            FlightLog::default(),
            0,
            time_scale,
        )
    }

    /// Stops the tasks (the sender sees "not commanding" first) and closes
    /// the link; returns how many OBSTACLE_DISTANCE messages the session
    /// sent (`--forward-obstacles`), counted once its sender has stopped.
    pub async fn close(mut self) -> u64 {
        if let Some(sp) = &self.setpoint {
            sp.send_replace(None);
        }
        // Give the sender a moment to notice `None`, then stop everyone.
        tokio::time::sleep(Duration::from_millis(20)).await;
        self.trigger.fire();
        let _ = tokio::time::timeout(Duration::from_secs(2), async {
            while self.tasks.join_next().await.is_some() {}
        })
        .await;
        self.tasks.abort_all();
        self.conn.flush();
        self.obstacles_sent.load(Ordering::Relaxed)
    }
}
