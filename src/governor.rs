//! The speed governor (`--governor`): wraps any controller and caps the
//! speed it commands at the fastest from which the vehicle, through PX4's
//! default velocity loop, still stops short of what the beams see in its
//! path. PX4's collision prevention does the same in Position mode
//! (CP_DIST) but not in Offboard, where the bridge flies; this is that rule
//! on the bridge's side, on the observation alone, so that `eval`, `demo`
//! and `fly` govern alike (docs/deploy.md, "The speed governor").

use std::sync::Arc;

use crate::controller::Controller;
use crate::env::{EnvConfig, EpisodeSpec};
use crate::mapper::Stops;
use crate::observation::{Normalisation, Observation, NUM_BEAMS};
use crate::oracle::Band;
use crate::realism::{Preset, Realism};
use crate::sensing::beam_angles;
use crate::vehicle::{Action, VehicleConfig, VehicleState};
use crate::world::World;

/// Travel at the current speed added to each stopping distance, s: an
/// allowance for stems seen late between the beams (30 degrees apart).
/// Tuned with the two below on the tuning seeds (docs/results.md, "The
/// speed governor").
pub const GOVERNOR_REACTION_S: f32 = 1.0;
/// Range the governor keeps when stopped, m.
pub const GOVERNOR_STOP_MARGIN_M: f32 = 2.5;
/// Clearance beside the vehicle's radius that counts as in its path, m.
pub const GOVERNOR_CORRIDOR_MARGIN_M: f32 = 0.5;

/// Below this measured speed, m/s, the direction of travel is the
/// commanded heading alone (the velocity's direction is noise).
const MOVING_MPS: f32 = 0.5;

/// A controller whose commanded speed is capped by the beams ahead.
pub struct Governed {
    inner: Box<dyn Controller>,
    stops: Stops,
    normalisation: Normalisation,
    vehicle: VehicleConfig,
    dt_s: f32,
    /// Half the width of the path that counts, m.
    corridor_m: f32,
    /// The speed last commanded (eq. 7 integrated, as the env and the
    /// bridge integrate it), m/s.
    commanded_mps: f32,
    /// The same before this step's action.
    before_mps: f32,
}

impl Governed {
    /// `inner` governed for `env`'s vehicle, sensor and time step, through
    /// the px4-like loop (PX4's defaults: docs/realism.md) whatever the
    /// env's own realism: a vehicle's loop is not known to the bridge, so
    /// the governor assumes the one PX4 ships.
    pub fn wrap(inner: Box<dyn Controller>, env: &EnvConfig) -> Box<dyn Controller> {
        Box::new(Governed::new(inner, env))
    }

    fn new(inner: Box<dyn Controller>, env: &EnvConfig) -> Governed {
        let px4 = Realism::preset(Preset::Px4Like);
        let stops = Stops::through(env, &px4, GOVERNOR_STOP_MARGIN_M, GOVERNOR_REACTION_S)
            .expect("px4-like has a lagging response");
        Governed {
            inner,
            stops,
            normalisation: env.normalisation.clone(),
            vehicle: env.vehicle.clone(),
            dt_s: env.dt_s,
            corridor_m: env.vehicle.radius_m + GOVERNOR_CORRIDOR_MARGIN_M,
            commanded_mps: 0.0,
            before_mps: 0.0,
        }
    }

    /// How far ahead along `travel` (rad from the heading, positive left,
    /// level) the nearest beam hit inside the corridor lies, m; the
    /// sensor's range when none is.
    fn clearance(&self, obs: &Observation, travel: f32) -> f32 {
        let range = self.normalisation.range_max_m;
        let t = [travel.cos(), travel.sin()];
        let mut clear = range;
        for i in 0..NUM_BEAMS {
            let d = self.normalisation.range_m(obs, i);
            if d >= range * 0.999 {
                continue;
            }
            let (az, el) = beam_angles(i);
            let u = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            let along = d * (u[0] * t[0] + u[1] * t[1]);
            // |u x t| for a level t.
            let side = u[0] * t[1] - u[1] * t[0];
            let lateral = d * (u[2] * u[2] + side * side).sqrt();
            if along > 0.0 && lateral < self.corridor_m {
                clear = clear.min(along);
            }
        }
        clear
    }

