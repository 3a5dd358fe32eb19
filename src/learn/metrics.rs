//! Training metrics: one CSV row per finished episode, and the learning
//! curve (the paper's Fig. 9) drawn from them.

use std::io::Write;
use std::path::Path;

use plotters::prelude::*;

use crate::env::Outcome;
use crate::error::InputError;
use crate::learn::agent::Losses;
use crate::learn::Demonstrator;

/// One finished training episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRow {
    /// Finished-episode count, from 1.
    pub episode: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Updates so far.
    pub updates: u64,
    /// Wall time so far, s.
    pub wall_s: f64,
    /// Curriculum stage (stages.len() = the full task).
    pub stage: usize,
    /// Environment row ("I".."IV").
    pub env: String,
    /// How it ended.
    pub outcome: Outcome,
    /// Steps.
    pub steps: usize,
    /// Sum of rewards.
    pub return_: f32,
    /// Latest losses.
    pub losses: Losses,
    /// The demonstrator that flew it (`[demos]`), or none: the actor.
    pub demo: Option<Demonstrator>,
}

/// The `flier` of the actor's own episodes (demonstrations name their
/// demonstrator, [`Demonstrator::name`]).
const ACTOR_FLIER: &str = "actor";

/// CSV header.
pub const HEADER: &str = "episode,env_steps,updates,wall_s,stage,env,outcome,steps,return,critic_loss,actor_loss,q_mean,log_std,flier";

impl EpisodeRow {
    /// As a CSV line.
    pub fn csv(&self) -> String {
        format!(
            "{},{},{},{:.2},{},{},{},{},{:.4},{:.6},{:.6},{:.4},{:.4},{}",
            self.episode,
            self.env_steps,
            self.updates,
            self.wall_s,
            self.stage,
            self.env,
            self.outcome.word(),
            self.steps,
            self.return_,
            self.losses.critic,
            self.losses.actor,
            self.losses.q_mean,
            self.losses.log_std,
            self.demo.map_or(ACTOR_FLIER, Demonstrator::name)
        )
    }
}

fn werr(path: &Path) -> impl Fn(std::io::Error) -> InputError + '_ {
    move |source| InputError::Write {
        path: path.to_path_buf(),
        source,
    }
}

/// Appends rows to `metrics.csv`, writing the header first if new.
pub fn append(path: &Path, rows: &[EpisodeRow]) -> Result<(), InputError> {
    let new = !path.exists();
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(werr(path))?;
    let mut s = String::new();
    if new {
        s.push_str(HEADER);
        s.push('\n');
    }
    for r in rows {
        s.push_str(&r.csv());
        s.push('\n');
    }
    f.write_all(s.as_bytes()).map_err(werr(path))
}

/// Keeps only rows with `episode <= upto` (after a resume).
pub fn truncate(path: &Path, upto: u64) -> Result<(), InputError> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| {
            l.starts_with("episode")
                || l.split(',')
                    .next()
                    .and_then(|e| e.parse::<u64>().ok())
                    .is_some_and(|e| e <= upto)
        })
        .collect();
    std::fs::write(path, kept.join("\n") + "\n").map_err(werr(path))
}

/// (episode, return, success) read back from `metrics.csv`, the actor's
/// episodes only (demonstrations left out).
pub fn read_curve(path: &Path) -> Vec<(u64, f32, bool)> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return vec![];
    };
    text.lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            if f.get(13).is_some_and(|flier| *flier != ACTOR_FLIER) {
                return None;
            }
            Some((
                f.first()?.parse().ok()?,
                f.get(8)?.parse().ok()?,
                *f.get(6)? == "success",
            ))
        })
        .collect()
}

/// (episode, moving-average return, moving success rate).
pub type MovingPoint = (u64, f32, f32);

/// Moving averages over `w` episodes.
pub fn moving(curve: &[(u64, f32, bool)], w: usize) -> Vec<MovingPoint> {
    let w = w.max(1);
    let mut out = Vec::with_capacity(curve.len());
    let (mut sr, mut ss) = (0.0f64, 0.0f64);
    for (i, &(e, r, s)) in curve.iter().enumerate() {
        sr += r as f64;
        ss += s as u8 as f64;
        if i >= w {
            sr -= curve[i - w].1 as f64;
            ss -= curve[i - w].2 as u8 as f64;
        }
        let n = (i + 1).min(w) as f64;
        out.push((e, (sr / n) as f32, (ss / n) as f32));
    }
    out
}

/// Draws the learning curve: moving-average return (left) and success
/// rate (right) against episodes.
pub fn plot_curve(csv: &Path, png: &Path, title: &str) -> Result<(), InputError> {
    plot_curves(&[(title, csv)], png, title)
}

/// Colours of the runs in [`plot_curves`], in order.
const RUN_COLORS: [RGBColor; 4] = [BLUE, RED, GREEN, MAGENTA];

/// Draws several runs' learning curves on shared axes (the paper's Fig. 9):
/// moving-average return (left) and success rate (right), one colour per
/// `(label, metrics.csv)`, with a legend when there is more than one.
pub fn plot_curves(runs: &[(&str, &Path)], png: &Path, title: &str) -> Result<(), InputError> {
    crate::plot::register_font();
    let fail = |e: String| InputError::Write {
        path: png.to_path_buf(),
        source: std::io::Error::other(e),
    };
    let curves: Vec<(&str, Vec<MovingPoint>)> = runs
        .iter()
        .map(|(label, csv)| (*label, moving(&read_curve(csv), 100)))
        .collect();
    std::fs::File::create(png).map_err(werr(png))?;
    let root = BitMapBackend::new(png, (1000, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
    let (left, right) = root.split_horizontally(500);
    let all = || curves.iter().flat_map(|c| c.1.iter());
    let n = all().map(|p| p.0).max().unwrap_or(1).max(1);
    let (lo, hi) = all().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), p| {
        (a.min(p.1), b.max(p.1))
    });
    let (lo, hi) = if lo.is_finite() {
        (lo.min(hi - 1.0), hi)
    } else {
        (0.0, 1.0)
    };
    let legend = curves.len() > 1;
    for (area, caption, return_side) in [
        (&left, format!("{title}: return (mean of 100)"), true),
        (&right, "success rate (mean of 100)".to_string(), false),
    ] {
        let (ylo, yhi) = if return_side { (lo, hi) } else { (0.0, 1.0) };
        let mut c = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0u64..n, ylo..yhi)
            .map_err(|e| fail(e.to_string()))?;
        c.configure_mesh()
            .x_desc("episode")
            .draw()
            .map_err(|e| fail(e.to_string()))?;
        for (i, (label, m)) in curves.iter().enumerate() {
            let color = RUN_COLORS[i % RUN_COLORS.len()];
            let series = c
                .draw_series(LineSeries::new(
                    m.iter().map(|p| (p.0, if return_side { p.1 } else { p.2 })),
                    color.stroke_width(2),
                ))
                .map_err(|e| fail(e.to_string()))?;
            if legend {
                series.label(*label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
        }
        if legend {
            c.configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(|e| fail(e.to_string()))?;
        }
    }
    root.present().map_err(|e| fail(e.to_string()))?;
    Ok(())
}
