//! `navbridge eval`: fly a controller over many episodes per environment
//! (the paper's Table I) and write the JSON report.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};

use navbridge::controller::{Choice, Flier};
use navbridge::env::{Env, EnvError};
use navbridge::error::InputError;
use navbridge::eval::{self, EpisodeRecord, EvalConfig, Report};
use navbridge::fsutil;
use navbridge::plot::{view_around, MapPlot, Track};
use navbridge::policy::file::{self as policy_file, EvaluationCard, EvaluationSetup};
use navbridge::policy::{Execution, Policy};
use navbridge::world::World;

use super::common::{self, ControllerArgs, EnvConfigArg, PriorErrorArgs, RealismArg};

/// Evaluate a controller over many episodes (the paper's Table I).
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    controller: ControllerArgs,
    /// Record the result in the policy's card (with --policy).
    #[arg(long)]
    record_in_card: bool,
    /// Environments, comma separated.
    #[arg(long, default_value = "I,II,III,IV")]
    envs: String,
    /// Scenario files to evaluate on instead of --envs (repeatable).
    #[arg(long)]
    scenario: Vec<PathBuf>,
    /// Episodes per environment.
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Evaluation seed.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    seed: u64,
    /// Obstacle density multiplier.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    density: f32,
    /// Area multiplier (paper Fig. 11); mission distances and, above 1, the
    /// time limit grow by its square root (docs/results.md, "The time limit
    /// at scale ×4").
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    scale: f32,
    #[command(flatten)]
    env_config: EnvConfigArg,
    #[command(flatten)]
    realism: RealismArg,
    /// Where to write the JSON report.
    #[arg(long)]
    json: PathBuf,
    /// Also write every episode's record here (JSON array: env, index,
    /// episode seed, outcome, steps, path length, the distance to the goal
    /// at the end), e.g. to fly an episode
    /// again with `sitl --episode-seed`.
    #[arg(long)]
    records: Option<PathBuf>,
    /// Draw the trajectories of the first few episodes per environment here.
    #[arg(long)]
    plot_dir: Option<PathBuf>,
    /// How many episodes per environment to draw with --plot-dir.
    #[arg(long, default_value_t = 3)]
    plots: usize,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// How a policy acts: `mean` (tanh(mu), the default) or `sample`
    /// (tanh(mu + sigma * nu), noise seeded per episode).
    #[arg(long, default_value_t = Execution::Mean)]
    execution: Execution,
    /// Fly a policy with this memory horizon in steps instead of its
    /// card's (0: the whole episode), to probe how much memory it uses
    /// (docs/learning.md, "Memory horizon").
    #[arg(long, value_name = "STEPS")]
    memory_steps: Option<usize>,
    /// Skip the oracle plan of each mission that the path efficiency needs
    /// (planning costs a few ms per episode; docs/oracle.md).
    #[arg(long)]
    no_efficiency: bool,
    /// Show the controller each episode's buildings' footprints before it
    /// flies, as `fly --prior-map FILE` does (what a city map such as
    /// OpenStreetMap gives; only the mapper and the escape use them:
    /// docs/prior-map.md).
    #[arg(long)]
    known_buildings: bool,
    #[command(flatten)]
    prior_error: PriorErrorArgs,
}

/// Everything checked and loaded before the first episode flies.
struct Plan {
    cfg: EvalConfig,
    flier: Flier,
    choice: Choice,
    threads: usize,
}

