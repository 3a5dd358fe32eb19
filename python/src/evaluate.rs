//! The evaluation harness from Python: `navbridge eval` on a controller
//! spec (reactive, bundled, a policy file) on all cores, or on a Python
//! callable (one thread, holding the GIL only while it acts); batches of
//! episodes for Ray tasks and their summary; the sweep's charts.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use navbridge::controller::{Choice, Controller, Flier};
use navbridge::eval::{self, EpisodeRecord, EvalConfig};
use navbridge::observation::Observation;
use navbridge::plot::RateChart;
use navbridge::policy::Execution;
use navbridge::vehicle::Action;
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use serde::Deserialize;

use crate::arrays;
use crate::errors::{bad_arg, py_err};
use crate::options::Setup;

/// Which Rust controller flies, as the Python side writes it.
#[derive(Debug, Clone, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum ControllerSpec {
    Reactive,
    Bug,
    Mapper,
    MapperLoop,
    Bundled,
    Policy { path: PathBuf },
}

/// Everything one evaluation needs, checked as `navbridge eval` checks it.
struct Plan {
    setup: Setup,
    cfg: EvalConfig,
}

impl Plan {
    fn new(setup_json: &str) -> PyResult<Plan> {
        let setup = Setup::parse(setup_json)?;
        let cfg = setup.config()?;
        Ok(Plan { setup, cfg })
    }

    /// The controller of `spec_json`, fit for these episodes, acting per
    /// the setup's execution.
    fn flier(&self, spec_json: &str) -> PyResult<Flier> {
        let spec: ControllerSpec =
            serde_json::from_str(spec_json).map_err(|e| bad_arg("controller", e))?;
        let choice = match spec {
            ControllerSpec::Reactive => Choice::Reactive,
            ControllerSpec::Bug => Choice::Bug,
            ControllerSpec::Mapper => Choice::Mapper,
            ControllerSpec::MapperLoop => Choice::MapperLoop,
            ControllerSpec::Bundled => Choice::Bundled,
            ControllerSpec::Policy { path } => Choice::Policy(path),
        };
        if self.setup.escape {
            choice.check_escapable("escape").map_err(py_err)?;
        }
        let execution = self.setup.execution()?;
        match choice.load(&self.cfg.env).map_err(py_err)? {
            Flier::Policy { path, policy } => Ok(Flier::Policy {
                path,
                policy: Box::new(policy.with_execution(execution)),
            }),
            Flier::Reactive(_) | Flier::Bug(_) | Flier::Mapper(_) if execution != Execution::Mean => {
                Err(bad_arg(
                    "execution",
                    format!(
                        "`{execution}` needs a policy: the reactive, bug and mapper controllers have no distribution"
                    ),
                ))
            }
            rule => Ok(rule),
        }
    }

    /// What the evaluation measures beyond the rates: the oracle's path
    /// efficiency only when asked (`efficiency=True`; `navbridge eval`
    /// plans by default and `--no-efficiency` is the Python default,
    /// because planning costs more than flying on the dense worlds).
    fn measures(&self) -> eval::Measures {
        eval::Measures {
            efficiency: self.setup.efficiency,
        }
    }

    /// `controller` with the mapper's escape and under the speed governor
    /// when the setup asks for them (`navbridge eval --escape --governor`).
    fn wrap(&self, controller: Box<dyn Controller>) -> Box<dyn Controller> {
        self.setup.aids().wrap(controller, &self.cfg.env)
    }

    /// Flies `jobs` with `flier` (governed as the setup says) on the
    /// setup's threads, the GIL released.
    fn fly(
        &self,
        py: Python<'_>,
        flier: &Flier,
        jobs: &[(usize, usize)],
    ) -> PyResult<Vec<EpisodeRecord>> {
        let pool = self.setup.pool()?;
        py.detach(|| {
            pool.install(|| {
                eval::evaluate_measured(
                    &self.cfg,
                    jobs,
                    self.measures(),
                    || self.wrap(flier.boxed()),
                    &|| {},
                )
            })
        })
        .map_err(py_err)
    }

