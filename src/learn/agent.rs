//! The actor-critic update that FRSVG(0), RSVG(0) and DDPG share: online
//! and target networks, the TD target with its terminal mask, the critic's
//! regression, the actor's ascent of dQ/da through its (reparameterised)
//! action, BPTT through whatever window the batch holds, Adam, and the soft
//! target update. What differs between the three algorithms is which nets
//! (recurrent or not), which actor (stochastic or deterministic), and when
//! and from what the update is called; that lives in their own files.

use std::collections::HashMap;

use candle_core::{backprop::GradStore, DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::learn::native::{self, Layout, Native};
use crate::learn::replay::Batch;
use crate::policy::net::{inputs, Actor, Critic, Lstm, LstmKernel, NetConfig};

/// Hyperparameters of the update (paper values as defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UpdateConfig {
    /// Discount gamma (paper: 0.99).
    pub gamma: f32,
    /// Soft target update rate tau (paper: 0.001).
    pub tau: f64,
    /// Adam learning rate of the actor (paper: 1e-4).
    pub actor_lr: f64,
    /// Adam learning rate of the critic (paper: 1e-3).
    pub critic_lr: f64,
    /// Critic L2 weight decay, coupled (added to the gradient, as PyTorch's
    /// Adam `weight_decay` and the paper's DDPG lineage do; paper: 1e-2).
    pub critic_weight_decay: f64,
    /// Entropy bonus alpha on the actor and in the target (not in the
    /// paper; 0 = off).
    pub entropy_coef: f32,
    /// Clip each network's gradient to this global norm (0 = off).
    pub grad_clip: f64,
    /// Rewards are multiplied by this before the TD target (1 = paper).
    pub reward_scale: f32,
    /// How the LSTMs run over a window: `candle` (default) or `fused`
    /// (hand-written recurrence; docs/learning.md). Left out of configs
    /// and cards when `candle`.
    #[serde(skip_serializing_if = "LstmKernel::is_candle")]
    pub lstm: LstmKernel,
    /// What runs the FRSVG(0) / RSVG(0) update: `candle` (default) or
    /// `native` (hand-written, docs/learning.md). Left out of configs and
    /// cards when `candle`.
    #[serde(skip_serializing_if = "Engine::is_candle")]
    pub engine: Engine,
    /// The actor does not step for the first this many updates (the critic
    /// and the targets do), so that a fresh critic beside a loaded actor
    /// (`init_policy`) learns its values before its gradient moves it.
    /// 0 = off; left out of configs and cards when 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub actor_delay_updates: u64,
    /// Weight beta of a behaviour-cloning anchor on the actor, as in
    /// TD3+BC (Fujimoto and Gu, 2021): beta times the masked mean of
    /// ||pi(h_t, nu) - a_t||^2 over the replayed actions a_t is added to the
    /// actor's loss, so that it moves only where its critic has data (a
    /// fine-tuned actor otherwise follows the critic's extrapolation).
    /// 0 = off; left out of configs and cards when 0.
    #[serde(skip_serializing_if = "is_zero_f32")]
    pub bc_coef: f32,
    /// Rate of a Polyak average of the actor's weights, kept after every
    /// update (avg <- rate * online + (1 - rate) * avg; about 1 / rate
    /// updates of memory). When set, the average, not the online actor, is
    /// what validation flies and a run ships: the online actor swings
    /// between candidates (docs/learning.md, "Averaged actor"). Training is
    /// unchanged (nothing reads the average). 0 = off; left out of configs
    /// and cards when 0.
    #[serde(skip_serializing_if = "is_zero_f64")]
    pub actor_average_rate: f64,
}

fn is_zero_f64(x: &f64) -> bool {
    *x == 0.0
}

fn is_zero_f32(x: &f32) -> bool {
    *x == 0.0
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// What runs an update (`[update] engine`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// candle's autograd graph (with `lstm`'s LSTM): today's path.
    #[default]
    Candle,
    /// The whole update by hand on flat buffers
    /// ([`native`](crate::learn::native)); recurrent stochastic nets only
    /// (FRSVG(0), RSVG(0)). Equal to candle within float rounding, not bit
    /// for bit.
    Native,
}

