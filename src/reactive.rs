//! A reactive baseline: a vector-field histogram over the 35 beams that
//! steers towards the goal bearing through the free sector nearest to it.
//! No learning and no memory: it is the classical "sense and avoid" method
//! of the paper's introduction, a check that the worlds are solvable, and a
//! demonstration that local traps (U-walls, courtyards) are real.

use serde::{Deserialize, Serialize};

use crate::controller::Controller;
use crate::env::EnvConfig;
use crate::observation::{GoalVector, Normalisation, Observation};
use crate::sensing::{beam_index, AZIMUTHS_DEG};
use crate::vehicle::{wrap_angle, Action, VehicleConfig};

/// The fraction of its stopping speed that the reactive rule gives up
/// turning by 90° or more ([`kept_in_turn`]).
pub(crate) const TURN_SLOWING: f32 = 0.6;

/// The share of a stopping speed kept while turning by `steer_to` rad:
/// `slowing` of it is given up at 90° or more, in proportion below.
pub(crate) fn kept_in_turn(steer_to: f32, slowing: f32) -> f32 {
    1.0 - slowing * (steer_to.abs() / std::f32::consts::FRAC_PI_2).min(1.0)
}

/// Tuning of the reactive controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReactiveConfig {
    /// A sector is free when its beams read at least this, m.
    pub free_range_m: f32,
    /// Brake when the chosen sector reads less than this, m.
    pub brake_range_m: f32,
    /// Climb away from anything closer than this above or below, m.
    pub vertical_margin_m: f32,
    /// Keep at least this much range when stopping, m.
    pub stop_margin_m: f32,
    /// The sectors beside a free sector must read at least this, m.
    pub side_range_m: f32,
}

impl Default for ReactiveConfig {
    fn default() -> Self {
        ReactiveConfig {
            free_range_m: 7.0,
            brake_range_m: 4.0,
            vertical_margin_m: 2.5,
            stop_margin_m: 2.0,
            side_range_m: 4.0,
        }
    }
}

/// The reactive controller.
#[derive(Debug, Clone)]
pub struct Reactive {
    tuning: ReactiveConfig,
    normalisation: Normalisation,
    vehicle: VehicleConfig,
    dt_s: f32,
    /// The speed its own throttle commands have produced: the vehicle's
    /// speed, which any autopilot reports. Not a memory of the world.
    speed_mps: f32,
    /// `speed_mps` before this step's command (what [`Controller::flown`]
    /// integrates the flown throttle from).
    speed_before_mps: f32,
}

impl Reactive {
    /// A controller for observations normalised by `normalisation`, flying a
    /// vehicle with limits `vehicle` at time step `dt_s`.
    pub fn new(
        tuning: ReactiveConfig,
        normalisation: Normalisation,
        vehicle: VehicleConfig,
        dt_s: f32,
    ) -> Self {
        Reactive {
            tuning,
            normalisation,
            vehicle,
            dt_s,
            speed_mps: 0.0,
            speed_before_mps: 0.0,
        }
    }

    /// The default tuning for the episodes of `env`: its normalisation,
    /// vehicle limits and time step.
    pub fn for_env(env: &EnvConfig) -> Self {
        Reactive::new(
            ReactiveConfig::default(),
            env.normalisation.clone(),
            env.vehicle.clone(),
            env.dt_s,
        )
    }

    /// Clearance of azimuth plane `az`: the level beam and the ±30° beams
    /// (the latter only for what lies within the vehicle's vertical band).
    fn clearance(&self, obs: &Observation, az: usize) -> f32 {
        let r = |el| self.normalisation.range_m(obs, beam_index(az, el));
        let level = r(2);
        // A ±30° beam that hits at range d is d/2 above or below us; it only
        // matters while that is within the vertical margin.
        let band = |d: f32| {
            if 0.5 * d < self.tuning.vertical_margin_m {
                d * 0.866
            } else {
                f32::INFINITY
            }
        };
        level.min(band(r(1))).min(band(r(3)))
    }

    /// The goal vector read back from an observation.
    pub(crate) fn goal(&self, obs: &Observation) -> GoalVector {
        self.normalisation.goal(obs)
    }

