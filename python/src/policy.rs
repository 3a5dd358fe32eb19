//! A frozen learned policy from Python: load a file (or the bundled
//! FRSVG(0)), act step by step with its recurrent state (and its previous
//! action, part of its input) carried inside.

use std::path::PathBuf;

use navbridge::controller::{Controller, BUNDLED_POLICY};
use navbridge::observation::{Layout, Observation, OBS_DIM};
use navbridge::policy::{self, Execution};
use pyo3::prelude::*;
use pyo3::types::PyByteArray;

use crate::arrays;
use crate::errors::{bad_arg, py_err};

/// A learned policy (the Rust side of `navbridge.Policy`).
#[pyclass(module = "navbridge._navbridge")]
pub struct Policy {
    pub inner: policy::Policy,
    /// The file it came from; `None` for the bundled one.
    pub file: Option<PathBuf>,
}

fn execution(s: &str) -> PyResult<Execution> {
    s.parse().map_err(|e| bad_arg("execution", e))
}

#[pymethods]
impl Policy {
    /// Loads `NAME.safetensors` with its `NAME.json` card.
    #[staticmethod]
    #[pyo3(signature = (path, execution = "mean"))]
    fn load(path: PathBuf, execution: &str) -> PyResult<Self> {
        let ex = self::execution(execution)?;
        let inner = policy::Policy::load(&path).map_err(py_err)?;
        Ok(Policy {
            inner: inner.with_execution(ex),
            file: Some(path),
        })
    }

    /// The bundled FRSVG(0) (policies/frsvg0.safetensors as built in).
    #[staticmethod]
    #[pyo3(signature = (execution = "mean"))]
    fn bundled(execution: &str) -> PyResult<Self> {
        let ex = self::execution(execution)?;
        let inner = policy::Policy::bundled().map_err(py_err)?;
        Ok(Policy {
            inner: inner.with_execution(ex),
            file: None,
        })
    }

    /// Forgets the episode: recurrent state and previous action to zero.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Seeds the sampling noise of the episode about to start (what `eval`
    /// does with each episode's seed; only `execution="sample"` uses it).
    fn seed_episode(&mut self, seed: u64) {
        self.inner.seed_episode(seed);
    }

    /// The action (3 float32, as bytes) for a float32 observation buffer,
    /// history carried: the policy's layout's width (`observation_width`),
    /// or any newer layout's, of which it reads its own prefix.
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyByteArray>> {
        let own = self.observation_width();
        let widths: Vec<usize> = Layout::ALL
            .iter()
            .map(|l| l.width())
            .filter(|&w| w >= own)
            .collect();
        let v = arrays::f32s_in_any(obs, "observation", &widths)?;
        if !v.iter().all(|x| x.is_finite()) {
            return Err(bad_arg("observation", "a value is not finite"));
        }
        let mut o = [0.0f32; OBS_DIM];
        o[..v.len()].copy_from_slice(&v);
        let a = self.inner.try_act(&Observation(o)).map_err(py_err)?;
        Ok(arrays::out(py, a))
    }

    /// The path reports name it by (the bundled one's repository path).
    #[getter]
    fn path(&self) -> String {
        self.file
            .as_ref()
            .map_or(BUNDLED_POLICY.to_string(), |p| p.display().to_string())
    }

    /// Floats of the observation it reads (its card's layout: 38 for
    /// layout 1, 41 for layout 2, 42 for layout 3).
    #[getter]
    fn observation_width(&self) -> usize {
        self.inner.network().obs_dim
    }

    /// The observation layout it reads (its card's `layout_version`: 1, 2
    /// or 3).
    #[getter]
    fn observation_layout(&self) -> u32 {
        self.inner.card().observation.layout_version
    }

    /// Steps of history it acts on (its card's memory horizon); None: the
    /// whole episode.
    #[getter]
    fn memory_steps(&self) -> Option<usize> {
        self.inner.card().memory_steps
    }

    /// Whether this is the bundled policy.
    #[getter]
    fn is_bundled(&self) -> bool {
        self.file.is_none()
    }

    /// The card's algorithm ("frsvg0", ...).
    #[getter]
    fn algorithm(&self) -> String {
        self.inner.card().algorithm.clone()
    }

    /// `mean` or `sample`.
    #[getter]
    fn execution(&self) -> String {
        self.inner.execution().to_string()
    }

    fn __repr__(&self) -> String {
        format!(
            "Policy({:?}, algorithm={:?}, execution={:?})",
            self.path(),
            self.algorithm(),
            self.execution()
        )
    }
}
