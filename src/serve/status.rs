//! The daemon's status: one JSON line per state change, on stdout or
//! appended to a file, so a supervisor or a test follows it line by line.

use std::io::Write;
use std::path::PathBuf;

use serde::Serialize;

/// What the daemon is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Opening the link / waiting for the autopilot's heartbeat.
    Connecting,
    /// Linked, waiting for a goal or a mission start.
    Idle,
    /// Flying a goal or a mission.
    Flying,
    /// The autopilot went silent: reconnecting after a backoff.
    LinkLost,
    /// A SIGHUP reload replaced the policy.
    Reloaded,
    /// A SIGHUP reload was refused: the old policy keeps flying.
    ReloadRefused,
    /// Shutting down.
    Stopping,
}

/// One status line.
#[derive(Debug, Clone, Serialize)]
pub struct Status {
    /// The new state.
    pub state: State,
    /// Flights flown so far.
    pub flights: u64,
    /// The last flight's outcome word, if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outcome: Option<String>,
    /// Words about it.
    pub detail: String,
}

/// Where status lines go.
#[derive(Debug, Clone, Default)]
pub enum Sink {
    /// Standard output (the default).
    #[default]
    Stdout,
    /// Appended to this file.
    File(PathBuf),
}

impl Sink {
    /// Writes `s` as one line; errors are logged (status never stops flying).
    pub fn write(&self, s: &Status) {
        let Ok(line) = serde_json::to_string(s) else {
            return;
        };
        tracing::info!("status: {line}");
        let r = match self {
            Sink::Stdout => {
                let mut out = std::io::stdout().lock();
                writeln!(out, "{line}").and_then(|_| out.flush())
            }
            // One write of the whole line: a reader never sees half of it.
            Sink::File(p) => std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .and_then(|mut f| f.write_all(format!("{line}\n").as_bytes())),
        };
        if let Err(e) = r {
            tracing::warn!("status line not written: {e}");
        }
    }
}
