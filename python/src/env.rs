//! One environment, episode by episode: the core of `navbridge.NavbridgeEnv`
//! (the Gymnasium env) and, as [`Slot`], of each of the vector env's slots.

use std::path::PathBuf;

use nalgebra::Point3;
use navbridge::env::{self, EnvError, Outcome, StepResult};
use navbridge::observation::Observation;
use navbridge::plot::{view_around, MapPlot, Track};
use navbridge::reward::RewardTerms;
use navbridge::seed;
use pyo3::prelude::*;
use pyo3::types::{PyByteArray, PyDict};

use crate::arrays;
use crate::errors::{bad_arg, py_err};
use crate::options::one_env;

/// An environment and the seeds of its resets: `reset(Some(s))` flies the
/// episode of seed `s` (the one `eval` flies with that episode seed), each
/// `reset(None)` after it the next of [`seed::reset_episode_seed`].
pub struct Slot {
    pub env: env::Env,
    reset_seed: u64,
    next_episode: u64,
}

impl Slot {
    /// A slot whose first unseeded reset flies `seed` (0 without).
    pub fn new(env: env::Env, seed: Option<u64>) -> Slot {
        Slot {
            env,
            reset_seed: seed.unwrap_or(0),
            next_episode: 0,
        }
    }

    /// Starts the next episode (of `seed` when given).
    pub fn reset(&mut self, seed: Option<u64>) -> Result<Observation, EnvError> {
        if let Some(s) = seed {
            self.reset_seed = s;
            self.next_episode = 0;
        }
        let episode = seed::reset_episode_seed(self.reset_seed, self.next_episode);
        self.next_episode += 1;
        self.env.reset(episode)
    }

    /// The episode seed of the current episode.
    pub fn episode_seed(&self) -> u64 {
        self.env.spec().seed
    }
}

/// The word for an outcome, as in reports ("success", ...).
pub fn outcome_word(o: Outcome) -> &'static str {
    o.word()
}

/// The reward terms' names, in the order of [`terms_array`].
pub const TERM_NAMES: [&str; 6] = ["transfer", "obstacle", "speed", "safe", "step", "terminal"];

/// The reward terms in [`TERM_NAMES`] order.
pub fn terms_array(t: &RewardTerms) -> [f32; 6] {
    [t.transfer, t.obstacle, t.speed, t.safe, t.step, t.terminal]
}

/// The action in a float32 buffer of 3 values.
pub fn action_of(a: &Bound<'_, PyAny>) -> PyResult<[f32; 3]> {
    let v = arrays::f32s_in(a, "action", 3)?;
    Ok([v[0], v[1], v[2]])
}

/// The Rust side of one Gymnasium environment.
#[pyclass(module = "navbridge._navbridge")]
pub struct Env {
    slot: Slot,
    trajectory: Vec<Point3<f32>>,
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (env = "IV", scenario = None, density = 1.0, scale = 1.0, config = None, seed = None, realism = None, observation_layout = None))]
    #[allow(clippy::too_many_arguments)] // Python's keyword arguments, one each
    fn new(
        env: &str,
        scenario: Option<PathBuf>,
        density: f32,
        scale: f32,
        config: Option<PathBuf>,
        seed: Option<u64>,
        realism: Option<&str>,
        observation_layout: Option<u32>,
    ) -> PyResult<Self> {
        let env = one_env(
            env,
            scenario,
            density,
            scale,
            config,
            realism,
            observation_layout,
        )?;
        Ok(Env {
            slot: Slot::new(env, seed),
            trajectory: Vec::new(),
        })
    }

    /// Starts an episode: (observation bytes, info).
    #[pyo3(signature = (seed = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
    ) -> PyResult<(Bound<'py, PyByteArray>, Bound<'py, PyDict>)> {
        let obs = self.slot.reset(seed).map_err(py_err)?;
        self.trajectory = vec![self.slot.env.state().position];
        let info = self.info(py, None)?;
        Ok((
            arrays::out(py, obs.0[..self.observation_width()].iter().copied()),
            info,
        ))
    }

    /// Flies one action (a float32 buffer of 3): (observation bytes,
    /// reward, terminated, truncated, info).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyByteArray>, f64, bool, bool, Bound<'py, PyDict>)> {
        let action = action_of(action)?;
        let r = self.slot.env.step(action).map_err(py_err)?;
        self.trajectory.push(self.slot.env.state().position);
        let info = self.info(py, Some(&r))?;
        Ok((
            arrays::out(
                py,
                r.observation.0[..self.observation_width()].iter().copied(),
            ),
            r.reward as f64,
            r.outcome.is_terminal(),
            r.outcome == Outcome::Trapped,
            info,
        ))
    }

    /// The top view with the trajectory so far: (height, width, 3) uint8
    /// RGB bytes.
    #[pyo3(signature = (width = 480, height = 480))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        width: u32,
        height: u32,
    ) -> PyResult<Bound<'py, PyByteArray>> {
        if !(64..=4096).contains(&width) || !(64..=4096).contains(&height) {
            return Err(bad_arg(
                "render size",
                format!("{width}x{height} is outside 64..4096 pixels"),
            ));
        }
        let env = &self.slot.env;
        let spec = env.spec();
        let view = view_around(self.trajectory.iter().copied().chain([spec.goal]), 40.0);
        let plot = MapPlot {
            world: env.world(),
            title: format!("{}: {}", env.world().name, outcome_word(env.outcome())),
            start_goal: Some((spec.start, spec.goal)),
            tracks: vec![Track {
                points: &self.trajectory,
                outcome: env.outcome(),
            }],
            view: Some(view),
            size_px: (width, height),
        };
        let rgb = plot
            .render_rgb()
            .map_err(pyo3::exceptions::PyRuntimeError::new_err)?;
        Ok(PyByteArray::new(py, &rgb))
    }

    /// Steps per episode before the time limit truncates it.
    #[getter]
    fn max_steps(&self) -> usize {
        self.slot.env.max_steps()
    }

    /// Floats per observation: the config's `observation_layout` (38 for
    /// layout 1, the default; 41 with the velocity, 42 with the headroom).
    #[getter]
    fn observation_width(&self) -> usize {
        self.slot.env.config().observation_layout.width()
    }

    /// The scenario's name ("ENV-IV", ...).
    #[getter]
    fn name(&self) -> String {
        self.slot.env.scenarios()[0].name.clone()
    }
}

impl Env {
    fn info<'py>(
        &self,
        py: Python<'py>,
        step: Option<&StepResult>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let env = &self.slot.env;
        let d = PyDict::new(py);
        d.set_item("outcome", outcome_word(env.outcome()))?;
        d.set_item("distance_to_goal_m", env.goal_distance_m())?;
        d.set_item("episode_seed", self.slot.episode_seed())?;
        d.set_item("steps", env.steps())?;
        d.set_item("path_length_m", env.path_length_m())?;
        if let Some(r) = step {
            let terms = PyDict::new(py);
            for (k, v) in TERM_NAMES.iter().zip(terms_array(&r.terms)) {
                terms.set_item(k, v)?;
            }
            d.set_item("reward_terms", terms)?;
        }
        Ok(d)
    }
}
