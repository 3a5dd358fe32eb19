//! What `fly` is asked to do, and the checks of what a user can get wrong.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use nalgebra::Point3;

use super::mission::MissionSource;
use super::safety::SafetyConfig;
use super::trust::Trust;
use crate::env::EnvConfig;
use crate::error::InputError;
use crate::link::Address;
use crate::prior::PriorFile;

/// Where to fly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Goal {
    /// Local frame: north, east (m from the local origin), altitude (m above it).
    Local(Point3<f32>),
    /// Latitude, longitude (deg), altitude above home (m).
    Global {
        /// Latitude, deg.
        lat: f64,
        /// Longitude, deg.
        lon: f64,
        /// Altitude above home, m.
        alt: f32,
    },
}

/// Everything `fly` needs.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Where the autopilot is (udpin/udpout/tcp/serial address).
    pub connect: Address,
    /// Where to fly, local or global (unused when `mission` is given: the
    /// mission's waypoints are the goals).
    pub goal: Goal,
    /// A mission to fly instead of the one goal.
    pub mission: Option<MissionSource>,
    /// Arm and take off to this altitude first.
    pub takeoff_alt_m: Option<f32>,
    /// Land on arrival instead of holding.
    pub land: bool,
    /// Record a .tlog here.
    pub record: Option<PathBuf>,
    /// Env constants: dt, vehicle limits, normalisation, goal radius.
    pub env: EnvConfig,
    /// Safety rules.
    pub safety: SafetyConfig,
    /// Setpoint stream rate, Hz (at least 10).
    pub setpoint_hz: f32,
    /// Simulation only: the vehicle's time runs this many times faster than
    /// the wall clock (a SITL with `--speed`); every period and timeout is
    /// divided by it. 1 on a real vehicle.
    pub time_scale: f32,
    /// How long to wait for the first heartbeat.
    pub connect_timeout: Duration,
    /// Our system id (the vehicle's, as companions use).
    pub system_id: u8,
    /// Our component id (MAV_COMP_ID_ONBOARD_COMPUTER).
    pub component_id: u8,
    /// Signing, the followed autopilot, the obeyed ground stations.
    pub trust: Trust,
    /// Send what the beams see to the autopilot as OBSTACLE_DISTANCE
    /// ([`obstacles`](super::obstacles)).
    pub forward_obstacles: bool,
    /// The buildings known before the flight (`--prior-map`): shown to the
    /// controller before it flies, placed about HOME_POSITION first when
    /// the file is in longitude and latitude (docs/prior-map.md).
    pub prior: Option<Arc<PriorFile>>,
}

impl BridgeConfig {
    /// Defaults for `connect` and `goal`.
    pub fn new(connect: Address, goal: Goal) -> Self {
        BridgeConfig {
            connect,
            goal,
            mission: None,
            takeoff_alt_m: None,
            land: false,
            record: None,
            env: EnvConfig::default(),
            safety: SafetyConfig::default(),
            setpoint_hz: 20.0,
            time_scale: 1.0,
            connect_timeout: Duration::from_secs(30),
            system_id: 1,
            component_id: 191,
            trust: Trust::default(),
            forward_obstacles: false,
            prior: None,
        }
    }

    /// Checks what a user can get wrong.
    pub fn validated(self) -> Result<Self, InputError> {
        if let Goal::Local(p) = self.goal {
            if !p.iter().all(|v| v.is_finite()) {
                return Err(InputError::invalid(
                    "--goal",
                    "must be three finite numbers N,E,ALT",
                ));
            }
        }
        if let Goal::Global { lat, lon, alt } = self.goal {
            if !(lat.abs() <= 90.0 && lon.abs() <= 180.0 && alt.is_finite()) {
                return Err(InputError::invalid(
                    "--goal-global",
                    "latitude within ±90°, longitude within ±180°, finite altitude",
                ));
            }
        }
        if let Some(a) = self.takeoff_alt_m {
            if !(a.is_finite() && (1.0..=500.0).contains(&a)) {
                return Err(InputError::invalid(
                    "--takeoff-alt",
                    format!("{a} m is outside [1, 500]"),
                ));
            }
        }
        if !(self.setpoint_hz.is_finite() && (10.0..=100.0).contains(&self.setpoint_hz)) {
            return Err(InputError::invalid(
                "--setpoint-hz",
                "must be within [10, 100]",
            ));
        }
        if !(self.time_scale.is_finite() && (0.1..=50.0).contains(&self.time_scale)) {
            return Err(InputError::invalid(
                "--time-scale",
                "must be within [0.1, 50]",
            ));
        }
        let (m, r) = (self.safety.arrival_margin_m, self.env.goal_radius_m);
        if !(m.is_finite() && m >= 0.0 && m < r) {
            return Err(InputError::invalid(
                "--arrival-margin",
                format!("{m} m must be at least 0 and below the goal radius ({r} m)"),
            ));
        }
        let f = &self.safety.geofence;
        if !(f.min_alt_m < f.max_alt_m && f.max_radius_m > 0.0) {
            return Err(InputError::invalid(
                "geofence",
                "needs min < max altitude and a positive radius",
            ));
        }
        if self.trust.setup_signing && self.trust.signing.is_none() {
            return Err(InputError::invalid(
                "--setup-signing",
                "needs --signing-key FILE (the key to hand over)",
            ));
        }
        self.env.clone().validated()?;
        Ok(self)
    }
}
