//! `[update] engine = "native"`: the whole FRSVG(0) / RSVG(0) update by
//! hand on flat `f32` buffers (docs/learning.md, docs/benchmarks.md).
//!
//! Why by hand: at the small preset an update is ~1 500 tiny candle ops,
//! and their overhead, not the arithmetic, is most of its time (measured
//! in docs/benchmarks.md "Where training time goes"). Here the four nets
//! are four flat buffers, every dense layer is one `matrixmultiply::sgemm`
//! per pass, the LSTM is [`lstm_kernel`](crate::policy::lstm_kernel), and
//! Adam, clipping and the soft target update are single loops.
//!
//! The maths is `agent.rs`'s, step for step (tested against candle's
//! gradients and a whole update's new parameters): the TD target
//! y = r + gamma (1 - terminal) (Q'(h', a') - alpha log pi'(a')) from the
//! target nets, the critic's masked mean squared TD error, the actor's
//! -Q(h, a) (+ alpha log pi) through the stepped critic's head on the
//! critic's (pre-step) features, burn-in cut from the gradient, global
//! norm clipping and Adam with coupled L2 decay, then the soft update.
//! The noise is drawn from the update's rng in the candle path's order.
//!
//! Two threads: the TD target's two forwards run side by side, and so do
//! the critic's step and the actor's forward (they share no data). Each
//! task computes exactly what it computes alone, so the result does not
//! depend on the thread count, bit for bit (tested).
//!
//! The candle var maps stay the truth for everything else (acting,
//! policy files, checkpoints): the new values are written back after each
//! update, the Adam moments when a checkpoint asks.

mod nets;
mod params;
#[cfg(test)]
mod tests;

use std::collections::HashMap;

use candle_core::{Tensor, Var};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::learn::agent::{Losses, UpdateConfig};
use crate::learn::replay::Batch;
use crate::policy::net::NetConfig;

use nets::{ActorPass, HeadPass, Nets, Shape, TrunkPass};
pub(crate) use params::Layout;

/// Adam with coupled L2 decay over one flat buffer (`agent::Adam`'s
/// arithmetic, in the same f32 operations).
#[derive(Debug, Clone)]
pub(crate) struct Adam {
    pub(crate) m: Vec<f32>,
    pub(crate) v: Vec<f32>,
    pub(crate) step: u64,
    lr: f64,
    weight_decay: f64,
}

impl Adam {
    const B1: f64 = 0.9;
    const B2: f64 = 0.999;
    const EPS: f64 = 1e-8;

    pub(crate) fn new(m: Vec<f32>, v: Vec<f32>, step: u64, lr: f64, weight_decay: f64) -> Self {
        Adam {
            m,
            v,
            step,
            lr,
            weight_decay,
        }
    }

    /// One step of `p` down `g`, `g` first clipped to global norm `clip`
    /// (0 = off; the norm is summed per tensor of `layout`, as candle's).
    fn apply(&mut self, p: &mut [f32], g: &[f32], layout: &Layout, clip: f64) {
        self.step += 1;
        let mut sq = 0.0f64;
        if clip > 0.0 {
            for r in layout.ranges() {
                sq += g[r.clone()].iter().map(|v| v * v).sum::<f32>() as f64;
            }
        }
        let scale = if clip > 0.0 && sq.sqrt() > clip {
            (clip / sq.sqrt()) as f32
        } else {
            1.0
        };
        let f = |x: f64| x as f32;
        let (b1, b2) = (f(Self::B1), f(Self::B2));
        let (nb1, nb2) = (f(1.0 - Self::B1), f(1.0 - Self::B2));
        let ibc1 = f(1.0 / (1.0 - Self::B1.powi(self.step as i32)));
        let ibc2 = f(1.0 / (1.0 - Self::B2.powi(self.step as i32)));
        let (wd, eps, lr) = (f(self.weight_decay), f(Self::EPS), f(self.lr));
        for i in 0..p.len() {
            let mut gi = g[i] * scale;
            if self.weight_decay > 0.0 {
                gi += p[i] * wd;
            }
            self.m[i] = self.m[i] * b1 + gi * nb1;
            self.v[i] = self.v[i] * b2 + gi * gi * nb2;
            let denom = (self.v[i] * ibc2).sqrt() + eps;
            p[i] -= (self.m[i] * ibc1 / denom) * lr;
        }
    }
}

