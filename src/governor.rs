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
use crate::prior::PriorMap;
use crate::sensing::beam_angles;
use crate::vehicle::{Action, VehicleState};
use crate::world::World;

/// Travel at the current speed added to each stopping distance, s: an
/// allowance for stems seen late between the beams (30 degrees apart).
/// Tuned with the two below on the tuning seeds (docs/results.md, "The
/// speed governor").
pub const GOVERNOR_REACTION_S: f32 = 1.0;
/// Range the governor keeps when stopped, m.
pub const GOVERNOR_STOP_MARGIN_M: f32 = 2.0;
/// Clearance beside the vehicle's radius that counts as in its path, m.
pub const GOVERNOR_CORRIDOR_MARGIN_M: f32 = 0.5;

/// Below this measured speed, m/s, the direction of travel is the
/// commanded heading alone (the velocity's direction is noise).
const MOVING_MPS: f32 = 0.5;
/// A turn of more than this, rad, looks somewhere new: the last step's
/// clearance says nothing of it. Below it, the clearance is the smaller
/// of this step's and the last one's, so that a return that reads far
/// where the last step saw something near (an outlier: multipath, a
/// glancing surface) is not believed until the next step says so too.
const SAME_HEADING_RAD: f32 = 0.26;

/// The rule: one episode's governor, for a vehicle, sensor and time step.
#[derive(Debug, Clone)]
pub struct Governor {
    stops: Stops,
    normalisation: Normalisation,
    /// The vehicle's turn rate at full steer, rad/s.
    max_turn_rate_rps: f32,
    dt_s: f32,
    /// Half the width of the path that counts, m.
    corridor_m: f32,
    /// The last step's clearance as seen, m (`None` at the start of an
    /// episode).
    last_clear: Option<f32>,
}

/// A controller whose commanded speed is capped by the beams ahead.
pub struct Governed {
    inner: Box<dyn Controller>,
    governor: Governor,
}

impl Governed {
    /// `inner` under [`Governor::for_env`].
    pub fn wrap(inner: Box<dyn Controller>, env: &EnvConfig) -> Box<dyn Controller> {
        Box::new(Governed {
            inner,
            governor: Governor::for_env(env),
        })
    }
}

impl Governor {
    /// The governor for `env`'s vehicle, sensor and time step, through the
    /// px4-like loop (PX4's defaults: docs/realism.md) whatever the env's
    /// own realism: a vehicle's loop is not known to the bridge, so the
    /// governor assumes the one PX4 ships.
    pub fn for_env(env: &EnvConfig) -> Governor {
        let stops = Stops::px4(env, GOVERNOR_STOP_MARGIN_M, GOVERNOR_REACTION_S);
        Governor {
            stops,
            normalisation: env.normalisation.clone(),
            max_turn_rate_rps: env.vehicle.max_turn_rate_rps,
            dt_s: env.dt_s,
            corridor_m: env.vehicle.radius_m + GOVERNOR_CORRIDOR_MARGIN_M,
            last_clear: None,
        }
    }

    /// Forgets the last episode's clearance.
    pub fn reset(&mut self) {
        self.last_clear = None;
    }

