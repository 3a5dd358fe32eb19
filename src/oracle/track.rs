//! The oracle's closed-loop tracker, for a vehicle that does not do
//! exactly what eq. 7 says (realism: the velocity loop's lag, latency,
//! wind; docs/oracle.md). Each step, from the true state:
//!
//! 1. **Where it is on the path**: the arc length of its projection on
//!    the path (never backwards), and how far off the path it is.
//! 2. **Carrot**: a point a speed-dependent lookahead ahead on the path,
//!    held on a sharp vertex until the vehicle is near it (no corner
//!    cutting); a speed that lets it slow down to each sharp vertex's
//!    turning speed in time.
//! 3. **Wind**: the ground velocity it wants minus its estimate of the
//!    wind (the gap between where its model of the vehicle said it would
//!    be and where it is) gives the air velocity to command.
//! 4. **Safety filter**: its model of the vehicle (the env's response
//!    model, latency and sub-step, plus the wind estimate) flies the
//!    action, then full brake until it stops, and the world's swept test
//!    must find it all clear with a buffer; else the nearest action that
//!    is, else the one whose contact comes latest.
//! 5. **Re-planning** from where it is when it strays too far from the
//!    path or stops making progress along it.

use std::sync::Arc;

use nalgebra::{Point3, Vector3};

use super::band::Band;
use super::search::plan_in;
use super::OracleConfig;
use crate::env::EnvConfig;
use crate::realism::flight::ENV_SUBSTEP_S;
use crate::vehicle::{wrap_angle, Action, Command, Motion, Response, VehicleConfig, VehicleState};
use crate::world::{Scratch, World};

/// Vertices turning more than this (rad) are sharp: the carrot waits on
/// them and the speed comes down to their turning speed.
const SHARP_RAD: f32 = 0.3;
/// The carrot leaves a sharp vertex when the vehicle is this close, m.
const SWITCH_M: f32 = 1.5;
/// Deceleration the speed profile plans with, m/s² (the lag brakes at
/// about 0.86 m/s per step on full throttle down).
const BRAKE_MPS2: f32 = 0.45;
/// Extra clearance the safety filter asks of the predicted flight, m:
/// room for px4-like's gusts (0.3 m/s over a 1 s step), which its model
/// cannot predict. (Sized from each realism's gusts instead, 1.05 m on
/// harsh, it changed nothing there: docs/oracle.md.)
const BUFFER_M: f32 = 0.35;
/// The safety filter brakes its prediction for at most this many steps
/// after the action (from full speed the lag needs about four to stop).
const MAX_BRAKE_STEPS: usize = 6;
/// Below this speed (m/s) the brake is done.
const STOPPED_MPS: f32 = 0.05;
/// Re-plan when farther than this from the path, m.
const STRAY_M: f32 = 2.5;
/// Re-plan after this many steps without 0.5 m of progress.
const STALL_STEPS: usize = 15;
/// At most this many re-plans per episode.
const MAX_REPLANS: usize = 20;
/// The follower's own plans keep these margins (m), the first that
/// solves: room for tracking errors where the streets allow it. First
/// each of `TRACK_MARGINS_M` once on the coarse grid over the first
/// region, then each of `FINE_MARGINS_M` with the planner's full search.
pub(super) const TRACK_MARGINS_M: [f32; 2] = [1.2, 0.6];
/// The fine searches, the last one the planner's own margin.
pub(super) const FINE_MARGINS_M: [f32; 2] = [0.5, 0.3];

/// The env's vehicle response, as the env flies it (`Realistic::fly`).
#[derive(Debug, Clone)]
struct Model {
    response: Response,
    latency_s: f32,
    substeps: usize,
    dt: f32,
}

impl Model {
    fn of(env: &EnvConfig) -> Model {
        let r = env.realism();
        let latency_s = r.latency_ms / 1000.0;
        let response = r.response();
        let calm = r.wind_mps == 0.0 && r.gust_mps == 0.0;
        let substeps = if response.is_ideal() && latency_s == 0.0 && calm {
            1
        } else {
            (env.dt_s / ENV_SUBSTEP_S).round().max(1.0) as usize
        };
        Model {
            response,
            latency_s,
            substeps,
            dt: env.dt_s,
        }
    }