    /// The clearance of each azimuth plane, m ([`Reactive::clearance`]).
    pub(crate) fn clearances(&self, obs: &Observation) -> [f32; AZIMUTHS_DEG.len()] {
        std::array::from_fn(|a| self.clearance(obs, a))
    }

    /// Whether azimuth plane `i` is free: clear, with room for the body
    /// beside it while turning into it (obstacle enlargement).
    pub(crate) fn free(&self, clear: &[f32; AZIMUTHS_DEG.len()], i: usize) -> bool {
        let n = clear.len();
        let side = |j: Option<usize>| j.map_or(f32::INFINITY, |j| clear[j]);
        clear[i] >= self.tuning.free_range_m
            && side(i.checked_sub(1)).min(side((i + 1 < n).then_some(i + 1)))
                >= self.tuning.side_range_m
    }

    /// Where to head, rad from the heading, and the clearance that way:
    /// the free sector closest to the goal bearing.
    pub(crate) fn choose(
        &self,
        obs: &Observation,
        clear: &[f32; AZIMUTHS_DEG.len()],
    ) -> (f32, f32) {
        let goal = self.normalisation.goal(obs);
        let az: Vec<f32> = AZIMUTHS_DEG.iter().map(|d| d.to_radians()).collect();
        // Free sector closest to the goal bearing; the goal bearing itself if
        // the sectors on both sides of it are free.
        let bearing = goal.horizontal_rad;
        let free = |i: usize| self.free(clear, i);
        let mut best: Option<(f32, usize)> = None;
        for (i, &a) in az.iter().enumerate() {
            if free(i) {
                let cost = wrap_angle(a - bearing).abs();
                if best.is_none_or(|(c, _)| cost < c) {
                    best = Some((cost, i));
                }
            }
        }
        match best {
            Some((_, i)) => {
                let lo = (0..az.len()).rev().find(|&j| az[j] <= bearing);
                let hi = (0..az.len()).find(|&j| az[j] >= bearing);
                let direct = matches!((lo, hi), (Some(a), Some(b)) if free(a) && free(b));
                if direct {
                    (bearing, clear[lo.unwrap()].min(clear[hi.unwrap()]))
                } else if bearing.abs() > std::f32::consts::FRAC_PI_2 && free(3) {
                    // Goal behind us: turn towards it on the freer side.
                    (bearing.signum() * std::f32::consts::FRAC_PI_2, clear[3])
                } else {
                    (az[i], clear[i])
                }
            }
            None => {
                // Boxed in: turn hard towards the more open side and stop.
                (
                    if right_is_more_open(clear) { 1.0 } else { -1.0 }
                        * std::f32::consts::FRAC_PI_2,
                    0.0,
                )
            }
        }
    }

    /// The believed speed after `throttle` (in [-1, 1]) from the speed
    /// before this step's command: its own command's, or the flown one's.
    fn believe(&mut self, throttle: f32) {
        let a = self.vehicle.max_accel_mps2 * self.dt_s;
        let v = self.speed_before_mps + throttle * a;
        self.speed_mps = v.clamp(0.0, self.vehicle.max_speed_mps);
    }

    /// The action that turns towards `steer_to` (rad from the heading) at
    /// the fastest speed that can still stop inside `ahead_clear` (m),
    /// climbing towards the goal's altitude, away from ground and ceiling.
    pub(crate) fn drive(
        &mut self,
        obs: &Observation,
        clear: &[f32; AZIMUTHS_DEG.len()],
        steer_to: f32,
        ahead_clear: f32,
    ) -> Action {
        let goal = self.normalisation.goal(obs);
        let dz = goal.distance_m * goal.vertical_rad.sin();
        self.drive_climbing(obs, clear, steer_to, ahead_clear, dz)
    }

