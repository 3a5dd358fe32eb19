//! The networks (candle): a recurrent actor and a recurrent critic, each
//! with its own trunk, and their feed-forward variants for DDPG.
//!
//! ```text
//! actor:  [o_t, a_{t-1}] -> FC -> relu -> FC -> relu -> LSTM -> mu, log_std
//!         a_t = tanh(mu + sigma * nu),  nu ~ N(0, I)     (reparameterised)
//! critic: [o_t, a_{t-1}] -> FC -> relu -> FC -> relu -> LSTM -> z_t
//!         Q(h_t, a_t) = FC(relu(FC([z_t, a_t])))
//! ```
//!
//! The critic's action joins after its LSTM: the recurrent state summarises
//! the history h_t = (o_t, a_{t-1}, o_{t-1}, ...) and the head scores any
//! action against it. So one pass of the trunk over a replayed window gives
//! Q(h_t, a) both for the stored action (critic loss) and for the policy's
//! action (actor loss), without feeding the policy's actions back into the
//! history. Feed-forward nets (DDPG) replace the LSTM with a third FC layer
//! and see only o_t.
//!
//! Parameter names follow PyTorch (`fc1.weight`, `lstm.weight_ih_l0`,
//! gates ordered i, f, g, o), so a saved actor loads into an equivalent
//! `torch.nn` module.

use candle_core::{DType, Device, Result, Tensor, D};
use candle_nn::{Init, Linear, Module, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::observation::Layout;

/// Width of the action.
pub const ACT_DIM: usize = 3;

/// Bounds of the actor's log standard deviation.
pub const LOG_STD_MIN: f64 = -5.0;
/// See [`LOG_STD_MIN`].
pub const LOG_STD_MAX: f64 = 1.0;

/// How the LSTM of a window runs in training (`[update] lstm`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LstmKernel {
    /// candle's ops, one small op at a time (~12 per step): today's path.
    #[default]
    Candle,
    /// The hand-written recurrence ([`lstm_kernel`](super::lstm_kernel))
    /// as one candle op with its own backward (equal to the candle path
    /// within float rounding, tested; not bit for bit).
    Fused,
}

impl LstmKernel {
    /// Whether this is the default (configs and cards leave it out).
    pub fn is_candle(&self) -> bool {
        *self == LstmKernel::Candle
    }
}

/// Sizes of one network; recorded in the policy card.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// Preset name ("default", "small", "paper" or "custom").
    pub preset: String,
    /// Observation width: the first `obs_dim` floats of the observation,
    /// its layout's ([`Layout::width`]).
    pub obs_dim: usize,
    /// Action width (must be [`ACT_DIM`]).
    pub act_dim: usize,
    /// First fully connected layer.
    pub fc1: usize,
    /// Second fully connected layer.
    pub fc2: usize,
    /// LSTM hidden size (or the third FC layer when not recurrent).
    pub core: usize,
    /// LSTM (true) or a plain FC layer (false, DDPG).
    pub recurrent: bool,
    /// Whether the previous action is part of the input (the history h_t).
    pub prev_action_input: bool,
}

impl NetConfig {
    /// A named preset: `default` (128/128/LSTM 128: fits 2-core training),
    /// `small` (64/64/LSTM 64), `paper` (500/400/LSTM 400), reading
    /// observation layout 1 (see [`NetConfig::reading`]).
    pub fn preset(name: &str, recurrent: bool) -> Option<Self> {
        let (fc1, fc2, core) = match name {
            "default" => (128, 128, 128),
            "small" => (64, 64, 64),
            "paper" => (500, 400, 400),
            _ => return None,
        };
        Some(NetConfig {
            preset: name.to_string(),
            obs_dim: Layout::Goal.width(),
            act_dim: ACT_DIM,
            fc1,
            fc2,
            core,
            recurrent,
            prev_action_input: recurrent,
        })
    }

    /// The same sizes reading observation `layout`.
    pub fn reading(self, layout: Layout) -> Self {
        NetConfig {
            obs_dim: layout.width(),
            ..self
        }
    }

    /// Width of the per-step input.
    pub fn input_dim(&self) -> usize {
        self.obs_dim
            + if self.prev_action_input {
                self.act_dim
            } else {
                0
            }
    }

    /// Number of parameters of the actor.
    pub fn actor_parameters(&self) -> usize {
        let core = if self.recurrent {
            4 * self.core * (self.fc2 + self.core) + 8 * self.core
        } else {
            self.core * self.fc2 + self.core
        };
        (self.input_dim() + 1) * self.fc1
            + (self.fc1 + 1) * self.fc2
            + core
            + 2 * (self.core + 1) * self.act_dim
    }

