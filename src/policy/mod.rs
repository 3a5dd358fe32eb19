//! Learned policies: the networks ([`net`]), the frozen file ([`file`]),
//! and [`Policy`], the one inference type that `eval`, `demo` and `fly` use.
//!
//! Inference is built from plain (detached) tensors read from the file, so
//! that carrying the LSTM state from step to step never keeps a graph alive.
//! The state is carried across `act` calls and cleared only by `reset`.
//! Candle is told to use one thread (see `main.rs`): batch-1 steps are
//! slower with more.

pub mod file;
pub mod net;
pub mod reference;

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

use crate::controller::Controller;
use crate::observation::Observation;
use crate::vehicle::Action;
pub use file::{PolicyCard, PolicyError};
use net::{Actor, LstmState, NetConfig, ACT_DIM};

/// A frozen actor that flies: carries its LSTM state and its previous
/// action from step to step and acts with the mean action tanh(mu).
#[derive(Debug, Clone)]
pub struct Policy {
    actor: Actor,
    card: PolicyCard,
    state: Option<LstmState>,
    prev: Action,
    name: String,
}

impl Policy {
    /// Loads and checks `NAME.safetensors` + `NAME.json`.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let (card, tensors) = file::load(path)?;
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
            card,
            state: None,
            prev: [0.0; ACT_DIM],
            name,
        })
    }

    /// The card.
    pub fn card(&self) -> &PolicyCard {
        &self.card
    }

    /// Network sizes.
    pub fn network(&self) -> &NetConfig {
        &self.card.network
    }

    /// One step: the mean action for `obs` given the carried history.
    pub fn try_act(&mut self, obs: &Observation) -> Result<Action, PolicyError> {
        let cfg = self.actor.config();
        let mut x: Vec<f32> = obs.0.to_vec();
        if cfg.prev_action_input {
            x.extend_from_slice(&self.prev);
        }
        let n = x.len();
        let x = Tensor::from_vec(x, (1, n), &Device::Cpu)?;
        let out = self.actor.step(&x, self.state.take())?;
        self.state = out.state.as_ref().map(LstmState::detach);
        let a: Vec<f32> = out.mean_action()?.flatten_all()?.to_vec1()?;
        let action = [a[0], a[1], a[2]];
        self.prev = action;
        Ok(action)
    }
}

impl Controller for Policy {
    fn reset(&mut self) {
        self.state = None;
        self.prev = [0.0; ACT_DIM];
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

    fn name(&self) -> String {
        self.name.clone()
    }
}
