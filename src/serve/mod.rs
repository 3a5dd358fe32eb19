//! `navbridge serve`: the companion-computer daemon. It keeps a link to the
//! autopilot open, idles until an allowed ground station sends a goal
//! (DO_REPOSITION) or starts a mission (MAV_CMD_MISSION_START: the
//! `--mission` file, else the mission stored on the autopilot), flies it
//! with the same flight code as `fly` ([`Session::fly`]), and returns to
//! idle. When the autopilot goes silent it closes the link and reopens it
//! after a backoff. A reload request (SIGHUP in the binary) loads the
//! policy file again and swaps it in only if it loads and checks; a flight
//! in progress keeps its controller. Readiness and the watchdog go to
//! systemd ([`notify`]); each state change is one JSON line ([`status`]).
//!
//! As in mini-redis, the shutdown trigger and the reload requests are
//! parameters: the binary passes SIGINT/SIGTERM and SIGHUP, tests their own.
//! docs/serve.md documents it with its systemd unit.

pub mod notify;
pub mod status;

use std::future::Future;
use std::time::Duration;

use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};

use crate::bridge::connection::InboundCommand;
use crate::bridge::mission::MissionSource;
use crate::bridge::shutdown::{self, Shutdown};
use crate::bridge::{BridgeConfig, BridgeError, FlightEnd, Goal, Session};
use crate::controller::{Aids, Choice, Flier};
use crate::link::dialect::{MavCmd, MavResult, MavSeverity};
use crate::mission::Mission;
pub use notify::Notifier;
use status::{Sink, State, Status};

/// The first wait before reopening a lost link (vehicle time); doubled
/// after each failed try up to [`ServeConfig::backoff_max`].
const BACKOFF_START: Duration = Duration::from_millis(500);

/// What the daemon needs.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// The flight settings every flight starts from (link, env, safety,
    /// take-off altitude for goals given on the ground, time scale).
    pub bridge: BridgeConfig,
    /// What a reload loads again.
    pub controller: Choice,
    /// The mission a MISSION_START flies (`None`: download it from the autopilot).
    pub mission: Option<Mission>,
    /// Ground stations (system ids) whose goals and mission starts are taken.
    pub gcs_sysids: Vec<u8>,
    /// Where status lines go.
    pub status: Sink,
    /// The longest wait between two reconnection tries (vehicle time).
    pub backoff_max: Duration,
    /// What every flight adds round the controller (`--escape`,
    /// `--governor`).
    pub aids: Aids,
}

/// What a run of the daemon did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Summary {
    /// Flights flown.
    pub flights: u64,
    /// Links opened.
    pub links: u64,
    /// Policy reloads accepted.
    pub reloads: u64,
}

/// What a ground station asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Task {
    Goal(Goal),
    Mission,
}

/// Why a linked spell ended.
enum Unlinked {
    Shutdown,
    LinkLost(String),
}

/// Serves until `shutdown` completes, flying `flier` (already loaded and
/// checked by the caller: a bad policy at start is bad input); each message
/// on `reload` reloads `cfg.controller`.
pub async fn serve(
    cfg: ServeConfig,
    flier: Flier,
    notifier: Notifier,
    reload: mpsc::Receiver<()>,
    shutdown: impl Future<Output = ()>,
) -> Result<Summary, BridgeError> {
    let cfg = ServeConfig {
        bridge: cfg.bridge.validated()?,
        ..cfg
    };
    let watchdog = notify::watchdog_interval();
    let (trigger, stop) = shutdown::channel();
    let mut daemon = Daemon {
        cfg,
        flier,
        notifier: &notifier,
        summary: Summary::default(),
        outcome: None,
        ready: false,
    };
    let body = daemon.run(stop, reload);
    tokio::pin!(body, shutdown);
    let mut dog = tokio::time::interval(watchdog.unwrap_or(Duration::from_secs(3600)));
    dog.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut fired = false;
    loop {
        tokio::select! {
            r = &mut body => return r,
            _ = &mut shutdown, if !fired => {
                fired = true;
                notifier.notify("STOPPING=1");
                trigger.fire();
            }
            // In the daemon's own task: a wedged daemon stops the pings.
            _ = dog.tick(), if watchdog.is_some() => notifier.notify("WATCHDOG=1"),
        }
    }
}

struct Daemon<'a> {
    cfg: ServeConfig,
    flier: Flier,
    notifier: &'a Notifier,
    summary: Summary,
    outcome: Option<String>,
    ready: bool,
}

