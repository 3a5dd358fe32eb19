//! The actor's and the critic's forward and backward passes on flat
//! buffers: FC -> relu -> FC -> relu -> LSTM (`lstm_kernel`) -> heads, the
//! same maths as `policy::net` (tested against it). Rows are batch-major
//! (`row = sequence * steps + step`), as the candle tensors are.

use std::ops::Range;

use crate::policy::lstm_kernel::{self, gemm, rows, Dims, Mat, Tape};
use crate::policy::net::{NetConfig, LOG_STD_MAX, LOG_STD_MIN};

use super::params::{pair_mut, Layout};

/// `y[r, out] = x[r, inp] w^T + bias` for a row-major `w` `[out, inp]`.
fn dense(x: &[f32], n: usize, inp: usize, w: &[f32], bias: &[f32], y: &mut Vec<f32>) {
    let out = bias.len();
    y.clear();
    for _ in 0..n {
        y.extend_from_slice(bias);
    }
    // w^T: element (k, o) sits at o * inp + k.
    let wt = Mat {
        data: w,
        rs: 1,
        cs: inp,
    };
    gemm(n, inp, out, rows(x, inp), wt, 1.0, y);
}

/// The backward of [`dense`]: `dw += dy^T x`, `db += sum_r dy` when `grads`
/// is given, and `dx = dy w + beta dx` when `dx` is.
fn dense_back(
    x: &[f32],
    dy: &[f32],
    (n, inp, out): (usize, usize, usize),
    w: &[f32],
    grads: Option<(&mut [f32], &mut [f32])>,
    dx: Option<(&mut Vec<f32>, f32)>,
) {
    if let Some((dw, db)) = grads {
        let dyt = Mat {
            data: dy,
            rs: 1,
            cs: out,
        };
        gemm(out, n, inp, dyt, rows(x, inp), 1.0, dw);
        for r in dy.chunks_exact(out) {
            db.iter_mut().zip(r).for_each(|(b, d)| *b += d);
        }
    }
    if let Some((dx, beta)) = dx {
        dx.resize(n * inp, 0.0);
        gemm(n, out, inp, rows(dy, out), rows(w, inp), beta, dx);
    }
}

/// `d *= (y > 0)`: the relu's backward from its output.
fn relu_back(y: &[f32], d: &mut [f32]) {
    d.iter_mut().zip(y).for_each(|(d, &y)| {
        if y <= 0.0 {
            *d = 0.0
        }
    });
}

fn relu(y: &mut [f32]) {
    y.iter_mut().for_each(|v| *v = v.max(0.0));
}

/// Where the trunk's tensors sit in a net's buffer.
#[derive(Debug, Clone)]
pub(crate) struct TrunkIdx {
    fc1: (Range<usize>, Range<usize>),
    fc2: (Range<usize>, Range<usize>),
    w_ih: Range<usize>,
    w_hh: Range<usize>,
    b_ih: Range<usize>,
    b_hh: Range<usize>,
}

fn layer(l: &Layout, name: &str) -> (Range<usize>, Range<usize>) {
    (
        l.range(&format!("{name}.weight")),
        l.range(&format!("{name}.bias")),
    )
}

impl TrunkIdx {
    fn of(l: &Layout) -> Self {
        TrunkIdx {
            fc1: layer(l, "fc1"),
            fc2: layer(l, "fc2"),
            w_ih: l.range("lstm.weight_ih_l0"),
            w_hh: l.range("lstm.weight_hh_l0"),
            b_ih: l.range("lstm.bias_ih_l0"),
            b_hh: l.range("lstm.bias_hh_l0"),
        }
    }
}

/// What a trunk's forward keeps for its backward.
#[derive(Debug, Default)]
pub(crate) struct TrunkPass {
    h1: Vec<f32>,
    h2: Vec<f32>,
    xw: Vec<f32>,
    tape: Option<Tape>,
    /// The LSTM's outputs, `[rows, core]`.
    pub(crate) z: Vec<f32>,
}

/// Sizes of one pass: `batch` sequences of `steps`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Shape {
    pub(crate) batch: usize,
    pub(crate) steps: usize,
}

impl Shape {
    pub(crate) fn rows(&self) -> usize {
        self.batch * self.steps
    }
}

