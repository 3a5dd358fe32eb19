//! The non-sparse reward of the paper's eq. 8-11 plus terminal rewards.
//! docs/reward.md explains each term and our reading where the paper is
//! ambiguous (eq. 10 as printed is a constant).

use serde::{Deserialize, Serialize};

/// Every constant of the reward. Paper values where it gives them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Eq. 8's epsilon: reward per metre of progress towards the goal.
    pub transfer_gain: f32,
    /// Eq. 9's lambda: obstacle penalty at zero range.
    pub obstacle_gain: f32,
    /// Eq. 9's sigma: decay of the obstacle penalty with the nearest range, 1/m.
    pub obstacle_decay_per_m: f32,
    /// Eq. 10's alpha: the speed penalty at top speed next to an obstacle
    /// (paper Table II: 0.5, ablation 3.0).
    pub speed_gain: f32,
    /// Eq. 10's beta: how sharply the speed penalty grows towards top speed, s/m.
    pub speed_decay_s_per_m: f32,
    /// r_safe: reward when the forward beam sees free space (paper: 0.2).
    pub safe_reward: f32,
    /// The forward beam counts as free at or beyond this range, m.
    pub safe_range_m: f32,
    /// r_step: added every step (paper: -0.5; ablation 0.0).
    pub step_reward: f32,
    /// Added on reaching the goal.
    pub success_reward: f32,
    /// Added on a collision.
    pub collision_reward: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            transfer_gain: 1.0,
            obstacle_gain: 1.0,
            obstacle_decay_per_m: 0.5,
            speed_gain: 0.5,
            speed_decay_s_per_m: 1.0,
            safe_reward: 0.2,
            safe_range_m: 10.0,
            step_reward: -0.5,
            success_reward: 100.0,
            collision_reward: -100.0,
        }
    }
}

/// The terms of one step's reward, kept apart for logging and ablations.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct RewardTerms {
    /// Eq. 8.
    pub transfer: f32,
    /// Eq. 9.
    pub obstacle: f32,
    /// Eq. 10 (our reading).
    pub speed: f32,
    /// r_safe.
    pub safe: f32,
    /// r_step.
    pub step: f32,
    /// Success or collision reward, 0 otherwise.
    pub terminal: f32,
}

impl RewardTerms {
    /// Eq. 11 plus the terminal reward.
    pub fn total(&self) -> f32 {
        self.transfer + self.obstacle + self.speed + self.safe + self.step + self.terminal
    }
}

/// What the reward needs to know about one step.
#[derive(Debug, Clone, Copy)]
pub struct StepFacts {
    /// Distance to the goal before the step, m.
    pub prev_goal_distance_m: f32,
    /// Distance to the goal after the step, m.
    pub goal_distance_m: f32,
    /// The nearest beam reading after the step, m.
    pub min_range_m: f32,
    /// The forward beam's reading after the step, m.
    pub forward_range_m: f32,
    /// The sensor's maximum range, m.
    pub max_range_m: f32,
    /// Horizontal speed after the step, m/s.
    pub speed_mps: f32,
    /// The vehicle's top speed, m/s.
    pub max_speed_mps: f32,
    /// The step reached the goal.
    pub success: bool,
    /// The step ended in a collision.
    pub collision: bool,
}

impl RewardConfig {
    /// The reward of one step.
    pub fn terms(&self, f: &StepFacts) -> RewardTerms {
        let proximity = (1.0 - f.min_range_m / f.max_range_m).clamp(0.0, 1.0);
        RewardTerms {
            transfer: self.transfer_gain * (f.prev_goal_distance_m - f.goal_distance_m),
            obstacle: -self.obstacle_gain * (-self.obstacle_decay_per_m * f.min_range_m).exp(),
            speed: -self.speed_gain
                * (self.speed_decay_s_per_m * (f.speed_mps - f.max_speed_mps)).exp()
                * proximity,
            safe: if f.forward_range_m >= self.safe_range_m.min(f.max_range_m) {
                self.safe_reward
            } else {
                0.0
            },
            step: self.step_reward,
            terminal: if f.collision {
                self.collision_reward
            } else if f.success {
                self.success_reward
            } else {
                0.0
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts() -> StepFacts {
        StepFacts {
            prev_goal_distance_m: 100.0,
            goal_distance_m: 97.0,
            min_range_m: 10.0,
            forward_range_m: 10.0,
            max_range_m: 10.0,
            speed_mps: 3.0,
            max_speed_mps: 3.0,
            success: false,
            collision: false,
        }
    }

    #[test]
    fn progress_in_the_open_pays() {
        let r = RewardConfig::default().terms(&facts());
        assert!((r.transfer - 3.0).abs() < 1e-6);
        assert_eq!(r.speed, 0.0);
        assert_eq!(r.safe, 0.2);
        assert_eq!(r.step, -0.5);
        assert!(r.total() > 2.5);
    }

    #[test]
    fn speeding_next_to_an_obstacle_costs() {
        let c = RewardConfig::default();
        let near_fast = c.terms(&StepFacts {
            min_range_m: 1.0,
            forward_range_m: 1.0,
            ..facts()
        });
        let near_slow = c.terms(&StepFacts {
            min_range_m: 1.0,
            forward_range_m: 1.0,
            speed_mps: 0.5,
            ..facts()
        });
        assert!(near_fast.speed < near_slow.speed);
        assert!(near_fast.obstacle < c.terms(&facts()).obstacle);
        assert_eq!(near_fast.safe, 0.0);
        let crash = c.terms(&StepFacts {
            collision: true,
            success: true,
            ..facts()
        });
        assert_eq!(crash.terminal, -100.0);
    }
}