impl Engine {
    /// Whether this is the default (configs and cards leave it out).
    pub fn is_candle(&self) -> bool {
        *self == Engine::Candle
    }
}

impl Default for UpdateConfig {
    fn default() -> Self {
        UpdateConfig {
            gamma: 0.99,
            tau: 0.001,
            actor_lr: 1e-4,
            critic_lr: 1e-3,
            critic_weight_decay: 1e-2,
            entropy_coef: 0.0,
            grad_clip: 10.0,
            reward_scale: 1.0,
            lstm: LstmKernel::Candle,
            engine: Engine::Candle,
            actor_delay_updates: 0,
            bc_coef: 0.0,
            actor_average_rate: 0.0,
        }
    }
}

/// What one update measured.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Losses {
    /// Mean squared TD error.
    pub critic: f32,
    /// -mean Q(h, pi(h)) (+ entropy term).
    pub actor: f32,
    /// Mean Q of the stored actions.
    pub q_mean: f32,
    /// Mean log standard deviation of the actor (0 for deterministic).
    pub log_std: f32,
}

/// Adam with coupled L2 decay; its moments are saved in checkpoints.
#[derive(Debug)]
pub struct Adam {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    step: u64,
    lr: f64,
    weight_decay: f64,
}

impl Adam {
    const B1: f64 = 0.9;
    const B2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    fn new(map: &VarMap, lr: f64, weight_decay: f64) -> candle_core::Result<Self> {
        let vars = named_vars(map);
        let m = vars
            .iter()
            .map(|(_, v)| v.zeros_like())
            .collect::<candle_core::Result<Vec<_>>>()?;
        let v = m.clone();
        Ok(Adam {
            vars,
            m,
            v,
            step: 0,
            lr,
            weight_decay,
        })
    }

    fn apply(&mut self, grads: &GradStore, clip: f64) -> candle_core::Result<()> {
        self.step += 1;
        let mut gs = Vec::with_capacity(self.vars.len());
        let mut sq = 0.0f64;
        for (_, var) in &self.vars {
            let g = match grads.get(var.as_tensor()) {
                Some(g) => g.clone(),
                None => var.zeros_like()?,
            };
            if clip > 0.0 {
                sq += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
            }
            gs.push(g);
        }
        let scale = if clip > 0.0 && sq.sqrt() > clip {
            clip / sq.sqrt()
        } else {
            1.0
        };
        let bc1 = 1.0 - Self::B1.powi(self.step as i32);
        let bc2 = 1.0 - Self::B2.powi(self.step as i32);
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let mut g = gs[i].affine(scale, 0.0)?;
            if self.weight_decay > 0.0 {
                g = (g + var.as_tensor().affine(self.weight_decay, 0.0)?)?;
            }
            self.m[i] = ((&self.m[i] * Self::B1)? + (&g * (1.0 - Self::B1))?)?;
            self.v[i] = ((&self.v[i] * Self::B2)? + (g.sqr()? * (1.0 - Self::B2))?)?;
            let mhat = (&self.m[i] / bc1)?;
            let denom = ((&self.v[i] / bc2)?.sqrt()? + Self::EPS)?;
            let next = (var.as_tensor() - (mhat / denom)?.affine(self.lr, 0.0)?)?;
            var.set(&next)?;
        }
        Ok(())
    }

    fn state(&self, prefix: &str, out: &mut HashMap<String, Tensor>) {
        for (i, (n, _)) in self.vars.iter().enumerate() {
            out.insert(format!("{prefix}.m.{n}"), self.m[i].clone());
            out.insert(format!("{prefix}.v.{n}"), self.v[i].clone());
        }
    }

    fn restore(
        &mut self,
        prefix: &str,
        t: &HashMap<String, Tensor>,
        step: u64,
    ) -> candle_core::Result<()> {
        for (i, (n, _)) in self.vars.iter().enumerate() {
            let get = |k: String| {
                t.get(&k)
                    .cloned()
                    .ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks {k}")))
            };
            self.m[i] = get(format!("{prefix}.m.{n}"))?;
            self.v[i] = get(format!("{prefix}.v.{n}"))?;
        }
        self.step = step;
        Ok(())
    }
}