/// FC -> relu -> FC -> relu -> LSTM over `x` (`[rows, input]`).
fn trunk_forward(
    net: &NetConfig,
    ix: &TrunkIdx,
    p: &[f32],
    x: &[f32],
    s: Shape,
    out: &mut TrunkPass,
) {
    let n = s.rows();
    dense(
        x,
        n,
        net.input_dim(),
        &p[ix.fc1.0.clone()],
        &p[ix.fc1.1.clone()],
        &mut out.h1,
    );
    relu(&mut out.h1);
    dense(
        &out.h1,
        n,
        net.fc1,
        &p[ix.fc2.0.clone()],
        &p[ix.fc2.1.clone()],
        &mut out.h2,
    );
    relu(&mut out.h2);
    let bias: Vec<f32> = p[ix.b_ih.clone()]
        .iter()
        .zip(&p[ix.b_hh.clone()])
        .map(|(a, b)| a + b)
        .collect();
    dense(&out.h2, n, net.fc2, &p[ix.w_ih.clone()], &bias, &mut out.xw);
    let d = Dims {
        batch: s.batch,
        steps: s.steps,
        hidden: net.core,
    };
    let tape = lstm_kernel::forward(d, &out.xw, &p[ix.w_hh.clone()]);
    tape.hidden_into(&mut out.z);
    out.tape = Some(tape);
}

/// Backpropagates `dz` (`[rows, core]`) through the trunk into `g`; the
/// state is cut after `detach_after` steps (burn-in).
#[allow(clippy::too_many_arguments)]
fn trunk_backward(
    net: &NetConfig,
    ix: &TrunkIdx,
    p: &[f32],
    x: &[f32],
    pass: &TrunkPass,
    dz: &[f32],
    detach_after: usize,
    g: &mut [f32],
) {
    let (h, n) = (net.core, dz.len() / net.core);
    let mut go = vec![0.0; n * 2 * h];
    for (o, d) in go.chunks_exact_mut(2 * h).zip(dz.chunks_exact(h)) {
        o[..h].copy_from_slice(d);
    }
    let tape = pass.tape.as_ref().expect("trunk backward before forward");
    let (d_xw, d_whh) = tape.backward(&p[ix.w_hh.clone()], &go, detach_after);
    g[ix.w_hh.clone()]
        .iter_mut()
        .zip(&d_whh)
        .for_each(|(g, d)| *g += d);
    let (mut dh2, mut dh1) = (Vec::new(), Vec::new());
    let w_ih = &p[ix.w_ih.clone()];
    let grads = pair_mut(g, ix.w_ih.clone(), ix.b_ih.clone());
    dense_back(
        &pass.h2,
        &d_xw,
        (n, net.fc2, 4 * h),
        w_ih,
        Some(grads),
        Some((&mut dh2, 0.0)),
    );
    // b_hh enters the gates as b_ih does: the same gradient.
    let b_hh = &mut g[ix.b_hh.clone()];
    for r in d_xw.chunks_exact(4 * h) {
        b_hh.iter_mut().zip(r).for_each(|(b, d)| *b += d);
    }
    relu_back(&pass.h2, &mut dh2);
    let grads = pair_mut(g, ix.fc2.0.clone(), ix.fc2.1.clone());
    let w2 = &p[ix.fc2.0.clone()];
    dense_back(
        &pass.h1,
        &dh2,
        (n, net.fc1, net.fc2),
        w2,
        Some(grads),
        Some((&mut dh1, 0.0)),
    );
    relu_back(&pass.h1, &mut dh1);
    let grads = pair_mut(g, ix.fc1.0.clone(), ix.fc1.1.clone());
    let w1 = &p[ix.fc1.0.clone()];
    dense_back(
        x,
        &dh1,
        (n, net.input_dim(), net.fc1),
        w1,
        Some(grads),
        None,
    );
}

/// Where both nets' tensors sit in their buffers, and their sizes.
#[derive(Debug, Clone)]
pub(crate) struct Nets {
    pub(crate) net: NetConfig,
    actor: TrunkIdx,
    mu: (Range<usize>, Range<usize>),
    log_std: (Range<usize>, Range<usize>),
    critic: TrunkIdx,
    q1: (Range<usize>, Range<usize>),
    q2: (Range<usize>, Range<usize>),
}

