//! How a flight went: what the flight logic records while it flies
//! ([`FlightLog`]) and the report made from it in one place.

use nalgebra::Point3;
use tokio::time::Instant;

use super::end::FlightEnd;
use super::estimator::EstimatorSummary;
use super::mission::MissionProgress;
use crate::link::Flavour;

/// How a flight went.
#[derive(Debug, Clone, serde::Serialize)]
pub struct FlightReport {
    /// How it ended.
    pub outcome: FlightEnd,
    /// Why, in words.
    pub message: String,
    /// The autopilot ("px4" / "ardupilot").
    pub autopilot: String,
    /// Distance flown while the bridge was in control, m.
    pub path_length_m: f32,
    /// Local positions while in control, every control step.
    #[serde(skip)]
    pub trajectory: Vec<Point3<f32>>,
    /// Seconds in control (vehicle time).
    pub duration_s: f32,
    /// Setpoints sent.
    pub setpoints_sent: u64,
    /// Controller steps.
    pub controller_steps: u64,
    /// Safety and flow events, in order.
    pub events: Vec<String>,
    /// Input refused, ignored, rejected or denied, per reason
    /// (docs/security.md).
    pub rejected: std::collections::BTreeMap<String, u64>,
    /// How long the hold setpoint streamed before the mode request, s
    /// (vehicle time; `None` if it never got that far).
    pub engage_lead_s: Option<f32>,
    /// OBSTACLE_DISTANCE messages sent (`--forward-obstacles`; filled in
    /// by `bridge::fly` once its sender has stopped).
    pub obstacle_messages_sent: u64,
    /// How far the mission got (mission flights only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mission: Option<MissionProgress>,
    /// What the autopilot's estimator said of its position while in control.
    pub estimator: EstimatorSummary,
}

/// What the flight logic records as it goes.
#[derive(Debug, Default)]
pub struct FlightLog {
    /// The autopilot, once its heartbeat came.
    pub flavour: Option<Flavour>,
    /// Events in order (each also sent as STATUSTEXT).
    pub events: Vec<String>,
    /// Local positions at each controller step.
    pub trajectory: Vec<Point3<f32>>,
    /// Distance flown while in control, m.
    pub path_length_m: f32,
    /// Controller steps that produced a setpoint.
    pub steps: u64,
    /// When the bridge took control.
    pub engaged_at: Option<Instant>,
    /// How long setpoints streamed before the mode request (vehicle time).
    pub engage_lead: Option<std::time::Duration>,
    /// Mission progress, for a mission flight.
    pub mission: Option<MissionProgress>,
    /// The estimator's reports at each control step.
    pub estimator: EstimatorSummary,
}

impl FlightReport {
    /// The report of a flight that ended with `outcome` because of `message`,
    /// with `setpoints_sent` setpoints; durations are wall time × `time_scale`.
    pub fn new(
        outcome: FlightEnd,
        message: String,
        log: FlightLog,
        setpoints_sent: u64,
        time_scale: f32,
    ) -> Self {
        FlightReport {
            outcome,
            message,
            autopilot: log
                .flavour
                .map_or("unknown".into(), |f| format!("{f:?}").to_lowercase()),
            path_length_m: log.path_length_m,
            trajectory: log.trajectory,
            duration_s: log
                .engaged_at
                .map_or(0.0, |t| t.elapsed().as_secs_f32() * time_scale),
            setpoints_sent,
            controller_steps: log.steps,
            events: log.events,
            rejected: Default::default(),
            engage_lead_s: log.engage_lead.map(|d| d.as_secs_f32()),
            obstacle_messages_sent: 0,
            mission: log.mission,
            estimator: log.estimator,
        }
    }
}
