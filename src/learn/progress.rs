//! Reporting while training runs: the metrics rows (one per finished
//! episode, flushed to `metrics.csv` with the learning curve), the rolling
//! window of recent outcomes, and the [`Progress`] the caller's progress bar
//! sees. Nothing here feeds back into learning.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::env::Outcome;
use crate::error::InputError;
use crate::learn::agent::Losses;
use crate::learn::checkpoint::Counters;
use crate::learn::metrics::{self, EpisodeRow};
use crate::learn::workers::Flown;

/// Episodes the rolling rates and mean return cover.
const RECENT: usize = 100;

/// What the progress callback sees.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    /// Finished episodes.
    pub episodes: u64,
    /// Target episodes.
    pub target_episodes: u64,
    /// Environment steps.
    pub env_steps: u64,
    /// Updates.
    pub updates: u64,
    /// Environment steps per second over this run.
    pub steps_per_s: f64,
    /// Success rate over the last 100 episodes.
    pub success_rate: f64,
    /// Collision rate over the last 100 episodes.
    pub collision_rate: f64,
    /// Mean return over the last 100 episodes.
    pub mean_return: f64,
    /// Latest losses.
    pub losses: Losses,
    /// Curriculum stage.
    pub stage: usize,
}

/// Adds an episode's outcome and return to the rolling window.
pub(crate) fn remember(recent: &mut Vec<(Outcome, f32)>, outcome: Outcome, ret: f32) {
    recent.push((outcome, ret));
    if recent.len() > RECENT {
        recent.remove(0);
    }
}

/// Metrics rows waiting for the next flush, and this run's clock.
pub(crate) struct Reporter {
    csv: PathBuf,
    curve: PathBuf,
    title: &'static str,
    rows: Vec<EpisodeRow>,
    started: Instant,
    wall_before: f64,
    steps_before: u64,
}

impl Reporter {
    /// Starts the clock for a run that continues from `c`.
    pub fn new(out: &Path, title: &'static str, c: &Counters) -> Self {
        Reporter {
            csv: out.join("metrics.csv"),
            curve: out.join("learning_curve.png"),
            title,
            rows: Vec::new(),
            started: Instant::now(),
            wall_before: c.wall_s,
            steps_before: c.env_steps,
        }
    }

    /// Wall time of the whole run, resumed parts included, s.
    pub fn wall_s(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// Queues the row of an episode that just finished.
    pub fn row(
        &mut self,
        c: &Counters,
        updates: u64,
        flown: &Flown,
        outcome: Outcome,
        losses: Losses,
    ) {
        self.rows.push(EpisodeRow {
            episode: c.episodes,
            env_steps: c.env_steps,
            updates,
            wall_s: self.wall_s(),
            stage: flown.stage,
            env: flown.env.clone(),
            outcome,
            steps: flown.steps,
            return_: flown.ret,
            losses,
            demo: flown.demo,
        });
    }

    /// The progress after the latest finished episodes.
    pub fn progress(&self, c: &Counters, target: u64, losses: Losses, stage: usize) -> Progress {
        let n = c.recent.len().max(1) as f64;
        let rate = |o: Outcome| c.recent.iter().filter(|r| r.0 == o).count() as f64 / n;
        Progress {
            episodes: c.episodes,
            target_episodes: target,
            env_steps: c.env_steps,
            updates: c.updates,
            steps_per_s: (c.env_steps - self.steps_before) as f64
                / self.started.elapsed().as_secs_f64().max(1e-9),
            success_rate: rate(Outcome::Success),
            collision_rate: rate(Outcome::Collision),
            mean_return: c.recent.iter().map(|r| r.1 as f64).sum::<f64>() / n,
            losses,
            stage,
        }
    }

    /// Appends the queued rows to `metrics.csv`.
    pub fn flush(&mut self) -> Result<(), InputError> {
        metrics::append(&self.csv, &self.rows)?;
        self.rows.clear();
        Ok(())
    }

    /// Redraws the learning curve from `metrics.csv`.
    pub fn plot(&self) -> Result<(), InputError> {
        metrics::plot_curve(&self.csv, &self.curve, self.title)
    }
}
