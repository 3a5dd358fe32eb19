//! A plain hand-written forward pass of the actor (matrix-vector loops over
//! `Vec<f32>`): the floor the candle step is benchmarked against, and an
//! independent check that the candle network computes what we think.

use std::collections::HashMap;

use candle_core::Tensor;

use crate::policy::net::NetConfig;
use crate::policy::PolicyError;

/// A dot product with eight independent accumulators, so that the compiler
/// can vectorise it (a plain `zip().sum()` must keep the sequential order).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for ((s, x), y) in acc.iter_mut().zip(x).zip(y) {
            *s += x * y;
        }
    }
    acc.iter().sum::<f32>() + tail
}

struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    inp: usize,
    out: usize,
}

impl Dense {
    fn apply(&self, x: &[f32], y: &mut [f32]) {
        for (o, yo) in y.iter_mut().enumerate().take(self.out) {
            let row = &self.w[o * self.inp..(o + 1) * self.inp];
            *yo = self.b[o] + dot(row, &x[..self.inp]);
        }
    }
}

/// The actor as loops; state carried like [`crate::policy::Policy`].
pub struct ReferenceActor {
    cfg: NetConfig,
    fc1: Dense,
    fc2: Dense,
    core: Dense,
    w_hh: Vec<f32>,
    mu: Dense,
    h: Vec<f32>,
    c: Vec<f32>,
    buf: [Vec<f32>; 4],
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

impl ReferenceActor {
    /// Builds it from the actor's named tensors.
    pub fn new(cfg: &NetConfig, t: &HashMap<String, Tensor>) -> Result<Self, PolicyError> {
        let get = |n: &str| -> Result<Vec<f32>, PolicyError> {
            let x = t
                .get(n)
                .ok_or_else(|| candle_core::Error::Msg(format!("missing {n}")))?;
            Ok(x.flatten_all()?.to_vec1()?)
        };
        let dense = |p: &str, inp: usize, out: usize| -> Result<Dense, PolicyError> {
            Ok(Dense {
                w: get(&format!("{p}.weight"))?,
                b: get(&format!("{p}.bias"))?,
                inp,
                out,
            })
        };
        let (core, w_hh) = if cfg.recurrent {
            let b: Vec<f32> = get("lstm.bias_ih_l0")?
                .iter()
                .zip(get("lstm.bias_hh_l0")?)
                .map(|(a, b)| a + b)
                .collect();
            (
                Dense {
                    w: get("lstm.weight_ih_l0")?,
                    b,
                    inp: cfg.fc2,
                    out: 4 * cfg.core,
                },
                get("lstm.weight_hh_l0")?,
            )
        } else {
            (dense("fc3", cfg.fc2, cfg.core)?, vec![])
        };
        let width = 4 * cfg.core.max(cfg.fc1).max(cfg.fc2);
        Ok(ReferenceActor {
            cfg: cfg.clone(),
            fc1: dense("fc1", cfg.input_dim(), cfg.fc1)?,
            fc2: dense("fc2", cfg.fc1, cfg.fc2)?,
            core,
            w_hh,
            mu: dense("mu", cfg.core, cfg.act_dim)?,
            h: vec![0.0; cfg.core],
            c: vec![0.0; cfg.core],
            buf: [
                vec![0.0; width],
                vec![0.0; width],
                vec![0.0; width],
                vec![0.0; width],
            ],
        })
    }

    /// Clears the state.
    pub fn reset(&mut self) {
        self.h.iter_mut().for_each(|v| *v = 0.0);
        self.c.iter_mut().for_each(|v| *v = 0.0);
    }

    /// One step on the full input (`[o_t, a_{t-1}]` or `o_t`): the mean action.
    pub fn step(&mut self, x: &[f32]) -> [f32; 3] {
        let [b1, b2, b3, _] = &mut self.buf;
        self.fc1.apply(x, b1);
        b1[..self.cfg.fc1].iter_mut().for_each(|v| *v = v.max(0.0));
        self.fc2.apply(&b1[..self.cfg.fc1], b2);
        b2[..self.cfg.fc2].iter_mut().for_each(|v| *v = v.max(0.0));
        let hsz = self.cfg.core;
        self.core.apply(&b2[..self.cfg.fc2], b3);
        if self.cfg.recurrent {
            for (g, gate) in b3.iter_mut().take(4 * hsz).enumerate() {
                let row = &self.w_hh[g * hsz..(g + 1) * hsz];
                *gate += dot(row, &self.h);
            }
            for k in 0..hsz {
                let i = sigmoid(b3[k]);
                let f = sigmoid(b3[hsz + k]);
                let g = b3[2 * hsz + k].tanh();
                let o = sigmoid(b3[3 * hsz + k]);
                self.c[k] = f * self.c[k] + i * g;
                self.h[k] = o * self.c[k].tanh();
            }
        } else {
            for (h, z) in self.h.iter_mut().zip(b3.iter()) {
                *h = z.max(0.0);
            }
        }
        let mut m = [0.0f32; 3];
        self.mu.apply(&self.h, &mut m);
        m.map(f32::tanh)
    }
}
