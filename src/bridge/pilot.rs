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
    /// The operating ceiling, m above home (the geofence's top): layout
    /// 3's headroom is measured to it, as the env measures to its band's.
    ceiling_m: f32,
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
            ceiling_m: crate::bridge::safety::Geofence::default().max_alt_m,
        }
    }

    /// The same pilot measuring the headroom to `ceiling_m` (the flight's
    /// geofence top, which `sitl` sets to the world's band).
    pub fn with_ceiling(mut self, ceiling_m: f32) -> Self {
        self.ceiling_m = ceiling_m;
        self
    }

    /// Starts the controller afresh (at the engage).
    pub fn reset(&mut self) {
        self.controller.reset();
    }

    /// Hands the flight back to the controller after the bridge overrode
    /// it: the vehicle was braked, so whatever the controller remembers of
    /// its motion is wrong, but not what it has sensed (the mapper's map:
    /// [`Controller::resume`]).
    pub fn resume(&mut self) {
        self.controller.resume();
    }

    /// Shows the controller the buildings known before the flight
    /// ([`Controller::see_prior`]).
    pub fn see_prior(&mut self, prior: std::sync::Arc<crate::prior::PriorMap>) {
        self.controller.see_prior(&prior);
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
        let headroom_m = self.ceiling_m - p.z;
        let obs = self
            .normalisation
            .observe(&scan, &goal_vec, &velocity, headroom_m);
        let state = VehicleState::believed(p, yaw.value, &v, self.vehicle.max_speed_mps);
        self.controller.see_estimate(&state);
        let action = sanitize(self.controller.act(&obs)).unwrap_or([0.0, -1.0, 0.0]);
        let (velocity, heading) = self.vehicle.setpoint(&state, action, self.dt_s);
        Ok(Setpoint {
            velocity,
            yaw: heading,
        })
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use tokio::time::Instant;

    use super::*;
    use crate::bridge::telemetry::{Kinematics, Stamped};
    use crate::env::Env;
    use crate::observation::Observation;
    use crate::vehicle::Action;
    use crate::world::generate::Knobs;
    use crate::world::EnvKind;

    /// A controller that keeps what it was shown: the observations and the
    /// estimates.
    struct Recorder(Arc<Mutex<Vec<Observation>>>, Arc<Mutex<Vec<VehicleState>>>);

    impl Controller for Recorder {
        fn reset(&mut self) {}
        fn see_estimate(&mut self, believed: &VehicleState) {
            self.1.lock().unwrap().push(*believed);
        }
        fn act(&mut self, o: &Observation) -> Action {
            self.0.lock().unwrap().push(*o);
            [0.0; 3]
        }
        fn name(&self) -> String {
            "recorder".into()
        }
    }

    /// Telemetry that reports the env's state gives the controller the
    /// env's observation, float for float, the velocity (layout 2) and the
    /// headroom (layout 3) included, and the env's estimate of the state
    /// (the mapper's pose): in ENV-IV with the fence `sitl` gives `fly`, in
    /// ENV-I (no band) with fly's default geofence.
    #[test]
    fn the_bridge_observes_what_the_env_observes() {
        for (kind, fence) in [(EnvKind::IV, true), (EnvKind::I, false)] {
            observes_what_the_env_observes(kind, fence);
        }
    }

    fn observes_what_the_env_observes(kind: EnvKind, fence: bool) {
        let cfg = EnvConfig::default();
        let mut env = Env::paper(cfg.clone(), &[kind], Knobs::default()).unwrap();
        // A start high enough that a 30 m band leaves under 20 m of headroom
        // (the scale), so that the headroom is not clipped to 1.
        let seed = (0..100)
            .find(|&s| {
                env.reset(s).unwrap();
                env.state().position.z > 12.0
            })
            .expect("a start above 12 m");
        env.reset(seed).unwrap();
        env.step([0.4, 1.0, 0.0]).unwrap();
        let want = env.step([-0.3, 1.0, 0.6]).unwrap().observation;
        let (seen, believed) = (Arc::new(Mutex::new(Vec::new())), Arc::default());
        let recorder = Recorder(Arc::clone(&seen), Arc::clone(&believed));
        let mut pilot = Pilot::new(Box::new(recorder), &cfg);
        if fence {
            pilot = pilot.with_ceiling(env.world().fence().expect("a band"));
        }
        let (s, now) = (env.state(), Instant::now());
        let mut t = TelemetryCache::default();
        t.kinematics = Some(Stamped {
            value: Kinematics {
                position: s.position,
                velocity: s.velocity(),
            },
            at: now,
        });
        t.heading = Some(Stamped {
            value: s.heading,
            at: now,
        });
        t.ranges.ranges_m = *env.last_scan().ranges_m();
        pilot.decide(&t, &env.spec().goal).unwrap();
        let got = seen.lock().unwrap()[0];
        for (i, (a, b)) in got.0.iter().zip(want.0.iter()).enumerate() {
            assert!((a - b).abs() < 1e-5, "float {i}: bridge {a}, env {b}");
        }
        assert!(got.0[38] > 0.1 && got.0[40] > 0.1, "{:?}", &got.0[38..]);
        let headroom = got.0[41];
        assert!(!fence || headroom < 1.0, "{kind:?}: headroom {headroom}");
        let (want, got) = (env.believed_state(), believed.lock().unwrap()[0]);
        assert_eq!(got.position, want.position);
        assert!(
            (got.heading - want.heading).abs() < 1e-6,
            "{got:?} {want:?}"
        );
        assert!((got.speed - want.speed).abs() < 1e-5, "{got:?} {want:?}");
        assert!(got.speed > 0.1, "moving: {got:?}");
    }
}
