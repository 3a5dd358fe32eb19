//! The no-progress rule, the one place it is defined: a flight that has not
//! come [`PROGRESS_M`] closer to its goal than its best so far has been
//! stalled since its last best. `fly` holds once that has lasted
//! `--no-progress-after` (vehicle time, [`NO_PROGRESS_AFTER_S`] by
//! default); `eval` records each episode's longest stall, so the harness's
//! rates can be read under the wire's rule (docs/deploy.md, "Give-up rules").

/// What counts as progress: this much closer than the best so far, m.
pub const PROGRESS_M: f32 = 1.0;
/// `fly`'s default give-up time, vehicle seconds.
pub const NO_PROGRESS_AFTER_S: f32 = 60.0;
/// `fly`'s default give-up time with `--escape`, vehicle seconds: the
/// mapper takes over after 20 s of stall ([`crate::escape::ESCAPE_AFTER_S`])
/// and its detour round a dead end comes no closer for a while. On the
/// tuning seeds (eval seed 7, px4-like) 60 s would keep 64.6 of the
/// escape's 75.1 % arrivals, 120 s keeps 74.0 % (docs/deploy.md, "The
/// mapper's escape").
pub const ESCAPING_NO_PROGRESS_AFTER_S: f32 = 120.0;

/// The best distance so far and when it was reached.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Progress {
    best: Option<(f32, f32)>,
}

impl Progress {
    /// Forgets the best (a new goal).
    pub fn restart(&mut self) {
        self.best = None;
    }

    /// The best distance so far, m (`None` before the first call).
    pub fn best_m(&self) -> Option<f32> {
        self.best.map(|(best, _)| best)
    }

    /// Seconds stalled at time `t_s`, `distance_m` from the goal: 0 when
    /// this is a new best by at least [`PROGRESS_M`] (or the first call).
    pub fn stalled_s(&mut self, t_s: f32, distance_m: f32) -> f32 {
        match self.best {
            Some((best, at)) if distance_m > best - PROGRESS_M => t_s - at,
            _ => {
                self.best = Some((distance_m, t_s));
                0.0
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stall_counts_from_the_last_metre_of_progress() {
        let mut p = Progress::default();
        assert_eq!(p.stalled_s(0.0, 50.0), 0.0);
        assert_eq!(p.stalled_s(10.0, 49.5), 10.0, "half a metre is no progress");
        assert_eq!(p.stalled_s(20.0, 60.0), 20.0, "backing off is none either");
        assert_eq!(
            p.stalled_s(25.0, 48.9),
            0.0,
            "a metre closer than the best is"
        );
        assert_eq!(p.stalled_s(30.0, 48.5), 5.0);
        p.restart();
        assert_eq!(p.stalled_s(31.0, 48.5), 0.0);
    }
}
