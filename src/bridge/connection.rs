//! The bridge's side of the connection: one `mavlink` async connection for
//! any transport, our identity, sequence numbers, MAVLink 2 signing, the
//! optional .tlog, our heartbeat, and a receive task that checks every
//! frame (signature, sender, values), publishes the telemetry cache and
//! routes acks and the commands addressed to us (from allowed ground
//! stations only).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mavlink::{AsyncMavConnection, MAVLinkMessageRaw, MavHeader, Message};
use tokio::sync::{broadcast, mpsc, watch};
use tokio::time::Instant;

use super::error::BridgeError;
use super::sanity::{Bad, RateLimit};
use super::shutdown::Shutdown;
use super::telemetry::TelemetryCache;
use super::trust::Trust;
use crate::link::command::ack;
use crate::link::dialect::{self, MavCmd, MavResult, MavSeverity};
use crate::link::signing::{self, LinkSigning};
use crate::link::tlog::Tlog;
use crate::link::{Address, CommandArgs, LinkError, Msg, SysComp};

/// Where commands go before the vehicle's heartbeat told us its ids.
const DEFAULT_VEHICLE: SysComp = SysComp::new(1, 1);

/// At most one STATUSTEXT about rejected frames or commands per this long.
const WARN_EVERY: Duration = Duration::from_secs(1);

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
    /// Our sequence number (signed frames bypass the crate's counter).
    seq: AtomicU8,
    /// Held from signing to sending, so that frames leave in the order of
    /// their signature timestamps (a receiver refuses older ones).
    send_order: tokio::sync::Mutex<()>,
    telemetry: watch::Sender<TelemetryCache>,
    acks: broadcast::Sender<(MavCmd, MavResult)>,
    /// Signing state, with a key.
    signing: Option<LinkSigning>,
    /// With a key: refuse unsigned frames (false only while handing the
    /// key to the autopilot with SETUP_SIGNING).
    strict: AtomicBool,
    /// A correctly signed frame came from the vehicle.
    vehicle_signs: AtomicBool,
    /// Ground stations whose commands we obey.
    gcs_sysids: Vec<u8>,
    /// Commands denied (unlisted ground station or bad values).
    denied: AtomicU64,
    /// Frames the dialect could not parse (unknown id or enum value).
    undecodable: AtomicU64,
    warnings: Mutex<RateLimit>,
    /// Mission-protocol replies addressed to us (bridge/mission.rs).
    missions: broadcast::Sender<(SysComp, Msg)>,
}

impl Connection {
    /// Opens `address` as `me`, believing whom `trust` says; frames are
    /// recorded to `tlog` if given.
    pub async fn open(
        address: &Address,
        me: SysComp,
        tlog: Option<Tlog>,
        trust: &Trust,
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
        let (missions, _) = broadcast::channel(64);
        Ok(Arc::new(Connection {
            conn,
            address: s,
            me,
            tlog,
            frames_sent: AtomicU64::new(0),
            seq: AtomicU8::new(0),
            send_order: tokio::sync::Mutex::new(()),
            telemetry: watch::Sender::new(TelemetryCache::locked_to(trust.target_system)),
            acks,
            signing: trust.signing.as_ref().map(LinkSigning::new),
            strict: AtomicBool::new(!trust.setup_signing),
            vehicle_signs: AtomicBool::new(false),
            gcs_sysids: trust.gcs_sysids.clone(),
            denied: AtomicU64::new(0),
            undecodable: AtomicU64::new(0),
            warnings: Mutex::new(RateLimit::new(WARN_EVERY)),
            missions,
        }))
    }

    /// A live view of the telemetry cache.
    pub fn telemetry(&self) -> watch::Receiver<TelemetryCache> {
        self.telemetry.subscribe()
    }

    /// The address as opened.
    pub fn address(&self) -> &str {
        &self.address
    }

    /// Mission-protocol messages addressed to us, from now on.
    pub fn mission_messages(&self) -> broadcast::Receiver<(SysComp, Msg)> {
        self.missions.subscribe()
    }

    /// The followed autopilot (system 1, component 1 until heard).
    pub fn vehicle(&self) -> SysComp {
        self.telemetry.borrow().vehicle.unwrap_or(DEFAULT_VEHICLE)
    }