    fn report(&self, flier: &Flier, records: &[EpisodeRecord]) -> PyResult<String> {
        let (name, algo) = flier.report_names();
        let mut report = eval::summarize(&self.cfg, &name, &algo, records);
        report.describe_policy(flier.policy().map(|p| p.card()));
        report.governed = self.setup.governor;
        report.escaped = self.setup.escape;
        report.guided = self.setup.guide;
        serde_json::to_string(&report).map_err(py_err)
    }
}

/// `navbridge eval --json` as a JSON string, for a Rust controller.
#[pyfunction]
pub fn evaluate(py: Python<'_>, controller: &str, setup: &str) -> PyResult<String> {
    let plan = Plan::new(setup)?;
    let flier = plan.flier(controller)?;
    let records = plan.fly(py, &flier, &eval::jobs(&plan.cfg))?;
    plan.report(&flier, &records)
}

/// The records (JSON list) of some episodes of an evaluation, given as
/// (row, index) pairs: one Ray task's batch.
#[pyfunction]
pub fn evaluate_batch(
    py: Python<'_>,
    controller: &str,
    setup: &str,
    jobs: Vec<(usize, usize)>,
) -> PyResult<String> {
    let plan = Plan::new(setup)?;
    let flier = plan.flier(controller)?;
    for &(row, index) in &jobs {
        if row >= plan.cfg.scenarios.len() || index >= plan.cfg.episodes {
            return Err(bad_arg(
                "jobs",
                format!("({row}, {index}) is not an episode of this evaluation"),
            ));
        }
    }
    let records = plan.fly(py, &flier, &jobs)?;
    serde_json::to_string(&records).map_err(py_err)
}

/// Every (row, index) pair of an evaluation, in the report's order.
#[pyfunction]
pub fn eval_jobs(setup: &str) -> PyResult<Vec<(usize, usize)>> {
    Ok(eval::jobs(&Plan::new(setup)?.cfg))
}

/// The report (JSON) of an evaluation's records, gathered from batches.
#[pyfunction]
pub fn summarize(controller: &str, setup: &str, records: &str) -> PyResult<String> {
    let plan = Plan::new(setup)?;
    let flier = plan.flier(controller)?;
    let mut records: Vec<EpisodeRecord> =
        serde_json::from_str(records).map_err(|e| bad_arg("records", e))?;
    records.sort_by_key(|r| (r.row, r.index));
    let expected = eval::jobs(&plan.cfg);
    let got: Vec<(usize, usize)> = records.iter().map(|r| (r.row, r.index)).collect();
    if got != expected {
        return Err(bad_arg(
            "records",
            format!(
                "{} records do not cover the {} episodes of this evaluation once each",
                got.len(),
                expected.len()
            ),
        ));
    }
    plan.report(&flier, &records)
}

/// `navbridge eval --json` for a Python controller, behind the adapter
/// `navbridge.evaluate` puts around it: `act(bytes) -> bytes`, and
/// `reset()`, `seed_episode(seed)` called before each episode when present.
/// Episodes fly one after another on one thread.
#[pyfunction]
pub fn evaluate_python(
    py: Python<'_>,
    controller: Py<PyAny>,
    name: &str,
    setup: &str,
) -> PyResult<String> {
    let plan = Plan::new(setup)?;
    let failure = Arc::new(Mutex::new(None));
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(py_err)?;
    let make = || {
        let obj = Python::attach(|py| controller.clone_ref(py));
        plan.wrap(Box::new(PyController {
            obj,
            failure: Arc::clone(&failure),
            name: name.to_string(),
            width: plan.cfg.env.observation_layout.width(),
        }))
    };
    let jobs = eval::jobs(&plan.cfg);
    let records = py.detach(|| {
        one.install(|| eval::evaluate_measured(&plan.cfg, &jobs, plan.measures(), make, &|| {}))
    });
    if let Some(e) = failure.lock().expect("not poisoned").take() {
        return Err(e);
    }
    let records = records.map_err(py_err)?;
    let mut report = eval::summarize(&plan.cfg, name, "python", &records);
    report.governed = plan.setup.governor;
    report.escaped = plan.setup.escape;
    report.guided = plan.setup.guide;
    serde_json::to_string(&report).map_err(py_err)
}

