//! A hand-written LSTM over a window, forward and backward through time,
//! on flat `f32` slices: what [`lstm_op`](super::lstm_op) runs inside
//! candle's graph when `[update] lstm = "fused"`.
//!
//! Why by hand: at the small preset (64 wide) candle spends most of an
//! update in per-op overhead (about 12 tensor ops per LSTM step forward and
//! as many backward, each allocating). Here one step is one matrix product
//! (`h W_hh^T`, all four gates at once) plus one loop over the gates, and
//! the backward is two products and one loop; nothing is allocated per
//! step. The products go to `matrixmultiply::sgemm` (already in the tree
//! via nalgebra; strides give the transposes for free).
//!
//! Layouts, PyTorch's gate order i, f, g, o:
//! `xw` `[batch, steps, 4 hidden]` (the input projection with both biases,
//! computed by candle as one product for the whole window), `w_hh`
//! `[4 hidden, hidden]`, output `[batch, steps, 2 hidden]` (h then c of
//! each step). The state starts from zero.

/// Sizes of one window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Sequences.
    pub batch: usize,
    /// Steps per sequence.
    pub steps: usize,
    /// Hidden size.
    pub hidden: usize,
}

impl Dims {
    fn gates(&self) -> usize {
        4 * self.hidden
    }
}

/// What the forward keeps for the backward, time-major (`[steps, batch, ..]`).
#[derive(Debug, Clone)]
pub struct Tape {
    dims: Dims,
    /// Activated gates i, f, g, o, `[steps, batch, 4 hidden]`.
    gates: Vec<f32>,
    /// Cell, `[steps, batch, hidden]`.
    c: Vec<f32>,
    /// tanh of the cell.
    tanh_c: Vec<f32>,
    /// Output.
    h: Vec<f32>,
}

/// A read-only matrix: `rows x cols` with element (r, k) at `r * rs + k * cs`.
pub(crate) struct Mat<'a> {
    pub(crate) data: &'a [f32],
    pub(crate) rs: usize,
    pub(crate) cs: usize,
}

impl Mat<'_> {
    fn reaches(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || (rows - 1) * self.rs + (cols - 1) * self.cs < self.data.len()
    }
}