    /// Sends one message. Errors are logged, not returned: a UDP peer that
    /// is not there yet is normal, and the safety rules notice a dead link.
    pub async fn send(&self, msg: &Msg) {
        let _order = self.send_order.lock().await;
        let header = MavHeader {
            system_id: u32::from(self.me.system),
            component_id: self.me.component,
            sequence: self.seq.fetch_add(1, Ordering::Relaxed),
        };
        let (sent, signed) = match &self.signing {
            Some(s) => {
                let raw = s.encode(header, msg);
                let bytes = raw.raw_bytes().to_vec();
                let r = self.conn.send_raw(&MAVLinkMessageRaw::V2(raw)).await;
                (r, Some(bytes))
            }
            None => (self.conn.send(&header, msg).await, None),
        };
        match sent {
            Ok(_) => {
                let n = self.frames_sent.fetch_add(1, Ordering::Relaxed) + 1;
                let keyed = msg.message_id() == signing::SETUP_SIGNING_ID;
                if let Some(t) = self.tlog.as_ref().filter(|_| !keyed) {
                    let seq = (n & 0xFF) as u8;
                    t.record(&signed.unwrap_or_else(|| {
                        crate::link::encode_v2(self.me.system, self.me.component, seq, msg)
                    }));
                }
            }
            Err(e) => tracing::debug!("send on {}: {e}", self.address),
        }
    }