    /// The names and shapes of the actor's tensors, as stored in a policy file.
    pub fn actor_shapes(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = vec![
            ("fc1.weight".to_string(), vec![self.fc1, self.input_dim()]),
            ("fc1.bias".to_string(), vec![self.fc1]),
            ("fc2.weight".to_string(), vec![self.fc2, self.fc1]),
            ("fc2.bias".to_string(), vec![self.fc2]),
        ];
        if self.recurrent {
            v.push(("lstm.weight_ih_l0".into(), vec![4 * self.core, self.fc2]));
            v.push(("lstm.weight_hh_l0".into(), vec![4 * self.core, self.core]));
            v.push(("lstm.bias_ih_l0".into(), vec![4 * self.core]));
            v.push(("lstm.bias_hh_l0".into(), vec![4 * self.core]));
        } else {
            v.push(("fc3.weight".into(), vec![self.core, self.fc2]));
            v.push(("fc3.bias".into(), vec![self.core]));
        }
        v.push(("mu.weight".into(), vec![self.act_dim, self.core]));
        v.push(("mu.bias".into(), vec![self.act_dim]));
        v.push(("log_std.weight".into(), vec![self.act_dim, self.core]));
        v.push(("log_std.bias".into(), vec![self.act_dim]));
        v
    }
}

fn head(vb: VarBuilder, inp: usize, out: usize, scale: f64, bias: f64) -> Result<Linear> {
    let w = vb.get_with_hints(
        (out, inp),
        "weight",
        Init::Uniform {
            lo: -scale,
            up: scale,
        },
    )?;
    let b = vb.get_with_hints(out, "bias", Init::Const(bias))?;
    Ok(Linear::new(w, Some(b)))
}

/// One LSTM layer with PyTorch's parameter layout. The input projection of
/// a whole window is one matrix product; only `h W_hh^T` runs per step.
#[derive(Debug, Clone)]
pub struct Lstm {
    w_ih: Tensor,
    w_hh: Tensor,
    w_hh_t: Tensor,
    b_ih: Tensor,
    b_hh: Tensor,
    hidden: usize,
    kernel: LstmKernel,
}

/// The recurrent state (h, c), each `[batch, hidden]`.
#[derive(Debug, Clone)]
pub struct LstmState {
    /// Output.
    pub h: Tensor,
    /// Cell.
    pub c: Tensor,
}

impl LstmState {
    /// A zero state for `batch` sequences.
    pub fn zeros(batch: usize, hidden: usize, device: &Device) -> Result<Self> {
        let z = Tensor::zeros((batch, hidden), DType::F32, device)?;
        Ok(LstmState { h: z.clone(), c: z })
    }

    /// The same values, cut from the graph that made them.
    pub fn detach(&self) -> Self {
        LstmState {
            h: self.h.detach(),
            c: self.c.detach(),
        }
    }
}

impl Lstm {
    fn new(vb: VarBuilder, inp: usize, hidden: usize) -> Result<Self> {
        let k = 1.0 / (hidden as f64).sqrt();
        let u = Init::Uniform { lo: -k, up: k };
        let w_ih = vb.get_with_hints((4 * hidden, inp), "weight_ih_l0", u)?;
        let w_hh = vb.get_with_hints((4 * hidden, hidden), "weight_hh_l0", u)?;
        // Forget-gate bias 1 (Jozefowicz et al. 2015): remember by default.
        let b_ih = vb.get_with_hints(4 * hidden, "bias_ih_l0", Init::Const(0.0))?;
        let b_hh = vb.get_with_hints(4 * hidden, "bias_hh_l0", Init::Const(0.0))?;
        Ok(Lstm {
            w_ih,
            // A view of the var: it follows optimiser steps.
            w_hh_t: w_hh.t()?,
            w_hh,
            b_ih,
            b_hh,
            hidden,
            kernel: LstmKernel::Candle,
        })
    }

    /// Sets the forget-gate part of `bias_ih_l0` to 1 in a freshly made var set.
    pub(crate) fn forget_bias_init(hidden: usize) -> Vec<f32> {
        let mut b = vec![0.0f32; 4 * hidden];
        b[hidden..2 * hidden].iter_mut().for_each(|v| *v = 1.0);
        b
    }

    /// One step from a pre-projected input `xw` (`[batch, 4 hidden]`).
    fn step(&self, xw: &Tensor, s: &LstmState) -> Result<LstmState> {
        let gates = (xw + s.h.matmul(&self.w_hh_t)?)?;
        let sig = candle_nn::ops::sigmoid(&gates)?;
        let h = self.hidden;
        let i = sig.narrow(1, 0, h)?;
        let f = sig.narrow(1, h, h)?;
        let o = sig.narrow(1, 3 * h, h)?;
        let g = gates.narrow(1, 2 * h, h)?.tanh()?;
        let c = ((f * &s.c)? + (i * g)?)?;
        let hh = (o * c.tanh()?)?;
        Ok(LstmState { h: hh, c })
    }