/// A var map's variables sorted by name (HashMap order is not stable).
fn named_vars(map: &VarMap) -> Vec<(String, Var)> {
    let data = map.data().lock().expect("var map lock");
    let mut v: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Copies of a var map's current values.
pub fn snapshot(map: &VarMap) -> candle_core::Result<HashMap<String, Tensor>> {
    named_vars(map)
        .into_iter()
        .map(|(k, v)| Ok((k, v.as_tensor().detach().copy()?)))
        .collect()
}

fn set_all(
    map: &VarMap,
    values: &HashMap<String, Tensor>,
    prefix: &str,
) -> candle_core::Result<()> {
    for (k, var) in named_vars(map) {
        let key = format!("{prefix}{k}");
        let t = values
            .get(&key)
            .ok_or_else(|| candle_core::Error::Msg(format!("checkpoint lacks {key}")))?;
        var.set(t)?;
    }
    Ok(())
}

/// target <- tau * online + (1 - tau) * target.
fn soft_update(online: &VarMap, target: &VarMap, tau: f64) -> candle_core::Result<()> {
    let t = named_vars(target);
    for ((_, o), (_, tv)) in named_vars(online).iter().zip(&t) {
        let next = ((o.as_tensor() * tau)? + (tv.as_tensor() * (1.0 - tau))?)?;
        tv.set(&next)?;
    }
    Ok(())
}

/// Draws every parameter from `rng` (candle's CPU device cannot be
/// seeded): PyTorch's defaults (U(+-1/sqrt(fan_in)) for linear layers,
/// U(+-1/sqrt(hidden)) for the LSTM), small output heads (U(+-3e-3)),
/// forget-gate bias 1, log-std bias -0.5.
fn init_params(map: &VarMap, cfg: &NetConfig, rng: &mut impl Rng) -> candle_core::Result<()> {
    let vars = named_vars(map);
    let fan_in: HashMap<String, usize> = vars
        .iter()
        .filter(|(k, _)| k.ends_with(".weight"))
        .map(|(k, v)| (k.trim_end_matches(".weight").to_string(), v.dims()[1]))
        .collect();
    for (k, v) in &vars {
        let n = v.elem_count();
        let layer = k.rsplit_once('.').map(|x| x.0).unwrap_or("");
        let head = ["mu", "log_std", "q2"].contains(&layer);
        let uniform = |rng: &mut dyn rand::RngCore, b: f32| -> Vec<f32> {
            (0..n).map(|_| rng.random_range(-b..=b)).collect()
        };
        let values: Vec<f32> = if layer == "lstm" {
            if k.contains("bias_ih") {
                Lstm::forget_bias_init(cfg.core)
            } else if k.contains("bias") {
                vec![0.0; n]
            } else {
                uniform(rng, 1.0 / (cfg.core as f32).sqrt())
            }
        } else if head {
            match (k.ends_with(".bias"), layer) {
                (true, "log_std") => vec![-0.5; n],
                (true, _) => vec![0.0; n],
                (false, _) => uniform(rng, 3e-3),
            }
        } else {
            let f = fan_in.get(layer).copied().unwrap_or(1).max(1);
            uniform(rng, 1.0 / (f as f32).sqrt())
        };
        v.set(&Tensor::from_vec(values, v.shape(), &Device::Cpu)?)?;
    }
    Ok(())
}

/// Standard normal noise of a shape, from `rng`.
pub fn normal(rng: &mut impl Rng, shape: &[usize]) -> candle_core::Result<Tensor> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect();
    Tensor::from_vec(v, shape, &Device::Cpu)
}

