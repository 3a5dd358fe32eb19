//! One network's parameters as one flat `f32` buffer, laid out tensor
//! after tensor in the var map's sorted name order, so that the gradient,
//! the Adam moments and the soft target update are single loops over
//! equal-length buffers, and a tensor is a range of it.

use std::collections::HashMap;
use std::ops::Range;

use candle_core::{Device, Tensor, Var};

/// Where each named tensor of a network lives in its flat buffer.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Layout {
    entries: Vec<(String, Vec<usize>, Range<usize>)>,
    len: usize,
}

impl Layout {
    /// The layout of `vars` (sorted by name, as `agent::named_vars` gives).
    pub(crate) fn of(vars: &[(String, Var)]) -> Self {
        let mut len = 0;
        let entries = vars
            .iter()
            .map(|(k, v)| {
                let n = v.elem_count();
                len += n;
                (k.clone(), v.dims().to_vec(), len - n..len)
            })
            .collect();
        Layout { entries, len }
    }

    /// Elements in all.
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// The range of tensor `name`; a missing name is a bug of the caller
    /// (the layouts come from the nets `policy::net` builds).
    pub(crate) fn range(&self, name: &str) -> Range<usize> {
        self.entries
            .iter()
            .find(|e| e.0 == name)
            .map(|e| e.2.clone())
            .unwrap_or_else(|| panic!("native update: no tensor {name} in the net"))
    }

    /// Each tensor's range, in order (the clip norm sums per tensor, as
    /// the candle Adam does).
    pub(crate) fn ranges(&self) -> impl Iterator<Item = &Range<usize>> {
        self.entries.iter().map(|e| &e.2)
    }

    /// Reads the current values of `vars` (same order as the layout).
    pub(crate) fn read(&self, vars: &[(String, Var)]) -> candle_core::Result<Vec<f32>> {
        self.read_tensors(vars.iter().map(|(_, v)| v.as_tensor().clone()))
    }

    /// Flattens tensors given in the layout's order.
    pub(crate) fn read_tensors(
        &self,
        ts: impl Iterator<Item = Tensor>,
    ) -> candle_core::Result<Vec<f32>> {
        let mut out = Vec::with_capacity(self.len);
        for t in ts {
            out.extend(t.flatten_all()?.to_vec1::<f32>()?);
        }
        if out.len() != self.len {
            candle_core::bail!(
                "native update: {} values for {} params",
                out.len(),
                self.len
            );
        }
        Ok(out)
    }

    /// Writes `data` into `vars` (same order as the layout).
    pub(crate) fn write(&self, data: &[f32], vars: &[(String, Var)]) -> candle_core::Result<()> {
        for ((_, shape, r), (_, v)) in self.entries.iter().zip(vars) {
            v.set(&Tensor::from_slice(
                &data[r.clone()],
                shape.as_slice(),
                &Device::Cpu,
            )?)?;
        }
        Ok(())
    }

    /// `data` as named tensors `{prefix}{name}` (checkpoints).
    pub(crate) fn tensors(
        &self,
        prefix: &str,
        data: &[f32],
        out: &mut HashMap<String, Tensor>,
    ) -> candle_core::Result<()> {
        for (k, shape, r) in &self.entries {
            let t = Tensor::from_slice(&data[r.clone()], shape.as_slice(), &Device::Cpu)?;
            out.insert(format!("{prefix}{k}"), t);
        }
        Ok(())
    }
}

/// Two disjoint mutable ranges of one buffer (a layer's weight and bias
/// gradients).
pub(crate) fn pair_mut(
    v: &mut [f32],
    a: Range<usize>,
    b: Range<usize>,
) -> (&mut [f32], &mut [f32]) {
    assert!(a.end <= b.start || b.end <= a.start, "overlapping ranges");
    if a.start < b.start {
        let (lo, hi) = v.split_at_mut(b.start);
        (&mut lo[a], &mut hi[..b.end - b.start])
    } else {
        let (lo, hi) = v.split_at_mut(a.start);
        (&mut hi[..a.end - a.start], &mut lo[b])
    }
}
