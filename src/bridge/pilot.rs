//! The pure part of a control step: telemetry → observation → controller →
//! setpoint, through the same observation code the env uses.

use nalgebra::Point3;

use super::offboard::Setpoint;
use super::telemetry::TelemetryCache;
use crate::controller::Controller;
use crate::env::EnvConfig;
use crate::observation::{BodyVelocity, GoalVector, Normalisation, ObservationError, RangeScan};
use crate::vehicle::{sanitize, VehicleConfig, VehicleState};

/// The pure part of a control step: telemetry → observation → controller →
/// setpoint. Benchmarked on its own (benches/bridge.rs).
pub struct Pilot {
    controller: Box<dyn Controller>,
    normalisation: Normalisation,
    vehicle: VehicleConfig,
    dt_s: f32,
    range_max_m: f32,
}

impl Pilot {
    /// A pilot flying `controller` with the env's constants.
    pub fn new(controller: Box<dyn Controller>, env: &EnvConfig) -> Self {
        Pilot {
            controller,
            normalisation: env.normalisation.clone(),
            vehicle: env.vehicle.clone(),
            dt_s: env.dt_s,
            range_max_m: env.sensor.range_m,
        }
    }

    /// Starts the controller afresh (after the bridge overrode it: the
    /// vehicle was braked, so whatever the controller remembers of its
    /// motion is wrong).
    pub fn reset(&mut self) {
        self.controller.reset();
    }

    /// The controller's name.
    pub fn name(&self) -> String {
        self.controller.name()
    }

    /// One step: the setpoint that flies the controller's action from the
    /// state in `t` toward `goal`.
    pub fn decide(
        &mut self,
        t: &TelemetryCache,
        goal: &Point3<f32>,
    ) -> Result<Setpoint, ObservationError> {
        let (Some(k), Some(yaw)) = (t.kinematics, t.heading) else {
            return Err(ObservationError::NotFinite { what: "position" });
        };
        let scan =
            RangeScan::from_measurements(t.ranges.clipped(self.range_max_m), self.range_max_m)?;
        let p = k.value.position;
        let goal_vec = GoalVector::new(&p, yaw.value, goal)?;
        let v = k.value.velocity;
        let velocity = BodyVelocity::from_world(&v, yaw.value)?;
        let obs = self.normalisation.observe(&scan, &goal_vec, &velocity);
        let action = sanitize(self.controller.act(&obs)).unwrap_or([0.0, -1.0, 0.0]);
        let state = VehicleState {
            position: p,
            heading: crate::vehicle::wrap_angle(yaw.value),
            speed: (v.x * v.x + v.y * v.y)
                .sqrt()
                .min(self.vehicle.max_speed_mps),
            climb: v.z,
        };
        let (velocity, heading) = self.vehicle.setpoint(&state, action, self.dt_s);
        Ok(Setpoint {
            velocity,
            yaw: heading,
        })
    }
}