/// What the critic's half of an update leaves for the actor's half.
#[derive(Debug)]
pub struct CriticStep {
    /// Its loss before the step.
    pub loss: f32,
    /// Mean Q of the stored actions before the step.
    pub q_mean: f32,
    /// The history features z_t (detached).
    features: Tensor,
}

/// Online and target actor and critic, their optimisers, and the halves of
/// an update (each algorithm's file puts them together).
pub struct ActorCritic {
    /// Network sizes (the same for all four).
    pub net: NetConfig,
    /// Stochastic actor (SVG) or deterministic (DDPG).
    pub stochastic: bool,
    /// Hyperparameters.
    pub cfg: UpdateConfig,
    actor_vars: VarMap,
    critic_vars: VarMap,
    target_actor_vars: VarMap,
    target_critic_vars: VarMap,
    /// The online actor.
    pub actor: Actor,
    critic: Critic,
    target_actor: Actor,
    target_critic: Critic,
    opt_actor: Adam,
    opt_critic: Adam,
    /// The hand-written update's state when `engine = "native"`.
    native: Option<Native>,
    /// The Polyak average of the actor when `actor_average_rate` > 0.
    average_actor_vars: Option<VarMap>,
    /// Updates made.
    pub updates: u64,
}

impl ActorCritic {
    /// Fresh networks with weights drawn from `seed`; targets start equal
    /// to the online nets (a soft update with tau = 1).
    pub fn new(
        net: &NetConfig,
        stochastic: bool,
        cfg: UpdateConfig,
        seed: u64,
    ) -> candle_core::Result<Self> {
        let dev = Device::Cpu;
        let mut rng = crate::seed::network_init(seed);
        let build_a = |m: &VarMap| Actor::new(VarBuilder::from_varmap(m, DType::F32, &dev), net);
        let build_c = |m: &VarMap| Critic::new(VarBuilder::from_varmap(m, DType::F32, &dev), net);
        let (av, cv, tav, tcv) = (VarMap::new(), VarMap::new(), VarMap::new(), VarMap::new());
        let (mut actor, mut target_actor) = (build_a(&av)?, build_a(&tav)?);
        let (mut critic, mut target_critic) = (build_c(&cv)?, build_c(&tcv)?);
        for a in [&mut actor, &mut target_actor] {
            a.set_lstm_kernel(cfg.lstm);
        }
        for c in [&mut critic, &mut target_critic] {
            c.set_lstm_kernel(cfg.lstm);
        }
        init_params(&av, net, &mut rng)?;
        init_params(&cv, net, &mut rng)?;
        soft_update(&av, &tav, 1.0)?;
        soft_update(&cv, &tcv, 1.0)?;
        let opt_actor = Adam::new(&av, cfg.actor_lr, 0.0)?;
        let opt_critic = Adam::new(&cv, cfg.critic_lr, cfg.critic_weight_decay)?;
        let average_actor_vars = if cfg.actor_average_rate > 0.0 {
            let avg = VarMap::new();
            build_a(&avg)?;
            soft_update(&av, &avg, 1.0)?;
            Some(avg)
        } else {
            None
        };
        let mut ac = ActorCritic {
            net: net.clone(),
            stochastic,
            cfg,
            actor_vars: av,
            critic_vars: cv,
            target_actor_vars: tav,
            target_critic_vars: tcv,
            actor,
            critic,
            target_actor,
            target_critic,
            opt_actor,
            opt_critic,
            native: None,
            average_actor_vars,
            updates: 0,
        };
        ac.native = ac.build_native()?;
        Ok(ac)
    }