/// target <- tau online + (1 - tau) target (candle's f32 operations).
fn soft_update(online: &[f32], target: &mut [f32], tau: f64) {
    let (a, b) = (tau as f32, (1.0 - tau) as f32);
    target
        .iter_mut()
        .zip(online)
        .for_each(|(t, o)| *t = o * a + *t * b);
}

/// Runs `a` here and `b` beside it when `two`, else one after the other.
fn join<A: Send, B: Send>(
    two: bool,
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    if !two {
        let ra = a();
        return (ra, b());
    }
    std::thread::scope(|s| {
        let hb = s.spawn(b);
        let ra = a();
        let rb = hb.join().unwrap_or_else(|e| std::panic::resume_unwind(e));
        (ra, rb)
    })
}

/// A batch as flat row-major buffers.
struct Data {
    b: usize,
    s: usize,
    /// Inputs of all s + 1 positions, `[b * (s + 1), input]`.
    x_full: Vec<f32>,
    /// Inputs of the first s positions, `[b * s, input]`.
    x_win: Vec<f32>,
    actions: Vec<f32>,
    /// What the anchor pulls each action towards (`Batch::targets`).
    targets: Vec<f32>,
    rewards: Vec<f32>,
    terminal: Vec<f32>,
    mask: Vec<f32>,
    /// max(sum of the mask, 1).
    count: f32,
    /// Where the behaviour-cloning anchor counts (`Batch::anchor`).
    anchor: Vec<f32>,
    /// max(sum of the anchor, 1).
    anchor_count: f32,
    burn_in: usize,
}

fn flat(t: &Tensor) -> candle_core::Result<Vec<f32>> {
    t.flatten_all()?.to_vec1::<f32>()
}

impl Data {
    fn of(net: &NetConfig, batch: &Batch) -> candle_core::Result<Self> {
        let (b, s1, od) = batch.obs.dims3()?;
        let s = s1 - 1;
        let (obs, prev) = (flat(&batch.obs)?, flat(&batch.prev)?);
        let (ad, inp) = (net.act_dim, net.input_dim());
        let mut x_full = Vec::with_capacity(b * s1 * inp);
        for r in 0..b * s1 {
            x_full.extend_from_slice(&obs[r * od..(r + 1) * od]);
            if net.prev_action_input {
                x_full.extend_from_slice(&prev[r * ad..(r + 1) * ad]);
            }
        }
        let mut x_win = Vec::with_capacity(b * s * inp);
        for i in 0..b {
            x_win.extend_from_slice(&x_full[i * s1 * inp..(i * s1 + s) * inp]);
        }
        let mask = flat(&batch.mask)?;
        let anchor = flat(&batch.anchor)?;
        Ok(Data {
            b,
            s,
            x_full,
            x_win,
            actions: flat(&batch.actions)?,
            targets: flat(&batch.targets)?,
            rewards: flat(&batch.rewards)?,
            terminal: flat(&batch.terminal)?,
            count: mask.iter().sum::<f32>().max(1.0),
            mask,
            anchor_count: anchor.iter().sum::<f32>().max(1.0),
            anchor,
            burn_in: batch.burn_in,
        })
    }

    fn full(&self) -> Shape {
        Shape {
            batch: self.b,
            steps: self.s + 1,
        }
    }

    fn window(&self) -> Shape {
        Shape {
            batch: self.b,
            steps: self.s,
        }
    }
}

fn normal_vec(rng: &mut impl Rng, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| rng.sample::<f32, _>(StandardNormal))
        .collect()
}

