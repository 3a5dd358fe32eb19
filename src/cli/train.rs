//! `navbridge train`: train a policy (FRSVG(0), RSVG(0) or DDPG) into a
//! directory, with a progress bar or a log line now and then.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use navbridge::fsutil;
use navbridge::learn::{Algo, Progress, TrainConfig, TrainSummary};

/// `--algo`: which learner trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AlgoArg {
    /// The paper's Fast Recurrent SVG(0).
    Frsvg0,
    /// Recurrent SVG(0), episode-end updates.
    Rsvg0,
    /// Feed-forward DDPG.
    Ddpg,
}

impl From<AlgoArg> for Algo {
    fn from(a: AlgoArg) -> Self {
        match a {
            AlgoArg::Frsvg0 => Algo::Frsvg0,
            AlgoArg::Rsvg0 => Algo::Rsvg0,
            AlgoArg::Ddpg => Algo::Ddpg,
        }
    }
}

/// Train a policy (FRSVG(0), RSVG(0) or DDPG) and write it to DIR.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// frsvg0, rsvg0 or ddpg.
    #[arg(long, value_enum, ignore_case = true)]
    algo: AlgoArg,
    /// Output directory: metrics.csv, learning_curve.png, checkpoint/, ALGO.safetensors + ALGO.json.
    #[arg(long)]
    out: PathBuf,
    /// Training configuration (TOML with the fields of `TrainConfig`).
    #[arg(long = "train-config", alias = "config", value_name = "FILE")]
    train_config: Option<PathBuf>,
    /// Episodes in total (overrides the config).
    #[arg(long)]
    episodes: Option<u64>,
    /// Training seed (overrides the config).
    #[arg(long)]
    seed: Option<u64>,
    /// Network preset: default, small, paper (overrides the config).
    #[arg(long)]
    preset: Option<String>,
    /// A scenario file (TOML, see sitl/) to train on instead of the built-in
    /// environments; repeat for several (overrides the config's `scenarios`).
    #[arg(long, value_name = "FILE")]
    scenario: Vec<PathBuf>,
    /// Continue from DIR/checkpoint.
    #[arg(long)]
    resume: bool,
    /// No progress bar (logs a line per checkpoint instead).
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    realism: super::common::RealismArg,
}

/// The configuration file with the flags' overrides, checked.
fn config(a: &Args) -> Result<TrainConfig> {
    let mut cfg = match &a.train_config {
        Some(p) => fsutil::read_toml(p)?,
        None => TrainConfig::default(),
    };
    cfg.algo = a.algo.into();
    if let Some(e) = a.episodes {
        cfg.episodes = e;
    }
    if let Some(s) = a.seed {
        cfg.seed = s;
    }
    if let Some(p) = &a.preset {
        cfg.preset = p.clone();
    }
    if !a.scenario.is_empty() {
        cfg.scenarios = a.scenario.clone();
    }
    cfg.env = a.realism.apply(cfg.env)?;
    Ok(cfg.validated()?)
}

/// Trains, then prints what was made and how it evaluates.
pub fn run(a: Args) -> Result<ExitCode> {
    let cfg = config(&a)?;
    let bar = ProgressBar::new(cfg.episodes);
    if a.quiet {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} train [{elapsed_precise}] {bar:30} {pos}/{len} ep {msg}",
        )
        .expect("valid template"),
    );
    let mut last_log = Instant::now();
    let summary = navbridge::learn::train(cfg, &a.out, a.resume, &mut |p| {
        bar.set_position(p.episodes);
        let msg = progress_line(p);
        if a.quiet || bar.is_hidden() {
            if last_log.elapsed().as_secs() >= 30 {
                tracing::info!("episode {} {msg}", p.episodes);
                last_log = Instant::now();
            }
        } else {
            bar.set_message(msg);
        }
    })?;
    bar.finish_and_clear();
    print_summary(&summary);
    Ok(ExitCode::SUCCESS)
}

fn progress_line(p: &Progress) -> String {
    format!(
        "| {:.0} steps/s | {} steps | success {:.0}% coll {:.0}% | return {:.1} | critic {:.3} actor {:.3} | stage {}",
        p.steps_per_s,
        p.env_steps,
        100.0 * p.success_rate,
        100.0 * p.collision_rate,
        p.mean_return,
        p.losses.critic,
        p.losses.actor,
        p.stage
    )
}

fn print_summary(summary: &TrainSummary) {
    let t = &summary.card.training;
    println!(
        "trained {} episodes, {} env steps, {} updates in {:.0} s; wrote {}",
        t.episodes,
        t.env_steps,
        t.updates,
        t.wall_time_s,
        summary.policy.display()
    );
    if let Some(l) = &summary.card.lineage {
        if let Some(v) = &l.validation {
            println!(
                "validated {} candidates: {} (seeds: validation_seed {})",
                v.candidates.len(),
                v.file,
                v.validation_seed
            );
        }
        println!("shipped ({}): {}", l.selection.rule, l.selection.reason);
    }
}