/// What the actor's forward keeps: the trunk, the clamped log std, the
/// noise scale and the action (and its log-density when asked).
#[derive(Debug, Default)]
pub(crate) struct ActorPass {
    pub(crate) trunk: TrunkPass,
    ls_raw: Vec<f32>,
    /// Clamped log standard deviation, `[rows, act]`.
    pub(crate) log_std: Vec<f32>,
    mu: Vec<f32>,
    /// tanh(mu + sigma nu), `[rows, act]`.
    pub(crate) a: Vec<f32>,
    /// log pi(a | h), `[rows]` (empty unless asked).
    pub(crate) logp: Vec<f32>,
}

/// What the critic's head keeps: `[z, a]`, its hidden layer and Q.
#[derive(Debug, Default)]
pub(crate) struct HeadPass {
    za: Vec<f32>,
    q1: Vec<f32>,
    /// Q, `[rows]`.
    pub(crate) q: Vec<f32>,
}

const SQUASH_EPS: f32 = 1e-6;

impl Nets {
    /// The indices of `actor` and `critic` layouts of `net`.
    pub(crate) fn new(net: &NetConfig, actor: &Layout, critic: &Layout) -> Self {
        Nets {
            net: net.clone(),
            actor: TrunkIdx::of(actor),
            mu: layer(actor, "mu"),
            log_std: layer(actor, "log_std"),
            critic: TrunkIdx::of(critic),
            q1: layer(critic, "q1"),
            q2: layer(critic, "q2"),
        }
    }

    /// The actor over `x` with noise `nu` (`[rows, act]`): the
    /// reparameterised action and, when `with_logp`, its log-density.
    pub(crate) fn actor_forward(
        &self,
        p: &[f32],
        x: &[f32],
        s: Shape,
        nu: &[f32],
        with_logp: bool,
        out: &mut ActorPass,
    ) {
        let (net, n) = (&self.net, s.rows());
        trunk_forward(net, &self.actor, p, x, s, &mut out.trunk);
        let z = &out.trunk.z;
        dense(
            z,
            n,
            net.core,
            &p[self.mu.0.clone()],
            &p[self.mu.1.clone()],
            &mut out.mu,
        );
        let (w, b) = (&p[self.log_std.0.clone()], &p[self.log_std.1.clone()]);
        dense(z, n, net.core, w, b, &mut out.ls_raw);
        let (lo, hi) = (LOG_STD_MIN as f32, LOG_STD_MAX as f32);
        out.log_std.clear();
        out.log_std
            .extend(out.ls_raw.iter().map(|v| v.max(lo).min(hi)));
        out.a.clear();
        out.a.extend(
            out.mu
                .iter()
                .zip(&out.log_std)
                .zip(nu)
                .map(|((m, l), e)| (m + l.exp() * e).tanh()),
        );
        out.logp.clear();
        if with_logp {
            let half_log_2pi = (0.5 * (2.0 * std::f64::consts::PI).ln()) as f32;
            let act = net.act_dim;
            for r in 0..n {
                let c = r * act..(r + 1) * act;
                let lp: f32 = (out.a[c.clone()].iter())
                    .zip(&out.log_std[c.clone()])
                    .zip(&nu[c])
                    .map(|((a, l), e)| {
                        let gauss = (e * e * -0.5 - l) - half_log_2pi;
                        gauss - (1.0 + SQUASH_EPS - a * a).ln()
                    })
                    .sum();
                out.logp.push(lp);
            }
        }
    }