    /// Flies `action` for one step from `state` (loop `motion`, previous
    /// setpoint `old`) in a steady `wind`; pushes each sub-step's position
    /// onto `out` and returns the new state, motion and setpoint.
    #[allow(clippy::too_many_arguments)]
    fn fly(
        &self,
        vehicle: &VehicleConfig,
        state: &VehicleState,
        motion: &Motion,
        old: &Command,
        action: Action,
        wind: &Vector3<f32>,
        out: &mut Vec<Point3<f32>>,
    ) -> (VehicleState, Motion, Command) {
        let (velocity, yaw) = vehicle.setpoint(state, action, self.dt);
        let new = Command {
            velocity,
            yaw: Some(yaw),
            yaw_rate: 0.0,
        };
        let h = self.dt / self.substeps as f32;
        let mut m = *motion;
        let mut p = state.position;
        for k in 0..self.substeps {
            let cmd = if (k as f32 + 0.5) * h < self.latency_s {
                old
            } else {
                &new
            };
            m = self.response.track(&m, cmd, h);
            p += (m.velocity + *wind) * h;
            out.push(p);
        }
        let v = m.velocity;
        let next = VehicleState {
            position: p,
            heading: m.heading,
            speed: v.x.hypot(v.y),
            climb: v.z,
        };
        (next, m, new)
    }
}

/// The closed-loop tracker of one episode.
#[derive(Debug, Clone)]
pub(super) struct Tracker {
    model: Model,
    vehicle: VehicleConfig,
    config: OracleConfig,
    world: Option<Arc<World>>,
    goal: Point3<f32>,
    band: Band,
    path: Vec<Point3<f32>>,
    /// Arc length at each vertex.
    cum: Vec<f32>,
    /// Per vertex: its horizontal turn, rad (0 at the ends).
    turn: Vec<f32>,
    /// Progress: arc length of the projection, and its segment.
    sigma: f32,
    seg: usize,
    motion: Option<Motion>,
    command: Option<Command>,
    wind: Vector3<f32>,
    predicted: Option<Point3<f32>>,
    best_sigma: f32,
    stall: usize,
    replans: usize,
    scratch: Scratch,
    buf: Vec<Point3<f32>>,
    /// This step's clearance asked of the safety filter's prediction, m.
    buffer: f32,
}

impl Tracker {
    pub(super) fn for_env(env: &EnvConfig, config: OracleConfig) -> Self {
        Tracker {
            model: Model::of(env),
            vehicle: env.vehicle.clone(),
            config,
            world: None,
            goal: Point3::origin(),
            band: Band { lo: 0.0, hi: 0.0 },
            path: Vec::new(),
            cum: Vec::new(),
            turn: Vec::new(),
            sigma: 0.0,
            seg: 0,
            motion: None,
            command: None,
            wind: Vector3::zeros(),
            predicted: None,
            best_sigma: 0.0,
            stall: 0,
            replans: 0,
            scratch: Scratch::default(),
            buf: Vec::new(),
            buffer: BUFFER_M,
        }
    }

    /// Forgets the episode (its world included).
    pub(super) fn reset(&mut self) {
        self.world = None;
        self.path.clear();
    }

    /// The path flown (the latest plan).
    pub(super) fn path(&self) -> &[Point3<f32>] {
        &self.path
    }

    /// Plans from `start` with the widest margin that solves; `None` when
    /// none does. The wider margins get one cheap try (the coarse grid
    /// over the first region only); the narrower ones the planner's full
    /// search.
    fn plan_from(&self, world: &World, start: &Point3<f32>) -> Option<Vec<Point3<f32>>> {
        let r = self.vehicle.radius_m;
        let coarse = TRACK_MARGINS_M.iter().map(|&m| {
            let cell = self.config.coarse_cell_m.max(self.config.cell_m);
            let cfg = OracleConfig {
                margin_m: m,
                cell_m: cell,
                coarse_cell_m: cell,
                ..self.config.clone()
            };
            (cfg, 1)
        });
        let fine = FINE_MARGINS_M.iter().map(|&m| {
            let cfg = OracleConfig {
                margin_m: m,
                ..self.config.clone()
            };
            (cfg, self.config.regions)
        });
        coarse
            .chain(fine)
            .find_map(|(cfg, tries)| plan_in(world, start, &self.goal, self.band, r, &cfg, tries))
            .map(|p| p.points)
    }