    /// Says `text` as a warning, at most once per [`WARN_EVERY`] (the
    /// rest is counted in the next one).
    async fn warn_limited(&self, text: String) {
        let held_back = self
            .warnings
            .lock()
            .map_or(None, |mut w| w.allow(Instant::now()));
        if let Some(n) = held_back {
            let more = if n > 0 {
                format!(" (+{n})")
            } else {
                String::new()
            };
            self.say(MavSeverity::MAV_SEVERITY_WARNING, &format!("{text}{more}"))
                .await;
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

    /// Receives until `shutdown`: every frame is checked (signature), goes
    /// to the .tlog and the telemetry cache (which checks sender and
    /// values); acks to `command` waiters; commands addressed to us to
    /// `inbound`.
    pub async fn receive(
        self: Arc<Self>,
        inbound: mpsc::Sender<InboundCommand>,
        mut shutdown: Shutdown,
    ) {
        loop {
            let r = tokio::select! {
                r = self.conn.recv_raw() => r,
                _ = shutdown.wait() => return,
            };
            let raw = match r {
                Ok(x) => x,
                Err(e) => {
                    tracing::debug!("receive on {}: {e}", self.address);
                    tokio::select! {
                        _ = tokio::time::sleep(Duration::from_millis(50)) => continue,
                        _ = shutdown.wait() => return,
                    }
                }
            };
            if let Some((from, msg)) = self.admit(&raw).await {
                self.take(from, &msg, &inbound).await;
            }
        }
    }

    /// The sender and message of `raw` if its signature is acceptable and
    /// the dialect parses it.
    async fn admit(&self, raw: &MAVLinkMessageRaw) -> Option<(SysComp, Msg)> {
        let from = SysComp::sender(&signing::raw_header(raw));
        let signed = signing::is_signed(raw);
        // While handing the key over, unsigned frames pass uncounted.
        let lenient = !signed && !self.strict.load(Ordering::Relaxed);
        if let Some(s) = self.signing.as_ref().filter(|_| !lenient) {
            match s.check(raw) {
                Ok(()) => {
                    if signed && from == self.vehicle() {
                        self.vehicle_signs.store(true, Ordering::Relaxed);
                    }
                }
                Err(why) => {
                    let text = format!(
                        "navbridge: refused {} {}/{}",
                        why.name(),
                        from.system,
                        from.component
                    );
                    self.warn_limited(text).await;
                    return None;
                }
            }
        }
        let keyed = raw.message_id() == signing::SETUP_SIGNING_ID;
        if let Some(t) = self.tlog.as_ref().filter(|_| !keyed) {
            t.record(match raw {
                MAVLinkMessageRaw::V1(v) => v.raw_bytes(),
                MAVLinkMessageRaw::V2(v) => v.raw_bytes(),
            });
        }
        let Some(msg) = signing::parse_raw(raw) else {
            self.undecodable.fetch_add(1, Ordering::Relaxed);
            return None;
        };
        Some((from, msg))
    }

    /// Folds one admitted message in and routes it.
    async fn take(&self, from: SysComp, msg: &Msg, inbound: &mpsc::Sender<InboundCommand>) {
        let now = Instant::now();
        let mut rejected: Option<Bad> = None;
        self.telemetry
            .send_modify(|t| rejected = t.update(from, msg, now));
        if let Some(bad) = rejected {
            self.warn_limited(format!("navbridge: bad {}", bad.key()))
                .await;
        }
        self.route(from, msg, inbound).await;
    }

    /// Acks (from the vehicle) to the waiters, commands for us to
    /// `inbound` when an allowed ground station sent them.
    async fn route(&self, from: SysComp, msg: &Msg, inbound: &mpsc::Sender<InboundCommand>) {
        let args = match msg {
            Msg::COMMAND_ACK(a) if a.target_system == 0 || a.target_system == self.me.system => {
                if from == self.vehicle() {
                    let _ = self.acks.send((a.command, a.result));
                }
                return;
            }
            Msg::MISSION_COUNT(_) | Msg::MISSION_ITEM_INT(_) | Msg::MISSION_ACK(_) => {
                use mavlink::Message;
                let (s, c) = (msg.target_system_id(), msg.target_component_id());
                if self.is_for_me(s.unwrap_or(0), c.unwrap_or(0)) {
                    let _ = self.missions.send((from, msg.clone()));
                }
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
        if !self.gcs_sysids.contains(&from.system) {
            self.deny(from, args.command, "not an allowed ground station")
                .await;
            return;
        }
        let goal_change = args.command == MavCmd::MAV_CMD_DO_REPOSITION;
        if goal_change && !args.params[4..].iter().all(|v| v.is_finite()) {
            self.deny(from, args.command, "position not finite").await;
            return;
        }
        let _ = inbound.try_send(InboundCommand { from, args });
    }

    /// Acks DENIED to `to` and says why (rate-limited).
    async fn deny(&self, to: SysComp, command: MavCmd, why: &str) {
        self.denied.fetch_add(1, Ordering::Relaxed);
        self.ack(to, command, MavResult::MAV_RESULT_DENIED).await;
        let text = format!("navbridge: denied {command:?} from {}: {why}", to.system);
        self.warn_limited(text).await;
    }

    /// Every counter of refused, ignored, rejected or denied input, by name.
    pub fn rejections(&self) -> BTreeMap<String, u64> {
        let mut m = self.telemetry.borrow().rejected.clone();
        let mut put = |k: &str, v: u64| {
            if v > 0 {
                m.insert(k.to_string(), v);
            }
        };
        if let Some(s) = &self.signing {
            let r = s.refused();
            put(signing::Refusal::Unsigned.name(), r.unsigned);
            put(signing::Refusal::BadSignature.name(), r.bad_signature);
            put(signing::Refusal::Replayed.name(), r.replayed);
        }
        put(
            "ignored: other system or component",
            self.telemetry.borrow().ignored,
        );
        put("commands denied", self.denied.load(Ordering::Relaxed));
        put("undecodable", self.undecodable.load(Ordering::Relaxed));
        m
    }

    /// With `--setup-signing`: hands our key to the vehicle with
    /// SETUP_SIGNING (up to three times, each followed by `wait`) until a
    /// correctly signed frame comes back from it, then refuses unsigned
    /// frames. Without it, nothing.
    pub async fn hand_over_key(&self, wait: Duration) -> Result<(), BridgeError> {
        let Some(s) = self
            .signing
            .as_ref()
            .filter(|_| !self.strict.load(Ordering::Relaxed))
        else {
            return Ok(());
        };
        let target = self.vehicle();
        for _ in 0..3 {
            let msg = Msg::SETUP_SIGNING(dialect::SETUP_SIGNING_DATA {
                initial_timestamp: signing::timestamp_now(),
                target_system: target.system,
                target_component: target.component,
                secret_key: *s.key_bytes(),
            });
            self.send(&msg).await;
            let deadline = Instant::now() + wait;
            while Instant::now() < deadline {
                if self.vehicle_signs.load(Ordering::Relaxed) {
                    self.strict.store(true, Ordering::Relaxed);
                    tracing::info!(
                        "the vehicle signs with our key: unsigned frames refused from now on"
                    );
                    return Ok(());
                }
                tokio::time::sleep(wait / 20).await;
            }
        }
        Err(BridgeError::Refused {
            what: "start signing (SETUP_SIGNING)".into(),
            result: "no correctly signed frame came back".into(),
        })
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
