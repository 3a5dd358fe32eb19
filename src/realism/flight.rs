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
use crate::observation::{BodyVelocity, RangeScan};
use crate::seed::{self, Realism as Part};
use crate::vehicle::{Action, Command, Motion, Response, VehicleConfig, VehicleState};
use crate::world::{Contact, Scratch, World};

/// Sub-step of the vehicle's motion inside an env step, s (when latency, a
/// lag or wind is on; the SITL's own tick is 20 ms).
pub const ENV_SUBSTEP_S: f32 = 0.05;

/// How one step ended for the vehicle.
#[derive(Debug, Clone, Copy)]
pub struct Flown {
    /// The state after the step (stopped at the contact, or at the goal).
    pub state: VehicleState,
    /// Distance flown, m.
    pub path_m: f32,
    /// What it hit, if anything (before reaching the goal).
    pub contact: Option<Contact>,
    /// Whether it passed within the goal radius first.
    pub reached: bool,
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
        goal: (&Point3<f32>, f32),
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
            let hit = world.sweep_sphere(&from, &(from + delta), vehicle.radius_m, scratch);
            let hit = crate::env::fence_contact(world, &from, &(from + delta), hit);
            let reach = crate::env::first_within(&from, &delta, goal.0, goal.1);
            match (hit, reach) {
                (Some((tc, _)), Some(tg)) if tg < tc => {
                    position = from + delta * tg;
                    reached = true;
                }
                (Some((tc, what)), _) => {
                    position = from + delta * tc;
                    contact = Some(what);
                    self.motion.velocity = Vector3::zeros();
                }
                (None, Some(tg)) => {
                    position = from + delta * tg;
                    reached = true;
                }
                (None, None) => position = from + delta,
            }
            path_m += (position - from).norm();
            if reached || contact.is_some() {
                break;
            }
        }
        self.command = new;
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
                    (&far, 2.0),
                    &mut Scratch::default(),
                )
                .state;
            out.push(s);
        }
        out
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