/// The critic's half: its loss, mean Q and features, and its gradient.
struct CriticGrad {
    loss: f32,
    q_mean: f32,
    features: TrunkPass,
    grad: Vec<f32>,
}

/// The native update's state: the four nets and both optimisers.
#[derive(Debug, Clone)]
pub(crate) struct Native {
    nets: Nets,
    actor_layout: Layout,
    critic_layout: Layout,
    actor: Vec<f32>,
    critic: Vec<f32>,
    target_actor: Vec<f32>,
    target_critic: Vec<f32>,
    opt_actor: Adam,
    opt_critic: Adam,
    cfg: UpdateConfig,
    threads: usize,
    /// Test hook: drop the entropy term's path through the action from
    /// the actor's gradient (a broken gradient the tests must catch).
    #[cfg(test)]
    pub(crate) break_gradient: bool,
}

/// The four nets' current values, in their layouts' order.
pub(crate) struct Weights {
    pub(crate) actor: Vec<f32>,
    pub(crate) critic: Vec<f32>,
    pub(crate) target_actor: Vec<f32>,
    pub(crate) target_critic: Vec<f32>,
}

impl Native {
    /// From the nets' current values and optimiser states.
    pub(crate) fn new(
        net: &NetConfig,
        cfg: &UpdateConfig,
        layouts: (Layout, Layout),
        w: Weights,
        opts: (Adam, Adam),
    ) -> Self {
        let (actor_layout, critic_layout) = layouts;
        Native {
            nets: Nets::new(net, &actor_layout, &critic_layout),
            actor_layout,
            critic_layout,
            actor: w.actor,
            critic: w.critic,
            target_actor: w.target_actor,
            target_critic: w.target_critic,
            opt_actor: opts.0,
            opt_critic: opts.1,
            cfg: cfg.clone(),
            threads: 2,
            #[cfg(test)]
            break_gradient: false,
        }
    }

    /// Threads for one update (1 or 2; the result is the same).
    pub(crate) fn set_threads(&mut self, threads: usize) {
        self.threads = threads;
    }

    /// Threads for one update.
    pub(crate) fn threads(&self) -> usize {
        self.threads
    }

    /// One whole update (TD target, critic step, actor step unless
    /// `step_actor` is false, targets).
    pub(crate) fn update(
        &mut self,
        batch: &Batch,
        rng: &mut impl Rng,
        step_actor: bool,
    ) -> candle_core::Result<Losses> {
        let d = Data::of(&self.nets.net, batch)?;
        let act = self.nets.net.act_dim;
        let nu_target = normal_vec(rng, d.b * (d.s + 1) * act);
        let nu = normal_vec(rng, d.b * d.s * act);
        let y = self.td_targets(&d, &nu_target);
        let two = self.threads >= 2;
        let with_logp = self.cfg.entropy_coef > 0.0;
        let mut pass = ActorPass::default();
        let (cg, ()) = {
            let this = &*self;
            join(
                two,
                || this.critic_grad(&d, &y),
                || {
                    this.nets.actor_forward(
                        &this.actor,
                        &d.x_win,
                        d.window(),
                        &nu,
                        with_logp,
                        &mut pass,
                    )
                },
            )
        };
        let clip = self.cfg.grad_clip;
        self.opt_critic
            .apply(&mut self.critic, &cg.grad, &self.critic_layout, clip);
        let (actor_loss, g) = self.actor_grad(&d, &cg.features.z, &nu, &pass);
        if step_actor {
            self.opt_actor
                .apply(&mut self.actor, &g, &self.actor_layout, clip);
        }
        soft_update(&self.actor, &mut self.target_actor, self.cfg.tau);
        soft_update(&self.critic, &mut self.target_critic, self.cfg.tau);
        let log_std = pass.log_std.iter().sum::<f32>() / pass.log_std.len().max(1) as f32;
        Ok(Losses {
            critic: cg.loss,
            actor: actor_loss,
            q_mean: cg.q_mean,
            log_std,
        })
    }

