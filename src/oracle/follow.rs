//! The oracle's path follower: turns the planned path into eq. 7 actions
//! `[steer, throttle, climb]` for the same vehicle every controller flies.
//!
//! Eq. 7 turns first and then moves along the new heading, so a step whose
//! heading change fits one step's turn moves exactly along the line to the
//! vertex aimed at: the follower flies the path's segments exactly, and
//! chooses only its speeds. It turns on the spot (speed 0) where a vertex
//! turns more than one step can, and plans its speeds so that it lands on
//! every vertex: on a sharp vertex slowly enough to stop there, on a gentle
//! one (a turn within one step's, a long next segment) at any speed. Climb
//! follows the segment's slope, which caps the speed on steep segments.
//! It reads the vehicle's true state through
//! [`Controller::see_state`](crate::controller::Controller::see_state).

use std::sync::Arc;

use nalgebra::Point3;

use super::band::Band;
use super::search::plan;
use super::track::Tracker;
use super::OracleConfig;
use crate::controller::Controller;
use crate::env::{EnvConfig, EpisodeSpec};
use crate::observation::Observation;
use crate::vehicle::{wrap_angle, Action, VehicleConfig, VehicleState};
use crate::world::World;

/// Closer than this (m) counts as standing on a vertex.
const ON_VERTEX_M: f32 = 0.01;

/// The oracle as a controller: plans at the start of each episode, then
/// follows the plan.
#[derive(Debug, Clone)]
pub struct Follower {
    vehicle: VehicleConfig,
    dt_s: f32,
    config: OracleConfig,
    path: Vec<Point3<f32>>,
    /// Per vertex: whether it may be passed at speed (else stop there).
    gentle: Vec<bool>,
    next: usize,
    state: Option<VehicleState>,
    /// Under realism (anything but the ideal vehicle): the closed-loop
    /// tracker flies instead (`track.rs`).
    tracker: Option<Tracker>,
}

impl Follower {
    /// A follower for the vehicle and time step of `env`.
    pub fn for_env(env: &EnvConfig, config: OracleConfig) -> Self {
        Follower {
            vehicle: env.vehicle.clone(),
            dt_s: env.dt_s,
            path: Vec::new(),
            gentle: Vec::new(),
            next: 1,
            state: None,
            tracker: (!env.realism().is_ideal()).then(|| Tracker::for_env(env, config.clone())),
            config,
        }
    }

    /// The path of the current episode (empty before the first plan).
    pub fn path(&self) -> &[Point3<f32>] {
        match &self.tracker {
            Some(t) => t.path(),
            None => &self.path,
        }
    }

    /// Marks each vertex gentle or sharp.
    fn classify(&mut self) {
        let v = &self.vehicle;
        let n = self.path.len();
        self.gentle = vec![false; n];
        for k in 1..n.saturating_sub(1) {
            let (a, b, c) = (self.path[k - 1], self.path[k], self.path[k + 1]);
            let (h0, h1) = (horizontal(&a, &b), horizontal(&b, &c));
            if h0 < ON_VERTEX_M || h1 < ON_VERTEX_M {
                continue;
            }
            let turn = wrap_angle(bearing(&b, &c) - bearing(&a, &b)).abs();
            let fast = v.max_climb_mps * h1 >= v.max_speed_mps * (c.z - b.z).abs();
            self.gentle[k] = turn <= 0.8 * v.max_turn_rate_rps * self.dt_s
                && fast
                && h1 >= 3.0 * v.max_speed_mps * self.dt_s;
        }
    }

