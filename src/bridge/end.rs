//! How a flight ends, in one vocabulary with the env's: a mission result
//! ([`Outcome`]'s success, collision, trapped) or why the bridge stopped
//! flying the mission before it had one.

use std::fmt;

use serde::{Serialize, Serializer};

use crate::env::Outcome;

/// How a flight ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FlightEnd {
    /// The mission has its result, in the harness's words: success (within
    /// the goal radius), trapped (the time limit, `--max-time`, the env's
    /// 300 s by default: holding) or collision (the autopilot reported a
    /// crash: released).
    Mission(Outcome),
    /// No progress toward the goal for `--no-progress-after`: holding. The
    /// companion's own rule, which the harness does not have.
    NoProgress,
    /// No heartbeat: the bridge stopped commanding.
    LinkLost,
    /// Someone else changed the mode: the bridge let go at once.
    Released,
    /// Outside the fence: holding.
    Geofence,
    /// SIGINT / SIGTERM / the caller's shutdown: holding.
    Interrupted,
}

impl FlightEnd {
    /// The goal was reached.
    pub const SUCCESS: FlightEnd = FlightEnd::Mission(Outcome::Success);

    /// Whether the bridge may still send commands to leave the vehicle holding
    /// (not when the link is gone, someone else took over, or the autopilot
    /// took the vehicle after a crash).
    pub fn may_command(&self) -> bool {
        !matches!(
            self,
            FlightEnd::LinkLost | FlightEnd::Released | FlightEnd::Mission(Outcome::Collision)
        )
    }

    /// Whether this is a good end: the goal reached, or an operator's stop.
    pub fn is_ok(&self) -> bool {
        matches!(self, &FlightEnd::SUCCESS | FlightEnd::Interrupted)
    }

    /// The lower-case word printed, serialised and logged for it.
    pub fn word(&self) -> &'static str {
        match self {
            FlightEnd::Mission(o) => o.word(),
            FlightEnd::NoProgress => "no_progress",
            FlightEnd::LinkLost => "link_lost",
            FlightEnd::Released => "released",
            FlightEnd::Geofence => "geofence",
            FlightEnd::Interrupted => "interrupted",
        }
    }
}

impl fmt::Display for FlightEnd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word())
    }
}

/// As its word, so `fly --json` reads `"outcome": "success"`.
impl Serialize for FlightEnd {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.word())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_are_the_envs_and_serialise_as_such() {
        assert_eq!(FlightEnd::SUCCESS.to_string(), "success");
        assert_eq!(FlightEnd::Mission(Outcome::Trapped).word(), "trapped");
        assert_eq!(FlightEnd::LinkLost.to_string(), "link_lost");
        let json = serde_json::to_string(&FlightEnd::Released).unwrap();
        assert_eq!(json, "\"released\"");
        let env = serde_json::to_string(&Outcome::Collision).unwrap();
        let ours = serde_json::to_string(&FlightEnd::Mission(Outcome::Collision)).unwrap();
        assert_eq!(env, ours);
    }

    #[test]
    fn good_ends_and_commanding() {
        assert!(FlightEnd::SUCCESS.is_ok() && FlightEnd::Interrupted.is_ok());
        assert!(!FlightEnd::Mission(Outcome::Trapped).is_ok());
        assert!(!FlightEnd::Geofence.is_ok() && !FlightEnd::Released.is_ok());
        assert!(FlightEnd::Geofence.may_command());
        assert!(!FlightEnd::LinkLost.may_command() && !FlightEnd::Released.may_command());
        assert!(!FlightEnd::Mission(Outcome::Collision).may_command());
        assert!(FlightEnd::NoProgress.may_command() && !FlightEnd::NoProgress.is_ok());
        assert_eq!(FlightEnd::NoProgress.to_string(), "no_progress");
    }
}