    /// Runs a window `x` (`[batch, steps, in]`) from `state` (zero when
    /// `None`); the state is cut from the graph after the first
    /// `detach_after` steps (burn-in: no gradient flows into them). Returns
    /// outputs `[batch, steps, hidden]`.
    fn seq(
        &self,
        x: &Tensor,
        state: Option<LstmState>,
        detach_after: usize,
    ) -> Result<(Tensor, LstmState)> {
        let (b, t, inp) = x.dims3()?;
        let xw = x
            .reshape((b * t, inp))?
            .matmul(&self.w_ih.t()?)?
            .broadcast_add(&(&self.b_ih + &self.b_hh)?)?
            .reshape((b, t, 4 * self.hidden))?;
        let mut s = match state {
            None if self.kernel == LstmKernel::Fused && t > 0 => {
                return self.fused_seq(&xw, detach_after)
            }
            None => LstmState::zeros(b, self.hidden, x.device())?,
            Some(s) => s,
        };
        let mut out = Vec::with_capacity(t);
        for k in 0..t {
            if k == detach_after && k > 0 {
                s = s.detach();
            }
            s = self.step(&xw.narrow(1, k, 1)?.squeeze(1)?, &s)?;
            out.push(s.h.clone());
        }
        Ok((Tensor::stack(&out, 1)?, s))
    }

    /// [`Lstm::seq`] from a zero state as one hand-written op.
    fn fused_seq(&self, xw: &Tensor, detach_after: usize) -> Result<(Tensor, LstmState)> {
        let (h, t) = (self.hidden, xw.dim(1)?);
        let op = crate::policy::lstm_op::LstmOp::new(h, detach_after);
        let hc = xw.contiguous()?.apply_op2(&self.w_hh, op)?;
        let last = hc.narrow(1, t - 1, 1)?.squeeze(1)?;
        let state = LstmState {
            h: last.narrow(1, 0, h)?,
            c: last.narrow(1, h, h)?,
        };
        Ok((hc.narrow(2, 0, h)?, state))
    }
}

/// The part after the two FC layers: an LSTM or a third FC layer.
#[derive(Debug, Clone)]
enum Core {
    Lstm(Lstm),
    Dense(Linear),
}

/// The shared trunk shape: FC -> FC -> core.
#[derive(Debug, Clone)]
struct Trunk {
    fc1: Linear,
    fc2: Linear,
    core: Core,
}

impl Trunk {
    fn new(vb: &VarBuilder, cfg: &NetConfig) -> Result<Self> {
        let fc1 = candle_nn::linear(cfg.input_dim(), cfg.fc1, vb.pp("fc1"))?;
        let fc2 = candle_nn::linear(cfg.fc1, cfg.fc2, vb.pp("fc2"))?;
        let core = if cfg.recurrent {
            Core::Lstm(Lstm::new(vb.pp("lstm"), cfg.fc2, cfg.core)?)
        } else {
            Core::Dense(candle_nn::linear(cfg.fc2, cfg.core, vb.pp("fc3"))?)
        };
        Ok(Trunk { fc1, fc2, core })
    }

    fn set_lstm_kernel(&mut self, kernel: LstmKernel) {
        if let Core::Lstm(l) = &mut self.core {
            l.kernel = kernel;
        }
    }

    fn seq(
        &self,
        x: &Tensor,
        state: Option<LstmState>,
        detach_after: usize,
    ) -> Result<(Tensor, Option<LstmState>)> {
        let z = self.fc2.forward(&self.fc1.forward(x)?.relu()?)?.relu()?;
        match &self.core {
            Core::Lstm(l) => {
                let (out, s) = l.seq(&z, state, detach_after)?;
                Ok((out, Some(s)))
            }
            Core::Dense(fc3) => Ok((fc3.forward(&z)?.relu()?, None)),
        }
    }
}

/// The actor's outputs over a window.
#[derive(Debug, Clone)]
pub struct ActorOut {
    /// Pre-squash mean, `[batch, steps, act]`.
    pub mu: Tensor,
    /// Log standard deviation, clamped, `[batch, steps, act]`.
    pub log_std: Tensor,
    /// The recurrent state after the last step.
    pub state: Option<LstmState>,
}

