//! FRSVG(0), the paper's Algorithm 1: a recurrent stochastic actor and a
//! recurrent critic, updated online while episodes run. Every
//! `update_every` environment steps, `batch` history windows of `window`
//! steps (each after up to `burn_in` steps that rebuild its LSTM state) are
//! drawn from the replay and one update is made:
//!
//! ```text
//! y_t   = r_t + gamma (1 - terminal_t) Q'(h_{t+1}, pi'(h_{t+1}, nu))
//! critic: minimise 1/(N T) sum (y_t - Q(h_t, a_t))^2            (BPTT)
//! actor:  ascend  1/(N T) sum dQ(h_t, a)/da|a=pi(h_t, nu) dpi/dtheta (BPTT)
//! targets: w' <- tau w + (1 - tau) w'
//! ```

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::learn::agent::{ActorCritic, Losses};
use crate::learn::replay::Replay;
use crate::learn::{Algorithm, WindowSchedule};

/// FRSVG(0)'s own knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Windows per minibatch (N).
    pub batch: usize,
    /// Steps per window that carry a loss (T).
    pub window: usize,
    /// Steps before each window that only rebuild the recurrent state.
    pub burn_in: usize,
    /// Environment steps between updates (k).
    pub update_every: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            batch: 32,
            window: 16,
            burn_in: 8,
            update_every: 16,
        }
    }
}

/// The algorithm's state between calls.
#[derive(Debug, Clone)]
pub struct Frsvg0 {
    schedule: WindowSchedule,
}

impl Frsvg0 {
    /// From its config.
    pub fn new(cfg: Config) -> Self {
        Frsvg0 {
            schedule: WindowSchedule::new(cfg.update_every, cfg.batch, cfg.window, cfg.burn_in),
        }
    }
}

impl Algorithm for Frsvg0 {
    fn name(&self) -> &'static str {
        "frsvg0"
    }

    fn recurrent(&self) -> bool {
        true
    }

    fn stochastic(&self) -> bool {
        true
    }

    fn after_steps(
        &mut self,
        ac: &mut ActorCritic,
        replay: &Replay,
        steps: usize,
        rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        self.schedule.after_steps(ac, replay, steps, rng)
    }
}