    /// [`Reactive::drive`] climbing `dz` m (up positive) instead of to the
    /// goal's altitude: the mapper flies under the canopy this way.
    pub(crate) fn drive_climbing(
        &mut self,
        obs: &Observation,
        clear: &[f32; AZIMUTHS_DEG.len()],
        steer_to: f32,
        ahead_clear: f32,
        dz: f32,
    ) -> Action {
        let turn_per_step = self.vehicle.max_turn_rate_rps * self.dt_s;
        let steer = (steer_to / turn_per_step).clamp(-1.0, 1.0);
        // Speed: the fastest speed from which we can still stop inside the
        // clearance of where we are heading (and of what is straight ahead),
        // slower while turning hard.
        let v = self.speed_mps;
        let clearance = ahead_clear.min(clear[3]).min(clear[2].max(clear[4]));
        let a = self.vehicle.max_accel_mps2 * self.dt_s;
        let room = (clearance - self.tuning.stop_margin_m).max(0.0);
        // Stopping from v at a per step covers about v (v + a) / (2 a).
        let v_stop = 0.5 * (-a + (a * a + 8.0 * a * room).sqrt());
        let turning = kept_in_turn(steer_to, TURN_SLOWING);
        let target = (v_stop * turning).min(self.vehicle.max_speed_mps);
        let throttle = ((target - v) / a).clamp(-1.0, 1.0);
        self.speed_before_mps = v;
        self.believe(throttle);
        // Climb by dz, away from the ground and ceiling.
        let mut climb = (dz / (self.vehicle.max_climb_mps * self.dt_s)).clamp(-1.0, 1.0);
        let below = self.normalisation.range_m(obs, beam_index(3, 0)) * 0.866;
        let above = self.normalisation.range_m(obs, beam_index(3, 4)) * 0.866;
        if below < self.tuning.vertical_margin_m {
            climb = climb.max(0.5);
        }
        if above < self.tuning.vertical_margin_m {
            climb = climb.min(-0.5);
        }
        // Do not climb or sink into something seen by the slanted beams.
        let slanted = |el: usize| {
            (2..5)
                .map(|a| self.normalisation.range_m(obs, beam_index(a, el)))
                .fold(f32::INFINITY, f32::min)
        };
        if climb > 0.0 && slanted(3).min(slanted(4)) < 2.0 * self.tuning.vertical_margin_m {
            climb = 0.0;
        }
        if climb < 0.0
            && slanted(1).min(slanted(0)) < 2.0 * self.tuning.vertical_margin_m
            && below > self.tuning.vertical_margin_m
        {
            climb = 0.0;
        }
        [steer, throttle, climb]
    }
}

/// Whether the planes right of straight ahead are, together, at least as
/// clear as those left of it: the side to turn to when boxed in.
pub(crate) fn right_is_more_open(clear: &[f32; AZIMUTHS_DEG.len()]) -> bool {
    let left: f32 = clear[..3].iter().sum();
    let right: f32 = clear[4..].iter().sum();
    right >= left
}

impl Controller for Reactive {
    fn reset(&mut self) {
        self.speed_mps = 0.0;
        self.speed_before_mps = 0.0;
    }

    fn act(&mut self, obs: &Observation) -> Action {
        let clear = self.clearances(obs);
        let (steer_to, ahead_clear) = self.choose(obs, &clear);
        self.drive(obs, &clear, steer_to, ahead_clear)
    }

    fn flown(&mut self, action: &Action) {
        self.believe(action[1].clamp(-1.0, 1.0));
    }

    fn name(&self) -> String {
        "reactive".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::OBS_DIM;

    /// A labeller's believed speed follows the flown throttle, not its own:
    /// in the open (turning hard towards this observation's goal) its own
    /// commands reach its target speed and stop asking for more, while a
    /// vehicle held at a standstill keeps it asking.
    #[test]
    fn the_believed_speed_follows_the_flown_throttle() {
        let open = Observation([1.0; OBS_DIM]);
        let env = EnvConfig::default();
        let (mut own, mut labeller) = (Reactive::for_env(&env), Reactive::for_env(&env));
        let (mut a, mut l) = ([0.0; 3], [0.0; 3]);
        for _ in 0..6 {
            a = own.act(&open);
            l = labeller.act(&open);
            labeller.flown(&[0.0, -1.0, 0.0]);
        }
        assert!(own.speed_mps > 1.0, "{}", own.speed_mps);
        assert!(a[1].abs() < 1e-6, "at its target speed it holds: {a:?}");
        assert_eq!(labeller.speed_mps, 0.0);
        assert_eq!(l[1], 1.0, "held still, it asks for full throttle: {l:?}");
    }
}
