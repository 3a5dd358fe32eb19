//! A reactive baseline: a vector-field histogram over the 35 beams that
//! steers towards the goal bearing through the free sector nearest to it.
//! No learning and no memory: it is the classical "sense and avoid" method
//! of the paper's introduction, a check that the worlds are solvable, and a
//! demonstration that local traps (U-walls, courtyards) are real.

use serde::{Deserialize, Serialize};

use crate::controller::Controller;
use crate::observation::{Normalisation, Observation};
use crate::sensing::{beam_index, AZIMUTHS_DEG};
use crate::vehicle::{wrap_angle, Action, VehicleConfig};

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
}

impl Default for ReactiveConfig {
    fn default() -> Self {
        ReactiveConfig {
            free_range_m: 7.0,
            brake_range_m: 4.0,
            vertical_margin_m: 2.5,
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
        }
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
}

impl Controller for Reactive {
    fn reset(&mut self) {}

    #[allow(clippy::needless_range_loop)] // indexes az, clear and free together
    fn act(&mut self, obs: &Observation) -> Action {
        let goal = self.normalisation.goal(obs);
        let turn_per_step = self.vehicle.max_turn_rate_rps * self.dt_s;
        let clear: Vec<f32> = (0..AZIMUTHS_DEG.len())
            .map(|a| self.clearance(obs, a))
            .collect();
        let az: Vec<f32> = AZIMUTHS_DEG.iter().map(|d| d.to_radians()).collect();
        // Free sector closest to the goal bearing; the goal bearing itself if
        // the sectors on both sides of it are free.
        let bearing = goal.horizontal_rad;
        let free = |i: usize| clear[i] >= self.tuning.free_range_m;
        let mut best: Option<(f32, usize)> = None;
        for i in 0..az.len() {
            if free(i) {
                let cost = wrap_angle(az[i] - bearing).abs();
                if best.is_none_or(|(c, _)| cost < c) {
                    best = Some((cost, i));
                }
            }
        }
        let (steer_to, ahead_clear) = match best {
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
                let left: f32 = clear[..3].iter().sum();
                let right: f32 = clear[4..].iter().sum();
                (
                    if right >= left { 1.0 } else { -1.0 } * std::f32::consts::FRAC_PI_2,
                    0.0,
                )
            }
        };
        let steer = (steer_to / turn_per_step).clamp(-1.0, 1.0);
        // Throttle without memory: accelerate when the way ahead is clear and
        // we are not turning hard, brake when it is not.
        let forward = clear[3];
        let throttle =
            if forward < self.tuning.brake_range_m || ahead_clear < self.tuning.brake_range_m {
                -1.0
            } else if steer.abs() > 0.99 && forward < self.tuning.free_range_m {
                -0.5
            } else if forward >= self.tuning.free_range_m {
                1.0
            } else {
                0.0
            };
        // Climb towards the goal's altitude, away from the ground and ceiling.
        let dz = goal.distance_m * goal.vertical_rad.sin();
        let mut climb = (dz / (self.vehicle.max_climb_mps * self.dt_s)).clamp(-1.0, 1.0);
        let below = self.normalisation.range_m(obs, beam_index(3, 0)) * 0.866;
        let above = self.normalisation.range_m(obs, beam_index(3, 4)) * 0.866;
        if below < self.tuning.vertical_margin_m {
            climb = climb.max(0.5);
        }
        if above < self.tuning.vertical_margin_m {
            climb = climb.min(-0.5);
        }
        [steer, throttle, climb]
    }

    fn name(&self) -> String {
        "reactive".into()
    }
}
