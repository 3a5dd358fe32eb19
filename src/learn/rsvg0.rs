//! RSVG(0) (Heess et al. 2015) as the paper describes it: the same
//! recurrent networks as FRSVG(0), but parameters change only after an
//! episode has ended, and each update backpropagates through whole
//! episodes drawn from the replay (no windows, no burn-in). Read top to
//! bottom: its knobs, its networks, and when it updates on what (the
//! update itself, the same for the three algorithms, is
//! [`ActorCritic::update`]).

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::learn::agent::{ActorCritic, Losses};
use crate::learn::replay::Replay;
use crate::learn::Algorithm;

/// RSVG(0)'s own knobs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Whole episodes per minibatch.
    pub batch: usize,
    /// Updates after each finished episode.
    pub updates_per_episode: usize,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            batch: 8,
            updates_per_episode: 4,
        }
    }
}

/// Networks: actor pi(h, nu) = tanh(mu(h) + sigma(h) nu) and critic
/// Q(h, a), both with an LSTM over the history; target copies pi' and Q'
/// (built by [`ActorCritic::new`]).
#[derive(Debug, Clone)]
pub struct Rsvg0 {
    cfg: Config,
}

impl Rsvg0 {
    /// From its config.
    pub fn new(cfg: Config) -> Self {
        Rsvg0 { cfg }
    }
}

impl Algorithm for Rsvg0 {
    fn name(&self) -> &'static str {
        "rsvg0"
    }

    fn recurrent(&self) -> bool {
        true
    }

    fn stochastic(&self) -> bool {
        true
    }

    /// After each finished episode, `updates_per_episode` updates, each from
    /// episodes drawn uniformly from the replay.
    fn after_episode(
        &mut self,
        ac: &mut ActorCritic,
        replay: &Replay,
        rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        (0..self.cfg.updates_per_episode)
            .map(|_| {
                let mut r = rng();
                let batch = replay.sample_episodes(self.cfg.batch, &mut r)?;
                ac.update(&batch, &mut r)
            })
            .collect()
    }
}