/// The seed of evaluation episode `index` of row `row` (what `reset(seed=)`
/// takes to fly that episode).
#[pyfunction]
pub fn eval_episode_seed(eval_seed: u64, row: usize, index: usize) -> u64 {
    navbridge::seed::eval_episode_seed(eval_seed, row, index)
}

/// Draws rates against a sweep's knob into a PNG (Fig. 10 / 11).
#[pyfunction]
#[pyo3(signature = (path, title, x_label, series, width = 800, height = 500))]
pub fn render_rate_chart(
    path: PathBuf,
    title: String,
    x_label: String,
    series: Vec<(String, Vec<(f64, f64)>)>,
    width: u32,
    height: u32,
) -> PyResult<()> {
    RateChart {
        title,
        x_label,
        series,
        size_px: (width, height),
    }
    .render_png(&path)
    .map_err(py_err)
}

/// A Python object flying as a [`Controller`]. Its first exception is kept
/// and the episode is stopped with a non-finite action, which the
/// environment refuses; [`evaluate_python`] then raises the exception.
struct PyController {
    obj: Py<PyAny>,
    failure: Arc<Mutex<Option<PyErr>>>,
    name: String,
    /// Floats of each observation it is given: the env's layout's, as
    /// `Env` gives them.
    width: usize,
}

impl PyController {
    fn failed(&self) -> bool {
        self.failure.lock().expect("not poisoned").is_some()
    }

    fn keep(&self, e: PyErr) {
        self.failure.lock().expect("not poisoned").get_or_insert(e);
    }

    fn call_if_present(&self, method: &str, args: Vec<u64>) {
        if self.failed() {
            return;
        }
        let r = Python::attach(|py| -> PyResult<()> {
            let obj = self.obj.bind(py);
            if obj.hasattr(method)? {
                obj.call_method1(method, pyo3::types::PyTuple::new(py, args)?)?;
            }
            Ok(())
        });
        if let Err(e) = r {
            self.keep(e);
        }
    }

    /// Calls the adapter the Python side wrapped around the controller:
    /// observation bytes in, 12 bytes (3 float32, checked there) out.
    fn try_act(&self, py: Python<'_>, obs: &Observation) -> PyResult<Action> {
        let out = self.obj.bind(py).call_method1(
            "act",
            (arrays::out(py, obs.0[..self.width].iter().copied()),),
        )?;
        let b = out.cast::<PyBytes>()?.as_bytes();
        if b.len() != 12 {
            return Err(bad_arg(
                "controller output",
                format!("{}: expected 3 float32", self.name),
            ));
        }
        let f = |i: usize| f32::from_ne_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        Ok([f(0), f(4), f(8)])
    }
}

impl Controller for PyController {
    fn reset(&mut self) {
        self.call_if_present("reset", vec![]);
    }

    fn seed_episode(&mut self, seed: u64) {
        self.call_if_present("seed_episode", vec![seed]);
    }

    fn act(&mut self, obs: &Observation) -> Action {
        if self.failed() {
            return [f32::NAN; 3];
        }
        match Python::attach(|py| self.try_act(py, obs)) {
            Ok(a) => a,
            Err(e) => {
                self.keep(e);
                [f32::NAN; 3]
            }
        }
    }

    fn name(&self) -> String {
        self.name.clone()
    }
}