    /// The tighter clearance of the commanded heading and of the measured
    /// velocity's direction (under the lag they differ).
    fn path_clearance(&self, obs: &Observation, steer: f32) -> f32 {
        let turn = steer.clamp(-1.0, 1.0) * self.vehicle.max_turn_rate_rps * self.dt_s;
        let clear = self.clearance(obs, turn);
        let v = self.normalisation.velocity_scale_mps;
        let (fwd, right) = (obs.0[NUM_BEAMS + 3] * v, obs.0[NUM_BEAMS + 4] * v);
        if fwd.hypot(right) > MOVING_MPS {
            clear.min(self.clearance(obs, (-right).atan2(fwd)))
        } else {
            clear
        }
    }

    fn step_mps(&self) -> f32 {
        self.vehicle.max_accel_mps2 * self.dt_s
    }

    /// The speed commanded by `throttle` from the speed before this step.
    fn commanded_after(&self, throttle: f32) -> f32 {
        (self.before_mps + throttle.clamp(-1.0, 1.0) * self.step_mps())
            .clamp(0.0, self.vehicle.max_speed_mps)
    }
}

impl Controller for Governed {
    fn reset(&mut self) {
        self.inner.reset();
        self.commanded_mps = 0.0;
        self.before_mps = 0.0;
    }
    fn seed_episode(&mut self, seed: u64) {
        self.inner.seed_episode(seed);
    }
    fn plan_episode(&mut self, world: &Arc<World>, spec: &EpisodeSpec, band: Band) {
        self.inner.plan_episode(world, spec, band);
    }
    fn see_state(&mut self, state: &VehicleState) {
        self.inner.see_state(state);
    }
    fn flies_on_true_pose(&self) -> bool {
        self.inner.flies_on_true_pose()
    }
    fn act(&mut self, obs: &Observation) -> Action {
        let mut a = self.inner.act(obs);
        self.before_mps = self.commanded_mps;
        let room = (self.path_clearance(obs, a[0]) - self.stops.margin_m).max(0.0);
        let cap = self.stops.stopping_speed(room);
        if self.commanded_after(a[1]) > cap {
            a[1] = ((cap - self.before_mps) / self.step_mps()).clamp(-1.0, 1.0);
        }
        self.commanded_mps = self.commanded_after(a[1]);
        a
    }
    fn flown(&mut self, action: &Action) {
        self.inner.flown(action);
        self.commanded_mps = self.commanded_after(action[1]);
    }
    fn name(&self) -> String {
        format!("{}+governor", self.inner.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, Outcome};
    use crate::oracle::follow::tests::{fly, u_trap};
    use crate::sensing::{beam_index, FORWARD_BEAM};
    use crate::world::generate::Knobs;
    use crate::world::EnvKind;

    /// Full throttle at the goal's bearing, whatever is in the way.
    struct Dash;

    impl Controller for Dash {
        fn reset(&mut self) {}
        fn act(&mut self, obs: &Observation) -> Action {
            let bearing = obs.0[NUM_BEAMS + 2] * std::f32::consts::PI;
            [(bearing / 0.5).clamp(-1.0, 1.0), 1.0, 0.0]
        }
        fn name(&self) -> String {
            "dash".into()
        }
    }

    fn open_obs() -> Observation {
        let mut o = Observation([0.0; crate::observation::OBS_DIM]);
        o.0[..NUM_BEAMS].fill(1.0);
        o.0[NUM_BEAMS] = 0.9;
        o
    }

    fn governed(env: &EnvConfig) -> Governed {
        Governed::new(Box::new(Dash), env)
    }

    /// A hit straight ahead is in the path at its range; one 60 degrees
    /// off at 8 m is 6.9 m to the side, outside it; a near one at 30
    /// degrees (1 m away, 0.5 m to the side) is inside.
    #[test]
    fn the_corridor_holds_what_is_in_the_path_and_nothing_beside_it() {
        let env = EnvConfig::default();
        let g = governed(&env);
        let range = env.normalisation.range_max_m;
        let mut o = open_obs();
        assert_eq!(g.clearance(&o, 0.0), range);
        o.0[FORWARD_BEAM] = 4.0 / range;
        assert!((g.clearance(&o, 0.0) - 4.0).abs() < 1e-4);
        let mut o = open_obs();
        o.0[beam_index(5, 2)] = 8.0 / range;
        assert_eq!(g.clearance(&o, 0.0), range, "60 degrees left, 8 m");
        assert!(g.clearance(&o, 1.0) < 8.0, "but ahead when turning left");
        let mut o = open_obs();
        o.0[beam_index(4, 2)] = 1.0 / range;
        assert!((g.clearance(&o, 0.0) - 30f32.to_radians().cos()).abs() < 1e-4);
    }

    /// In the open the inner controller's throttle passes untouched up to
    /// the speed that stops inside the sensor's range; with
    /// a wall 3 m ahead the command falls towards what stops short of it.
    #[test]
    fn full_throttle_passes_in_the_open_and_is_cut_near_a_wall() {
        let env = EnvConfig::default();
        let mut g = governed(&env);
        let o = open_obs();
        // The open is the sensor's range: the cap is what stops inside it.
        let open_cap = g
            .stops
            .stopping_speed(env.normalisation.range_max_m - GOVERNOR_STOP_MARGIN_M);
        assert!(open_cap > 2.5, "{open_cap}");
        for _ in 0..2 {
            assert_eq!(g.act(&o)[1], 1.0);
        }
        for _ in 0..3 {
            g.act(&o);
        }
        assert!(
            (g.commanded_mps - open_cap).abs() < 1e-4,
            "{}",
            g.commanded_mps
        );
        let mut near = open_obs();
        near.0[FORWARD_BEAM] = 3.0 / env.normalisation.range_max_m;
        let a = g.act(&near);
        assert!(a[1] < 0.0, "brakes: {a:?}");
        // Down towards the cap, as fast as eq. 7 lets the command fall.
        let cap = g.stops.stopping_speed(3.0 - GOVERNOR_STOP_MARGIN_M);
        let floor = (open_cap - g.step_mps()).max(cap);
        assert!(
            (g.commanded_mps - floor).abs() < 1e-4,
            "{} against {floor}",
            g.commanded_mps
        );
        assert_eq!(g.name(), "dash+governor");
    }

    /// Flown at the U's bottom wall under px4-like's loop, latency,
    /// noise and wind, the dash crashes on every seed; governed, it stops
    /// short of the wall on every one. (With the forward beam dead, as
    /// px4-like's dropouts make it now and then, the wall's middle is
    /// unseen, and the governor, which reads only this step's beams, lets
    /// the dash into it: the beams beside it hit the wall outside the
    /// path. Hence no dropouts here.)
    #[test]
    fn the_governor_stops_a_dash_short_of_a_wall_under_px4_like() {
        let (world, spec) = u_trap();
        let mut px4 = Realism::preset(Preset::Px4Like);
        px4.beam_dropout = 0.0;
        px4.range_dropout_fraction = 0.0;
        // 25 s: the dash reaches the wall in about 15; stopped, the
        // steady wind's residual (0.1 m/s) takes a stopped vehicle into
        // it after some 20 s more, and eq. 7 has no reverse to back off.
        let cfg = EnvConfig {
            realism: crate::realism::RealismSpec::pinned(&px4),
            max_time_s: 25.0,
            ..EnvConfig::default()
        };
        let mut env = Env::paper(cfg.clone(), &[EnvKind::I], Knobs::default()).unwrap();
        for seed in [1, 3, 5] {
            let spec = EpisodeSpec {
                seed,
                ..spec.clone()
            };
            let (o, _) = fly(&mut env, &mut Dash, &world, &spec);
            assert_eq!(o, Outcome::Collision, "ungoverned, seed {seed}");
            let mut g = Governed::wrap(Box::new(Dash), &cfg);
            let (o, _) = fly(&mut env, g.as_mut(), &world, &spec);
            assert_eq!(o, Outcome::Trapped, "governed, seed {seed}");
        }
    }
}