/// `c = a b + beta c` for `a` `m x k`, `b` `k x n` and a row-major `c`
/// (`m x n`), bounds checked.
pub(crate) fn gemm(m: usize, k: usize, n: usize, a: Mat, b: Mat, beta: f32, c: &mut [f32]) {
    assert!(
        a.reaches(m, k) && b.reaches(k, n),
        "gemm operand out of bounds"
    );
    assert!(m * n <= c.len(), "gemm result out of bounds");
    // SAFETY: the asserts above keep every element sgemm reads inside `a`
    // and `b` and every element it writes inside `c`; `c` is borrowed
    // mutably, so it aliases neither operand.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.data.as_ptr(),
            a.rs as isize,
            a.cs as isize,
            b.data.as_ptr(),
            b.rs as isize,
            b.cs as isize,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// tanh through one `exp`, `1 - 2 / (e^{2x} + 1)`, and below |x| = 1/4
/// (where that form loses digits to cancellation) its odd series to x^9,
/// whose next term is under 3e-9 there. Within 2e-7 (6e-7 relative) of
/// `f32::tanh`, exactly ±1 in the tails (an infinite `e^{2x}` gives 1).
/// Why: glibc's `tanhf` goes through `expm1f` and took 43 % of a training
/// run's CPU (perf, 2026-12-17); this costs about what a sigmoid does
/// (benches/learn.rs, `lstm_activation`).
#[inline]
pub fn tanh(x: f32) -> f32 {
    if x.abs() < 0.25 {
        let x2 = x * x;
        let p = 62.0 / 2835.0;
        let p = p * x2 - 17.0 / 315.0;
        let p = p * x2 + 2.0 / 15.0;
        let p = p * x2 - 1.0 / 3.0;
        x + x * x2 * p
    } else {
        1.0 - 2.0 / ((2.0 * x).exp() + 1.0)
    }
}

/// Runs the window from a zero state.
pub fn forward(d: Dims, xw: &[f32], w_hh: &[f32]) -> Tape {
    let (b, t, h, g) = (d.batch, d.steps, d.hidden, d.gates());
    assert_eq!(xw.len(), b * t * g, "xw is not [batch, steps, 4 hidden]");
    assert_eq!(w_hh.len(), g * h, "w_hh is not [4 hidden, hidden]");
    let mut tape = Tape {
        dims: d,
        gates: vec![0.0; t * b * g],
        c: vec![0.0; t * b * h],
        tanh_c: vec![0.0; t * b * h],
        h: vec![0.0; t * b * h],
    };
    for k in 0..t {
        let (before, now) = tape.h.split_at_mut(k * b * h);
        let gates = &mut tape.gates[k * b * g..(k + 1) * b * g];
        for s in 0..b {
            let row = (s * t + k) * g;
            gates[s * g..(s + 1) * g].copy_from_slice(&xw[row..row + g]);
        }
        if k > 0 {
            let h_prev = Mat {
                data: &before[(k - 1) * b * h..],
                rs: h,
                cs: 1,
            };
            // W_hh^T: element (j, r) of the transpose sits at r * h + j.
            let w_t = Mat {
                data: w_hh,
                rs: 1,
                cs: h,
            };
            gemm(b, h, g, h_prev, w_t, 1.0, gates);
        }
        let (c_before, c_rest) = tape.c.split_at_mut(k * b * h);
        let c_prev = (k > 0).then(|| &c_before[(k - 1) * b * h..]);
        let c = &mut c_rest[..b * h];
        let tanh_c = &mut tape.tanh_c[k * b * h..(k + 1) * b * h];
        let h_now = &mut now[..b * h];
        for s in 0..b {
            let a = &mut gates[s * g..(s + 1) * g];
            for j in 0..h {
                let i = sigmoid(a[j]);
                let f = sigmoid(a[h + j]);
                let gg = tanh(a[2 * h + j]);
                let o = sigmoid(a[3 * h + j]);
                (a[j], a[h + j], a[2 * h + j], a[3 * h + j]) = (i, f, gg, o);
                let cp = c_prev.as_ref().map_or(0.0, |c| c[s * h + j]);
                let cn = f * cp + i * gg;
                let tc = tanh(cn);
                c[s * h + j] = cn;
                tanh_c[s * h + j] = tc;
                h_now[s * h + j] = o * tc;
            }
        }
    }
    tape
}

impl Tape {
    /// The outputs `[batch, steps, 2 hidden]`: h then c of each step.
    pub fn output(&self) -> Vec<f32> {
        let Dims {
            batch: b,
            steps: t,
            hidden: h,
        } = self.dims;
        let mut out = vec![0.0; b * t * 2 * h];
        for k in 0..t {
            for s in 0..b {
                let src = (k * b + s) * h;
                let dst = (s * t + k) * 2 * h;
                out[dst..dst + h].copy_from_slice(&self.h[src..src + h]);
                out[dst + h..dst + 2 * h].copy_from_slice(&self.c[src..src + h]);
            }
        }
        out
    }

    /// The outputs h of every step, batch-major (`[batch, steps, hidden]`),
    /// into `out` (the native update's features).
    pub fn hidden_into(&self, out: &mut Vec<f32>) {
        let Dims {
            batch: b,
            steps: t,
            hidden: h,
        } = self.dims;
        out.clear();
        out.resize(b * t * h, 0.0);
        for k in 0..t {
            for s in 0..b {
                let src = (k * b + s) * h;
                let dst = (s * t + k) * h;
                out[dst..dst + h].copy_from_slice(&self.h[src..src + h]);
            }
        }
    }

    /// Backpropagates `grad_out` (`[batch, steps, 2 hidden]`, the gradient
    /// of h and c of each step) through the window. The state entering step
    /// `detach_after` is cut from the earlier steps (burn-in), as
    /// `LstmState::detach` does in the candle path. Returns the gradients
    /// of `xw` (`[batch, steps, 4 hidden]`) and `w_hh` (`[4 hidden, hidden]`).
    pub fn backward(
        &self,
        w_hh: &[f32],
        grad_out: &[f32],
        detach_after: usize,
    ) -> (Vec<f32>, Vec<f32>) {
        let d = self.dims;
        let (b, t, h, g) = (d.batch, d.steps, d.hidden, d.gates());
        assert_eq!(grad_out.len(), b * t * 2 * h, "grad_out is not [b, t, 2h]");
        let mut d_xw = vec![0.0; b * t * g];
        let mut d_w = vec![0.0; g * h];
        let mut da = vec![0.0; b * g];
        let mut dh_next = vec![0.0; b * h];
        let mut dc_next = vec![0.0; b * h];
        for k in (0..t).rev() {
            let at = |v: &[f32], s: usize, j: usize| v[(k * b + s) * h + j];
            for s in 0..b {
                let gates = &self.gates[(k * b + s) * g..(k * b + s + 1) * g];
                let go = &grad_out[(s * t + k) * 2 * h..(s * t + k + 1) * 2 * h];
                for j in 0..h {
                    let (i, f, gg, o) =
                        (gates[j], gates[h + j], gates[2 * h + j], gates[3 * h + j]);
                    let tc = at(&self.tanh_c, s, j);
                    let cp = if k > 0 {
                        self.c[((k - 1) * b + s) * h + j]
                    } else {
                        0.0
                    };
                    let dh = go[j] + dh_next[s * h + j];
                    let dc = go[h + j] + dc_next[s * h + j] + dh * o * (1.0 - tc * tc);
                    let row = &mut da[s * g..(s + 1) * g];
                    row[j] = dc * gg * i * (1.0 - i);
                    row[h + j] = dc * cp * f * (1.0 - f);
                    row[2 * h + j] = dc * i * (1.0 - gg * gg);
                    row[3 * h + j] = dh * tc * o * (1.0 - o);
                    dc_next[s * h + j] = dc * f;
                }
                let dst = (s * t + k) * g;
                d_xw[dst..dst + g].copy_from_slice(&da[s * g..(s + 1) * g]);
            }
            if k == 0 {
                break;
            }
            let h_prev = &self.h[(k - 1) * b * h..k * b * h];
            // dW_hh += da^T h_{k-1}: da^T (r, s) sits at s * g + r.
            let da_t = Mat {
                data: &da,
                rs: 1,
                cs: g,
            };
            gemm(g, b, h, da_t, rows(h_prev, h), 1.0, &mut d_w);
            if k == detach_after {
                dh_next.iter_mut().for_each(|v| *v = 0.0);
                dc_next.iter_mut().for_each(|v| *v = 0.0);
            } else {
                gemm(b, g, h, rows(&da, g), rows(w_hh, h), 0.0, &mut dh_next);
            }
        }
        (d_xw, d_w)
    }
}

/// A row-major matrix with `cols` columns.
pub(crate) fn rows(data: &[f32], cols: usize) -> Mat<'_> {
    Mat {
        data,
        rs: cols,
        cs: 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_is_within_2e7_of_std_and_saturates_cleanly() {
        let (mut abs, mut rel) = (0.0f32, 0.0f32);
        for k in -200_000..=200_000 {
            let x = k as f32 * 1e-4 + 1e-5;
            let e = (tanh(x) - x.tanh()).abs();
            (abs, rel) = (abs.max(e), rel.max(e / x.tanh().abs()));
        }
        assert!(
            abs <= 2e-7 && rel <= 6e-7,
            "worst error {abs}, relative {rel}"
        );
        for (x, want) in [
            (100.0, 1.0),
            (-100.0, -1.0),
            (f32::INFINITY, 1.0),
            (f32::NEG_INFINITY, -1.0),
        ] {
            assert_eq!(tanh(x), want, "tanh({x})");
        }
        assert_eq!(tanh(0.0), 0.0);
    }
}
