//! The hand-written LSTM ([`lstm_kernel`](super::lstm_kernel)) as one
//! candle custom op with its own backward, so the rest of an update (FC
//! layers, heads, losses, Adam) stays in candle while the recurrence runs
//! as one node of the graph instead of ~12 per step.
//!
//! `xw` `[batch, steps, 4 hidden]` and `w_hh` `[4 hidden, hidden]` in,
//! `[batch, steps, 2 hidden]` (h, c of each step) out, from a zero state.

use std::sync::Mutex;

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};

use crate::policy::lstm_kernel::{self, Dims, Tape};

/// One application of the LSTM to a window; keeps its forward's tape for
/// the backward.
pub(crate) struct LstmOp {
    hidden: usize,
    /// Steps whose state does not carry gradient into the earlier ones.
    detach_after: usize,
    tape: Mutex<Option<Tape>>,
}

impl LstmOp {
    pub(crate) fn new(hidden: usize, detach_after: usize) -> Self {
        LstmOp {
            hidden,
            detach_after,
            tape: Mutex::new(None),
        }
    }

    fn dims(&self, xw: &Shape) -> Result<Dims> {
        let (batch, steps, g) = xw.dims3()?;
        if g != 4 * self.hidden {
            candle_core::bail!("lstm op: xw has {g} columns, not 4 x {}", self.hidden);
        }
        Ok(Dims {
            batch,
            steps,
            hidden: self.hidden,
        })
    }
}

/// The contiguous `f32` data of a storage under its layout.
fn contiguous<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("lstm op: {what} is not contiguous"),
    }
}

impl CustomOp2 for LstmOp {
    fn name(&self) -> &'static str {
        "navbridge-lstm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let d = self.dims(l1.shape())?;
        let xw = contiguous(s1, l1, "xw")?;
        let w = contiguous(s2, l2, "w_hh")?;
        if l2.dims() != [4 * d.hidden, d.hidden] {
            candle_core::bail!("lstm op: w_hh is {:?}, not [4h, h]", l2.dims());
        }
        let tape = lstm_kernel::forward(d, xw, w);
        let out = tape.output();
        *self.tape.lock().expect("lstm tape lock") = Some(tape);
        Ok((
            CpuStorage::F32(out),
            Shape::from((d.batch, d.steps, 2 * d.hidden)),
        ))
    }

    fn bwd(
        &self,
        xw: &Tensor,
        w_hh: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let w: Vec<f32> = w_hh.flatten_all()?.to_vec1()?;
        let go: Vec<f32> = grad_res.flatten_all()?.to_vec1()?;
        let mut kept = self.tape.lock().expect("lstm tape lock");
        if kept.is_none() {
            let x: Vec<f32> = xw.flatten_all()?.to_vec1()?;
            *kept = Some(lstm_kernel::forward(self.dims(xw.shape())?, &x, &w));
        }
        let tape = kept.as_ref().expect("tape just set");
        let (d_xw, d_w) = tape.backward(&w, &go, self.detach_after);
        Ok((
            Some(Tensor::from_vec(d_xw, xw.shape(), xw.device())?),
            Some(Tensor::from_vec(d_w, w_hh.shape(), w_hh.device())?),
        ))
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Tensor, Var};
    use candle_nn::{VarBuilder, VarMap};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::policy::net::{Critic, LstmKernel, NetConfig};

    fn sorted(map: &VarMap) -> Vec<(String, Var)> {
        let mut v: Vec<_> = map.data().lock().unwrap().clone().into_iter().collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    fn uniform(rng: &mut ChaCha8Rng, shape: &[usize], b: f32) -> Tensor {
        let n = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-b..b)).collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    /// A small-preset critic whose weights are all drawn from seed 5.
    fn critic(kernel: LstmKernel) -> (Critic, VarMap) {
        let map = VarMap::new();
        let net = NetConfig::preset("small", true).unwrap();
        let vb = VarBuilder::from_varmap(&map, DType::F32, &Device::Cpu);
        let mut c = Critic::new(vb, &net).unwrap();
        c.set_lstm_kernel(kernel);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for (_, v) in sorted(&map) {
            v.set(&uniform(&mut rng, v.dims(), 0.3)).unwrap();
        }
        (c, map)
    }

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> (f32, f32) {
        let d = (a - b).unwrap().abs().unwrap().max_all().unwrap();
        let m = a.abs().unwrap().max_all().unwrap();
        (d.to_scalar().unwrap(), m.to_scalar().unwrap())
    }

    /// The fused LSTM gives candle's features and candle's gradient of
    /// every trunk weight, element by element, to 1e-5 (relative to the
    /// largest element where that exceeds 1), with and without burn-in.
    #[test]
    fn fused_lstm_matches_candle_outputs_and_gradients() {
        let (old, old_vars) = critic(LstmKernel::Candle);
        let (new, new_vars) = critic(LstmKernel::Fused);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let input = NetConfig::preset("small", true).unwrap().input_dim();
        let x = uniform(&mut rng, &[5, 12, input], 1.0);
        let r = uniform(&mut rng, &[5, 12, 64], 1.0);
        for detach_after in [0, 5] {
            let z_old = old.features(&x, detach_after).unwrap();
            let z_new = new.features(&x, detach_after).unwrap();
            let (d, _) = max_abs_diff(&z_old, &z_new);
            assert!(d <= 1e-5, "features differ by {d} (burn-in {detach_after})");
            let g_old = (z_old * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let g_new = (z_new * &r).unwrap().sum_all().unwrap().backward().unwrap();
            let mut reached = 0;
            for ((name, a), (_, b)) in sorted(&old_vars).iter().zip(sorted(&new_vars)) {
                let (Some(ga), Some(gb)) = (g_old.get(a.as_tensor()), g_new.get(b.as_tensor()))
                else {
                    assert!(
                        name.starts_with('q'),
                        "{name}: gradient missing on one side"
                    );
                    continue;
                };
                let (d, m) = max_abs_diff(ga, gb);
                assert!(
                    d <= 1e-5 * m.max(1.0),
                    "{name}: grads differ by {d} (max {m})"
                );
                assert!(m > 0.0, "{name}: zero gradient");
                reached += 1;
            }
            assert_eq!(reached, 8, "fc1, fc2 and the LSTM's four tensors");
        }
    }
}