    /// The native update's state from the current vars and optimisers
    /// (`None` unless `engine = "native"`).
    fn build_native(&self) -> candle_core::Result<Option<Native>> {
        if self.cfg.engine != Engine::Native {
            return Ok(None);
        }
        if !(self.net.recurrent && self.stochastic) {
            candle_core::bail!("engine = \"native\" runs recurrent stochastic nets only");
        }
        let (av, cv) = (named_vars(&self.actor_vars), named_vars(&self.critic_vars));
        let (al, cl) = (Layout::of(&av), Layout::of(&cv));
        let w = native::Weights {
            actor: al.read(&av)?,
            critic: cl.read(&cv)?,
            target_actor: al.read(&named_vars(&self.target_actor_vars))?,
            target_critic: cl.read(&named_vars(&self.target_critic_vars))?,
        };
        let adam = |o: &Adam, l: &Layout| -> candle_core::Result<native::Adam> {
            let m = l.read_tensors(o.m.iter().cloned())?;
            let v = l.read_tensors(o.v.iter().cloned())?;
            Ok(native::Adam::new(m, v, o.step, o.lr, o.weight_decay))
        };
        let opts = (adam(&self.opt_actor, &al)?, adam(&self.opt_critic, &cl)?);
        Ok(Some(Native::new(&self.net, &self.cfg, (al, cl), w, opts)))
    }

    /// Threads of the native update (1 or 2, the same result; bench and
    /// tests). No effect on the candle engine.
    pub fn set_native_threads(&mut self, threads: usize) {
        if let Some(n) = &mut self.native {
            n.set_threads(threads);
        }
    }

    /// A whole FRSVG(0) / RSVG(0) update by the native engine, or `None`
    /// when the engine is candle (the caller runs the candle halves).
    pub fn native_update(
        &mut self,
        batch: &Batch,
        rng: &mut impl Rng,
    ) -> candle_core::Result<Option<Losses>> {
        let step_actor = self.actor_steps();
        let Some(n) = &mut self.native else {
            return Ok(None);
        };
        let losses = n.update(batch, rng, step_actor)?;
        n.write_back([
            &named_vars(&self.actor_vars),
            &named_vars(&self.critic_vars),
            &named_vars(&self.target_actor_vars),
            &named_vars(&self.target_critic_vars),
        ])?;
        self.track_average()?;
        self.updates += 1;
        Ok(Some(losses))
    }

    /// Whether this update steps the actor (after `actor_delay_updates`).
    fn actor_steps(&self) -> bool {
        self.updates >= self.cfg.actor_delay_updates
    }

    /// Starts the actor and its target from a policy file's weights
    /// (fine-tuning); the critic keeps its fresh weights.
    pub fn load_actor(&mut self, t: &HashMap<String, Tensor>) -> candle_core::Result<()> {
        let names: Vec<String> = named_vars(&self.actor_vars)
            .into_iter()
            .map(|(k, _)| k)
            .collect();
        if let Some(extra) = t.keys().find(|k| !names.contains(k)) {
            candle_core::bail!("the actor has no tensor {extra}");
        }
        set_all(&self.actor_vars, t, "")?;
        set_all(&self.target_actor_vars, t, "")?;
        if let Some(avg) = &self.average_actor_vars {
            set_all(avg, t, "")?;
        }
        let threads = self.native.as_ref().map(Native::threads);
        self.native = self.build_native()?;
        if let Some(t) = threads {
            self.set_native_threads(t);
        }
        Ok(())
    }

    /// The online actor's current weights.
    pub fn actor_tensors(&self) -> candle_core::Result<HashMap<String, Tensor>> {
        snapshot(&self.actor_vars)
    }

    /// The weights a run validates and ships: the actor's average when
    /// `actor_average_rate` > 0, else the online actor's.
    pub fn shipped_actor_tensors(&self) -> candle_core::Result<HashMap<String, Tensor>> {
        snapshot(self.average_actor_vars.as_ref().unwrap_or(&self.actor_vars))
    }

    /// The critic's variable names, sorted.
    pub fn critic_var_names(&self) -> Vec<String> {
        named_vars(&self.critic_vars)
            .into_iter()
            .map(|(k, _)| k)
            .collect()
    }

    /// Critic loss on a batch without changing anything (tests, logs).
    pub fn critic_loss(&self, batch: &Batch, rng: &mut impl Rng) -> candle_core::Result<f32> {
        let (loss, _) = self.critic_loss_tensor(batch, rng)?;
        loss.to_scalar::<f32>()
    }

