//! FRSVG(0), the paper's Algorithm 1: a recurrent stochastic actor and a
//! recurrent critic, updated online while episodes run. Read top to
//! bottom: its knobs, its networks, one update, and when updates happen.
//! The harness around it (workers, replay, checkpoints, metrics) is in
//! [`train`](super::train) and shared with the other algorithms.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::learn::agent::{ActorCritic, Losses};
use crate::learn::replay::{Batch, Replay};
use crate::learn::{Algorithm, StepSchedule};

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

/// Networks: actor pi(h, nu) = tanh(mu(h) + sigma(h) nu) and critic
/// Q(h, a), both with an LSTM over the history h_t = (o_0, a_0, .., o_t);
/// target copies pi' and Q' (built by [`ActorCritic::new`]).
#[derive(Debug, Clone)]
pub struct Frsvg0 {
    cfg: Config,
    schedule: StepSchedule,
}

impl Frsvg0 {
    /// From its config.
    pub fn new(cfg: Config) -> Self {
        Frsvg0 {
            schedule: StepSchedule::new(cfg.update_every),
            cfg,
        }
    }
}

/// One update from a batch of N history windows of T steps, each after a
/// burn-in that only rebuilds the LSTM state (noise nu ~ N(0, I)).
pub fn update(
    ac: &mut ActorCritic,
    batch: &Batch,
    rng: &mut impl Rng,
) -> candle_core::Result<Losses> {
    // y_t = r_t + gamma (1 - terminal_t) Q'(h_{t+1}, pi'(h_{t+1}, nu))
    let y = ac.td_targets(batch, rng)?;
    // critic: minimise 1/(N T) sum (y_t - Q(h_t, a_t))^2, BPTT over the window
    let critic = ac.critic_step(batch, &y)?;
    // actor: ascend 1/(N T) sum dQ(h_t, a)/da|a=pi(h_t, nu) dpi/dtheta, BPTT
    let (actor, log_std) = ac.actor_step(batch, &critic, rng)?;
    // targets: w' <- tau w + (1 - tau) w'
    ac.track_targets()?;
    Ok(Losses {
        critic: critic.loss,
        actor,
        q_mean: critic.q_mean,
        log_std,
    })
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

    /// Every k environment steps (counted over all workers), one update
    /// from windows drawn uniformly from the replay.
    fn after_steps(
        &mut self,
        ac: &mut ActorCritic,
        replay: &Replay,
        steps: usize,
        rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        let c = &self.cfg;
        (0..self.schedule.due(steps))
            .map(|_| {
                let mut r = rng();
                let batch = replay.sample_windows(c.batch, c.window, c.burn_in, &mut r)?;
                update(ac, &batch, &mut r)
            })
            .collect()
    }

    fn pending_steps(&self) -> usize {
        self.schedule.pending()
    }

    fn set_pending_steps(&mut self, steps: usize) {
        self.schedule.set_pending(steps);
    }
}