    /// Backpropagates d loss / d a (`da`, `[rows, act]`) and d loss /
    /// d log pi (`dlogp`, `[rows]`, empty when the loss has no entropy
    /// term) through the actor into `g`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn actor_backward(
        &self,
        p: &[f32],
        x: &[f32],
        nu: &[f32],
        pass: &ActorPass,
        da: &[f32],
        dlogp: &[f32],
        detach_after: usize,
        g: &mut [f32],
    ) {
        let (net, act) = (&self.net, self.net.act_dim);
        let n = da.len() / act;
        let (mut dmu, mut dls) = (vec![0.0; n * act], vec![0.0; n * act]);
        let (lo, hi) = (LOG_STD_MIN as f32, LOG_STD_MAX as f32);
        for i in 0..n * act {
            let (a, l, raw) = (pass.a[i], pass.log_std[i], pass.ls_raw[i]);
            let dl = dlogp.get(i / act).copied().unwrap_or(0.0);
            let mut dadu = da[i];
            if dl != 0.0 {
                dadu += dl * 2.0 * a / (1.0 + SQUASH_EPS - a * a);
            }
            let du = dadu * (1.0 - a * a);
            dmu[i] = du;
            // clamp passes the gradient inside the bounds, half of it on
            // a bound (candle's maximum/minimum), none outside.
            let through = if raw > lo && raw < hi {
                1.0
            } else if raw == lo || raw == hi {
                0.5
            } else {
                0.0
            };
            dls[i] = (du * l.exp() * nu[i] - dl) * through;
        }
        let z = &pass.trunk.z;
        let mut dz = Vec::new();
        let dims = (n, net.core, act);
        let grads = pair_mut(g, self.mu.0.clone(), self.mu.1.clone());
        let w = &p[self.mu.0.clone()];
        dense_back(z, &dmu, dims, w, Some(grads), Some((&mut dz, 0.0)));
        let grads = pair_mut(g, self.log_std.0.clone(), self.log_std.1.clone());
        let w = &p[self.log_std.0.clone()];
        dense_back(z, &dls, dims, w, Some(grads), Some((&mut dz, 1.0)));
        trunk_backward(net, &self.actor, p, x, &pass.trunk, &dz, detach_after, g);
    }

    /// The critic's trunk over `x`: the history features z_t.
    pub(crate) fn critic_features(&self, p: &[f32], x: &[f32], s: Shape, out: &mut TrunkPass) {
        trunk_forward(&self.net, &self.critic, p, x, s, out);
    }

    /// Q(z, a) for features `[rows, core]` and actions `[rows, act]`.
    pub(crate) fn critic_q(&self, p: &[f32], z: &[f32], a: &[f32], out: &mut HeadPass) {
        let (h, act) = (self.net.core, self.net.act_dim);
        let n = z.len() / h;
        out.za.clear();
        for (zr, ar) in z.chunks_exact(h).zip(a.chunks_exact(act)) {
            out.za.extend_from_slice(zr);
            out.za.extend_from_slice(ar);
        }
        let (w, b) = (&p[self.q1.0.clone()], &p[self.q1.1.clone()]);
        dense(&out.za, n, h + act, w, b, &mut out.q1);
        relu(&mut out.q1);
        let (w, b) = (&p[self.q2.0.clone()], &p[self.q2.1.clone()]);
        dense(&out.q1, n, h, w, b, &mut out.q);
    }

    /// Backpropagates dQ (`[rows]`) through the critic's head: its
    /// weights' gradients into `g` when given, d/d[z, a] into `dza`.
    pub(crate) fn critic_head_backward(
        &self,
        p: &[f32],
        pass: &HeadPass,
        dq: &[f32],
        mut g: Option<&mut [f32]>,
        dza: &mut Vec<f32>,
    ) {
        let (h, act, n) = (self.net.core, self.net.act_dim, dq.len());
        let mut dq1 = Vec::new();
        let grads = g
            .as_deref_mut()
            .map(|g| pair_mut(g, self.q2.0.clone(), self.q2.1.clone()));
        let w = &p[self.q2.0.clone()];
        dense_back(&pass.q1, dq, (n, h, 1), w, grads, Some((&mut dq1, 0.0)));
        relu_back(&pass.q1, &mut dq1);
        let grads = g.map(|g| pair_mut(g, self.q1.0.clone(), self.q1.1.clone()));
        let w = &p[self.q1.0.clone()];
        dense_back(&pass.za, &dq1, (n, h + act, h), w, grads, Some((dza, 0.0)));
    }

    /// Backpropagates dz (`[rows, core]`) through the critic's trunk into `g`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn critic_trunk_backward(
        &self,
        p: &[f32],
        x: &[f32],
        pass: &TrunkPass,
        dz: &[f32],
        detach_after: usize,
        g: &mut [f32],
    ) {
        trunk_backward(&self.net, &self.critic, p, x, pass, dz, detach_after, g);
    }
}
