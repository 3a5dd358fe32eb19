//! Learned policies: the networks ([`net`]), the frozen file ([`file`])
//! with its card's record of where the weights came from ([`lineage`]),
//! and [`Policy`], the one inference type that `eval`, `demo` and `fly` use.
//!
//! Inference is built from plain (detached) tensors read from the file, so
//! that carrying the LSTM state from step to step never keeps a graph alive.
//! The state is carried across `act` calls and cleared by `reset`, or
//! within the card's memory horizon ([`memory`]).
//! Candle is told to use one thread (see `main.rs`): batch-1 steps are
//! slower with more.

pub mod file;
pub mod lineage;
pub mod lstm_kernel;
pub(crate) mod lstm_op;
pub mod memory;
pub mod net;
pub mod reference;

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use rand::Rng;
use rand_distr::StandardNormal;

use crate::controller::Controller;
use crate::observation::Observation;
use crate::vehicle::Action;
pub use file::{PolicyCard, PolicyError};
use memory::Memory;
use net::{Actor, NetConfig, ACT_DIM};

/// Where the bundled FRSVG(0) lives in the repository; its bytes are built
/// into the binary, so `fly` on a companion computer flies it from any
/// working directory, and reports name it by this path.
pub const BUNDLED_PATH: &str = "policies/frsvg0.safetensors";
const BUNDLED_WEIGHTS: &[u8] = include_bytes!("../../policies/frsvg0.safetensors");
const BUNDLED_CARD: &str = include_str!("../../policies/frsvg0.json");

/// How a policy turns its output distribution into an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Execution {
    /// The mean action tanh(mu): the same history always gives the same action.
    #[default]
    Mean,
    /// A sample tanh(mu + sigma * nu), nu ~ N(0, I), as in training (the
    /// paper's pi(h, nu)). The noise is seeded per episode
    /// ([`Controller::seed_episode`]), so evaluations stay reproducible.
    Sample,
}

impl std::fmt::Display for Execution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Execution::Mean => "mean",
            Execution::Sample => "sample",
        })
    }
}

impl std::str::FromStr for Execution {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "mean" => Ok(Execution::Mean),
            "sample" => Ok(Execution::Sample),
            other => Err(format!(
                "unknown execution {other:?}: expected `mean` or `sample`"
            )),
        }
    }
}

/// A frozen actor that flies: carries its LSTM state (within the card's
/// `memory_steps`, [`memory`]) and its previous action from step to step,
/// and acts with the mean action tanh(mu), or with a seeded sample of its
/// distribution ([`Execution::Sample`]).
#[derive(Debug, Clone)]
pub struct Policy {
    actor: Actor,
    card: PolicyCard,
    memory: Memory,
    prev: Action,
    name: String,
    execution: Execution,
    noise: rand_chacha::ChaCha8Rng,
}

impl Policy {
    /// Loads and checks `NAME.safetensors` + `NAME.json`.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let (card, tensors) = file::load(path)?;
        Self::from_tensors(card, tensors)
    }

    /// The bundled FRSVG(0) ([`BUNDLED_PATH`]), as built into this binary,
    /// with every check [`Policy::load`] makes.
    pub fn bundled() -> Result<Self, PolicyError> {
        let weights = Path::new(BUNDLED_PATH);
        let card = file::parse_card(BUNDLED_CARD, &file::card_path(weights))?;
        let (card, tensors) = file::from_bytes(card, BUNDLED_WEIGHTS, weights.to_path_buf())?;
        Self::from_tensors(card, tensors)
    }

    /// A policy from a card and the actor's tensors (detached copies are taken).
    pub fn from_tensors(
        card: PolicyCard,
        tensors: HashMap<String, Tensor>,
    ) -> Result<Self, PolicyError> {
        let tensors: HashMap<String, Tensor> = tensors
            .into_iter()
            .map(|(k, v)| Ok((k, v.detach().copy()?)))
            .collect::<Result<_, candle_core::Error>>()?;
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
        let actor = Actor::new(vb, &card.network)?;
        let name = card.algorithm.clone();
        Ok(Policy {
            actor,
            memory: Memory::new(card.memory_steps),
            card,
            prev: [0.0; ACT_DIM],
            name,
            execution: Execution::Mean,
            noise: crate::seed::execution_noise(0),
        })
    }

    /// The same policy acting per `execution`.
    pub fn with_execution(mut self, execution: Execution) -> Self {
        self.execution = execution;
        self
    }

    /// The same policy remembering at most `steps` steps (None: the whole
    /// episode), whatever its card says; for probes such as `eval
    /// --memory-steps`. The card records the horizon it flies with.
    pub fn with_memory_steps(mut self, steps: Option<usize>) -> Self {
        self.memory = Memory::new(steps);
        self.card.memory_steps = steps;
        self
    }

    /// How this policy acts.
    pub fn execution(&self) -> Execution {
        self.execution
    }

    /// The card.
    pub fn card(&self) -> &PolicyCard {
        &self.card
    }

    /// Network sizes.
    pub fn network(&self) -> &NetConfig {
        &self.card.network
    }

    /// One step: the action for `obs` given the carried history.
    pub fn try_act(&mut self, obs: &Observation) -> Result<Action, PolicyError> {
        let cfg = self.actor.config();
        let mut x: Vec<f32> = obs.0[..cfg.obs_dim].to_vec();
        if cfg.prev_action_input {
            x.extend_from_slice(&self.prev);
        }
        let n = x.len();
        let x = Tensor::from_vec(x, (1, n), &Device::Cpu)?;
        let out = self.memory.step(&self.actor, &x, &[false])?;
        let a = match self.execution {
            Execution::Mean => out.mean_action()?,
            Execution::Sample => {
                let nu: Vec<f32> = (0..ACT_DIM)
                    .map(|_| self.noise.sample::<f32, _>(StandardNormal))
                    .collect();
                let nu = Tensor::from_vec(nu, out.mu.shape(), &Device::Cpu)?;
                out.sample(&nu, false)?.0
            }
        };
        let a: Vec<f32> = a.flatten_all()?.to_vec1()?;
        let action = [a[0], a[1], a[2]];
        self.prev = action;
        Ok(action)
    }
}

impl Controller for Policy {
    fn reset(&mut self) {
        self.memory.clear();
        self.prev = [0.0; ACT_DIM];
    }

    fn seed_episode(&mut self, seed: u64) {
        self.noise = crate::seed::execution_noise(seed);
    }

    fn act(&mut self, obs: &Observation) -> Action {
        match self.try_act(obs) {
            Ok(a) => a,
            Err(e) => {
                // Only a bug can get here (shapes were checked at load):
                // hover rather than fly blind.
                tracing::error!("policy step failed: {e}; hovering");
                [0.0, -1.0, 0.0]
            }
        }
    }

    /// A labeller's next input carries the flown action, not its own.
    fn flown(&mut self, action: &Action) {
        self.prev = *action;
    }

    fn name(&self) -> String {
        let mut name = self.name.clone();
        if self.execution == Execution::Sample {
            name.push_str(" (sampled)");
        }
        if let Some(m) = self.memory.horizon() {
            name.push_str(&format!(" (memory {m} steps)"));
        }
        name
    }
}
