//! A dynamic window on an action (Fox, Burgard and Thrun 1997, "The
//! dynamic window approach to collision avoidance"): it predicts the
//! motion that the action for one control step, then a straight full
//! brake, gives through PX4's default velocity loop, and lets the action
//! through only when that motion stays clear of the obstacles the vehicle
//! has seen; else the candidate nearest to it that does.
//!
//! Why: under the loop's lag the vehicle keeps going where it went while
//! the heading turns, and a turn towards the path round a stem seen late
//! swung the vehicle into it (docs/results.md, "A dynamic window on the
//! mapper's actions"). The reactive rule and the stopping-distance rules
//! look along the heading alone; this looks along the motion.

use nalgebra::{Point3, Vector2, Vector3};

use crate::env::EnvConfig;
use crate::realism::flight::ENV_SUBSTEP_S;
use crate::realism::Realism;
use crate::vehicle::response::{Command, Motion, Response};
use crate::vehicle::{Action, VehicleConfig, VehicleState};

/// Clearance beside the vehicle's radius that the predicted motion keeps
/// from every obstacle, m. The best of 0.2, 0.4 and 0.8 m on the tuning
/// seeds.
pub const WINDOW_MARGIN_M: f32 = 0.4;
/// The steers the window tries besides the wanted one.
const STEERS: [f32; 5] = [-1.0, -0.5, 0.0, 0.5, 1.0];
/// A throttle change counts this much against a steer change of the
/// same size when the window picks the candidate nearest to the wanted.
const THROTTLE_WEIGHT: f32 = 0.5;
/// The predicted brake ends after this many control steps (from 3 m/s
/// the loop stops in four).
const MAX_STEPS: usize = 6;
/// The motion is tested against the obstacles every this many sub-steps.
const TEST_EVERY: usize = 2;
/// Below this speed, m/s, the predicted vehicle has stopped.
const STOPPED_MPS: f32 = 0.05;
/// Inside the margin, a motion that keeps [`WINDOW_CORE_M`] beside the
/// radius and stops no nearer than this closer to the nearest obstacle
/// than the vehicle is now makes nothing worse, m: the vehicle may move
/// out, or along, but not creep in step by step (eq. 7 holds the measured
/// speed, so a hold drifts on at the speed the loop has left).
const NO_NEARER_M: f32 = 0.02;
/// The clearance beside the radius that no motion may cross, m.
pub const WINDOW_CORE_M: f32 = 0.2;

/// Something seen, in the horizontal plane: a point and how far the
/// surface it stands for may lie from it (a map cell's half side), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// North, east, m.
    pub at: [f32; 2],
    /// How far from `at` its surface may lie, m.
    pub spread_m: f32,
}

/// The window for one vehicle and control step.
#[derive(Debug, Clone)]
pub struct DynamicWindow {
    response: Response,
    vehicle: VehicleConfig,
    dt_s: f32,
    clearance_m: f32,
    core_m: f32,
}

impl DynamicWindow {
    /// The window for `env`'s vehicle and step through the loop the
    /// bridge assumes ([`Realism::assumed_loop`]: PX4's default lag).
    pub fn px4(env: &EnvConfig) -> Self {
        DynamicWindow {
            response: Realism::assumed_loop().response(),
            vehicle: env.vehicle.clone(),
            dt_s: env.dt_s,
            clearance_m: env.vehicle.radius_m + WINDOW_MARGIN_M,
            core_m: env.vehicle.radius_m + WINDOW_CORE_M,
        }
    }

    /// The action to fly from `s` moving at the world-frame `velocity`
    /// (north, east): `wanted` when its motion stays clear of `obstacles`
    /// (inside the margin: outside the core, and stopping no nearer),
    /// else the clear candidate nearest to it (its steer or one of
    /// [`STEERS`], its throttle or a harder brake), else the candidate
    /// whose motion keeps farthest. The climb is left as wanted.
    pub fn filter(
        &self,
        s: &VehicleState,
        velocity: Vector2<f32>,
        wanted: Action,
        obstacles: &[Obstacle],
    ) -> Action {
        if obstacles.is_empty() {
            return wanted;
        }
        let now = nearest(s.position.xy().coords, obstacles);
        let clear = |d: f32, end: f32| {
            d >= self.clearance_m || (d >= self.core_m && end >= now - NO_NEARER_M)
        };
        let (d, end) = self.least_distance(s, velocity, wanted, obstacles);
        if clear(d, end) {
            return wanted;
        }
        // With none clear, the candidate that keeps farthest, counting what
        // its motion gains on the nearest distance by its end: a vehicle
        // stopped inside the margin then backs out instead of staying put.
        let keeps = |d: f32, end: f32| d.min(now) + (end - now).max(0.0);
        let steers = distinct(wanted[0], &STEERS);
        let throttles = distinct(wanted[1], &[wanted[1].min(0.0), -0.5, -1.0]);
        let mut nearest_clear: Option<(f32, Action)> = None;
        let mut farthest = (keeps(d, end), wanted);
        for &steer in &steers {
            for &throttle in &throttles {
                let a = [steer, throttle, wanted[2]];
                if a == wanted {
                    continue; // Flown above: not clear, and `farthest` so far.
                }
                let (d, end) = self.least_distance(s, velocity, a, obstacles);
                if keeps(d, end) > farthest.0 {
                    farthest = (keeps(d, end), a);
                }
                let change =
                    (steer - wanted[0]).abs() + THROTTLE_WEIGHT * (throttle - wanted[1]).abs();
                if clear(d, end) && nearest_clear.is_none_or(|(c, _)| change < c) {
                    nearest_clear = Some((change, a));
                }
            }
        }
        nearest_clear.map_or(farthest.1, |(_, a)| a)
    }

