//! A Bug-family baseline (Lumelsky and Stepanov's Bug algorithms, with
//! DistBug's leaving rule): the reactive controller while it makes
//! progress, and when it stops making progress, follows the obstacle's
//! boundary with the obstacle on one side until the goal is nearer than
//! where it started following and the way to the goal is open. It sees
//! exactly what the policies see (the observation), and remembers five
//! numbers: its mode and how many steps it has been in it, the side it
//! follows, the distance to the goal where it began following, and its
//! best distance so far. It is the
//! memory-using counterpart of [`Reactive`]: what a few numbers of memory
//! buy on the same observation, so the gap between the two is the value
//! of memory that a recurrent policy can aim for.

use crate::controller::Controller;
use crate::env::EnvConfig;
use crate::observation::Observation;
use crate::reactive::{right_is_more_open, Reactive};
use crate::sensing::AZIMUTHS_DEG;
use crate::vehicle::Action;

/// Steps without a new best goal distance before following a boundary.
const STALL_STEPS: u32 = 12;
/// What counts as progress towards the goal, m.
const PROGRESS_M: f32 = 1.0;
/// Leave the boundary only this much nearer the goal than where it began, m.
const LEAVE_GAIN_M: f32 = 2.0;
/// The distance from the followed boundary that following keeps, m.
const WALL_DISTANCE_M: f32 = 3.5;
/// Follow one side at most this long before trying the other, steps.
const FOLLOW_STEPS: u32 = 150;

/// Which side the followed boundary is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

impl Side {
    /// The azimuth plane `i` planes from the wall side (0: beside the wall,
    /// 3: straight ahead, 6: the far side).
    fn plane(self, i: usize) -> usize {
        match self {
            Side::Left => i,
            Side::Right => AZIMUTHS_DEG.len() - 1 - i,
        }
    }

    /// The sign of a turn towards the wall (positive azimuths are right).
    fn towards(self) -> f32 {
        match self {
            Side::Left => -1.0,
            Side::Right => 1.0,
        }
    }