impl Daemon<'_> {
    /// Writes a status line and tells systemd.
    fn status(&self, state: State, detail: impl Into<String>) {
        let s = Status {
            state,
            flights: self.summary.flights,
            outcome: self.outcome.clone(),
            detail: detail.into(),
        };
        self.notifier.notify(&format!("STATUS={}", s.detail));
        self.cfg.status.write(&s);
    }

    /// `d` of vehicle time in wall time.
    fn scaled(&self, d: Duration) -> Duration {
        d.div_f32(self.cfg.bridge.time_scale)
    }

    /// Link, serve, and relink after a backoff, until `stop`.
    async fn run(
        &mut self,
        mut stop: Shutdown,
        mut reload: mpsc::Receiver<()>,
    ) -> Result<Summary, BridgeError> {
        let mut backoff = BACKOFF_START;
        loop {
            self.status(
                State::Connecting,
                format!("opening {}", self.cfg.bridge.connect),
            );
            let opened = tokio::select! {
                s = Session::open(&self.cfg.bridge) => Some(s),
                _ = stop.wait() => None,
            };
            let why = match opened {
                None => break,
                // A bad address or record path is the user's: stop.
                Some(Err(BridgeError::Input(e))) => return Err(e.into()),
                Some(Err(e)) => e.to_string(),
                Some(Ok(mut session)) => {
                    self.summary.links += 1;
                    if !self.ready {
                        self.ready = true;
                        self.notifier.notify("READY=1");
                    }
                    let (ended, heard) = self.linked(&mut session, &stop, &mut reload).await;
                    session.close().await;
                    if heard {
                        backoff = BACKOFF_START;
                    }
                    match ended {
                        Unlinked::Shutdown => break,
                        Unlinked::LinkLost(why) => why,
                    }
                }
            };
            let wait = backoff;
            self.status(
                State::LinkLost,
                format!("{why}; reconnecting in {:.1} s", wait.as_secs_f32()),
            );
            backoff = (backoff * 2).min(self.cfg.backoff_max);
            tokio::select! {
                _ = tokio::time::sleep(self.scaled(wait)) => {}
                _ = stop.wait() => break,
            }
        }
        self.status(State::Stopping, "shutting down");
        Ok(self.summary.clone())
    }

    /// Serves one open link until it is lost or `stop`; also says whether
    /// the autopilot was heard on it.
    async fn linked(
        &mut self,
        session: &mut Session,
        stop: &Shutdown,
        reload: &mut mpsc::Receiver<()>,
    ) -> (Unlinked, bool) {
        let mut stop = stop.clone();
        let mut tel = session.telemetry();
        let wait = self.scaled(self.cfg.bridge.connect_timeout);
        let heard = tokio::select! {
            r = tokio::time::timeout(wait, tel.wait_for(|t| t.heartbeat.is_some())) => r.is_ok_and(|r| r.is_ok()),
            _ = stop.wait() => return (Unlinked::Shutdown, false),
        };
        if !heard {
            let why = format!("no autopilot heartbeat within {:.0} s", wait.as_secs_f32());
            return (Unlinked::LinkLost(why), false);
        }
        self.status(State::Idle, "waiting for a goal or a mission start");
        let lost_after = self.scaled(self.cfg.bridge.safety.heartbeat_timeout);
        let mut check = tokio::time::interval(self.scaled(Duration::from_millis(250)));
        check.set_missed_tick_behavior(MissedTickBehavior::Delay);
        loop {
            let cmd = tokio::select! {
                _ = stop.wait() => return (Unlinked::Shutdown, true),
                Some(()) = reload.recv() => { self.reload(); continue; }
                _ = check.tick() => {
                    let last = tel.borrow().heartbeat.map(|h| h.at);
                    if last.is_none_or(|at| Instant::now().duration_since(at) > lost_after) {
                        return (Unlinked::LinkLost("the autopilot went silent".into()), true);
                    }
                    continue;
                }
                c = session.next_command() => c,
            };
            let Some(cmd) = cmd else {
                return (Unlinked::LinkLost("receive task ended".into()), true);
            };
            let Some(task) = self.command(session, cmd).await else {
                continue;
            };
            match self.fly(session, task, &stop, reload).await {
                Some(FlightEnd::Interrupted) => return (Unlinked::Shutdown, true),
                Some(FlightEnd::LinkLost) => {
                    return (Unlinked::LinkLost("link lost in flight".into()), true)
                }
                _ => self.status(State::Idle, "waiting for a goal or a mission start"),
            }
        }
    }

    /// Answers a ground station's command; the task it starts, if any.
    async fn command(&self, session: &Session, c: InboundCommand) -> Option<Task> {
        let conn = session.connection();
        let command = c.args.command;
        if !self.cfg.gcs_sysids.contains(&c.from.system) {
            conn.ack(c.from, command, MavResult::MAV_RESULT_DENIED)
                .await;
            let text = format!(
                "navbridge: {command:?} from system {} refused: not an allowed ground station",
                c.from.system
            );
            conn.say(MavSeverity::MAV_SEVERITY_WARNING, &text).await;
            return None;
        }
        let (result, task) = match command {
            MavCmd::MAV_CMD_MISSION_START => (MavResult::MAV_RESULT_ACCEPTED, Some(Task::Mission)),
            MavCmd::MAV_CMD_DO_REPOSITION => match self.reposition(session, &c) {
                Ok(goal) => (MavResult::MAV_RESULT_ACCEPTED, Some(Task::Goal(goal))),
                Err(r) => (r, None),
            },
            _ => (MavResult::MAV_RESULT_UNSUPPORTED, None),
        };
        conn.ack(c.from, command, result).await;
        task
    }

    /// The goal a DO_REPOSITION asks for (the same reading as in flight,
    /// bridge/control.rs), or the result refusing it.
    fn reposition(&self, session: &Session, c: &InboundCommand) -> Result<Goal, MavResult> {
        let Some(home) = session.telemetry().borrow().home else {
            return Err(MavResult::MAV_RESULT_TEMPORARILY_REJECTED);
        };
        let [_, _, _, _, lat, lon, alt] = c.args.params;
        let alt = if c.args.is_amsl() { alt - home[2] } else { alt };
        let valid = lat.is_finite() && lon.is_finite() && alt.is_finite();
        if !(valid && lat.abs() <= 90.0 && lon.abs() <= 180.0) {
            return Err(MavResult::MAV_RESULT_DENIED);
        }
        Ok(Goal::Global {
            lat,
            lon,
            alt: alt as f32,
        })
    }

    /// Flies `task`; reloads asked for meanwhile apply to the next flight.
    /// The flight's end, or `None` if it could not start.
    async fn fly(
        &mut self,
        session: &mut Session,
        task: Task,
        stop: &Shutdown,
        reload: &mut mpsc::Receiver<()>,
    ) -> Option<FlightEnd> {
        let mut cfg = self.cfg.bridge.clone();
        let what = match task {
            Task::Goal(g) => {
                cfg.goal = g;
                "goal".to_string()
            }
            Task::Mission => {
                cfg.mission = Some(match &self.cfg.mission {
                    Some(m) => MissionSource::Plan(m.clone()),
                    None => MissionSource::Autopilot,
                });
                "mission".to_string()
            }
        };
        self.status(State::Flying, format!("flying a {what}"));
        let controller = self.cfg.aids.wrap(self.flier.boxed(), &self.cfg.bridge.env);
        let mut s = stop.clone();
        let stopped = async move { s.wait().await };
        tokio::pin!(stopped);
        let flight = session.fly(cfg, controller, stopped);
        tokio::pin!(flight);
        let r = loop {
            tokio::select! {
                r = &mut flight => break r,
                Some(()) = reload.recv() => self.reload(),
            }
        };
        self.summary.flights += 1;
        match r {
            Ok(report) => {
                tracing::info!(
                    "flight {}: {} ({})",
                    self.summary.flights,
                    report.outcome,
                    report.message
                );
                self.outcome = Some(report.outcome.word().into());
                Some(report.outcome)
            }
            Err(e) => {
                tracing::warn!("flight {}: {e}", self.summary.flights);
                self.outcome = Some(format!("refused: {e}"));
                None
            }
        }
    }

    /// Loads the controller again; only a file that loads and checks
    /// replaces the one flying.
    fn reload(&mut self) {
        match self.cfg.controller.load(&self.cfg.bridge.env) {
            Ok(f) => {
                self.flier = f;
                self.summary.reloads += 1;
                self.status(
                    State::Reloaded,
                    format!("{:?} reloaded", self.cfg.controller),
                );
            }
            Err(e) => {
                tracing::error!("reload refused, the old policy keeps flying: {e}");
                self.status(State::ReloadRefused, format!("{e}"));
            }
        }
    }
}