    fn masked_mean(x: &Tensor, mask: &Tensor) -> candle_core::Result<Tensor> {
        let n = mask.sum_all()?.to_scalar::<f32>()?.max(1.0) as f64;
        (x * mask)?.sum_all()? / n
    }

    /// y = r + gamma * (1 - terminal) * Q'(h_{t+1}, pi'(h_{t+1}, nu)).
    pub fn td_targets(&self, batch: &Batch, rng: &mut impl Rng) -> candle_core::Result<Tensor> {
        let x = inputs(&self.net, &batch.obs, &batch.prev)?;
        let (b, s1, _) = x.dims3()?;
        let s = s1 - 1;
        let out = self.target_actor.seq(&x, None, 0)?;
        let (a, logp) = if self.stochastic {
            let nu = normal(rng, &[b, s1, self.net.act_dim])?;
            out.sample(&nu, self.cfg.entropy_coef > 0.0)?
        } else {
            (out.mean_action()?, None)
        };
        let z = self.target_critic.features(&x, 0)?;
        let mut q_next = self.target_critic.q(&z, &a)?;
        if let Some(lp) = logp {
            q_next = (q_next - (lp * self.cfg.entropy_coef as f64)?)?;
        }
        let q_next = q_next.narrow(1, 1, s)?;
        let cont = batch.terminal.affine(-1.0, 1.0)?;
        let r = (&batch.rewards * self.cfg.reward_scale as f64)?;
        Ok((r + ((q_next * cont)? * self.cfg.gamma as f64)?)?.detach())
    }

    /// The critic's masked mean squared TD error against targets `y`, and
    /// the history features z_t it computed (the actor's half reuses them).
    fn critic_loss_against(
        &self,
        batch: &Batch,
        y: &Tensor,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let x = inputs(&self.net, &batch.obs, &batch.prev)?;
        let s = batch.actions.dim(1)?;
        let z = self.critic.features(&x.narrow(1, 0, s)?, batch.burn_in)?;
        let q = self.critic.q(&z, &batch.actions)?;
        let loss = Self::masked_mean(&(q - y)?.sqr()?, &batch.mask)?;
        Ok((loss, z))
    }

    fn critic_loss_tensor(
        &self,
        batch: &Batch,
        rng: &mut impl Rng,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let y = self.td_targets(batch, rng)?;
        self.critic_loss_against(batch, &y)
    }

    /// Gradients of the critic loss (tests).
    pub fn critic_grads(
        &self,
        batch: &Batch,
        rng: &mut impl Rng,
    ) -> candle_core::Result<HashMap<String, Option<f32>>> {
        let (loss, _) = self.critic_loss_tensor(batch, rng)?;
        let g = loss.backward()?;
        grad_sums(&self.critic_vars, &g)
    }

    /// Gradients of the actor loss (tests).
    pub fn actor_grads(
        &self,
        batch: &Batch,
        rng: &mut impl Rng,
    ) -> candle_core::Result<HashMap<String, Option<f32>>> {
        let (_, z) = self.critic_loss_tensor(batch, rng)?;
        let (loss, _) = self.actor_loss(batch, &z.detach(), rng)?;
        let g = loss.backward()?;
        grad_sums(&self.actor_vars, &g)
    }

    fn actor_loss(
        &self,
        batch: &Batch,
        z: &Tensor,
        rng: &mut impl Rng,
    ) -> candle_core::Result<(Tensor, f32)> {
        let x = inputs(&self.net, &batch.obs, &batch.prev)?;
        let (b, s) = batch.mask.dims2()?;
        let out = self.actor.seq(&x.narrow(1, 0, s)?, None, batch.burn_in)?;
        let (a, logp) = if self.stochastic {
            let nu = normal(rng, &[b, s, self.net.act_dim])?;
            out.sample(&nu, self.cfg.entropy_coef > 0.0)?
        } else {
            (out.mean_action()?, None)
        };
        let q = self.critic.q(z, &a)?;
        let mut loss = Self::masked_mean(&q.neg()?, &batch.mask)?;
        if self.cfg.bc_coef > 0.0 {
            let bc = (&a - &batch.targets)?.sqr()?.sum(2)?;
            loss = (loss + (Self::masked_mean(&bc, &batch.anchor)? * self.cfg.bc_coef as f64)?)?;
        }
        if let Some(lp) = logp {
            loss = (loss + (Self::masked_mean(&lp, &batch.mask)? * self.cfg.entropy_coef as f64)?)?;
        }
        let log_std = if self.stochastic {
            out.log_std.mean_all()?.to_scalar::<f32>()?
        } else {
            0.0
        };
        Ok((loss, log_std))
    }