    fn other(self) -> Side {
        match self {
            Side::Left => Side::Right,
            Side::Right => Side::Left,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// Heading for the goal with the reactive rule.
    ToGoal { stalled: u32 },
    /// Following a boundary since the goal was `hit_m` away.
    Follow { side: Side, hit_m: f32, steps: u32 },
}

/// The Bug controller.
#[derive(Debug, Clone)]
pub struct Bug {
    reactive: Reactive,
    mode: Mode,
    best_m: f32,
}

impl Bug {
    /// The default tuning for the episodes of `env`.
    pub fn for_env(env: &EnvConfig) -> Self {
        Bug {
            reactive: Reactive::for_env(env),
            mode: Mode::ToGoal { stalled: 0 },
            best_m: f32::INFINITY,
        }
    }

    /// Where to head while following `side`'s boundary, rad from the
    /// heading, and the clearance that way: away from it when it closes in
    /// ahead, towards it when it falls away (round a corner), else holding
    /// [`WALL_DISTANCE_M`] from it.
    fn follow(side: Side, clear: &[f32; AZIMUTHS_DEG.len()]) -> (f32, f32) {
        let c = |i: usize| clear[side.plane(i)];
        let toward = side.towards();
        let deg = |d: f32| d.to_radians();
        if c(3) < 5.0 || c(2) < 4.0 {
            // Blocked ahead: turn away, the harder the nearer.
            let turn = if c(3) < 3.0 { 90.0 } else { 60.0 };
            return (-toward * deg(turn), c(3).min(c(2)));
        }
        if c(0) > 8.0 {
            // The wall beside us falls away (a corner or a gate): turn into
            // it, as the boundary does.
            return (toward * deg(75.0), c(3).min(c(1)));
        }
        // Perpendicular distance to the wall from the beam beside it and
        // the one 30 degrees forward of it.
        let beside = c(0).min(c(1) * 0.866);
        let error = (beside - WALL_DISTANCE_M).clamp(-3.0, 3.0);
        (toward * deg(10.0 * error), c(3))
    }

    /// The free range towards the goal (DistBug's F): the level clearance
    /// of the plane nearest the goal's bearing, 0 when it is behind.
    fn free_towards_goal(obs_bearing: f32, clear: &[f32; AZIMUTHS_DEG.len()]) -> f32 {
        if obs_bearing.abs() > std::f32::consts::FRAC_PI_2 {
            return 0.0;
        }
        let nearest = (0..clear.len())
            .min_by(|&a, &b| {
                let da = (AZIMUTHS_DEG[a].to_radians() - obs_bearing).abs();
                let db = (AZIMUTHS_DEG[b].to_radians() - obs_bearing).abs();
                da.total_cmp(&db)
            })
            .unwrap_or(3);
        clear[nearest]
    }

    /// Moves between modes on this step's observation.
    fn update_mode(&mut self, obs: &Observation, clear: &[f32; AZIMUTHS_DEG.len()]) {
        let goal = self.reactive.goal(obs);
        let d = goal.distance_m;
        let progressed = d < self.best_m - PROGRESS_M;
        if progressed {
            self.best_m = d;
        }
        self.mode = match self.mode {
            Mode::ToGoal { stalled } => {
                let stalled = if progressed { 0 } else { stalled + 1 };
                if stalled >= STALL_STEPS {
                    // Follow the side that is more open, as the reactive rule
                    // turns when boxed in.
                    let side = if right_is_more_open(clear) {
                        Side::Left
                    } else {
                        Side::Right
                    };
                    Mode::Follow {
                        side,
                        hit_m: self.best_m.min(d),
                        steps: 0,
                    }
                } else {
                    Mode::ToGoal { stalled }
                }
            }
            Mode::Follow { side, hit_m, steps } => {
                let free = Bug::free_towards_goal(goal.horizontal_rad, clear);
                let nearer = d - free.min(d) < self.best_m.min(hit_m) - LEAVE_GAIN_M;
                if nearer && (free >= 7.0 || free >= d) {
                    self.best_m = self.best_m.min(d);
                    Mode::ToGoal { stalled: 0 }
                } else if steps >= FOLLOW_STEPS {
                    Mode::Follow {
                        side: side.other(),
                        hit_m,
                        steps: 0,
                    }
                } else {
                    Mode::Follow {
                        side,
                        hit_m,
                        steps: steps + 1,
                    }
                }
            }
        };
    }
}

impl Controller for Bug {
    fn reset(&mut self) {
        self.reactive.reset();
        self.mode = Mode::ToGoal { stalled: 0 };
        self.best_m = f32::INFINITY;
    }

    fn act(&mut self, obs: &Observation) -> Action {
        let clear = self.reactive.clearances(obs);
        self.update_mode(obs, &clear);
        match self.mode {
            Mode::ToGoal { .. } => self.reactive.act(obs),
            Mode::Follow { side, .. } => {
                let (steer_to, ahead) = Bug::follow(side, &clear);
                self.reactive.drive(obs, &clear, steer_to, ahead)
            }
        }
    }

    fn name(&self) -> String {
        "bug".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, Outcome};
    use crate::oracle::follow::tests::{fly, u_trap};
    use crate::world::generate::Knobs;
    use crate::world::EnvKind;

    /// The dead end that holds the reactive rule (oracle's test): the Bug
    /// controller, on the same observations, follows the U's wall out and
    /// round to the goal, ideal and px4-like alike.
    #[test]
    fn bug_escapes_the_u_trap_that_holds_the_reactive_rule() {
        let (world, spec) = u_trap();
        for preset in [
            crate::realism::Preset::Ideal,
            crate::realism::Preset::Px4Like,
        ] {
            let cfg = EnvConfig::default()
                .with_realism_preset(Some(preset))
                .unwrap();
            let mut env = Env::paper(cfg.clone(), &[EnvKind::I], Knobs::default()).unwrap();
            let (r, _) = fly(&mut env, &mut Reactive::for_env(&cfg), &world, &spec);
            assert_ne!(
                r,
                Outcome::Success,
                "{preset:?}: the trap should hold the reactive rule"
            );
            let (b, flown) = fly(&mut env, &mut Bug::for_env(&cfg), &world, &spec);
            assert_eq!(b, Outcome::Success, "{preset:?}: flown {flown} m");
        }
    }
}
