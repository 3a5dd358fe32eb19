//! Learning. The three algorithms ([`frsvg0`], [`rsvg0`], [`ddpg`]) each
//! read top to bottom in their own file: knobs, networks, one update, when
//! it happens. They share the networks and the halves of an update
//! ([`agent`]), the history replay ([`replay`]), and the harness: the
//! training loop ([`train`]), the environment workers (`workers`),
//! checkpoints (`checkpoint`), progress and metrics ([`progress`],
//! [`metrics`]), and the errors ([`error`]).

pub mod agent;
mod checkpoint;
pub mod ddpg;
pub mod error;
pub mod frsvg0;
pub mod metrics;
pub mod progress;
pub mod replay;
pub mod rsvg0;
pub mod train;
mod workers;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::env::EnvConfig;
use crate::error::InputError;
use crate::policy::net::NetConfig;
use agent::{ActorCritic, Losses, UpdateConfig};
use replay::Replay;

pub use error::LearnError;
pub use train::{train, Progress, TrainSummary};

/// What distinguishes one algorithm from another: its nets, its actor, and
/// when and from what it updates. `rng()` hands out a fresh generator per
/// update (derived from the training seed and a counter).
pub trait Algorithm: Send {
    /// "frsvg0", "rsvg0" or "ddpg".
    fn name(&self) -> &'static str;
    /// LSTM nets fed the history (true) or feed-forward nets (false).
    fn recurrent(&self) -> bool;
    /// Stochastic reparameterised actor (true) or deterministic (false).
    fn stochastic(&self) -> bool;
    /// Std of the Gaussian noise added to a deterministic actor's action.
    fn exploration_noise(&self) -> f32 {
        0.0
    }
    /// Called after `steps` more environment steps (default: no update).
    fn after_steps(
        &mut self,
        _ac: &mut ActorCritic,
        _replay: &Replay,
        _steps: usize,
        _rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        Ok(vec![])
    }
    /// Environment steps counted towards the next update (checkpointed, so
    /// that a resumed run updates when the uninterrupted one would).
    fn pending_steps(&self) -> usize {
        0
    }
    /// Restores what [`Algorithm::pending_steps`] reported.
    fn set_pending_steps(&mut self, _steps: usize) {}
    /// Called after an episode was stored (default: no update).
    fn after_episode(
        &mut self,
        _ac: &mut ActorCritic,
        _replay: &Replay,
        _rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        Ok(vec![])
    }
}

/// When FRSVG(0) and DDPG update: once every `every` environment steps,
/// counted over all workers; the count carries across calls (and
/// checkpoints), so steps that do not fill a period wait for the next.
#[derive(Debug, Clone)]
pub struct StepSchedule {
    every: usize,
    pending: usize,
}

impl StepSchedule {
    /// A schedule with no steps pending (`every` 0 counts as 1).
    pub fn new(every: usize) -> Self {
        StepSchedule {
            every: every.max(1),
            pending: 0,
        }
    }

    /// Counts `steps` more environment steps; returns the updates now due.
    pub fn due(&mut self, steps: usize) -> usize {
        self.pending += steps;
        let n = self.pending / self.every;
        self.pending %= self.every;
        n
    }

    /// Steps counted since the last update.
    pub fn pending(&self) -> usize {
        self.pending
    }

    /// Restores a checkpointed [`StepSchedule::pending`].
    pub fn set_pending(&mut self, steps: usize) {
        self.pending = steps;
    }
}

/// The algorithms `train --algo` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// The paper's Fast Recurrent SVG(0).
    Frsvg0,
    /// Recurrent SVG(0), episode-end updates.
    Rsvg0,
    /// Feed-forward DDPG.
    Ddpg,
}

impl std::str::FromStr for Algo {
    type Err = InputError;
    fn from_str(s: &str) -> Result<Self, InputError> {
        match s.to_ascii_lowercase().as_str() {
            "frsvg0" => Ok(Algo::Frsvg0),
            "rsvg0" => Ok(Algo::Rsvg0),
            "ddpg" => Ok(Algo::Ddpg),
            _ => Err(InputError::invalid(
                "--algo",
                format!("unknown algorithm {s:?}: expected frsvg0, rsvg0 or ddpg"),
            )),
        }
    }
}

impl Algo {
    /// Its lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Frsvg0 => "frsvg0",
            Algo::Rsvg0 => "rsvg0",
            Algo::Ddpg => "ddpg",
        }
    }
}

/// A curriculum stage: easier worlds until an episode count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage {
    /// The stage lasts while fewer episodes than this have finished.
    pub until_episode: u64,
    /// Obstacle density multiplier.
    #[serde(default = "one")]
    pub density: f32,
    /// Area multiplier (missions shrink with its square root).
    #[serde(default = "one")]
    pub scale: f32,
    /// Episode time limit, s (default: the env's).
    #[serde(default)]
    pub max_time_s: Option<f32>,
}

fn one() -> f32 {
    1.0
}