    /// The critic's and the actor's gradients on `batch` at the current
    /// weights, nothing stepped (tests against candle's).
    #[cfg(test)]
    pub(crate) fn grads(
        &self,
        batch: &Batch,
        rng: &mut impl Rng,
    ) -> candle_core::Result<(Vec<f32>, Vec<f32>)> {
        let d = Data::of(&self.nets.net, batch)?;
        let act = self.nets.net.act_dim;
        let nu_target = normal_vec(rng, d.b * (d.s + 1) * act);
        let nu = normal_vec(rng, d.b * d.s * act);
        let y = self.td_targets(&d, &nu_target);
        let cg = self.critic_grad(&d, &y);
        let mut pass = ActorPass::default();
        let with_logp = self.cfg.entropy_coef > 0.0;
        self.nets
            .actor_forward(&self.actor, &d.x_win, d.window(), &nu, with_logp, &mut pass);
        let (_, g) = self.actor_grad(&d, &cg.features.z, &nu, &pass);
        Ok((cg.grad, g))
    }

    /// y = r scale + gamma (1 - terminal) (Q'(h_{t+1}, a') - alpha log pi'),
    /// `[b, s]`; the target actor and critic run side by side.
    fn td_targets(&self, d: &Data, nu: &[f32]) -> Vec<f32> {
        let with_logp = self.cfg.entropy_coef > 0.0;
        let (mut pa, mut z) = (ActorPass::default(), TrunkPass::default());
        let nets = &self.nets;
        join(
            self.threads >= 2,
            || {
                nets.actor_forward(
                    &self.target_actor,
                    &d.x_full,
                    d.full(),
                    nu,
                    with_logp,
                    &mut pa,
                )
            },
            || nets.critic_features(&self.target_critic, &d.x_full, d.full(), &mut z),
        );
        let mut head = HeadPass::default();
        nets.critic_q(&self.target_critic, &z.z, &pa.a, &mut head);
        let (s1, alpha) = (d.s + 1, self.cfg.entropy_coef);
        let mut y = Vec::with_capacity(d.b * d.s);
        for i in 0..d.b {
            for k in 0..d.s {
                let (r, next) = (i * d.s + k, i * s1 + k + 1);
                let mut q = head.q[next];
                if with_logp {
                    q -= pa.logp[next] * alpha;
                }
                let cont = 1.0 - d.terminal[r];
                y.push(d.rewards[r] * self.cfg.reward_scale + q * cont * self.cfg.gamma);
            }
        }
        y
    }

    /// The critic's loss sum(mask (Q - y)^2) / count, its mean Q, its
    /// features and its gradient (BPTT through the window).
    fn critic_grad(&self, d: &Data, y: &[f32]) -> CriticGrad {
        let (nets, p) = (&self.nets, &self.critic);
        let mut features = TrunkPass::default();
        nets.critic_features(p, &d.x_win, d.window(), &mut features);
        let mut head = HeadPass::default();
        nets.critic_q(p, &features.z, &d.actions, &mut head);
        let (mut loss, mut q_sum) = (0.0f32, 0.0f32);
        let mut dq = Vec::with_capacity(y.len());
        for ((q, y), m) in head.q.iter().zip(y).zip(&d.mask) {
            let e = q - y;
            loss += e * e * m;
            q_sum += q * m;
            dq.push(2.0 * e * m / d.count);
        }
        let mut grad = vec![0.0; self.critic_layout.len()];
        let mut dza = Vec::new();
        nets.critic_head_backward(p, &head, &dq, Some(&mut grad), &mut dza);
        let h = nets.net.core;
        let dz: Vec<f32> = dza
            .chunks_exact(h + nets.net.act_dim)
            .flat_map(|r| r[..h].iter().copied())
            .collect();
        nets.critic_trunk_backward(p, &d.x_win, &features, &dz, d.burn_in, &mut grad);
        CriticGrad {
            loss: loss / d.count,
            q_mean: q_sum / d.count,
            features,
            grad,
        }
    }