    /// The critic's half of an update: one Adam step down the masked mean
    /// of (y_t - Q(h_t, a_t))^2, backpropagated through the window.
    pub fn critic_step(&mut self, batch: &Batch, y: &Tensor) -> candle_core::Result<CriticStep> {
        let (loss, z) = self.critic_loss_against(batch, y)?;
        let z = z.detach();
        let q_mean = {
            let q = self.critic.q(&z, &batch.actions)?;
            Self::masked_mean(&q, &batch.mask)?.to_scalar::<f32>()?
        };
        let g = loss.backward()?;
        self.opt_critic.apply(&g, self.cfg.grad_clip)?;
        Ok(CriticStep {
            loss: loss.to_scalar()?,
            q_mean,
            features: z,
        })
    }

    /// The actor's half of an update, after the critic's: one Adam step up
    /// the masked mean of Q(h_t, pi(h_t)) through the (reparameterised)
    /// action, on the critic's features. Returns the loss and the mean log
    /// standard deviation.
    pub fn actor_step(
        &mut self,
        batch: &Batch,
        critic: &CriticStep,
        rng: &mut impl Rng,
    ) -> candle_core::Result<(f32, f32)> {
        let (loss, log_std) = self.actor_loss(batch, &critic.features, rng)?;
        if self.actor_steps() {
            let g = loss.backward()?;
            self.opt_actor.apply(&g, self.cfg.grad_clip)?;
        }
        Ok((loss.to_scalar()?, log_std))
    }

    /// One update from a batch of sequences, the same for the three
    /// algorithms (what differs is which sequences and when: windows for
    /// FRSVG(0), whole episodes for RSVG(0), single steps for DDPG). In the
    /// comments, h_t is the history (the observation alone for a
    /// feed-forward net).
    pub fn update(&mut self, batch: &Batch, rng: &mut impl Rng) -> candle_core::Result<Losses> {
        if let Some(losses) = self.native_update(batch, rng)? {
            return Ok(losses);
        }
        // y_t = r_t + gamma (1 - terminal_t) Q'(h_{t+1}, pi'(h_{t+1}, nu))
        let y = self.td_targets(batch, rng)?;
        // critic: minimise the masked mean of (y_t - Q(h_t, a_t))^2, BPTT
        let critic = self.critic_step(batch, &y)?;
        // actor: ascend the masked mean of dQ(h_t, a)/da|a=pi(h_t, nu) dpi/dtheta
        let (actor, log_std) = self.actor_step(batch, &critic, rng)?;
        // targets: w' <- tau w + (1 - tau) w'
        self.track_targets()?;
        Ok(Losses {
            critic: critic.loss,
            actor,
            q_mean: critic.q_mean,
            log_std,
        })
    }

    /// Moves both targets a step tau towards the online nets, which ends
    /// an update.
    pub fn track_targets(&mut self) -> candle_core::Result<()> {
        soft_update(&self.actor_vars, &self.target_actor_vars, self.cfg.tau)?;
        soft_update(&self.critic_vars, &self.target_critic_vars, self.cfg.tau)?;
        self.track_average()?;
        self.updates += 1;
        Ok(())
    }

    /// Moves the actor's average a step towards the online actor (no-op
    /// when averaging is off).
    fn track_average(&self) -> candle_core::Result<()> {
        match &self.average_actor_vars {
            Some(avg) => soft_update(&self.actor_vars, avg, self.cfg.actor_average_rate),
            None => Ok(()),
        }
    }

