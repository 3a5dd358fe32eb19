//! Why `fly` stops before or outside a flight (a flight that ends is an
//! [`FlightEnd`](super::FlightEnd) in the report, not an error).

use crate::error::InputError;
use crate::link::LinkError;

/// Errors that stop `fly` before or outside a flight.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    /// The link could not be opened.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// A value the user gave is out of range.
    #[error(transparent)]
    Input(#[from] InputError),
    /// No autopilot answered on the link.
    #[error("no autopilot heartbeat on {address} within {secs:.0} s")]
    NoHeartbeat {
        /// The link it listened on.
        address: String,
        /// Seconds waited.
        secs: f32,
    },
    /// Position, attitude or home never came.
    #[error("the vehicle sends no {what}; the bridge needs it")]
    NoTelemetry {
        /// What is missing.
        what: &'static str,
    },
    /// The vehicle refused a step of the flow.
    #[error("the vehicle refused to {what}: {result}")]
    Refused {
        /// What was asked.
        what: String,
        /// The result, or "no answer".
        result: String,
    },
    /// Someone else changed the mode before the flight began.
    #[error("{0}")]
    TakenOver(String),
    /// `--target-system` named a system no autopilot heartbeat came from.
    #[error("invalid --target-system: no autopilot heartbeat from system {target} on {address} within {secs:.0} s (autopilots heard: {heard})")]
    UnknownTarget {
        /// The system asked for.
        target: u8,
        /// The link it listened on.
        address: String,
        /// Seconds waited.
        secs: f32,
        /// The autopilots that were heard, as SYS/COMP, or "none".
        heard: String,
    },
    /// Disarmed and no take-off asked for.
    #[error("the vehicle is disarmed; pass --takeoff-alt M to arm and take off")]
    Disarmed,
}

impl crate::error::Blame for BridgeError {
    fn is_input(&self) -> bool {
        matches!(
            self,
            BridgeError::Input(_) | BridgeError::UnknownTarget { .. }
        )
    }
}
