//! DDPG (Lillicrap et al. 2016): feed-forward actor and critic that see
//! only the current observation (no memory), a deterministic actor
//! a = tanh(mu(o)) explored with Gaussian noise, and the same replay and
//! update as the recurrent agents with windows of one step.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::learn::agent::{ActorCritic, Losses};
use crate::learn::replay::Replay;
use crate::learn::{Algorithm, WindowSchedule};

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

/// The algorithm's state.
#[derive(Debug, Clone)]
pub struct Ddpg {
    noise_std: f32,
    schedule: WindowSchedule,
}

impl Ddpg {
    /// From its config: windows of one step, no burn-in.
    pub fn new(cfg: Config) -> Self {
        Ddpg {
            noise_std: cfg.noise_std,
            schedule: WindowSchedule::new(cfg.update_every, cfg.batch, 1, 0),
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
        self.noise_std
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