    /// Everything a checkpoint needs, as named tensors.
    pub fn state(&self) -> candle_core::Result<HashMap<String, Tensor>> {
        let mut out = HashMap::new();
        for (prefix, map) in [
            ("actor.", &self.actor_vars),
            ("critic.", &self.critic_vars),
            ("target_actor.", &self.target_actor_vars),
            ("target_critic.", &self.target_critic_vars),
        ]
        .into_iter()
        .chain(
            self.average_actor_vars
                .iter()
                .map(|m| ("average_actor.", m)),
        ) {
            for (k, v) in snapshot(map)? {
                out.insert(format!("{prefix}{k}"), v);
            }
        }
        self.opt_actor.state("adam_actor", &mut out);
        self.opt_critic.state("adam_critic", &mut out);
        if let Some(n) = &self.native {
            n.adam_state(&mut out)?;
        }
        Ok(out)
    }

    /// Restores what [`ActorCritic::state`] saved.
    pub fn restore(
        &mut self,
        t: &HashMap<String, Tensor>,
        updates: u64,
    ) -> candle_core::Result<()> {
        set_all(&self.actor_vars, t, "actor.")?;
        set_all(&self.critic_vars, t, "critic.")?;
        set_all(&self.target_actor_vars, t, "target_actor.")?;
        set_all(&self.target_critic_vars, t, "target_critic.")?;
        if let Some(avg) = &self.average_actor_vars {
            // A checkpoint from before averaging was on: the average
            // starts at the online actor.
            let saved = t.keys().any(|k| k.starts_with("average_actor."));
            if saved {
                set_all(avg, t, "average_actor.")?;
            } else {
                soft_update(&self.actor_vars, avg, 1.0)?;
            }
        }
        self.opt_actor.restore("adam_actor", t, updates)?;
        self.opt_critic.restore("adam_critic", t, updates)?;
        self.updates = updates;
        let threads = self.native.as_ref().map(Native::threads);
        self.native = self.build_native()?;
        if let Some(t) = threads {
            self.set_native_threads(t);
        }
        Ok(())
    }
}

#[cfg(test)]
impl ActorCritic {
    /// The native engine's state (tests).
    pub(crate) fn native_mut(&mut self) -> Option<&mut Native> {
        self.native.as_mut()
    }

    /// candle's full gradients of the critic loss (critic vars) and of the
    /// actor loss (actor vars, on the critic's detached features), flat in
    /// sorted-name order, zero where the loss does not reach (tests).
    pub(crate) fn candle_grads(
        &self,
        batch: &Batch,
        rng: &mut impl Rng,
    ) -> candle_core::Result<(Vec<f32>, Vec<f32>)> {
        let flat = |vars: &VarMap, g: &GradStore| -> candle_core::Result<Vec<f32>> {
            let mut out = Vec::new();
            for (_, v) in named_vars(vars) {
                let t = match g.get(v.as_tensor()) {
                    Some(t) => t.clone(),
                    None => v.zeros_like()?,
                };
                out.extend(t.flatten_all()?.to_vec1::<f32>()?);
            }
            Ok(out)
        };
        let (loss, z) = self.critic_loss_tensor(batch, rng)?;
        let critic = flat(&self.critic_vars, &loss.backward()?)?;
        let (loss, _) = self.actor_loss(batch, &z.detach(), rng)?;
        let actor = flat(&self.actor_vars, &loss.backward()?)?;
        Ok((critic, actor))
    }
}

/// The sum of absolute gradients of each named variable of `vars`, `None`
/// where the loss does not reach it (tests).
fn grad_sums(
    vars: &VarMap,
    grads: &candle_core::backprop::GradStore,
) -> candle_core::Result<HashMap<String, Option<f32>>> {
    named_vars(vars)
        .into_iter()
        .map(|(k, v)| {
            let sum = match grads.get(v.as_tensor()) {
                Some(t) => Some(t.abs()?.sum_all()?.to_scalar::<f32>()?),
                None => None,
            };
            Ok((k, sum))
        })
        .collect()
}
