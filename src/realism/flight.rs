//! One env step under realism: the action's latency and loss, the response
//! model sub-stepped in vehicle time, the wind, and the sensors' and the
//! estimator's errors on what the policy sees. The env calls this only when
//! a knob is on; with every knob off it runs eq. 7 as it always has.
//!
//! The action becomes a setpoint as the bridge makes one: eq. 7 from the
//! current state gives the velocity and heading to fly (what `fly` sends to
//! the autopilot), and the response model follows that setpoint, as the
//! SITL's autopilot does at its 20 ms ticks.

use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::nav::NavNoise;
use super::sensor::RangeNoise;
use super::wind::Wind;
use super::Realism;
use crate::env::{sweep_segment, SegmentEnd};
use crate::observation::{BodyVelocity, RangeScan};
use crate::seed::{self, Realism as Part};
use crate::vehicle::{Action, Command, Motion, Response, VehicleConfig, VehicleState};
use crate::world::{Contact, Scratch, World};

/// Sub-step of the vehicle's motion inside an env step, s (when latency, a
/// lag or wind is on; the SITL's own tick is 20 ms).
pub const ENV_SUBSTEP_S: f32 = 0.05;

/// How long the vehicle brakes after it believed it had arrived short of
/// the goal, s: long enough for px4-like's lag to bring it to rest.
pub const BRAKE_S: f32 = 3.0;

/// What the stop after a believed arrival did.
struct Braked {
    position: Point3<f32>,
    path_m: f32,
    contact: Option<Contact>,
    /// The truth passed within the goal radius on the way.
    inside: bool,
}

/// How one step ended for the vehicle.
#[derive(Debug, Clone, Copy)]
pub struct Flown {
    /// The state after the step (stopped at the contact, or at the goal).
    pub state: VehicleState,
    /// Distance flown, m.
    pub path_m: f32,
    /// What it hit, if anything (before reaching the goal).
    pub contact: Option<Contact>,
    /// Whether it arrived first: passed within the goal radius, or, where
    /// the estimate is not exact, believed it had (see [`Arrival`]).
    pub reached: bool,
    /// Whether that arrival was believed on the estimate while the true
    /// position was outside the goal radius.
    pub short: bool,
}

/// Where the vehicle believes the goal to be: the arrival rule of an
/// estimate that is not exact. The vehicle (like `fly`) knows only its
/// estimate, so it declares arrival when the estimate comes within the goal
/// radius less a margin; the harness scores that moment by the truth. Over
/// one step the estimate's error is taken as the one of the step's start
/// (it is correlated over [`super::nav::NOISE_TAU_S`] and drifts slowly), so
/// the estimate's path is the true one shifted by it.
#[derive(Debug, Clone, Copy)]
pub struct Arrival {
    /// The goal, world frame.
    pub goal: Point3<f32>,
    /// The goal radius the truth must be within, m.
    pub radius_m: f32,
    /// How far inside the radius the estimate must be, m (used only where
    /// the estimate has noise or drift).
    pub margin_m: f32,
    /// The controller flies on the true pose (the oracle), so its arrival
    /// is judged on the truth, whatever the estimate says.
    pub on_truth: bool,
}

/// One episode's realism state: the vehicle's loop velocity, the setpoint in
/// force, and the generators of every noise, seeded from the episode.
#[derive(Debug, Clone)]
pub struct Realistic {
    knobs: Realism,
    response: Response,
    motion: Motion,
    command: Command,
    wind: Wind,
    ranges: RangeNoise,
    nav: NavNoise,
    /// The last estimate's position error (estimate minus truth).
    nav_error: Vector3<f32>,
    loss_rng: ChaCha8Rng,
}

