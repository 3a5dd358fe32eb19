//! Many environments stepped together in Rust on all cores (rayon), numpy
//! arrays in and out: the core of `navbridge.VectorEnv`. Autoreset is
//! Gymnasium 1.x's default, next-step: the step after an episode ends
//! resets that slot (its action is ignored) and returns the new episode's
//! first observation with reward 0 and neither flag set.

use std::path::PathBuf;
use std::time::Instant;

use navbridge::env::{EnvError, Outcome};
use navbridge::observation::OBS_DIM;
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyDict};
use rayon::prelude::*;

use crate::arrays;
use crate::env::{outcome_word, terms_array, Slot, TERM_NAMES};
use crate::errors::{bad_arg, py_err};
use crate::options::one_env;

/// What one slot did in one vector step.
struct SlotStep {
    obs: [f32; OBS_DIM],
    reward: f32,
    outcome: Outcome,
    terms: [f32; 6],
    /// False where the slot was reset instead of stepped.
    stepped: bool,
}

impl Slot {
    fn vector_step(&mut self, action: [f32; 3]) -> Result<SlotStep, EnvError> {
        if self.env.outcome().is_done() {
            let obs = self.reset(None)?;
            return Ok(SlotStep {
                obs: obs.0,
                reward: 0.0,
                outcome: Outcome::Running,
                terms: [0.0; 6],
                stepped: false,
            });
        }
        let r = self.env.step(action)?;
        Ok(SlotStep {
            obs: r.observation.0,
            reward: r.reward,
            outcome: r.outcome,
            terms: terms_array(&r.terms),
            stepped: true,
        })
    }
}

/// The Rust side of `navbridge.VectorEnv`.
#[pyclass(module = "navbridge._navbridge")]
pub struct VectorEnv {
    slots: Vec<Slot>,
    core_s: f64,
}

#[pymethods]
impl VectorEnv {
    #[new]
    #[pyo3(signature = (n, env = "IV", scenario = None, density = 1.0, scale = 1.0, config = None, seed = None, realism = None, observation_layout = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n: usize,
        env: &str,
        scenario: Option<PathBuf>,
        density: f32,
        scale: f32,
        config: Option<PathBuf>,
        seed: Option<u64>,
        realism: Option<&str>,
        observation_layout: Option<u32>,
    ) -> PyResult<Self> {
        if !(1..=65536).contains(&n) {
            return Err(bad_arg("num_envs", format!("{n} is outside [1, 65536]")));
        }
        let first = one_env(
            env,
            scenario,
            density,
            scale,
            config,
            realism,
            observation_layout,
        )?;
        let base = seed.unwrap_or(0);
        let mut slots = Vec::with_capacity(n);
        for i in 0..n {
            let e = navbridge::env::Env::new(
                first.config().clone(),
                first.scenarios().to_vec(),
                first.knobs(),
            )
            .map_err(py_err)?;
            slots.push(Slot::new(e, Some(base.wrapping_add(i as u64))));
        }
        Ok(VectorEnv { slots, core_s: 0.0 })
    }

    /// Resets every slot (slot i to `seeds[i]` where given, else its next
    /// episode): observations (n, observation_width) float32 and episode seeds (n,) uint64,
    /// as bytes.
    #[pyo3(signature = (seeds = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seeds: Option<Vec<Option<u64>>>,
    ) -> PyResult<(Bound<'py, PyByteArray>, Bound<'py, PyByteArray>)> {
        if let Some(s) = &seeds {
            if s.len() != self.slots.len() {
                return Err(bad_arg(
                    "seed",
                    format!("{} seeds for {} environments", s.len(), self.slots.len()),
                ));
            }
        }
        let slots = &mut self.slots;
        let obs: Result<Vec<[f32; OBS_DIM]>, EnvError> = py.detach(|| {
            slots
                .par_iter_mut()
                .enumerate()
                .map(|(i, s)| s.reset(seeds.as_ref().and_then(|v| v[i])).map(|o| o.0))
                .collect()
        });
        let obs = obs.map_err(py_err)?;
        let seeds = self.slots.iter().map(Slot::episode_seed);
        let w = self.observation_width();
        Ok((
            arrays::out(py, obs.iter().flat_map(|o| o[..w].iter().copied())),
            arrays::out(py, seeds),
        ))
    }

    /// Steps every slot with its row of `actions` (a C-contiguous float32
    /// (n, 3) buffer); returns observations (n, observation_width) float32, rewards (n,)
    /// float64, terminated and truncated (n,) bool as bytes, and a dict of
    /// info values.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyByteArray>,
        Bound<'py, PyByteArray>,
        Bound<'py, PyByteArray>,
        Bound<'py, PyByteArray>,
        Bound<'py, PyDict>,
    )> {
        let a = arrays::f32s_in(actions, "actions", 3 * self.slots.len())?;
        let acts: Vec<[f32; 3]> = a.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect();
        let slots = &mut self.slots;
        let (steps, secs) = py.detach(|| {
            let t = Instant::now();
            let r: Result<Vec<SlotStep>, EnvError> = slots
                .par_iter_mut()
                .zip(acts.par_iter())
                .map(|(s, &a)| s.vector_step(a))
                .collect();
            (r, t.elapsed().as_secs_f64())
        });
        self.core_s += secs;
        let steps = steps.map_err(py_err)?;
        let w = self.observation_width();
        Ok((
            arrays::out(py, steps.iter().flat_map(|s| s.obs[..w].iter().copied())),
            arrays::out(py, steps.iter().map(|s| s.reward as f64)),
            arrays::out(py, steps.iter().map(|s| s.outcome.is_terminal())),
            arrays::out(py, steps.iter().map(|s| s.outcome == Outcome::Trapped)),
            self.info(py, &steps)?,
        ))
    }

    /// Seconds spent inside the Rust stepping so far (for the per-step
    /// Python overhead in docs/benchmarks.md).
    #[getter]
    fn core_seconds(&self) -> f64 {
        self.core_s
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// Steps per episode before the time limit truncates it.
    #[getter]
    fn max_steps(&self) -> usize {
        self.slots[0].env.max_steps()
    }

    /// Floats per observation row: the config's `observation_layout`.
    #[getter]
    fn observation_width(&self) -> usize {
        self.slots[0].env.config().observation_layout.width()
    }
}

impl VectorEnv {
    /// The step's info values (bytes of float32 / uint64 / bool): per slot its outcome, distance to the goal,
    /// episode seed, and (where it stepped) the reward terms.
    fn info<'py>(&self, py: Python<'py>, steps: &[SlotStep]) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let words: Vec<&str> = steps.iter().map(|s| outcome_word(s.outcome)).collect();
        d.set_item("outcome", words)?;
        let dist = self.slots.iter().map(|s| s.env.goal_distance_m());
        d.set_item("distance_to_goal_m", arrays::out(py, dist))?;
        let seeds = self.slots.iter().map(Slot::episode_seed);
        d.set_item("episode_seed", arrays::out(py, seeds))?;
        d.set_item("stepped", arrays::out(py, steps.iter().map(|s| s.stepped)))?;
        let terms = PyDict::new(py);
        for (k, name) in TERM_NAMES.iter().enumerate() {
            terms.set_item(name, arrays::out(py, steps.iter().map(|s| s.terms[k])))?;
        }
        d.set_item("reward_terms", terms)?;
        Ok(d)
    }
}