    /// The action that flies the next step of the path from `s`.
    fn action(&mut self, s: &VehicleState) -> Action {
        let p = s.position;
        let last = self.path.len() - 1;
        while self.next < last
            && horizontal(&p, &self.path[self.next]) < ON_VERTEX_M
            && (p.z - self.path[self.next].z).abs() < ON_VERTEX_M
        {
            self.next += 1;
        }
        let target = self.path[self.next];
        let (v, dt) = (&self.vehicle, self.dt_s);
        let d = horizontal(&p, &target);
        let dz = target.z - p.z;
        let aim = if d >= ON_VERTEX_M {
            bearing(&p, &target)
        } else if self.next < last {
            bearing(&target, &self.path[self.next + 1])
        } else {
            s.heading
        };
        let err = wrap_angle(aim - s.heading);
        let turn = v.max_turn_rate_rps * dt;
        let climb = |frac: f32| (dz * frac / (v.max_climb_mps * dt)).clamp(-1.0, 1.0);
        if err.abs() > turn * (1.0 + 1e-4) {
            let along = if d < ON_VERTEX_M { 1.0 } else { 0.0 };
            return [err.signum(), -1.0, climb(along)];
        }
        let speed = self.speed(s.speed, d, dz);
        let frac = if d < ON_VERTEX_M {
            1.0
        } else {
            (speed * dt / d).min(1.0)
        };
        [
            err / turn,
            (speed - s.speed) / (v.max_accel_mps2 * dt),
            climb(frac),
        ]
    }

    /// The speed of the next step: as fast as limits allow while still
    /// landing on the vertex ahead (`d` m away horizontally, `dz` above).
    fn speed(&self, u: f32, d: f32, dz: f32) -> f32 {
        let (v, dt) = (&self.vehicle, self.dt_s);
        let dv = v.max_accel_mps2 * dt;
        let cap = if dz.abs() > 1e-6 {
            v.max_climb_mps * d / dz.abs()
        } else {
            f32::INFINITY
        };
        let lo = (u - dv).max(0.0);
        let hi = (u + dv).min(v.max_speed_mps).min(cap).max(lo);
        if self.next == self.path.len() - 1 {
            return hi;
        }
        let gentle = self.gentle[self.next];
        let arrive = if gentle { v.max_speed_mps } else { dv };
        if d >= lo * dt && d <= hi.min(arrive) * dt {
            return d / dt;
        }
        // The distance a step at speed `w` and the braking after it cover
        // at least, landing on the vertex at a speed it allows.
        let reach = |w: f32| {
            if gentle {
                return (w + (w - dv).max(0.0)) * dt;
            }
            let (mut total, mut s) = (w * dt, w);
            while s > arrive + 1e-6 {
                s = (s - dv).max(0.0);
                total += s * dt;
            }
            total
        };
        if reach(hi) <= d {
            return hi;
        }
        let (mut a, mut b) = (lo, hi);
        for _ in 0..40 {
            let m = 0.5 * (a + b);
            if reach(m) <= d {
                a = m;
            } else {
                b = m;
            }
        }
        a
    }
}

/// Horizontal distance from `a` to `b`, m.
fn horizontal(a: &Point3<f32>, b: &Point3<f32>) -> f32 {
    (b.x - a.x).hypot(b.y - a.y)
}

/// Heading from `a` to `b` (clockwise from north, as the vehicle's).
fn bearing(a: &Point3<f32>, b: &Point3<f32>) -> f32 {
    (b.y - a.y).atan2(b.x - a.x)
}

impl Controller for Follower {
    fn reset(&mut self) {
        self.path.clear();
        self.gentle.clear();
        self.next = 1;
        self.state = None;
        if let Some(t) = self.tracker.as_mut() {
            t.reset();
        }
    }

    fn plan_episode(&mut self, world: &Arc<World>, spec: &EpisodeSpec, band: Band) {
        if let Some(t) = self.tracker.as_mut() {
            t.start(Arc::clone(world), spec.start, spec.goal, band);
            return;
        }
        let radius = self.vehicle.radius_m;
        self.path = match plan(world, &spec.start, &spec.goal, band, radius, &self.config) {
            Some(p) => p.points,
            None => {
                tracing::debug!(seed = spec.seed, "oracle: no path; flying straight");
                vec![spec.start, spec.goal]
            }
        };
        self.next = 1;
        self.classify();
    }

    fn see_state(&mut self, state: &VehicleState) {
        self.state = Some(*state);
    }

    fn flies_on_true_pose(&self) -> bool {
        true
    }

    fn act(&mut self, _observation: &Observation) -> Action {
        let Some(s) = self.state else {
            return [0.0, -1.0, 0.0];
        };
        if let Some(t) = self.tracker.as_mut() {
            return t.act(&s);
        }
        if self.path.len() >= 2 {
            self.action(&s)
        } else {
            [0.0, -1.0, 0.0]
        }
    }

