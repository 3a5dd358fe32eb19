//! DDPG (Lillicrap et al. 2016): feed-forward actor and critic that see
//! only the current observation (no memory), a deterministic actor
//! explored with Gaussian noise, and the same replay as the recurrent
//! agents with windows of one step. Read top to bottom: its knobs, its
//! networks, and when it updates on what (the update itself, the same for
//! the three algorithms, is [`ActorCritic::update`]).

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::learn::agent::{ActorCritic, Losses};
use crate::learn::replay::Replay;
use crate::learn::{Algorithm, StepSchedule};

/// DDPG's own knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Transitions per minibatch.
    pub batch: usize,
    /// Environment steps between updates.
    pub update_every: usize,
    /// Standard deviation of the exploration noise added to tanh(mu).
    pub noise_std: f32,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            batch: 64,
            update_every: 4,
            noise_std: 0.3,
        }
    }
}

/// Networks: actor mu(o) = tanh(.) (acting adds N(0, noise_std^2) noise,
/// clamped to [-1, 1]) and critic Q(o, a), both feed-forward; target
/// copies mu' and Q' (built by [`ActorCritic::new`]).
#[derive(Debug, Clone)]
pub struct Ddpg {
    cfg: Config,
    schedule: StepSchedule,
}

impl Ddpg {
    /// From its config.
    pub fn new(cfg: Config) -> Self {
        Ddpg {
            schedule: StepSchedule::new(cfg.update_every),
            cfg,
        }
    }
}

impl Algorithm for Ddpg {
    fn name(&self) -> &'static str {
        "ddpg"
    }

    fn recurrent(&self) -> bool {
        false
    }

    fn stochastic(&self) -> bool {
        false
    }

    fn exploration_noise(&self) -> f32 {
        self.cfg.noise_std
    }

    /// Every `update_every` environment steps (counted over all workers),
    /// one update from transitions drawn uniformly from the replay
    /// (windows of one step, no burn-in).
    fn after_steps(
        &mut self,
        ac: &mut ActorCritic,
        replay: &Replay,
        steps: usize,
        rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        (0..self.schedule.due(steps))
            .map(|_| {
                let mut r = rng();
                let batch = replay.sample_windows(self.cfg.batch, 1, 0, &mut r)?;
                ac.update(&batch, &mut r)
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