    /// A new episode: plans from its start.
    pub(super) fn start(
        &mut self,
        world: Arc<World>,
        start: Point3<f32>,
        goal: Point3<f32>,
        band: Band,
    ) {
        self.goal = goal;
        self.band = band;
        let path = self
            .plan_from(&world, &start)
            .unwrap_or_else(|| vec![start, goal]);
        self.world = Some(world);
        self.set_path(path);
        self.motion = None;
        self.command = None;
        self.wind = Vector3::zeros();
        self.predicted = None;
        self.replans = 0;
    }

    fn set_path(&mut self, path: Vec<Point3<f32>>) {
        let n = path.len();
        self.cum = vec![0.0; n];
        self.turn = vec![0.0; n];
        for k in 1..n {
            self.cum[k] = self.cum[k - 1] + (path[k] - path[k - 1]).norm();
        }
        for k in 1..n.saturating_sub(1) {
            let (a, b, c) = (path[k - 1], path[k], path[k + 1]);
            let bearing = |p: &Point3<f32>, q: &Point3<f32>| (q.y - p.y).atan2(q.x - p.x);
            let short = |p: &Point3<f32>, q: &Point3<f32>| (q.x - p.x).hypot(q.y - p.y) < 1e-3;
            self.turn[k] = if short(&a, &b) || short(&b, &c) {
                std::f32::consts::PI
            } else {
                wrap_angle(bearing(&b, &c) - bearing(&a, &b)).abs()
            };
        }
        self.path = path;
        self.sigma = 0.0;
        self.seg = 0;
        self.best_sigma = 0.0;
        self.stall = 0;
    }

    /// The point at arc length `s` (clamped to the path).
    fn at(&self, s: f32) -> Point3<f32> {
        let n = self.path.len();
        let s = s.clamp(0.0, self.cum[n - 1]);
        let mut k = self.seg.min(n - 2);
        while k + 2 < n && self.cum[k + 1] < s {
            k += 1;
        }
        while k > 0 && self.cum[k] > s {
            k -= 1;
        }
        let len = self.cum[k + 1] - self.cum[k];
        let t = if len > 1e-6 {
            (s - self.cum[k]) / len
        } else {
            1.0
        };
        self.path[k] + (self.path[k + 1] - self.path[k]) * t.clamp(0.0, 1.0)
    }

