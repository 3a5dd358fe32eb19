//! The bridge's side of the connection: one `mavlink` async connection for
//! any transport, our identity (system, component), sequence numbers, the
//! optional .tlog, and a receive task that feeds the telemetry cache and
//! routes acks and goal commands.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mavlink::{AsyncMavConnection, MavHeader};
use tokio::sync::{broadcast, mpsc, watch};
use tokio::time::Instant;

use super::telemetry::Telemetry;
use crate::link::dialect::{self, MavCmd, MavResult, MavSeverity};
use crate::link::tlog::Tlog;
use crate::link::{Address, LinkError, Msg};

/// A command the bridge received for itself (from a ground station).
#[derive(Debug, Clone)]
pub struct InboundCommand {
    /// Who sent it.
    pub from: (u32, u8),
    /// The command.
    pub command: MavCmd,
    /// params 1..7 (COMMAND_INT x, y as integers scaled 1e7 are converted to degrees).
    pub params: [f64; 7],
    /// For COMMAND_INT: the frame; None for COMMAND_LONG.
    pub frame: Option<dialect::MavFrame>,
}

/// The shared connection.
pub struct Link {
    conn: mavlink::AsyncConnection<Msg>,
    address: String,
    system: u8,
    component: u8,
    tlog: Option<Tlog>,
    sent: AtomicU64,
    /// The telemetry cache.
    pub telemetry: Arc<Mutex<Telemetry>>,
    acks: broadcast::Sender<(MavCmd, MavResult)>,
    statustexts: AtomicU64,
}

impl Link {
    /// Opens `address`; frames are recorded to `tlog` if given.
    pub async fn open(
        address: &Address,
        system: u8,
        component: u8,
        tlog: Option<Tlog>,
    ) -> Result<Arc<Link>, LinkError> {
        let s = address.to_mavlink_string();
        let mut conn =
            mavlink::connect_async::<Msg>(&s)
                .await
                .map_err(|source| LinkError::Open {
                    address: s.clone(),
                    source,
                })?;
        conn.set_allow_recv_any_version(true);
        conn.set_protocol_version(mavlink::MavlinkVersion::V2);
        let (acks, _) = broadcast::channel(64);
        Ok(Arc::new(Link {
            conn,
            address: s,
            system,
            component,
            tlog,
            sent: AtomicU64::new(0),
            telemetry: Arc::new(Mutex::new(Telemetry::default())),
            acks,
            statustexts: AtomicU64::new(0),
        }))
    }

    /// Our (system, component).
    pub fn identity(&self) -> (u8, u8) {
        (self.system, self.component)
    }

    /// Frames sent so far.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Sends one message. Errors are logged, not returned: a UDP peer that
    /// is not there yet is normal, and the safety rules notice a dead link.
    pub async fn send(&self, msg: &Msg) {
        let header = MavHeader {
            system_id: u32::from(self.system),
            component_id: self.component,
            sequence: 0,
        };
        match self.conn.send(&header, msg).await {
            Ok(_) => {
                self.sent.fetch_add(1, Ordering::Relaxed);
                if let Some(t) = &self.tlog {
                    let seq = (self.sent.load(Ordering::Relaxed) & 0xFF) as u8;
                    t.record(&crate::link::encode_v2(
                        self.system,
                        self.component,
                        seq,
                        msg,
                    ));
                }
            }
            Err(e) => tracing::debug!("send on {}: {e}", self.address),
        }
    }

    /// Logs `text` and sends it as STATUSTEXT.
    pub async fn say(&self, severity: MavSeverity, text: &str) {
        match severity {
            MavSeverity::MAV_SEVERITY_EMERGENCY
            | MavSeverity::MAV_SEVERITY_ALERT
            | MavSeverity::MAV_SEVERITY_CRITICAL
            | MavSeverity::MAV_SEVERITY_ERROR => {
                tracing::error!("{text}")
            }
            MavSeverity::MAV_SEVERITY_WARNING => tracing::warn!("{text}"),
            _ => tracing::info!("{text}"),
        }
        self.statustexts.fetch_add(1, Ordering::Relaxed);
        self.send(&crate::link::statustext(severity, text)).await;
    }