impl Realistic {
    /// The realism of the episode of `episode_seed`, the vehicle at rest in `start`.
    pub fn new(knobs: &Realism, episode_seed: u64, start: &VehicleState) -> Self {
        let motion = Motion {
            velocity: Vector3::zeros(),
            heading: start.heading,
            yaw_rate: 0.0,
        };
        Realistic {
            knobs: knobs.clone(),
            response: knobs.response(),
            motion,
            command: Command {
                velocity: Vector3::zeros(),
                yaw: Some(start.heading),
                yaw_rate: 0.0,
            },
            wind: Wind::new(knobs, seed::realism(episode_seed, Part::Wind)),
            ranges: RangeNoise::new(
                knobs,
                seed::realism(episode_seed, Part::Ranges),
                seed::realism(episode_seed, Part::Beams),
            ),
            nav: NavNoise::new(knobs, seed::realism(episode_seed, Part::Nav)),
            nav_error: Vector3::zeros(),
            loss_rng: seed::realism(episode_seed, Part::ActionLoss),
        }
    }

    /// Flies `action` for `dt` s from `state` in `world`: the previous
    /// setpoint stays in force for the latency (or the whole step, when the
    /// link loses the action), then the new one; collisions and the goal
    /// are tested on every sub-step's segment.
    #[allow(clippy::too_many_arguments)]
    pub fn fly(
        &mut self,
        vehicle: &VehicleConfig,
        dt: f32,
        state: &VehicleState,
        action: Action,
        world: &World,
        arrival: &Arrival,
        scratch: &mut Scratch,
    ) -> Flown {
        let lost =
            self.knobs.action_loss > 0.0 && self.loss_rng.random::<f32>() < self.knobs.action_loss;
        let old = self.command;
        let new = if lost {
            old
        } else {
            let (velocity, yaw) = vehicle.setpoint(state, action, dt);
            Command {
                velocity,
                yaw: Some(yaw),
                yaw_rate: 0.0,
            }
        };
        let latency = self.knobs.latency_ms / 1000.0;
        let simple = self.response.is_ideal() && latency == 0.0 && self.wind.is_calm();
        let n = if simple {
            1
        } else {
            (dt / ENV_SUBSTEP_S).round().max(1.0) as usize
        };
        let h = dt / n as f32;
        let (believed, within) = self.believed_goal(arrival);
        let mut position = state.position;
        let mut path_m = 0.0;
        let (mut contact, mut reached) = (None, false);
        for k in 0..n {
            let t_mid = (k as f32 + 0.5) * h;
            let cmd = if t_mid < latency { old } else { new };
            self.motion = self.response.track(&self.motion, &cmd, h);
            let ground = self.motion.velocity + self.wind.advance(h);
            let delta = ground * h;
            let from = position;
            let r = vehicle.radius_m;
            match sweep_segment(world, &from, &delta, r, (&believed, within), scratch) {
                SegmentEnd::Reached(tg) => {
                    position = from + delta * tg;
                    reached = true;
                }
                SegmentEnd::Hit(tc, what) => {
                    position = from + delta * tc;
                    contact = Some(what);
                    self.motion.velocity = Vector3::zeros();
                }
                SegmentEnd::Clear => position = from + delta,
            }
            path_m += (position - from).norm();
            if reached || contact.is_some() {
                break;
            }
        }
        self.command = new;
        let mut short = false;
        if reached && self.believes(arrival) && (position - arrival.goal).norm() > arrival.radius_m
        {
            let b = self.brake(vehicle, world, arrival, position, new, scratch);
            position = b.position;
            path_m += b.path_m;
            contact = b.contact;
            reached = contact.is_none();
            short = reached && !b.inside;
        }
        let v = self.motion.velocity;
        Flown {
            state: VehicleState {
                position,
                heading: self.motion.heading,
                speed: (v.x * v.x + v.y * v.y).sqrt(),
                climb: v.z,
            },
            path_m,
            contact,
            reached,
            short,
        }
    }