    fn name(&self) -> String {
        "oracle".to_string()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::env::{Env, Outcome};
    use crate::reactive::Reactive;
    use crate::world::generate::Knobs;
    use crate::world::{EnvKind, FamilyKind, Obstacle};

    /// A U of 40 m tall walls, open towards the start, the goal behind its
    /// bottom: a dead end 40 m wide and 30 m deep, taller than the band.
    pub(crate) fn u_trap() -> (Arc<World>, EpisodeSpec) {
        let wall = |x, y, hx, hy| {
            Obstacle::cuboid_on_ground(x, y, 0.0, [hx, hy, 20.0], FamilyKind::Wall, 0)
        };
        let walls = vec![
            wall(30.0, 0.0, 0.5, 20.5),
            wall(15.0, 20.0, 15.0, 0.5),
            wall(15.0, -20.0, 15.0, 0.5),
        ];
        let world = World::new("u-trap", [100.0, 100.0], 60.0, walls);
        let spec = EpisodeSpec {
            start: Point3::new(-10.0, 0.0, 5.0),
            goal: Point3::new(55.0, 0.0, 8.0),
            ..EpisodeSpec::default()
        };
        (Arc::new(world), spec)
    }

    /// Flies `c` through `spec` in `world` (run_episode would reload the
    /// spec's world): the outcome and the distance flown.
    pub(crate) fn fly(
        env: &mut Env,
        c: &mut dyn Controller,
        world: &Arc<World>,
        spec: &EpisodeSpec,
    ) -> (Outcome, f32) {
        c.reset();
        c.seed_episode(spec.seed);
        c.plan_episode(world, spec, Band { lo: 3.0, hi: 20.0 });
        env.judge_arrival_on_truth(c.flies_on_true_pose());
        let mut obs = env.reset_in(Arc::clone(world), spec.clone());
        loop {
            crate::controller::show_step(c, env);
            let step = env.step(c.act(&obs)).unwrap();
            obs = step.observation;
            if step.outcome.is_done() {
                return (step.outcome, env.path_length_m());
            }
        }
    }

    /// Asserts that the controller `make` builds for an env goes round
    /// the U to the goal under px4-like (lag, latency, noise, wind), on
    /// several episode seeds.
    pub(crate) fn escapes_the_u_trap_under_px4_like(
        make: impl Fn(&EnvConfig) -> Box<dyn Controller>,
    ) {
        let (world, spec) = u_trap();
        let cfg = EnvConfig::default()
            .with_realism_preset(Some(crate::realism::Preset::Px4Like))
            .unwrap();
        let mut env = Env::paper(cfg.clone(), &[EnvKind::I], Knobs::default()).unwrap();
        for seed in [1, 3, 5] {
            let spec = EpisodeSpec {
                seed,
                ..spec.clone()
            };
            let (o, _) = fly(&mut env, make(&cfg).as_mut(), &world, &spec);
            assert_eq!(o, Outcome::Success, "episode seed {seed}");
        }
    }

    #[test]
    fn the_tracker_escapes_the_u_trap_under_px4_like() {
        escapes_the_u_trap_under_px4_like(|cfg| {
            Box::new(Follower::for_env(cfg, OracleConfig::default()))
        });
    }

    #[test]
    fn oracle_escapes_the_u_trap_the_reactive_controller_cannot() {
        let (world, spec) = u_trap();
        let cfg = EnvConfig::default();
        let mut env = Env::paper(cfg.clone(), &[EnvKind::I], Knobs::default()).unwrap();
        let fly = |env: &mut Env, c: &mut dyn Controller| fly(env, c, &world, &spec);
        let mut reactive = Reactive::for_env(&cfg);
        let (r, _) = fly(&mut env, &mut reactive);
        assert_ne!(
            r,
            Outcome::Success,
            "the trap should hold the reactive controller"
        );
        let mut oracle = Follower::for_env(&cfg, OracleConfig::default());
        let (o, flown) = fly(&mut env, &mut oracle);
        assert_eq!(o, Outcome::Success);
        let planned: f32 = oracle.path().windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        assert!(
            planned > 65.0 + 10.0,
            "the path goes round the U: {planned} m"
        );
        assert!(
            (flown - planned).abs() < 2.5,
            "flown {flown} m, planned {planned} m"
        );
    }
}