    /// The least distance from the vehicle's centre to an obstacle's
    /// surface along the motion of `action` for one step, then full
    /// brakes at the heading reached until it stops, and the distance
    /// where it stops, m.
    fn least_distance(
        &self,
        s: &VehicleState,
        velocity: Vector2<f32>,
        action: Action,
        obstacles: &[Obstacle],
    ) -> (f32, f32) {
        let per_step = (self.dt_s / ENV_SUBSTEP_S).round().max(1.0) as usize;
        let h = self.dt_s / per_step as f32;
        let mut m = Motion {
            velocity: Vector3::new(velocity.x, velocity.y, 0.0),
            heading: s.heading,
            yaw_rate: 0.0,
        };
        let mut p = s.position.xy().coords;
        let mut cmd = self.command(s, [action[0], action[1], 0.0]);
        let mut least = f32::INFINITY;
        for k in 0..MAX_STEPS * per_step {
            if k > 0 && k % per_step == 0 {
                let speed = m.velocity.xy().norm();
                if speed < STOPPED_MPS {
                    break;
                }
                let at = VehicleState {
                    position: Point3::new(p.x, p.y, s.position.z),
                    heading: m.heading,
                    speed,
                    climb: 0.0,
                };
                cmd = self.command(&at, [0.0, -1.0, 0.0]);
            }
            m = self.response.track(&m, &cmd, h);
            p += m.velocity.xy() * h;
            if k % TEST_EVERY == TEST_EVERY - 1 {
                least = least.min(nearest(p, obstacles));
            }
        }
        let end = nearest(p, obstacles);
        (least.min(end), end)
    }

    /// What eq. 7 sends for `a` from `s` (the bridge's setpoint).
    fn command(&self, s: &VehicleState, a: Action) -> Command {
        let (velocity, yaw) = self.vehicle.setpoint(s, a, self.dt_s);
        Command {
            velocity,
            yaw: Some(yaw),
            yaw_rate: 0.0,
        }
    }
}

/// `first`, then each of `more` not yet in the list.
fn distinct(first: f32, more: &[f32]) -> Vec<f32> {
    let mut v = vec![first];
    for &x in more {
        if !v.contains(&x) {
            v.push(x);
        }
    }
    v
}

/// The distance from `p` to the nearest obstacle's surface, m.
fn nearest(p: Vector2<f32>, obstacles: &[Obstacle]) -> f32 {
    obstacles
        .iter()
        .map(|o| (p - Vector2::from(o.at)).norm() - o.spread_m)
        .fold(f32::INFINITY, f32::min)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window() -> DynamicWindow {
        DynamicWindow::px4(&EnvConfig::default())
    }

    /// Flying north at 3 m/s.
    fn flying() -> (VehicleState, Vector2<f32>) {
        let s = VehicleState {
            speed: 3.0,
            ..VehicleState::at_rest(Point3::new(0.0, 0.0, 10.0), 0.0)
        };
        (s, Vector2::new(3.0, 0.0))
    }

    fn point(x: f32, y: f32) -> Obstacle {
        Obstacle {
            at: [x, y],
            spread_m: 0.0,
        }
    }

    #[test]
    fn what_stays_clear_flies_as_wanted() {
        let (s, v) = flying();
        let w = window();
        let wanted = [0.3, 1.0, -0.2];
        assert_eq!(w.filter(&s, v, wanted, &[]), wanted);
        let far = [point(40.0, 0.0), point(0.0, 8.0)];
        assert_eq!(w.filter(&s, v, wanted, &far), wanted);
    }

    #[test]
    fn full_throttle_at_a_wall_within_the_stopping_distance_brakes() {
        let (s, v) = flying();
        let w = window();
        let wall: Vec<Obstacle> = (-10..=10).map(|k| point(7.0, k as f32)).collect();
        let wanted = [0.0, 1.0, 0.0];
        let hit = w.least_distance(&s, v, wanted, &wall).0;
        assert!(hit < 0.5 * w.clearance_m, "it would hit: {hit}");
        let a = w.filter(&s, v, wanted, &wall);
        assert!(a[1] < 0.0, "{a:?}");
        assert!(w.least_distance(&s, v, a, &wall).0 > w.least_distance(&s, v, wanted, &wall).0);
    }

    /// The case the window is for: a stem seen late ahead right, the path
    /// round it to the right. Turning right swings the lagging vehicle
    /// into it; the window steers otherwise, and the stem is missed.
    #[test]
    fn a_turn_into_a_stem_seen_late_is_refused() {
        let (s, v) = flying();
        let w = window();
        let stem = [point(2.7, 1.5)];
        let wanted = [1.0, -1.0, 0.0];
        assert!(w.least_distance(&s, v, wanted, &stem).0 < w.clearance_m);
        let a = w.filter(&s, v, wanted, &stem);
        assert!(a[0] < wanted[0], "{a:?}");
        assert!(
            w.least_distance(&s, v, a, &stem).0 >= w.clearance_m,
            "{a:?}"
        );
    }
}