/// Everything `navbridge train` reads (a TOML file; every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Algorithm.
    pub algo: Algo,
    /// Training seed: weights, episodes, noise.
    pub seed: u64,
    /// Episodes to train (in total, counting resumed runs).
    pub episodes: u64,
    /// Network preset: default, small or paper.
    pub preset: String,
    /// Environments, comma separated (each episode draws one).
    pub envs: String,
    /// Environments stepped in lockstep (one batched actor step for all).
    pub workers: usize,
    /// Threads that step them.
    pub threads: usize,
    /// Replay capacity, steps.
    pub replay_capacity_steps: usize,
    /// No updates before the replay holds this many steps.
    pub warmup_steps: usize,
    /// Checkpoint after every this many finished episodes.
    pub checkpoint_every_episodes: u64,
    /// Episodes per environment of the evaluation run at the end (0: none).
    pub eval_episodes: usize,
    /// Curriculum stages, in order; after the last, the full task.
    pub curriculum: Vec<Stage>,
    /// Environment constants.
    pub env: EnvConfig,
    /// The shared update's hyperparameters.
    pub update: UpdateConfig,
    /// FRSVG(0) knobs.
    pub frsvg0: frsvg0::Config,
    /// RSVG(0) knobs.
    pub rsvg0: rsvg0::Config,
    /// DDPG knobs.
    pub ddpg: ddpg::Config,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            algo: Algo::Frsvg0,
            seed: 0,
            episodes: 3000,
            preset: "default".into(),
            envs: "I,II,III,IV".into(),
            workers: 8,
            threads: 2,
            replay_capacity_steps: 200_000,
            warmup_steps: 2_000,
            checkpoint_every_episodes: 50,
            eval_episodes: 0,
            curriculum: vec![],
            env: EnvConfig::default(),
            update: UpdateConfig::default(),
            frsvg0: frsvg0::Config::default(),
            rsvg0: rsvg0::Config::default(),
            ddpg: ddpg::Config::default(),
        }
    }
}

impl TrainConfig {
    /// The network sizes for this algorithm.
    pub fn net(&self) -> Result<NetConfig, InputError> {
        NetConfig::preset(&self.preset, self.algo != Algo::Ddpg).ok_or_else(|| {
            InputError::invalid(
                "preset",
                format!(
                    "unknown preset {:?}: expected default, small or paper",
                    self.preset
                ),
            )
        })
    }

    /// The algorithm object.
    pub fn algorithm(&self) -> Box<dyn Algorithm> {
        match self.algo {
            Algo::Frsvg0 => Box::new(frsvg0::Frsvg0::new(self.frsvg0.clone())),
            Algo::Rsvg0 => Box::new(rsvg0::Rsvg0::new(self.rsvg0.clone())),
            Algo::Ddpg => Box::new(ddpg::Ddpg::new(self.ddpg.clone())),
        }
    }

    /// Checks values that would make training meaningless.
    pub fn validated(self) -> Result<Self, InputError> {
        let env = self.env.clone().validated()?;
        self.net()?;
        crate::world::EnvKind::parse_list(&self.envs)?;
        let pos = |what: &str, v: usize| {
            if v == 0 {
                Err(InputError::invalid(what, "must be at least 1"))
            } else {
                Ok(())
            }
        };
        pos("workers", self.workers)?;
        pos("threads", self.threads)?;
        pos("replay_capacity_steps", self.replay_capacity_steps)?;
        pos("frsvg0.batch", self.frsvg0.batch)?;
        pos("frsvg0.window", self.frsvg0.window)?;
        pos("frsvg0.update_every", self.frsvg0.update_every)?;
        pos("rsvg0.batch", self.rsvg0.batch)?;
        pos("ddpg.batch", self.ddpg.batch)?;
        pos("ddpg.update_every", self.ddpg.update_every)?;
        if self.episodes == 0 {
            return Err(InputError::invalid("episodes", "must be at least 1"));
        }
        let u = &self.update;
        if !(0.0..=1.0).contains(&u.gamma)
            || !(0.0..=1.0).contains(&u.tau)
            || u.actor_lr <= 0.0
            || u.critic_lr <= 0.0
        {
            return Err(InputError::invalid(
                "update",
                "gamma and tau must be in [0, 1], learning rates positive",
            ));
        }
        let mut last = 0;
        for (i, s) in self.curriculum.iter().enumerate() {
            if s.until_episode <= last && i > 0 {
                return Err(InputError::invalid(
                    format!("curriculum[{i}].until_episode"),
                    "must increase",
                ));
            }
            last = s.until_episode;
            crate::world::generate::Knobs {
                density: s.density,
                scale: s.scale,
            }
            .validated()?;
            if let Some(t) = s.max_time_s {
                if !(t.is_finite() && t > 0.0) {
                    return Err(InputError::invalid(
                        format!("curriculum[{i}].max_time_s"),
                        "must be positive",
                    ));
                }
            }
        }
        Ok(TrainConfig { env, ..self })
    }
}