    /// Sends COMMAND_LONG `command` to the vehicle and waits for its ack,
    /// retrying `tries` times every `wait`. `None` if nothing came back.
    pub async fn command(
        &self,
        command: MavCmd,
        params: [f32; 7],
        wait: Duration,
        tries: u8,
    ) -> Option<MavResult> {
        let target = self
            .telemetry
            .lock()
            .expect("telemetry lock")
            .vehicle
            .unwrap_or((1, 1));
        let mut acks = self.acks.subscribe();
        for confirmation in 0..tries {
            let msg = Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command,
                target_system: target.0.min(255) as u8,
                target_component: target.1,
                confirmation,
            });
            self.send(&msg).await;
            let deadline = Instant::now() + wait;
            loop {
                match tokio::time::timeout_at(deadline, acks.recv()).await {
                    Ok(Ok((c, r))) if c == command => {
                        if r == MavResult::MAV_RESULT_IN_PROGRESS {
                            continue;
                        }
                        return Some(r);
                    }
                    Ok(Ok(_)) | Ok(Err(broadcast::error::RecvError::Lagged(_))) => continue,
                    Ok(Err(broadcast::error::RecvError::Closed)) => return None,
                    Err(_) => break,
                }
            }
        }
        None
    }

    /// Acknowledges a command addressed to the bridge.
    pub async fn ack(&self, to: (u32, u8), command: MavCmd, result: MavResult) {
        let msg = Msg::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            target_system: to.0.min(255) as u8,
            target_component: to.1,
        });
        self.send(&msg).await;
    }

    /// Receives until `stop` turns true: every frame goes to the .tlog and
    /// the telemetry cache; acks to `command` waiters; commands addressed to
    /// us to `inbound`.
    pub async fn receive(
        self: Arc<Self>,
        inbound: mpsc::Sender<InboundCommand>,
        mut stop: watch::Receiver<bool>,
    ) {
        loop {
            let r = tokio::select! {
                r = self.conn.recv() => r,
                _ = stop.wait_for(|s| *s) => return,
            };
            let (header, msg) = match r {
                Ok(x) => x,
                Err(e) => {
                    tracing::debug!("receive on {}: {e}", self.address);
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_millis(50)) => continue,
                        _ = stop.wait_for(|s| *s) => return,
                    }
                }
            };
            if let Some(t) = &self.tlog {
                t.record(&crate::link::encode_v2(
                    header.system_id.min(255) as u8,
                    header.component_id,
                    header.sequence,
                    &msg,
                ));
            }
            let from = (header.system_id, header.component_id);
            let now = Instant::now();
            self.telemetry
                .lock()
                .expect("telemetry lock")
                .update(from, &msg, now);
            match &msg {
                Msg::COMMAND_ACK(a) if a.target_system == 0 || a.target_system == self.system => {
                    let _ = self.acks.send((a.command, a.result));
                }
                Msg::COMMAND_LONG(c)
                    if c.target_system == self.system
                        && (c.target_component == self.component || c.target_component == 0) =>
                {
                    let p = [
                        c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                    ]
                    .map(f64::from);
                    let _ = inbound.try_send(InboundCommand {
                        from,
                        command: c.command,
                        params: p,
                        frame: None,
                    });
                }
                Msg::COMMAND_INT(c)
                    if c.target_system == self.system
                        && (c.target_component == self.component || c.target_component == 0) =>
                {
                    let p = [
                        f64::from(c.param1),
                        f64::from(c.param2),
                        f64::from(c.param3),
                        f64::from(c.param4),
                        f64::from(c.x) * 1e-7,
                        f64::from(c.y) * 1e-7,
                        f64::from(c.z),
                    ];
                    let _ = inbound.try_send(InboundCommand {
                        from,
                        command: c.command,
                        params: p,
                        frame: Some(c.frame),
                    });
                }
                _ => {}
            }
        }
    }

    /// Flushes the .tlog.
    pub fn flush(&self) {
        if let Some(t) = &self.tlog {
            t.flush();
        }
    }
}