    /// The vehicle's stop after it believed it had arrived at `from` with
    /// the truth outside the radius: `fly` commands a hold, which takes
    /// effect after the latency, and the vehicle brakes through its
    /// response model for [`BRAKE_S`], as the SITL's hold does. The truth
    /// may still pass within the radius on the way (the SITL counts that
    /// as reaching the goal), or the vehicle may hit something.
    fn brake(
        &mut self,
        vehicle: &VehicleConfig,
        world: &World,
        arrival: &Arrival,
        from: Point3<f32>,
        flying: Command,
        scratch: &mut Scratch,
    ) -> Braked {
        let latency = self.knobs.latency_ms / 1000.0;
        let mut b = Braked {
            position: from,
            path_m: 0.0,
            contact: None,
            inside: false,
        };
        let n = (BRAKE_S / ENV_SUBSTEP_S).round() as usize;
        for k in 0..n {
            let hold = Command {
                velocity: Vector3::zeros(),
                yaw: Some(self.motion.heading),
                yaw_rate: 0.0,
            };
            let t_mid = (k as f32 + 0.5) * ENV_SUBSTEP_S;
            let cmd = if t_mid < latency { flying } else { hold };
            self.motion = self.response.track(&self.motion, &cmd, ENV_SUBSTEP_S);
            let delta = (self.motion.velocity + self.wind.advance(ENV_SUBSTEP_S)) * ENV_SUBSTEP_S;
            let p = b.position;
            let goal = (&arrival.goal, arrival.radius_m);
            match sweep_segment(world, &p, &delta, vehicle.radius_m, goal, scratch) {
                SegmentEnd::Reached(tg) => {
                    b.position = p + delta * tg;
                    b.inside = true;
                }
                SegmentEnd::Hit(tc, what) => {
                    b.position = p + delta * tc;
                    b.contact = Some(what);
                    self.motion.velocity = Vector3::zeros();
                }
                SegmentEnd::Clear => b.position = p + delta,
            }
            b.path_m += (b.position - p).norm();
            if b.inside || b.contact.is_some() {
                break;
            }
        }
        b
    }

    /// Whether the arrival is judged on the estimate: it differs from the
    /// truth, and the controller flies on it.
    fn believes(&self, a: &Arrival) -> bool {
        self.nav.is_noisy() && !a.on_truth
    }

    /// The point the estimate must come near, and how near, for the
    /// vehicle to believe it has arrived: the goal and its radius where the
    /// estimate is exact, else the goal shifted by the estimate's error and
    /// the radius less the margin.
    fn believed_goal(&self, a: &Arrival) -> (Point3<f32>, f32) {
        if self.believes(a) {
            (a.goal - self.nav_error, (a.radius_m - a.margin_m).max(0.0))
        } else {
            (a.goal, a.radius_m)
        }
    }

