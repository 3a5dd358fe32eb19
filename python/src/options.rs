//! The arguments the Python side passes, parsed once into library values:
//! which world an environment draws from, and an evaluation's setup (a JSON
//! document, so that Ray tasks and the sweep's files carry the same value).

use std::path::PathBuf;

use navbridge::controller::Aids;
use navbridge::env::{self, EnvConfig};
use navbridge::eval::{self, EvalConfig};
use navbridge::observation::Layout;
use navbridge::policy::Execution;
use navbridge::prior::PriorError;
use navbridge::world::generate::Knobs;
use navbridge::world::{EnvKind, Scenario};
use pyo3::PyResult;
use serde::Deserialize;

use crate::errors::{bad_arg, py_err};

/// One environment's world: a built-in ENV-I..IV or a scenario file, its
/// knobs and its constants (with `realism` as the realism preset, as
/// `--realism` gives it, and `layout`, where given, as the config's
/// `observation_layout`).
pub fn one_env(
    name: &str,
    scenario: Option<PathBuf>,
    density: f32,
    scale: f32,
    config: Option<PathBuf>,
    realism: Option<&str>,
    layout: Option<u32>,
) -> PyResult<env::Env> {
    let scenario = match scenario {
        Some(p) => Scenario::load(&p),
        None => name.parse::<EnvKind>().map(EnvKind::scenario),
    }
    .map_err(py_err)?;
    let knobs = Knobs { density, scale }.validated().map_err(py_err)?;
    let mut config = env_config(config.as_deref(), realism)?;
    if let Some(v) = layout {
        config.observation_layout =
            Layout::try_from(v).map_err(|m| bad_arg("observation_layout", m))?;
    }
    env::Env::new(config, vec![scenario], knobs).map_err(py_err)
}

/// The constants of `--env-config FILE` with the `--realism` preset, checked.
fn env_config(file: Option<&std::path::Path>, realism: Option<&str>) -> PyResult<EnvConfig> {
    let preset = realism
        .map(str::parse::<navbridge::realism::Preset>)
        .transpose()
        .map_err(py_err)?;
    EnvConfig::load(file)
        .and_then(|c| c.with_realism_preset(preset))
        .map_err(py_err)
}

/// An evaluation's setup: the fields of `navbridge eval`'s flags.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setup {
    /// `--envs`.
    pub envs: String,
    /// `--scenario` (repeatable; replaces `envs`).
    #[serde(default)]
    pub scenario: Vec<PathBuf>,
    /// `--episodes`.
    pub episodes: usize,
    /// `--seed`.
    pub seed: u64,
    /// `--density`.
    pub density: f32,
    /// `--scale`.
    pub scale: f32,
    /// `--env-config`.
    #[serde(default)]
    pub config: Option<PathBuf>,
    /// `--realism` (a preset name; default: the config's, else ideal).
    #[serde(default)]
    pub realism: Option<String>,
    /// `--execution` (`mean` or `sample`).
    pub execution: String,
    /// `--threads` (default: all cores).
    #[serde(default)]
    pub threads: Option<usize>,
    /// Plan each mission with the oracle for the path efficiency (what
    /// `navbridge eval` does unless `--no-efficiency`); default off.
    #[serde(default)]
    pub efficiency: bool,
    /// `--governor`: the speed governor over the controller; default off.
    #[serde(default)]
    pub governor: bool,
    /// `--escape`: the mapper takes over the controller's stalls; default off.
    #[serde(default)]
    pub escape: bool,
    /// `--guide`: with the escape, the controller flies towards the
    /// escape's path; default off.
    #[serde(default)]
    pub guide: bool,
    /// `--known-buildings`: each episode's buildings shown to the
    /// controller beforehand; default off.
    #[serde(default)]
    pub known_buildings: bool,
    /// `--prior-offset`: the buildings' map this many metres off; default 0.
    #[serde(default)]
    pub prior_offset: f32,
    /// `--prior-missing`: the chance a building is missing from it; default 0.
    #[serde(default)]
    pub prior_missing: f32,
}

impl Setup {
    /// Parses the JSON the Python side wrote.
    pub fn parse(json: &str) -> PyResult<Setup> {
        serde_json::from_str(json).map_err(|e| bad_arg("evaluation setup", e))
    }

    /// The evaluation it describes, every value checked as `eval` does.
    pub fn config(&self) -> PyResult<EvalConfig> {
        let knobs = Knobs {
            density: self.density,
            scale: self.scale,
        }
        .validated()
        .map_err(py_err)?;
        eval::check_episodes(self.episodes).map_err(py_err)?;
        self.aids().check("guide", "escape=True").map_err(py_err)?;
        Ok(EvalConfig {
            scenarios: eval::scenarios(&self.envs, &self.scenario).map_err(py_err)?,
            episodes: self.episodes,
            seed: self.seed,
            knobs,
            env: env_config(self.config.as_deref(), self.realism.as_deref())?,
            keep_trajectories: 0,
            prior: PriorError {
                offset_m: self.prior_offset,
                missing: self.prior_missing,
            }
            .for_map(
                self.known_buildings,
                "known_buildings=True",
                ["prior_offset", "prior_missing"],
            )
            .map_err(py_err)?,
        })
    }

    /// What `escape`, `governor` and `guide` add round the controller.
    pub fn aids(&self) -> Aids {
        Aids {
            escape: self.escape,
            governor: self.governor,
            guide: self.guide,
        }
    }

    /// `mean` or `sample`.
    pub fn execution(&self) -> PyResult<Execution> {
        self.execution.parse().map_err(|e| bad_arg("execution", e))
    }

    /// A worker pool of `threads` (all cores without).
    pub fn pool(&self) -> PyResult<rayon::ThreadPool> {
        let threads = match self.threads {
            Some(t) if t == 0 || t > 1024 => {
                return Err(bad_arg("threads", format!("{t} is outside [1, 1024]")))
            }
            Some(t) => t,
            None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        };
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(py_err)
    }
}