/// Runs the evaluation, prints the table, writes the report (and pictures).
pub fn run(a: Args) -> Result<ExitCode> {
    let plan = plan(&a)?;
    let make = || a.controller.wrap(plan.flier.boxed(), &plan.cfg.env);
    println!("controller: {}", make().name());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(plan.threads)
        .build()
        .context("building the worker pool")?;
    let bar = progress_bar((plan.cfg.scenarios.len() * a.episodes) as u64);
    let measures = eval::Measures {
        efficiency: !a.no_efficiency,
    };
    let jobs = eval::jobs(&plan.cfg);
    let records = pool
        .install(|| eval::evaluate_measured(&plan.cfg, &jobs, measures, make, &|| bar.inc(1)))
        .map_err(|e| blame_file(e, &plan.cfg, &a.scenario))?;
    bar.finish_and_clear();
    let (name, algo) = plan.flier.report_names();
    let mut report = eval::summarize(&plan.cfg, &name, &algo, &records);
    report.describe_policy(plan.flier.policy().map(Policy::card));
    report.governed = a.controller.governor;
    report.escaped = a.controller.escape;
    report.guided = a.controller.guide;
    if let Some(l) = &report.lineage {
        println!("{}", l.line());
    }
    if a.record_in_card {
        record_in_card(&plan, &report, a.execution)?;
    }
    print!("{}", report.table());
    fsutil::write_atomic(&a.json, serde_json::to_string_pretty(&report)?.as_bytes())?;
    println!("wrote {}", a.json.display());
    if let Some(p) = &a.records {
        fsutil::write_atomic(p, serde_json::to_string_pretty(&records)?.as_bytes())?;
        println!("wrote {}", p.display());
    }
    if let Some(dir) = &a.plot_dir {
        draw_trajectories(&plan.cfg, &records, &algo, dir)?;
        println!("wrote trajectory pictures to {}", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// An unsolvable scenario names its file (when it came from one) and field.
fn blame_file(e: EnvError, cfg: &EvalConfig, files: &[PathBuf]) -> anyhow::Error {
    if let EnvError::Unsolvable { world, .. } = &e {
        let row = cfg.scenarios.iter().position(|s| &s.name == world);
        if let Some(path) = row.and_then(|r| files.get(r)) {
            return InputError::Parse {
                path: path.clone(),
                message: e.to_string(),
            }
            .into();
        }
    }
    e.into()
}

/// Checks every flag and file, in the order the user reads them.
fn plan(a: &Args) -> Result<Plan> {
    let knobs = common::knobs(a.density, a.scale)?;
    eval::check_episodes(a.episodes)?;
    let scenarios = eval::scenarios(&a.envs, &a.scenario)?;
    let env = a.realism.apply(a.env_config.load()?)?;
    let choice = a.controller.checked_choice()?;
    let flier = match choice.load(&env)? {
        Flier::Policy { path, policy } => Flier::Policy {
            policy: Box::new(
                with_memory_flag(*policy, a.memory_steps, &path)?.with_execution(a.execution),
            ),
            path,
        },
        other => other,
    };
    check_policy_flags(a, &choice, &flier)?;
    fsutil::check_writable(&a.json)?;
    if let Some(p) = &a.records {
        fsutil::check_writable(p)?;
    }
    if let Some(dir) = &a.plot_dir {
        common::create_dir(dir)?;
    }
    let threads = match a.threads {
        Some(t) if t == 0 || t > 1024 => {
            return Err(
                InputError::invalid("--threads", format!("{t} is outside [1, 1024]")).into(),
            )
        }
        Some(t) => t,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let cfg = EvalConfig {
        scenarios,
        episodes: a.episodes,
        seed: a.seed,
        knobs,
        env,
        keep_trajectories: if a.plot_dir.is_some() { a.plots } else { 0 },
        prior: a
            .prior_error
            .error(a.known_buildings, "--known-buildings")?,
    };
    Ok(Plan {
        cfg,
        flier,
        choice,
        threads,
    })
}

/// The policy with `--memory-steps` applied, when given.
fn with_memory_flag(
    policy: Policy,
    steps: Option<usize>,
    path: &Path,
) -> Result<Policy, InputError> {
    let Some(steps) = steps else {
        return Ok(policy);
    };
    let steps = (steps > 0).then_some(steps);
    navbridge::policy::memory::check_horizon(steps, policy.network().recurrent)
        .map_err(|m| InputError::invalid("--memory-steps", format!("{m} ({})", path.display())))?;
    Ok(policy.with_memory_steps(steps))
}

/// `--record-in-card`, `--execution` and `--memory-steps` only make sense for a policy.
fn check_policy_flags(a: &Args, choice: &Choice, flier: &Flier) -> Result<(), InputError> {
    if a.record_in_card && !matches!(choice, Choice::Policy(_)) {
        return Err(InputError::invalid("--record-in-card", "needs --policy"));
    }
    if a.memory_steps.is_some() && a.record_in_card {
        return Err(InputError::invalid(
            "--memory-steps",
            "given with --record-in-card: the card records how the policy flies as shipped",
        ));
    }
    if a.controller.governor && a.record_in_card {
        return Err(InputError::invalid(
            "--governor",
            "given with --record-in-card: the card records how the policy flies as shipped",
        ));
    }
    if a.controller.escape && a.record_in_card {
        return Err(InputError::invalid(
            "--escape",
            "given with --record-in-card: the card records how the policy flies as shipped",
        ));
    }
    if a.memory_steps.is_some() && flier.policy().is_none() {
        return Err(InputError::invalid(
            "--memory-steps",
            "needs a policy (--policy FILE or the bundled one)",
        ));
    }
    if a.execution != Execution::Mean && flier.policy().is_none() {
        return Err(InputError::invalid(
            "--execution",
            format!(
                "`{}` needs a policy (--policy FILE or the bundled one): the reactive controller has no distribution",
                a.execution
            ),
        ));
    }
    Ok(())
}

fn progress_bar(total: u64) -> ProgressBar {
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{spinner} eval [{elapsed_precise}] {bar:40} {pos}/{len} episodes ({per_sec}, eta {eta})")
            .expect("valid template"),
    );
    bar
}

/// Writes the result, with everything that decided it, into the policy's card.
fn record_in_card(plan: &Plan, report: &Report, execution: Execution) -> Result<()> {
    let (Choice::Policy(path), Some(policy)) = (&plan.choice, plan.flier.policy()) else {
        return Ok(());
    };
    let mut card = policy.card().clone();
    card.evaluation = Some(EvaluationCard {
        seed: plan.cfg.seed,
        envs: report.envs.clone(),
        average: report.average.clone(),
        setup: Some(EvaluationSetup {
            density: plan.cfg.knobs.density,
            scale: plan.cfg.knobs.scale,
            execution: execution.to_string(),
            env: serde_json::to_value(&plan.cfg.env)?,
        }),
    });
    policy_file::write_card(
        &policy_file::card_path(&policy_file::weights_path(path)),
        &card,
    )?;
    Ok(())
}

/// One picture per kept trajectory, named by environment, index and outcome.
fn draw_trajectories(
    cfg: &EvalConfig,
    records: &[EpisodeRecord],
    algo: &str,
    dir: &Path,
) -> Result<()> {
    for rec in records.iter().filter(|r| r.trajectory.is_some()) {
        let points = rec.trajectory.as_deref().unwrap_or_default();
        let world = episode_world(cfg, rec)?;
        let view = view_around(points.iter().copied().chain([rec.spec.goal]), 40.0);
        let path = dir.join(format!(
            "env-{}-episode-{}-{}.png",
            rec.env,
            rec.index,
            format!("{:?}", rec.outcome).to_lowercase()
        ));
        MapPlot {
            world: &world,
            title: format!(
                "ENV-{} episode {} ({}): {:?}, {:.0} m flown",
                rec.env, rec.index, algo, rec.outcome, rec.path_length_m
            ),
            start_goal: Some((rec.spec.start, rec.spec.goal)),
            tracks: vec![Track {
                points,
                outcome: rec.outcome,
            }],
            view: Some(view),
            size_px: (900, 900),
        }
        .render_png(&path)?;
    }
    Ok(())
}

/// The world an evaluated episode flew in, rebuilt from its spec.
fn episode_world(cfg: &EvalConfig, rec: &EpisodeRecord) -> Result<Arc<World>> {
    let mut env = Env::new(
        cfg.env.clone(),
        vec![cfg.scenarios[rec.row].clone()],
        cfg.knobs,
    )?;
    env.reset_to(rec.spec.clone());
    Ok(Arc::clone(env.world()))
}