    /// Projection of `p` on the segments from the current one on: its arc
    /// length, segment and distance (the nearest over a few segments).
    fn project(&self, p: &Point3<f32>) -> (f32, usize, f32) {
        let n = self.path.len();
        let mut best = (self.sigma, self.seg, f32::INFINITY);
        for k in self.seg..(self.seg + 4).min(n - 1) {
            let (a, b) = (self.path[k], self.path[k + 1]);
            let ab = b - a;
            let len2 = ab.norm_squared();
            let t = if len2 > 1e-9 {
                ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = (a + ab * t - p).norm();
            if d < best.2 {
                best = (self.cum[k] + t * len2.sqrt(), k, d);
            }
        }
        best
    }

    /// The speed the path allows at arc length `s` for a vehicle now at
    /// `speed`: low enough to come down to each sharp vertex's turning
    /// speed in time. The speed commanded now takes effect only over the
    /// coming step, during which the vehicle goes on at about `speed`, so
    /// the braking distance left is what remains after that step.
    fn speed_limit(&self, s: f32, speed: f32) -> f32 {
        let vmax = self.vehicle.max_speed_mps;
        let ahead = speed * self.model.dt;
        let mut v = vmax;
        for k in (self.seg + 1)..self.path.len() - 1 {
            let d = self.cum[k] - s;
            if d > 20.0 {
                break;
            }
            let th = self.turn[k];
            if th <= SHARP_RAD {
                continue;
            }
            let turning = (vmax * (1.0 - th / std::f32::consts::FRAC_PI_2)).max(0.9);
            v = v.min(turning + (2.0 * BRAKE_MPS2 * (d - ahead).max(0.0)).sqrt());
        }
        v
    }

    /// The action for this step from the true state `s`.
    pub(super) fn act(&mut self, s: &VehicleState) -> Action {
        let Some(world) = self.world.clone() else {
            return [0.0, -1.0, 0.0];
        };
        let p = s.position;
        // The wind: what the model missed last step.
        if let Some(q) = self.predicted {
            let miss = (p - q) / self.model.dt;
            self.wind += Vector3::new(miss.x, miss.y, 0.0) * 0.5;
            let w = self.wind.norm();
            if w > 5.0 {
                self.wind *= 5.0 / w;
            }
        }
        // The model's loop velocity, with the true speed and heading.
        let motion = {
            let dir = match self.motion {
                Some(m) if m.velocity.x.hypot(m.velocity.y) > 1e-3 => {
                    let v = m.velocity;
                    (v.x, v.y)
                }
                _ => (s.heading.cos(), s.heading.sin()),
            };
            let norm = dir.0.hypot(dir.1).max(1e-6);
            Motion {
                velocity: Vector3::new(dir.0 / norm * s.speed, dir.1 / norm * s.speed, s.climb),
                heading: s.heading,
                yaw_rate: self.motion.map_or(0.0, |m| m.yaw_rate),
            }
        };
        let command = self.command.unwrap_or(Command {
            velocity: motion.velocity,
            yaw: Some(s.heading),
            yaw_rate: 0.0,
        });
        // Progress along the path; re-plan when lost.
        let (sigma, seg, off) = self.project(&p);
        if sigma > self.sigma {
            self.sigma = sigma;
            self.seg = seg;
        }
        if self.sigma > self.best_sigma + 0.5 {
            self.best_sigma = self.sigma;
            self.stall = 0;
        } else {
            self.stall += 1;
        }
        if (off > STRAY_M || self.stall > STALL_STEPS) && self.replans < MAX_REPLANS {
            self.replans += 1;
            if let Some(path) = self.plan_from(&world, &p) {
                self.set_path(path);
            } else {
                self.stall = 0;
            }
        }
        // The filter's clearance: the buffer, or, where the vehicle is
        // already closer than that to something, no closer than it is
        // (less 2 cm), so that a tight street still has actions it accepts.
        self.buffer = (self.clearance(&world, &p, BUFFER_M) - 0.02).clamp(0.0, BUFFER_M);
        let nominal = self.nominal(s);
        let (action, verdict) = self.safe(&world, s, &motion, &command, nominal);
        tracing::trace!(
            buffer = self.buffer, ?verdict,
            x = p.x, y = p.y, z = p.z, speed = s.speed, heading = s.heading,
            sigma = self.sigma, seg = self.seg, segs = self.path.len() - 1, off,
            limit = self.speed_limit(self.sigma, s.speed), ?nominal, ?action,
            wind = ?(self.wind.x, self.wind.y), miss = ?self.predicted.map(|q| (p - q).norm()),
            "oracle tracker step"
        );
        self.buf.clear();
        let (next, m, c) = self.model.fly(
            &self.vehicle,
            s,
            &motion,
            &command,
            action,
            &self.wind,
            &mut self.buf,
        );
        self.predicted = Some(next.position);
        self.motion = Some(m);
        self.command = Some(c);
        action
    }

    /// The pursuit action: towards the carrot at the path's speed, the
    /// wind taken out.
    fn nominal(&self, s: &VehicleState) -> Action {
        let (v, dt) = (&self.vehicle, self.model.dt);
        let p = s.position;
        let last = self.path.len() - 1;
        let lookahead = (1.0 + s.speed).clamp(SWITCH_M, 4.0);
        let mut target = self.sigma + lookahead;
        for k in (self.seg + 1)..last {
            if self.cum[k] >= target {
                break;
            }
            if self.turn[k] > SHARP_RAD && (self.path[k] - p).norm() > SWITCH_M {
                target = self.cum[k];
                break;
            }
        }
        let carrot = self.at(target);
        let to = Vector3::new(carrot.x - p.x, carrot.y - p.y, 0.0);
        let dist = to.norm();
        let mut speed = self.speed_limit(self.sigma, s.speed);
        if self.seg + 1 >= last {
            speed = v.max_speed_mps;
        }
        // Off the path: slower, to get back on it first.
        let (_, _, off) = self.project(&p);
        speed /= 1.0 + off;
        let dir = if dist > 1e-3 {
            to / dist
        } else {
            Vector3::new(s.heading.cos(), s.heading.sin(), 0.0)
        };
        let air = dir * speed - self.wind;
        let want_heading = air.y.atan2(air.x);
        let err = wrap_angle(want_heading - s.heading);
        let turn = v.max_turn_rate_rps * dt;
        let want_speed = air.norm() * err.cos().max(0.0);
        let z_ref = self.at(self.sigma + s.speed.max(1.0) * dt).z;
        let climb = ((z_ref - p.z) / dt / v.max_climb_mps).clamp(-1.0, 1.0);
        [
            (err / turn).clamp(-1.0, 1.0),
            ((want_speed - s.speed) / (v.max_accel_mps2 * dt)).clamp(-1.0, 1.0),
            climb,
        ]
    }

    /// `nominal` if the model flies it and then brakes to a stop clear of
    /// the world (with a buffer), else the nearest action that does, else
    /// the one whose predicted contact comes latest (a collision put off
    /// is one the next steps may still avoid). With it, the filter's
    /// verdict on it ([`Tracker::clear_steps`]).
    fn safe(
        &mut self,
        world: &World,
        s: &VehicleState,
        motion: &Motion,
        command: &Command,
        nominal: Action,
    ) -> (Action, Option<usize>) {
        let mut candidates = vec![nominal];
        for st in [-1.0f32, -0.5, 0.0, 0.5, 1.0] {
            for th in [-1.0f32, -0.5, 0.0, 0.5, 1.0] {
                candidates.push([st, th, nominal[2]]);
            }
        }
        candidates.push([nominal[0], -1.0, 0.0]);
        let cost = |a: &Action| (a[0] - nominal[0]).abs() + (a[1] - nominal[1]).abs();
        candidates[1..].sort_by(|a, b| cost(a).total_cmp(&cost(b)));
        let mut best = ([nominal[0], -1.0, 0.0], 0);
        for a in &candidates {
            match self.clear_steps(world, s, motion, command, *a) {
                None => return (*a, None),
                Some(n) if n > best.1 => best = (*a, n),
                Some(_) => {}
            }
        }
        (best.0, Some(best.1))
    }

    /// How far the vehicle's sphere at `p` is from touching anything, m,
    /// up to `cap` (bisection on the world's sphere test, 2 cm).
    fn clearance(&mut self, world: &World, p: &Point3<f32>, cap: f32) -> f32 {
        let r = self.vehicle.radius_m;
        if world.sphere_is_free(p, r + cap, &mut self.scratch) {
            return cap;
        }
        let (mut lo, mut hi) = (0.0f32, cap);
        while hi - lo > 0.02 {
            let mid = 0.5 * (lo + hi);
            if world.sphere_is_free(p, r + mid, &mut self.scratch) {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// Flies `action` in the model, then full brake until the model has
    /// stopped (at most [`MAX_BRAKE_STEPS`]), each step swept through the
    /// world with the radius plus buffer: `None` if all of it is clear (or
    /// it reaches the goal first), else how many steps were clear before
    /// the first contact.
    fn clear_steps(
        &mut self,
        world: &World,
        s: &VehicleState,
        motion: &Motion,
        command: &Command,
        action: Action,
    ) -> Option<usize> {
        let r = self.vehicle.radius_m + self.buffer;
        let (mut st, mut m, mut c) = (*s, *motion, *command);
        let goal_r = 2.0;
        for step in 0..=MAX_BRAKE_STEPS {
            let a = if step == 0 { action } else { [0.0, -1.0, 0.0] };
            let from = st.position;
            self.buf.clear();
            let (ns, nm, nc) =
                self.model
                    .fly(&self.vehicle, &st, &m, &c, a, &self.wind, &mut self.buf);
            // The chord, its radius grown by how far the sub-steps bow off it.
            let to = ns.position;
            let ab = to - from;
            let len2 = ab.norm_squared();
            let bow = self
                .buf
                .iter()
                .map(|q| {
                    let t = if len2 > 1e-9 {
                        ((q - from).dot(&ab) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    (from + ab * t - q).norm()
                })
                .fold(0.0f32, f32::max);
            if world
                .sweep_sphere(&from, &to, r + bow, &mut self.scratch)
                .is_some()
            {
                return Some(step);
            }
            if (to - self.goal).norm() < goal_r {
                return None;
            }
            let v = nm.velocity;
            if step > 0
                && v.norm() < STOPPED_MPS
                && (ns.position - from).norm() < STOPPED_MPS * self.model.dt
            {
                return None;
            }
            (st, m, c) = (ns, nm, nc);
        }
        None
    }
}
