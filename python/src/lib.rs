//! `navbridge._navbridge`: the Rust core of the Python package. Each module
//! binds one library job and holds no logic of its own beyond turning
//! arguments and results into Python values: `env` (one episode at a time),
//! `vector` (many environments stepped on all cores), `policy` (a frozen
//! learned policy), `evaluate` (the harness behind `navbridge eval`),
//! `errors` (library errors as the right Python exceptions). The pure-Python
//! package `navbridge` wraps them into Gymnasium's API.

mod arrays;
mod env;
mod errors;
mod evaluate;
mod options;
mod policy;
mod vector;

use pyo3::prelude::*;

/// The Rust core of navbridge (use the `navbridge` package, not this).
#[pymodule]
fn _navbridge(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<env::Env>()?;
    m.add_class::<vector::VectorEnv>()?;
    m.add_class::<policy::Policy>()?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate_batch, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate_python, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::eval_jobs, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::summarize, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::eval_episode_seed, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::render_rate_chart, m)?)?;
    // The default layout's width (what `Env` gives without
    // `observation_layout = 2` in its config) and the newest's.
    m.add("OBS_DIM", navbridge::observation::Layout::default().width())?;
    m.add("OBS_DIM_NEWEST", navbridge::observation::OBS_DIM)?;
    let widths: Vec<usize> = navbridge::observation::Layout::ALL
        .iter()
        .map(|l| l.width())
        .collect();
    m.add("OBSERVATION_WIDTHS", widths)?;
    m.add("ACT_DIM", navbridge::policy::net::ACT_DIM)?;
    m.add("BUNDLED_POLICY", navbridge::controller::BUNDLED_POLICY)?;
    Ok(())
}
