//! The bridge's side of the connection: one `mavlink` async connection for
//! any transport, our identity, sequence numbers, the optional .tlog, our
//! heartbeat, and a receive task that publishes the telemetry cache and
//! routes acks and the commands addressed to us.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use mavlink::{AsyncMavConnection, MavHeader};
use tokio::sync::{broadcast, mpsc, watch};
use tokio::time::Instant;

use super::shutdown::Shutdown;
use super::telemetry::TelemetryCache;
use crate::link::command::ack;
use crate::link::dialect::{self, MavCmd, MavResult, MavSeverity};
use crate::link::tlog::Tlog;
use crate::link::{Address, CommandArgs, LinkError, Msg, SysComp};

/// Where commands go before the vehicle's heartbeat told us its ids.
const DEFAULT_VEHICLE: SysComp = SysComp::new(1, 1);

/// A command the bridge received for itself (from a ground station).
#[derive(Debug, Clone)]
pub struct InboundCommand {
    /// Who sent it (the ack goes there).
    pub from: SysComp,
    /// What it asks for.
    pub args: CommandArgs,
}

/// The shared connection.
pub struct Connection {
    conn: mavlink::AsyncConnection<Msg>,
    address: String,
    me: SysComp,
    tlog: Option<Tlog>,
    /// Frames sent, for the .tlog's sequence numbers.
    frames_sent: AtomicU64,
    telemetry: watch::Sender<TelemetryCache>,
    acks: broadcast::Sender<(MavCmd, MavResult)>,
}

impl Connection {
    /// Opens `address` as `me`; frames are recorded to `tlog` if given.
    pub async fn open(
        address: &Address,
        me: SysComp,
        tlog: Option<Tlog>,
    ) -> Result<Arc<Connection>, LinkError> {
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
        Ok(Arc::new(Connection {
            conn,
            address: s,
            me,
            tlog,
            frames_sent: AtomicU64::new(0),
            telemetry: watch::Sender::new(TelemetryCache::default()),
            acks,
        }))
    }

    /// A live view of the telemetry cache.
    pub fn telemetry(&self) -> watch::Receiver<TelemetryCache> {
        self.telemetry.subscribe()
    }

    /// The followed autopilot (system 1, component 1 until heard).
    pub fn vehicle(&self) -> SysComp {
        self.telemetry.borrow().vehicle.unwrap_or(DEFAULT_VEHICLE)
    }

    /// Sends one message. Errors are logged, not returned: a UDP peer that
    /// is not there yet is normal, and the safety rules notice a dead link.
    pub async fn send(&self, msg: &Msg) {
        let header = MavHeader {
            system_id: u32::from(self.me.system),
            component_id: self.me.component,
            sequence: 0,
        };
        match self.conn.send(&header, msg).await {
            Ok(_) => {
                let n = self.frames_sent.fetch_add(1, Ordering::Relaxed) + 1;
                if let Some(t) = &self.tlog {
                    let seq = (n & 0xFF) as u8;
                    t.record(&crate::link::encode_v2(
                        self.me.system,
                        self.me.component,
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
        let target = self.vehicle();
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
                target_system: target.system,
                target_component: target.component,
                confirmation,
            });
            self.send(&msg).await;
            if let Some(r) = await_ack(&mut acks, command, Instant::now() + wait).await {
                return r;
            }
        }
        None
    }

    /// Acknowledges a command addressed to the bridge.
    pub async fn ack(&self, to: SysComp, command: MavCmd, result: MavResult) {
        self.send(&ack(to, command, result)).await;
    }

    /// Sends our HEARTBEAT every `period` until `shutdown`.
    pub async fn heartbeat(self: Arc<Self>, period: Duration, mut shutdown: Shutdown) {
        let mut tick = tokio::time::interval(period);
        loop {
            tokio::select! {
                _ = shutdown.wait() => return,
                _ = tick.tick() => {}
            }
            let msg = Msg::HEARTBEAT(dialect::HEARTBEAT_DATA {
                custom_mode: 0,
                mavtype: dialect::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
                autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_INVALID,
                base_mode: dialect::MavModeFlag::empty(),
                system_status: dialect::MavState::MAV_STATE_ACTIVE,
                mavlink_version: 3,
            });
            self.send(&msg).await;
        }
    }

    /// Receives until `shutdown`: every frame goes to the .tlog and the
    /// telemetry cache; acks to `command` waiters; commands addressed to
    /// us to `inbound`.
    pub async fn receive(
        self: Arc<Self>,
        inbound: mpsc::Sender<InboundCommand>,
        mut shutdown: Shutdown,
    ) {
        loop {
            let r = tokio::select! {
                r = self.conn.recv() => r,
                _ = shutdown.wait() => return,
            };
            let (header, msg) = match r {
                Ok(x) => x,
                Err(e) => {
                    tracing::debug!("receive on {}: {e}", self.address);
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_millis(50)) => continue,
                        _ = shutdown.wait() => return,
                    }
                }
            };
            let from = SysComp::sender(&header);
            if let Some(t) = &self.tlog {
                t.record(&crate::link::encode_v2(
                    from.system,
                    from.component,
                    header.sequence,
                    &msg,
                ));
            }
            let now = Instant::now();
            self.telemetry.send_modify(|t| t.update(from, &msg, now));
            self.route(from, &msg, &inbound);
        }
    }

    /// Acks to the waiters, commands for us to `inbound`.
    fn route(&self, from: SysComp, msg: &Msg, inbound: &mpsc::Sender<InboundCommand>) {
        let args = match msg {
            Msg::COMMAND_ACK(a) if a.target_system == 0 || a.target_system == self.me.system => {
                let _ = self.acks.send((a.command, a.result));
                return;
            }
            Msg::COMMAND_LONG(c) if self.is_for_me(c.target_system, c.target_component) => {
                CommandArgs::from_long(c)
            }
            Msg::COMMAND_INT(c) if self.is_for_me(c.target_system, c.target_component) => {
                CommandArgs::from_int(c)
            }
            _ => return,
        };
        let _ = inbound.try_send(InboundCommand { from, args });
    }

    /// Commands must name our system; our component or all of them.
    fn is_for_me(&self, system: u8, component: u8) -> bool {
        system == self.me.system && (component == self.me.component || component == 0)
    }

    /// Flushes the .tlog.
    pub fn flush(&self) {
        if let Some(t) = &self.tlog {
            t.flush();
        }
    }
}

/// The result of `command` from `acks` before `deadline` (IN_PROGRESS
/// keeps waiting); `Some(None)` if the channel closed, `None` on timeout.
async fn await_ack(
    acks: &mut broadcast::Receiver<(MavCmd, MavResult)>,
    command: MavCmd,
    deadline: Instant,
) -> Option<Option<MavResult>> {
    loop {
        match tokio::time::timeout_at(deadline, acks.recv()).await {
            Ok(Ok((c, r))) if c == command => {
                if r != MavResult::MAV_RESULT_IN_PROGRESS {
                    return Some(Some(r));
                }
            }
            Ok(Ok(_)) | Ok(Err(broadcast::error::RecvError::Lagged(_))) => {}
            Ok(Err(broadcast::error::RecvError::Closed)) => return Some(None),
            Err(_) => return None,
        }
    }
}