    /// The actor's loss -sum(mask Q(z, a)) / count (+ alpha sum(mask log
    /// pi) / count) through the critic's current head, and its gradient.
    fn actor_grad(&self, d: &Data, z: &[f32], nu: &[f32], pass: &ActorPass) -> (f32, Vec<f32>) {
        let nets = &self.nets;
        let (h, act) = (nets.net.core, nets.net.act_dim);
        let mut head = HeadPass::default();
        nets.critic_q(&self.critic, z, &pass.a, &mut head);
        let alpha = self.cfg.entropy_coef;
        let (mut q_sum, mut lp_sum) = (0.0f32, 0.0f32);
        for (r, m) in d.mask.iter().enumerate() {
            q_sum += -head.q[r] * m;
            if let Some(lp) = pass.logp.get(r) {
                lp_sum += lp * m;
            }
        }
        let mut loss = q_sum / d.count;
        if !pass.logp.is_empty() {
            loss += lp_sum / d.count * alpha;
        }
        let beta = self.cfg.bc_coef;
        let dq: Vec<f32> = d.mask.iter().map(|m| -m / d.count).collect();
        let dlogp: Vec<f32> = if pass.logp.is_empty() {
            Vec::new()
        } else {
            d.mask.iter().map(|m| m / d.count * alpha).collect()
        };
        #[cfg(test)]
        let dlogp = if self.break_gradient {
            Vec::new()
        } else {
            dlogp
        };
        let mut dza = Vec::new();
        nets.critic_head_backward(&self.critic, &head, &dq, None, &mut dza);
        let mut da: Vec<f32> = dza
            .chunks_exact(h + act)
            .flat_map(|r| r[h..].iter().copied())
            .collect();
        if beta > 0.0 {
            loss += behaviour_cloning(d, &pass.a, beta, &mut da);
        }
        let mut g = vec![0.0; self.actor_layout.len()];
        let p = &self.actor;
        nets.actor_backward(p, &d.x_win, nu, pass, &da, &dlogp, d.burn_in, &mut g);
        (loss, g)
    }

    /// Writes the four nets into their var maps' vars (sorted by name).
    pub(crate) fn write_back(&self, vars: [&[(String, Var)]; 4]) -> candle_core::Result<()> {
        self.actor_layout.write(&self.actor, vars[0])?;
        self.critic_layout.write(&self.critic, vars[1])?;
        self.actor_layout.write(&self.target_actor, vars[2])?;
        self.critic_layout.write(&self.target_critic, vars[3])
    }

    /// Both optimisers' moments as named tensors (checkpoints), under
    /// `agent::Adam::state`'s names.
    pub(crate) fn adam_state(&self, out: &mut HashMap<String, Tensor>) -> candle_core::Result<()> {
        let (a, c) = (&self.actor_layout, &self.critic_layout);
        a.tensors("adam_actor.m.", &self.opt_actor.m, out)?;
        a.tensors("adam_actor.v.", &self.opt_actor.v, out)?;
        c.tensors("adam_critic.m.", &self.opt_critic.m, out)?;
        c.tensors("adam_critic.v.", &self.opt_critic.v, out)
    }
}

/// The behaviour-cloning anchor (`bc_coef` = beta): returns beta times the
/// mean of ||a - target||^2 over the anchor's positions (the replayed
/// action, or its label: `Batch::targets`) and adds its
/// gradient with respect to the actions `a` (rows of the window, `act`
/// wide) to `da`.
fn behaviour_cloning(d: &Data, a: &[f32], beta: f32, da: &mut [f32]) -> f32 {
    let act = a.len() / d.anchor.len().max(1);
    let mut sum = 0.0;
    for (r, m) in d.anchor.iter().enumerate() {
        for j in r * act..(r + 1) * act {
            let diff = a[j] - d.targets[j];
            sum += diff * diff * m;
            da[j] += 2.0 * beta * diff * m / d.anchor_count;
        }
    }
    beta * sum / d.anchor_count
}