impl ActorOut {
    /// The reparameterised action tanh(mu + sigma * nu) and, when asked, its
    /// log-density (summed over channels, `[batch, steps]`).
    pub fn sample(&self, nu: &Tensor, with_log_prob: bool) -> Result<(Tensor, Option<Tensor>)> {
        let u = (&self.mu + (self.log_std.exp()? * nu)?)?;
        let a = u.tanh()?;
        if !with_log_prob {
            return Ok((a, None));
        }
        let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let gauss = ((nu.sqr()? * -0.5)? - &self.log_std)?.affine(1.0, -half_log_2pi)?;
        let squash = (a.sqr()?.affine(-1.0, 1.0 + 1e-6)?).log()?;
        Ok((a, Some((gauss - squash)?.sum(D::Minus1)?)))
    }

    /// The deterministic (mean) action tanh(mu).
    pub fn mean_action(&self) -> Result<Tensor> {
        self.mu.tanh()
    }
}

/// The actor network.
#[derive(Debug, Clone)]
pub struct Actor {
    trunk: Trunk,
    mu: Linear,
    log_std: Linear,
    cfg: NetConfig,
}

impl Actor {
    /// Builds (or loads, depending on `vb`) an actor.
    pub fn new(vb: VarBuilder, cfg: &NetConfig) -> Result<Self> {
        Ok(Actor {
            trunk: Trunk::new(&vb, cfg)?,
            mu: head(vb.pp("mu"), cfg.core, cfg.act_dim, 3e-3, 0.0)?,
            log_std: head(vb.pp("log_std"), cfg.core, cfg.act_dim, 3e-3, -0.5)?,
            cfg: cfg.clone(),
        })
    }

    /// Runs its LSTM (if any) with `kernel` from now on.
    pub fn set_lstm_kernel(&mut self, kernel: LstmKernel) {
        self.trunk.set_lstm_kernel(kernel);
    }

    /// Sizes.
    pub fn config(&self) -> &NetConfig {
        &self.cfg
    }

    /// Runs a window of inputs `[batch, steps, input_dim]`.
    pub fn seq(
        &self,
        x: &Tensor,
        state: Option<LstmState>,
        detach_after: usize,
    ) -> Result<ActorOut> {
        let (z, state) = self.trunk.seq(x, state, detach_after)?;
        let mu = self.mu.forward(&z)?;
        let log_std = self.log_std.forward(&z)?.clamp(LOG_STD_MIN, LOG_STD_MAX)?;
        Ok(ActorOut { mu, log_std, state })
    }

    /// One step for a batch of inputs `[batch, input_dim]`.
    pub fn step(&self, x: &Tensor, state: Option<LstmState>) -> Result<ActorOut> {
        self.seq(&x.unsqueeze(1)?, state, 0)
    }
}

/// The critic network.
#[derive(Debug, Clone)]
pub struct Critic {
    trunk: Trunk,
    q1: Linear,
    q2: Linear,
}

impl Critic {
    /// Builds a critic.
    pub fn new(vb: VarBuilder, cfg: &NetConfig) -> Result<Self> {
        Ok(Critic {
            trunk: Trunk::new(&vb, cfg)?,
            q1: candle_nn::linear(cfg.core + cfg.act_dim, cfg.core, vb.pp("q1"))?,
            q2: head(vb.pp("q2"), cfg.core, 1, 3e-3, 0.0)?,
        })
    }

    /// Runs its LSTM (if any) with `kernel` from now on.
    pub fn set_lstm_kernel(&mut self, kernel: LstmKernel) {
        self.trunk.set_lstm_kernel(kernel);
    }

    /// The history features z_t of a window `[batch, steps, input_dim]`.
    pub fn features(&self, x: &Tensor, detach_after: usize) -> Result<Tensor> {
        Ok(self.trunk.seq(x, None, detach_after)?.0)
    }

    /// Q(z_t, a_t) for features `[batch, steps, core]` and actions
    /// `[batch, steps, act]`: `[batch, steps]`.
    pub fn q(&self, z: &Tensor, a: &Tensor) -> Result<Tensor> {
        let za = Tensor::cat(&[z, a], D::Minus1)?;
        self.q2
            .forward(&self.q1.forward(&za)?.relu()?)?
            .squeeze(D::Minus1)
    }
}

/// Builds the per-step input `[o_t, a_{t-1}]` (or `o_t` alone) for a window:
/// `obs` `[batch, steps, obs_dim]`, `prev` `[batch, steps, act]`.
pub fn inputs(cfg: &NetConfig, obs: &Tensor, prev: &Tensor) -> Result<Tensor> {
    if cfg.prev_action_input {
        Tensor::cat(&[obs, prev], D::Minus1)
    } else {
        Ok(obs.clone())
    }
}