    /// What the policy is given at `state` after `dt` s: the scan with the
    /// rangefinders' errors, the estimated position and heading, and the
    /// velocity the loop flies, in the estimated heading's frame: what the
    /// SITL reports in LOCAL_POSITION_NED, so that the harness and the wire
    /// give a policy the same input (docs/learning.md, "Observation layout
    /// 2", says what that leaves out).
    pub fn sense(
        &mut self,
        truth: &RangeScan,
        state: &VehicleState,
        dt: f32,
    ) -> (RangeScan, Point3<f32>, f32, BodyVelocity) {
        let mut r = *truth.ranges_m();
        let max = truth.max_range_m();
        self.ranges.corrupt(&mut r, max, dt);
        let (p, h) = self.nav.estimate(&state.position, state.heading, dt);
        self.nav_error = p - state.position;
        let v = BodyVelocity::from_world(&self.motion.velocity, h)
            .expect("simulated velocity and estimated heading are finite");
        (RangeScan::from_simulation(r, max), p, h, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realism::Preset;

    fn fly_straight(knobs: &Realism, steps: usize) -> Vec<VehicleState> {
        let w = World::empty([500.0, 500.0], 100.0);
        let v = VehicleConfig::default();
        let mut s = VehicleState::at_rest(Point3::new(0.0, 0.0, 10.0), 0.0);
        let mut r = Realistic::new(knobs, 42, &s);
        let far = Point3::new(1e4, 0.0, 10.0);
        let mut out = Vec::new();
        for _ in 0..steps {
            s = r
                .fly(
                    &v,
                    1.0,
                    &s,
                    [0.0, 1.0, 0.0],
                    &w,
                    &Arrival {
                        goal: far,
                        radius_m: 2.0,
                        margin_m: 0.5,
                        on_truth: false,
                    },
                    &mut Scratch::default(),
                )
                .state;
            out.push(s);
        }
        out
    }

    /// Flies at full speed along +x towards a goal 30 m ahead, the
    /// estimate `ahead` m in front of the truth, until the episode ends.
    fn arrive_with_error(knobs: &Realism, ahead: f32, on_truth: bool) -> Flown {
        let w = World::empty([500.0, 500.0], 100.0);
        let v = VehicleConfig::default();
        let mut s = VehicleState::at_rest(Point3::new(0.0, 0.0, 10.0), 0.0);
        let mut r = Realistic::new(knobs, 42, &s);
        let arrival = Arrival {
            goal: Point3::new(30.0, 0.0, 10.0),
            radius_m: 2.0,
            margin_m: 0.5,
            on_truth,
        };
        for _ in 0..40 {
            r.nav_error = Vector3::new(ahead, 0.0, 0.0);
            let f = r.fly(
                &v,
                1.0,
                &s,
                [0.0, 1.0, 0.0],
                &w,
                &arrival,
                &mut Scratch::default(),
            );
            if f.reached || f.contact.is_some() {
                return f;
            }
            s = f.state;
        }
        panic!("never arrived");
    }

    #[test]
    fn an_arrival_believed_on_a_wrong_estimate_is_short_unless_the_stop_reaches_the_goal() {
        let noisy = Realism {
            position_sigma_m: 0.1,
            ..Realism::preset(Preset::Px4Like)
        };
        // Believed at 1.5 m with the truth 7.5 m out: braking does not cover it.
        let far = arrive_with_error(&noisy, 6.0, false);
        assert!(far.reached && far.short, "{far:?}");
        let d = (far.state.position - Point3::new(30.0, 0.0, 10.0)).norm();
        assert!(d > 2.0, "stopped {d} m from the goal");
        // Believed at 1.5 m with the truth 1.8 m out: inside before it stops.
        let near = arrive_with_error(&noisy, 0.3, false);
        assert!(near.reached && !near.short, "{near:?}");
        // The same error with an exact estimate is no error at all, nor for
        // a controller that flies on the true pose.
        for exact in [
            arrive_with_error(&Realism::preset(Preset::Ideal), 6.0, false),
            arrive_with_error(&noisy, 6.0, true),
        ] {
            assert!(exact.reached && !exact.short);
            let d = (exact.state.position - Point3::new(30.0, 0.0, 10.0)).norm();
            assert!((d - 2.0).abs() < 1e-3, "{d}");
        }
    }

    #[test]
    fn the_command_path_without_dynamics_is_eq7() {
        let knobs = Realism {
            range_sigma_m: 0.1,
            ..Realism::default()
        };
        let v = VehicleConfig::default();
        let mut s = VehicleState::at_rest(Point3::new(0.0, 0.0, 10.0), 0.0);
        let got = fly_straight(&knobs, 5);
        for g in got {
            s = v.step(&s, [0.0, 1.0, 0.0], 1.0);
            assert_eq!(g.position, s.position);
            assert_eq!(g.speed, s.speed);
        }
    }

    #[test]
    fn latency_and_lag_slow_the_vehicle_down() {
        let ideal = fly_straight(&Realism::default(), 5);
        let late = fly_straight(
            &Realism {
                latency_ms: 300.0,
                ..Realism::default()
            },
            5,
        );
        let lag = fly_straight(&Realism::preset(Preset::Px4Like), 5);
        // 300 ms of the previous (slower) setpoint each step.
        let lost = ideal[4].position.x - late[4].position.x;
        assert!(lost > 0.5 && lost < 2.0, "latency cost {lost} m");
        assert!(lag[4].position.x < ideal[4].position.x);
        // Same seed, same flight.
        let again = fly_straight(&Realism::preset(Preset::Harsh), 20);
        assert_eq!(again, fly_straight(&Realism::preset(Preset::Harsh), 20));
    }
}