    /// `a`, the action for `obs`, with its throttle lowered where needed.
    /// Eq. 7's throttle adds to the measured speed (the env's
    /// `VehicleState::speed` under realism, the bridge's telemetry), so
    /// the cap is taken from the speed the observation reports.
    pub fn limit(&mut self, obs: &Observation, mut a: Action) -> Action {
        // The heading change the steer commands over the step (eq. 7).
        let turn = a[0].clamp(-1.0, 1.0) * self.max_turn_rate_rps * self.dt_s;
        let velocity = self.velocity(obs);
        let seen = self.path_clearance(obs, turn, velocity);
        let clear = match self.last_clear.filter(|_| turn.abs() < SAME_HEADING_RAD) {
            Some(last) => seen.min(last),
            None => seen,
        };
        self.last_clear = Some(seen);
        let room = (clear - self.stops.margin_m).max(0.0);
        let cap = self.stops.stopping_speed(room);
        let speed = velocity.0.hypot(velocity.1);
        if self.stops.commanded(speed, a[1]) > cap {
            a[1] = self.stops.throttle_towards(speed, cap);
        }
        a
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

    /// The measured horizontal velocity in the observation, (forward,
    /// right), m/s.
    fn velocity(&self, obs: &Observation) -> (f32, f32) {
        let v = self.normalisation.velocity(obs);
        (v.forward_mps, v.right_mps)
    }

    /// The tighter clearance of the commanded heading (`turn` rad from
    /// the heading) and of the measured `(forward, right)` velocity's
    /// direction (under the lag they differ).
    fn path_clearance(&self, obs: &Observation, turn: f32, (fwd, right): (f32, f32)) -> f32 {
        let clear = self.clearance(obs, turn);
        if fwd.hypot(right) > MOVING_MPS {
            clear.min(self.clearance(obs, (-right).atan2(fwd)))
        } else {
            clear
        }
    }
}

impl Controller for Governed {
    fn reset(&mut self) {
        self.inner.reset();
        self.governor.reset();
    }
    fn resume(&mut self) {
        self.inner.resume();
        self.governor.reset();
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
    fn see_prior(&mut self, prior: &Arc<PriorMap>) {
        self.inner.see_prior(prior);
    }
    fn see_estimate(&mut self, believed: &VehicleState) {
        self.inner.see_estimate(believed);
    }
    fn flies_on_true_pose(&self) -> bool {
        self.inner.flies_on_true_pose()
    }
    fn act(&mut self, obs: &Observation) -> Action {
        let a = self.inner.act(obs);
        self.governor.limit(obs, a)
    }
    fn flown(&mut self, action: &Action) {
        self.inner.flown(action);
    }
    fn name(&self) -> String {
        format!("{}+governor", self.inner.name())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::env::{Env, Outcome};
    use crate::oracle::follow::tests::{fly, u_trap};
    use crate::realism::{Preset, Realism};
    use crate::sensing::{beam_index, FORWARD_BEAM};
    use crate::world::generate::Knobs;
    use crate::world::EnvKind;

    /// Full throttle at the goal's bearing, whatever is in the way.
    pub(crate) struct Dash;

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
        Governed {
            inner: Box::new(Dash),
            governor: Governor::for_env(env),
        }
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
        assert_eq!(g.governor.clearance(&o, 0.0), range);
        o.0[FORWARD_BEAM] = 4.0 / range;
        assert!((g.governor.clearance(&o, 0.0) - 4.0).abs() < 1e-4);
        let mut o = open_obs();
        o.0[beam_index(5, 2)] = 8.0 / range;
        assert_eq!(g.governor.clearance(&o, 0.0), range, "60 degrees left, 8 m");
        assert!(
            g.governor.clearance(&o, 1.0) < 8.0,
            "but ahead when turning left"
        );
        let mut o = open_obs();
        o.0[beam_index(4, 2)] = 1.0 / range;
        assert!((g.governor.clearance(&o, 0.0) - 30f32.to_radians().cos()).abs() < 1e-4);
    }

    /// In the open the inner controller's throttle passes untouched up to
    /// the speed that stops inside the sensor's range; at that speed with
    /// a wall 3 m ahead it brakes as hard as eq. 7 allows, and nearer the
    /// cap the throttle lands the command on it.
    #[test]
    fn full_throttle_passes_in_the_open_and_is_cut_near_a_wall() {
        let env = EnvConfig::default();
        let mut g = governed(&env);
        let range = env.normalisation.range_max_m;
        let open_cap = g
            .governor
            .stops
            .stopping_speed(range - GOVERNOR_STOP_MARGIN_M);
        let top = env.vehicle.max_speed_mps;
        assert!(open_cap > 2.5 && open_cap <= top, "{open_cap}");
        let moving = |v: f32, wall_m: Option<f32>| {
            let mut o = open_obs();
            o.0[NUM_BEAMS + 3] = v / env.normalisation.velocity_scale_mps;
            if let Some(d) = wall_m {
                o.0[FORWARD_BEAM] = d / range;
            }
            o
        };
        assert_eq!(g.act(&moving(0.0, None))[1], 1.0);
        assert_eq!(g.act(&moving(1.5, None))[1], 1.0);
        let a = g.act(&moving(2.5, None))[1];
        let flown = (2.5 + a).min(top);
        assert!(a > 0.0 && flown <= open_cap + 1e-4, "up to the cap: {a}");
        assert_eq!(g.act(&moving(open_cap, Some(3.0)))[1], -1.0);
        g.reset();
        let cap = g
            .governor
            .stops
            .stopping_speed(6.0 - GOVERNOR_STOP_MARGIN_M);
        let a = g.act(&moving(cap + 0.5, Some(6.0)))[1];
        assert!((a + 0.5).abs() < 1e-4, "down to the cap: {a}");
        assert_eq!(g.name(), "dash+governor");
    }

    /// A far return one step after a near one, on the same heading, is
    /// not believed until the next step repeats it; after a turn it is.
    #[test]
    fn one_far_return_does_not_lift_the_cap() {
        let env = EnvConfig::default();
        let mut g = governed(&env);
        let range = env.normalisation.range_max_m;
        let wall = |d: f32| {
            let mut o = open_obs();
            o.0[FORWARD_BEAM] = d / range;
            o
        };
        let near = g.act(&wall(2.5))[1];
        assert!(near < 0.5, "{near}");
        assert_eq!(g.act(&open_obs())[1], near, "the outlier is not believed");
        assert_eq!(g.act(&open_obs())[1], 1.0, "twice is believed");
        let mut turning = Governed::wrap(Box::new(Turn), &env);
        turning.act(&wall(2.5));
        assert_eq!(
            turning.act(&open_obs())[1],
            1.0,
            "a turn looks somewhere new"
        );
    }

    /// Full throttle, turning hard left.
    struct Turn;

    impl Controller for Turn {
        fn reset(&mut self) {}
        fn act(&mut self, _obs: &Observation) -> Action {
            [1.0, 1.0, 0.0]
        }
        fn name(&self) -> String {
            "turn".into()
        }
    }

    /// Flown at the U's bottom wall under px4-like's loop, latency,
    /// noise and wind, the dash crashes on every seed; governed, it stops
    /// short of the wall on every one. (With the forward beam dead, as
    /// px4-like's dropouts make it now and then, the wall's middle is
    /// unseen, and the governor, which reads only the last two steps'
    /// beams, lets the dash into it: the beams beside it hit the wall
    /// outside the path. Hence no dropouts here.)
    #[test]
    fn the_governor_stops_a_dash_short_of_a_wall_under_px4_like() {
        let (world, spec) = u_trap();
        let mut px4 = Realism::preset(Preset::Px4Like);
        px4.beam_dropout = 0.0;
        px4.range_dropout_fraction = 0.0;
        // The whole 300 s: it stops and holds there, gusts and all.
        let cfg = EnvConfig {
            realism: crate::realism::RealismSpec::pinned(&px4),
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
