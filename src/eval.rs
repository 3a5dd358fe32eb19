//! The evaluation harness behind the paper's Table I: many episodes per
//! environment, success / collision / trapped rates, path lengths, and the
//! JSON of design.md. Episodes run in parallel; each one's seed depends only
//! on the evaluation seed, its environment and its index, and results are
//! gathered in index order, so the numbers do not depend on thread count.

use std::collections::BTreeMap;
use std::sync::Arc;

use nalgebra::Point3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::controller::Controller;
use crate::env::{Env, EnvConfig, EnvError, EpisodeSpec, Outcome};
use crate::error::InputError;
use crate::oracle::{self, Band, OracleConfig};
use crate::policy::file::LineageSummary;
use crate::prior::{PriorError, PriorMap};
use crate::progress::{Progress, NO_PROGRESS_AFTER_S};
use crate::seed;
use crate::stats::{self, Interval};
use crate::world::generate::Knobs;
use crate::world::{Contact, EnvKind, Scenario};

/// Most episodes per environment one evaluation accepts.
pub const MAX_EPISODES: usize = 1_000_000;

/// The rows to evaluate on: the scenario files, or the built-in
/// environments of a list such as `I,II,IV` when no file is given.
pub fn scenarios(envs: &str, files: &[std::path::PathBuf]) -> Result<Vec<Scenario>, InputError> {
    if files.is_empty() {
        Ok(EnvKind::parse_list(envs)?
            .into_iter()
            .map(EnvKind::scenario)
            .collect())
    } else {
        files.iter().map(|p| Scenario::load(p)).collect()
    }
}

/// Checks an episode count (`--episodes`): 1 to [`MAX_EPISODES`].
pub fn check_episodes(episodes: usize) -> Result<usize, InputError> {
    if episodes == 0 || episodes > MAX_EPISODES {
        return Err(InputError::invalid(
            "--episodes",
            format!("{episodes} is outside [1, {MAX_EPISODES}]"),
        ));
    }
    Ok(episodes)
}

/// What to evaluate on.
#[derive(Debug, Clone)]
pub struct EvalConfig {
    /// One scenario per environment row (ENV-I..IV or user files).
    pub scenarios: Vec<Scenario>,
    /// Episodes per environment.
    pub episodes: usize,
    /// Evaluation seed.
    pub seed: u64,
    /// Density and scale multipliers.
    pub knobs: Knobs,
    /// Episode rules.
    pub env: EnvConfig,
    /// Keep the trajectories of the first this-many episodes per environment.
    pub keep_trajectories: usize,
    /// Show each controller its episode's buildings before it flies, as
    /// `fly --prior-map` shows them from a file (`--known-buildings`;
    /// [`crate::prior`]), as wrong as this says (`--prior-offset`,
    /// `--prior-missing`); none: it flies without them.
    pub prior: Option<PriorError>,
}

/// One evaluated episode (read back from JSON without its trajectory and
/// spec, which is all [`summarize`] needs).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Environment row name.
    pub env: String,
    /// Index of its environment row in [`EvalConfig::scenarios`].
    pub row: usize,
    /// Index within its environment.
    pub index: usize,
    /// Episode seed.
    pub seed: u64,
    /// How it ended.
    pub outcome: Outcome,
    /// Steps flown.
    pub steps: usize,
    /// Distance flown, m.
    pub path_length_m: f32,
    /// Sum of rewards.
    pub return_: f32,
    /// Straight-line start-to-target distance, m.
    pub mission_distance_m: f32,
    /// Straight-line distance to the target when it ended, m: how far a
    /// trapped mission got (0 to the goal radius for a success).
    #[serde(default)]
    pub final_goal_distance_m: f32,
    /// Length of the oracle's path for this mission, m (when measured and
    /// the oracle found one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle_path_length_m: Option<f32>,
    /// The oracle's length over the flown length, for a success with an
    /// oracle length (docs/oracle.md).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_efficiency: Option<f32>,
    /// The longest time without a metre of progress towards the goal
    /// ([`crate::progress`]), vehicle seconds: `fly`'s give-up rule with
    /// `--no-progress-after T` would have ended this mission as no_progress
    /// wherever this exceeds T (absent in reports from before it was
    /// recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub longest_stall_s: Option<f32>,
    /// Median altitude after each step, m.
    #[serde(default)]
    pub altitude_median_m: f32,
    /// 95th percentile of the altitude after each step, m.
    #[serde(default)]
    pub altitude_p95_m: f32,
    /// The altitude after each step, m (what the row's distribution pools).
    #[serde(default)]
    pub altitudes_m: Vec<f32>,
    /// Missions redrawn before this one because the oracle could not solve them.
    #[serde(default)]
    pub redraws: usize,
    /// What a collision touched ([`hit_name`]); absent for other outcomes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hit: Option<String>,
    /// Positions, start first (only for the first few episodes).
    #[serde(skip)]
    pub trajectory: Option<Vec<Point3<f32>>>,
    /// The episode, to redraw its world.
    #[serde(skip)]
    pub spec: EpisodeSpec,
}

/// The rates of one environment row (design.md's JSON fields plus extras).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvSummary {
    /// Row name ("I".."IV" or a scenario name).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub env: String,
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that reached the target.
    pub success_rate: f64,
    /// Fraction that collided.
    pub collision_rate: f64,
    /// Fraction that ran out of time.
    pub trapped_rate: f64,
    /// Fraction that believed, on the position estimate, that they had
    /// arrived outside the goal radius ([`Outcome::Short`]; 0 where the
    /// estimate is exact, and in reports from before it was counted).
    #[serde(default)]
    pub short_rate: f64,
    /// Mean distance flown over all episodes, m.
    pub mean_path_length_m: f64,
    /// Mean steps over all episodes.
    pub mean_steps: f64,
    /// Mean return over all episodes.
    pub mean_return: f64,
    /// Wilson 95 % interval of `success_rate` (absent in reports from
    /// before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success_ci: Option<Interval>,
    /// Wilson 95 % interval of `collision_rate`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collision_ci: Option<Interval>,
    /// Wilson 95 % interval of `trapped_rate`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trapped_ci: Option<Interval>,
    /// Wilson 95 % interval of `short_rate`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub short_ci: Option<Interval>,
    /// Mean over successful episodes of the oracle's path length over the
    /// flown length (absent when not measured or nothing succeeded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path_efficiency: Option<f64>,
    /// Median altitude over every step of every episode, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub altitude_median_m: Option<f64>,
    /// 95th percentile of the altitude over every step of every episode, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub altitude_p95_m: Option<f64>,
    /// Missions redrawn because the oracle could not solve them.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub redraws: usize,
    /// Fraction that reached the target without a stall longer than
    /// `fly`'s default give-up time ([`NO_PROGRESS_AFTER_S`]): the success
    /// rate under the wire's rules (absent when the records lack
    /// `longest_stall_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fly_success_rate: Option<f64>,
    /// Fraction that `fly`'s default give-up rule would have ended as
    /// no_progress, whatever the harness's outcome.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fly_no_progress_rate: Option<f64>,
    /// Collisions by what they touched ([`hit_name`]), most first in the
    /// table; absent when nothing collided.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub collisions_by: BTreeMap<String, usize>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// What a collision touched: "ground", "ceiling", "boundary", "fence" (the
/// operating band's top), or an obstacle as "FAMILY/SHAPE" ("tree/ball" is
/// a crown, "tree/cylinder" a trunk, "block/cuboid" a building).
pub fn hit_name(world: &crate::world::World, contact: Contact) -> String {
    match contact {
        Contact::Ground => "ground".into(),
        Contact::Ceiling => "ceiling".into(),
        Contact::Boundary => "boundary".into(),
        Contact::Fence => "fence".into(),
        Contact::Obstacle(i) => match world.obstacles().get(i) {
            Some(o) => {
                let family = serde_json::to_value(o.family)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_else(|| "obstacle".into());
                let shape = format!("{:?}", o.shape.shape_type()).to_lowercase();
                format!("{family}/{shape}")
            }
            None => "obstacle".into(),
        },
    }
}

fn count_hits<'a>(hits: impl Iterator<Item = &'a str>) -> BTreeMap<String, usize> {
    let mut out = BTreeMap::new();
    for h in hits {
        *out.entry(h.to_string()).or_default() += 1;
    }
    out
}

/// Under `fly`'s default give-up rule, the fractions of `records` that
/// arrive and that it ends as no_progress; `None` unless every record has
/// its longest stall.
fn fly_rates(records: &[&EpisodeRecord]) -> Option<(f64, f64)> {
    if records.is_empty() {
        return None;
    }
    let (mut arrived, mut held) = (0usize, 0usize);
    for r in records {
        let stalled = r.longest_stall_s? > NO_PROGRESS_AFTER_S;
        held += usize::from(stalled);
        arrived += usize::from(!stalled && r.outcome == Outcome::Success);
    }
    let n = records.len() as f64;
    Some((arrived as f64 / n, held as f64 / n))
}

/// The nearest-rank `q` quantile of sorted values (`None` if empty).
pub fn quantile(sorted: &[f32], q: f64) -> Option<f32> {
    let n = sorted.len();
    (n > 0).then(|| sorted[((q * n as f64).ceil() as usize).clamp(1, n) - 1])
}

/// The mean of the values that are there, if any.
fn mean_of(values: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = values.flatten().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

impl EnvSummary {
    fn of(env: String, records: &[&EpisodeRecord]) -> Self {
        let n = records.len().max(1) as f64;
        let rate = |o: Outcome| records.iter().filter(|r| r.outcome == o).count() as f64 / n;
        let mut alts: Vec<f32> = records.iter().flat_map(|r| r.altitudes_m.clone()).collect();
        alts.sort_unstable_by(f32::total_cmp);
        let q = |q: f64| quantile(&alts, q).map(f64::from);
        let fly = fly_rates(records);
        EnvSummary {
            env,
            episodes: records.len(),
            success_rate: rate(Outcome::Success),
            collision_rate: rate(Outcome::Collision),
            trapped_rate: rate(Outcome::Trapped),
            short_rate: rate(Outcome::Short),
            mean_path_length_m: records.iter().map(|r| r.path_length_m as f64).sum::<f64>() / n,
            mean_steps: records.iter().map(|r| r.steps as f64).sum::<f64>() / n,
            mean_return: records.iter().map(|r| r.return_ as f64).sum::<f64>() / n,
            path_efficiency: mean_of(records.iter().map(|r| r.path_efficiency.map(f64::from))),
            altitude_median_m: q(0.5),
            altitude_p95_m: q(0.95),
            redraws: records.iter().map(|r| r.redraws).sum(),
            collisions_by: count_hits(records.iter().filter_map(|r| r.hit.as_deref())),
            fly_success_rate: fly.map(|(arrived, _)| arrived),
            fly_no_progress_rate: fly.map(|(_, held)| held),
            success_ci: None,
            collision_ci: None,
            trapped_ci: None,
            short_ci: None,
        }
        .with_intervals()
    }

    /// Fills in the Wilson 95 % intervals of the three rates over
    /// `episodes` trials. For the average row, whose rates are the mean of
    /// rows of equal size, that is the interval of the pooled counts.
    pub fn with_intervals(self) -> Self {
        let n = self.episodes as u64;
        EnvSummary {
            success_ci: Some(stats::wilson95_of_rate(self.success_rate, n)),
            collision_ci: Some(stats::wilson95_of_rate(self.collision_rate, n)),
            trapped_ci: Some(stats::wilson95_of_rate(self.trapped_rate, n)),
            short_ci: Some(stats::wilson95_of_rate(self.short_rate, n)),
            ..self
        }
    }
}

/// The evaluation report: design.md's `--json` document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Policy file or controller name.
    pub policy: String,
    /// Algorithm ("reactive", "frsvg0", ...).
    pub algo: String,
    /// Evaluation seed.
    pub seed: u64,
    /// Density multiplier used.
    pub density: f32,
    /// Scale multiplier used.
    pub scale: f32,
    /// One row per environment.
    pub envs: Vec<EnvSummary>,
    /// The mean of the rows (each row weighs the same).
    pub average: EnvSummary,
    /// Where the evaluated policy came from (commit, training seed,
    /// episodes: its card's lineage summary); absent for controllers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lineage: Option<LineageSummary>,
    /// The realism knobs flown under, resolved (absent when ideal, so that
    /// ideal reports stay as they were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub realism: Option<crate::realism::Realism>,
    /// The memory horizon the policy flew with, steps (its card's, or
    /// `eval --memory-steps`); absent: the whole episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory_steps: Option<usize>,
    /// Whether the speed governor capped the controller's speed
    /// (`--governor`, [`crate::governor`]); absent: it did not.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub governed: bool,
    /// Whether the mapper took over whenever the controller stalled
    /// (`--escape`, [`crate::escape`]); absent: it did not.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub escaped: bool,
    /// Whether the controller flew towards the escape's planned path
    /// (`--guide`); absent: straight at the goal.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub guided: bool,
    /// Each episode's time limit, s (`max_time_s`, times √scale above
    /// scale 1); absent in reports from before 2026-12-24 (evening), whose
    /// limit was `max_time_s` at every scale.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit_s: Option<f32>,
    /// Whether each controller was shown its episode's buildings' footprints
    /// before it flew (`--known-buildings`); absent: it was not.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub known_buildings: bool,
    /// How wrong those footprints were (`--prior-offset`, `--prior-missing`);
    /// absent: exact, or not shown.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_error: Option<PriorError>,
}

/// Short row name: "I" for ENV-I, else the scenario's name.
pub fn row_name(s: &Scenario) -> String {
    s.name.strip_prefix("ENV-").unwrap_or(&s.name).to_string()
}

/// Flies one episode to its end (showing `controller` the world's
/// buildings first, made as wrong as `prior` says, when there is one).
pub fn run_episode(
    env: &mut Env,
    controller: &mut dyn Controller,
    spec: EpisodeSpec,
    keep: bool,
    prior: Option<PriorError>,
) -> Result<EpisodeRecord, EnvError> {
    controller.reset();
    controller.seed_episode(spec.seed);
    env.judge_arrival_on_truth(controller.flies_on_true_pose());
    let mut obs = env.reset_to(spec.clone());
    let band = Band::of(&env.scenarios()[spec.scenario]);
    controller.plan_episode(env.world(), &spec, band);
    if let Some(error) = prior {
        let map = error.apply(PriorMap::of_world(env.world(), [0.0, 0.0]), spec.seed);
        controller.see_prior(&Arc::new(map));
    }
    let mut trajectory = keep.then(|| vec![env.state().position]);
    let mut altitudes = Vec::new();
    let mut ret = 0.0;
    let dt_s = env.config().dt_s;
    let mut progress = Progress::default();
    progress.stalled_s(0.0, env.goal_distance_m());
    let mut longest_stall_s = 0f32;
    loop {
        crate::controller::show_step(controller, env);
        let action = controller.act(&obs);
        let step = env.step(action)?;
        ret += step.reward;
        obs = step.observation;
        altitudes.push(env.state().position.z);
        let t_s = env.steps() as f32 * dt_s;
        longest_stall_s = longest_stall_s.max(progress.stalled_s(t_s, env.goal_distance_m()));
        if let Some(t) = trajectory.as_mut() {
            t.push(env.state().position);
        }
        if step.outcome.is_done() {
            let mut sorted = altitudes.clone();
            sorted.sort_unstable_by(f32::total_cmp);
            return Ok(EpisodeRecord {
                env: row_name(&env.scenarios()[spec.scenario]),
                row: 0,
                index: 0,
                seed: spec.seed,
                outcome: step.outcome,
                steps: env.steps(),
                path_length_m: env.path_length_m(),
                return_: ret,
                mission_distance_m: (spec.goal - spec.start).norm(),
                final_goal_distance_m: env.goal_distance_m(),
                oracle_path_length_m: None,
                path_efficiency: None,
                longest_stall_s: Some(longest_stall_s),
                altitude_median_m: quantile(&sorted, 0.5).unwrap_or(0.0),
                altitude_p95_m: quantile(&sorted, 0.95).unwrap_or(0.0),
                altitudes_m: altitudes,
                redraws: 0,
                hit: (step.outcome == Outcome::Collision)
                    .then(|| env.last_contact().map(|c| hit_name(env.world(), c)))
                    .flatten(),
                trajectory,
                spec,
            });
        }
    }
}

/// Runs the evaluation. `make_controller` builds one controller per worker;
/// `on_episode` is called after each episode (for a progress bar).
pub fn evaluate<F>(
    cfg: &EvalConfig,
    make_controller: F,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EnvError>
where
    F: Fn() -> Box<dyn Controller> + Sync,
{
    evaluate_jobs(cfg, &jobs(cfg), make_controller, on_episode)
}

/// Every (environment row, episode index) of an evaluation, row by row:
/// the order [`evaluate`] returns its records in.
pub fn jobs(cfg: &EvalConfig) -> Vec<(usize, usize)> {
    (0..cfg.scenarios.len())
        .flat_map(|e| (0..cfg.episodes).map(move |i| (e, i)))
        .collect()
}

/// Runs some episodes of an evaluation, given as (row, index) pairs, in
/// parallel; each is the episode [`evaluate`] flies for that pair, so
/// batches run anywhere (e.g. Ray tasks) add up to the whole evaluation.
pub fn evaluate_jobs<F>(
    cfg: &EvalConfig,
    jobs: &[(usize, usize)],
    make_controller: F,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EnvError>
where
    F: Fn() -> Box<dyn Controller> + Sync,
{
    let eval_seed = |e, i| seed::eval_episode_seed(cfg.seed, e, i);
    evaluate_seeded(cfg, jobs, &eval_seed, make_controller, on_episode)
}

/// [`evaluate_jobs`] with another source of episode seeds: `episode_seed(row,
/// index)` (training's validation uses [`seed::validation_episode_seed`], so
/// that checkpoint selection never sees an evaluation episode).
pub fn evaluate_seeded<F>(
    cfg: &EvalConfig,
    jobs: &[(usize, usize)],
    episode_seed: &(dyn Fn(usize, usize) -> u64 + Sync),
    make_controller: F,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EnvError>
where
    F: Fn() -> Box<dyn Controller> + Sync,
{
    let measures = Measures::default();
    run_jobs(
        cfg,
        jobs,
        episode_seed,
        measures,
        make_controller,
        on_episode,
    )
}

/// What an evaluation measures beyond the rates.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Measures {
    /// Plan each mission with the oracle, for the path efficiency
    /// (`eval` does by default; `--no-efficiency` skips it).
    pub efficiency: bool,
}

/// [`evaluate_jobs`], measuring `measures` too.
pub fn evaluate_measured<F>(
    cfg: &EvalConfig,
    jobs: &[(usize, usize)],
    measures: Measures,
    make_controller: F,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EnvError>
where
    F: Fn() -> Box<dyn Controller> + Sync,
{
    let eval_seed = |e, i| seed::eval_episode_seed(cfg.seed, e, i);
    run_jobs(cfg, jobs, &eval_seed, measures, make_controller, on_episode)
}

/// The episodes of `jobs`, seeded by `episode_seed`, in parallel.
fn run_jobs<F>(
    cfg: &EvalConfig,
    jobs: &[(usize, usize)],
    episode_seed: &(dyn Fn(usize, usize) -> u64 + Sync),
    measures: Measures,
    make_controller: F,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeRecord>, EnvError>
where
    F: Fn() -> Box<dyn Controller> + Sync,
{
    let results: Vec<Result<EpisodeRecord, EnvError>> = jobs
        .par_iter()
        .map_init(
            || {
                let envs: Vec<Env> = cfg
                    .scenarios
                    .iter()
                    .map(|s| {
                        Env::new(cfg.env.clone(), vec![s.clone()], cfg.knobs).expect("one scenario")
                    })
                    .collect();
                (envs, make_controller())
            },
            |(envs, controller), &(e, i)| {
                let env = &mut envs[e];
                let spec = env.draw(episode_seed(e, i))?;
                let redraws = env.redraws();
                let oracle = measures
                    .efficiency
                    .then(|| oracle_length(env, &spec))
                    .flatten();
                let mut r = run_episode(
                    env,
                    controller.as_mut(),
                    spec,
                    i < cfg.keep_trajectories,
                    cfg.prior,
                );
                if let Ok(rec) = r.as_mut() {
                    rec.row = e;
                    rec.index = i;
                    rec.redraws = redraws;
                    rec.oracle_path_length_m = oracle;
                    rec.path_efficiency = oracle
                        .filter(|_| rec.outcome == Outcome::Success && rec.path_length_m > 0.0)
                        .map(|l| l / rec.path_length_m);
                }
                on_episode();
                r
            },
        )
        .collect();
    results.into_iter().collect()
}

/// The length of the oracle's path for the mission of `spec`, drawn in
/// `env` (its world is loaded), if the oracle finds one.
pub fn oracle_length(env: &Env, spec: &EpisodeSpec) -> Option<f32> {
    let band = Band::of(&env.scenarios()[spec.scenario]);
    let radius = env.config().vehicle.radius_m;
    let cfg = OracleConfig::default();
    oracle::plan(env.world(), &spec.start, &spec.goal, band, radius, &cfg).map(|p| p.length_m())
}

/// Summarises records into the report.
pub fn summarize(cfg: &EvalConfig, policy: &str, algo: &str, records: &[EpisodeRecord]) -> Report {
    let rows: Vec<EnvSummary> = cfg
        .scenarios
        .iter()
        .enumerate()
        .map(|(row, s)| {
            let rs: Vec<&EpisodeRecord> = records.iter().filter(|r| r.row == row).collect();
            EnvSummary::of(row_name(s), &rs)
        })
        .collect();
    let n = rows.len().max(1) as f64;
    let mean = |f: fn(&EnvSummary) -> f64| rows.iter().map(f).sum::<f64>() / n;
    let average = EnvSummary {
        env: String::new(),
        episodes: rows.iter().map(|r| r.episodes).sum(),
        success_rate: mean(|r| r.success_rate),
        collision_rate: mean(|r| r.collision_rate),
        trapped_rate: mean(|r| r.trapped_rate),
        short_rate: mean(|r| r.short_rate),
        mean_path_length_m: mean(|r| r.mean_path_length_m),
        mean_steps: mean(|r| r.mean_steps),
        mean_return: mean(|r| r.mean_return),
        path_efficiency: mean_of(rows.iter().map(|r| r.path_efficiency)),
        altitude_median_m: mean_of(rows.iter().map(|r| r.altitude_median_m)),
        altitude_p95_m: mean_of(rows.iter().map(|r| r.altitude_p95_m)),
        redraws: rows.iter().map(|r| r.redraws).sum(),
        collisions_by: count_hits(records.iter().filter_map(|r| r.hit.as_deref())),
        fly_success_rate: mean_of(rows.iter().map(|r| r.fly_success_rate)),
        fly_no_progress_rate: mean_of(rows.iter().map(|r| r.fly_no_progress_rate)),
        success_ci: None,
        collision_ci: None,
        trapped_ci: None,
        short_ci: None,
    }
    .with_intervals();
    Report {
        policy: policy.to_string(),
        algo: algo.to_string(),
        seed: cfg.seed,
        density: cfg.knobs.density,
        scale: cfg.knobs.scale,
        envs: rows,
        average,
        lineage: None,
        memory_steps: None,
        governed: false,
        escaped: false,
        guided: false,
        time_limit_s: Some(cfg.knobs.time_limit_s(cfg.env.max_time_s)),
        realism: Some(cfg.env.realism()).filter(|r| !r.is_ideal()),
        known_buildings: cfg.prior.is_some(),
        prior_error: cfg.prior.filter(|e| !e.is_exact()),
    }
}

impl Report {
    /// Records what the policy's card says of how it flew: its lineage and
    /// its memory horizon (nothing for a controller without a card).
    pub fn describe_policy(&mut self, card: Option<&crate::policy::PolicyCard>) {
        self.lineage = card.and_then(|c| c.lineage_summary());
        self.memory_steps = card.and_then(|c| c.memory_steps);
    }

    /// The table printed on stdout.
    pub fn table(&self) -> String {
        let mut s = format!(
            "{:<10} {:>8} {:>23} {:>23} {:>23} {:>7} {:>9} {:>10} {:>8} {:>10} {:>8} {:>8} {:>8}\n",
            "env",
            "episodes",
            "success",
            "collision",
            "trapped",
            "short",
            "fly_60s",
            "path_m",
            "steps",
            "efficiency",
            "alt_med",
            "alt_p95",
            "redraws"
        );
        let opt = |v: Option<f64>, digits: usize| match v {
            Some(v) => format!("{v:.digits$}"),
            None => "-".to_string(),
        };
        let row = |name: &str, r: &EnvSummary| {
            format!(
                "{:<10} {:>8} {:>23} {:>23} {:>23} {:>7} {:>9} {:>10.1} {:>8.1} {:>10} {:>8} {:>8} {:>8}\n",
                name,
                r.episodes,
                rate_cell(r.success_rate, r.success_ci),
                rate_cell(r.collision_rate, r.collision_ci),
                rate_cell(r.trapped_rate, r.trapped_ci),
                format!("{:.2}%", 100.0 * r.short_rate),
                r.fly_success_rate.map_or("-".to_string(), |v| format!("{:.2}%", 100.0 * v)),
                r.mean_path_length_m,
                r.mean_steps,
                opt(r.path_efficiency, 3),
                opt(r.altitude_median_m, 1),
                opt(r.altitude_p95_m, 1),
                r.redraws
            )
        };
        for r in &self.envs {
            s.push_str(&row(&r.env, r));
        }
        s.push_str(&row("average", &self.average));
        for r in &self.envs {
            if !r.collisions_by.is_empty() {
                s.push_str(&format!(
                    "collisions in {}: {}\n",
                    r.env,
                    hits_line(&r.collisions_by)
                ));
            }
        }
        s
    }
}

/// "tree/ball 12, fence 3": collisions by what they touched, most first.
fn hits_line(by: &BTreeMap<String, usize>) -> String {
    let mut v: Vec<(&String, &usize)> = by.iter().collect();
    v.sort_by(|a, b| b.1.cmp(a.1).then(a.0.cmp(b.0)));
    v.iter()
        .map(|(k, n)| format!("{k} {n}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// "98.25% [97.6, 98.7]": a rate and its interval, in percent.
fn rate_cell(rate: f64, ci: Option<Interval>) -> String {
    match ci {
        Some(i) => format!(
            "{:.2}% [{:.1}, {:.1}]",
            100.0 * rate,
            100.0 * i.lo,
            100.0 * i.hi
        ),
        None => format!("{:.2}%", 100.0 * rate),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reactive::Reactive;

    fn config() -> EvalConfig {
        EvalConfig {
            scenarios: scenarios("I,II", &[]).unwrap(),
            episodes: 3,
            seed: 5,
            knobs: Knobs::default(),
            env: EnvConfig::default(),
            keep_trajectories: 0,
            prior: None,
        }
    }

    /// Batches of jobs, run apart and summarised from their JSON, give the
    /// whole evaluation's report.
    #[test]
    fn batches_add_up_to_the_evaluation() {
        let cfg = config();
        let make = || Box::new(Reactive::for_env(&cfg.env)) as Box<dyn Controller>;
        let all = evaluate(&cfg, make, &|| {}).unwrap();
        let jobs = jobs(&cfg);
        assert_eq!(jobs.len(), 6);
        let mut parts = Vec::new();
        for batch in jobs.chunks(4).rev() {
            let recs = evaluate_jobs(&cfg, batch, make, &|| {}).unwrap();
            let text = serde_json::to_string(&recs).unwrap();
            parts.extend(serde_json::from_str::<Vec<EpisodeRecord>>(&text).unwrap());
        }
        parts.sort_by_key(|r| (r.row, r.index));
        let whole = summarize(&cfg, "reactive", "reactive", &all);
        assert_eq!(summarize(&cfg, "reactive", "reactive", &parts), whole);
        assert_eq!(whole.envs.len(), 2);
    }

    /// Every rate of the report carries its Wilson interval, the average's
    /// over the pooled episodes; the table prints them.
    #[test]
    fn every_rate_has_its_wilson_interval() {
        let cfg = config();
        let make = || Box::new(Reactive::for_env(&cfg.env)) as Box<dyn Controller>;
        let r = summarize(&cfg, "r", "r", &evaluate(&cfg, make, &|| {}).unwrap());
        for row in r.envs.iter().chain([&r.average]) {
            let n = row.episodes as u64;
            for (rate, ci) in [
                (row.success_rate, row.success_ci),
                (row.collision_rate, row.collision_ci),
                (row.trapped_rate, row.trapped_ci),
            ] {
                assert_eq!(ci, Some(stats::wilson95_of_rate(rate, n)));
                let ci = ci.unwrap();
                assert!(ci.lo <= rate && rate <= ci.hi, "{rate} outside {ci:?}");
            }
        }
        assert_eq!(r.average.episodes, 6);
        let table = r.table();
        let i = r.average.success_ci.unwrap();
        assert!(
            table.contains(&format!("[{:.1}, {:.1}]", 100.0 * i.lo, 100.0 * i.hi)),
            "{table}"
        );
        // Reports from before the intervals still read.
        let mut v = serde_json::to_value(&r).unwrap();
        v["average"].as_object_mut().unwrap().remove("success_ci");
        let back: Report = serde_json::from_value(v).unwrap();
        assert!(back.average.success_ci.is_none() && back.lineage.is_none());
    }

    /// Flies one action throughout: [0, 0, 1] climbs at full rate (in a
    /// banded world it meets the fence), [0, -1, 0] holds still.
    struct Fixed(crate::vehicle::Action);
    impl Controller for Fixed {
        fn reset(&mut self) {}
        fn act(&mut self, _o: &crate::observation::Observation) -> crate::vehicle::Action {
            self.0
        }
        fn name(&self) -> String {
            format!("fixed {:?}", self.0)
        }
    }

    /// The records of a vehicle that holds still at its start.
    fn hover(cfg: &EvalConfig) -> Vec<EpisodeRecord> {
        let make = || Box::new(Fixed([0.0, -1.0, 0.0])) as Box<dyn Controller>;
        evaluate(cfg, make, &|| {}).unwrap()
    }

    /// Each collision names what it touched, the rows count them, and the
    /// table prints them: a climber in the banded ENV-IV meets the fence.
    #[test]
    fn collisions_are_broken_down_by_what_they_touched() {
        let cfg = EvalConfig {
            scenarios: scenarios("IV", &[]).unwrap(),
            episodes: 6,
            ..config()
        };
        let records = evaluate(
            &cfg,
            || Box::new(Fixed([0.0, 0.0, 1.0])) as Box<dyn Controller>,
            &|| {},
        )
        .unwrap();
        for r in &records {
            assert_eq!(r.hit.is_some(), r.outcome == Outcome::Collision, "{r:?}");
        }
        let report = summarize(&cfg, "climber", "climber", &records);
        let row = &report.envs[0];
        let counted: usize = row.collisions_by.values().sum();
        assert_eq!(counted as f64, row.collision_rate * row.episodes as f64);
        assert!(
            row.collisions_by.get("fence").copied().unwrap_or(0) > 0,
            "{row:?}"
        );
        assert_eq!(report.average.collisions_by, row.collisions_by);
        assert!(
            report.table().contains("collisions in IV: fence"),
            "{}",
            report.table()
        );
    }

    /// A record says how far from the goal its mission ended: within the
    /// goal radius for a success, the whole mission for a vehicle that
    /// never left its start.
    #[test]
    fn records_say_how_far_from_the_goal_each_mission_ended() {
        let mut cfg = config();
        let radius = cfg.env.goal_radius_m;
        let make = || Box::new(Reactive::for_env(&cfg.env)) as Box<dyn Controller>;
        let flown = evaluate(&cfg, make, &|| {}).unwrap();
        let arrived: Vec<_> = flown
            .iter()
            .filter(|r| r.outcome == Outcome::Success)
            .collect();
        assert!(!arrived.is_empty());
        assert!(
            arrived
                .iter()
                .all(|r| r.final_goal_distance_m <= radius + 1e-3),
            "{arrived:?}"
        );
        cfg.env.max_time_s = 5.0;
        for r in &hover(&cfg) {
            assert_eq!(r.outcome, Outcome::Trapped);
            assert!(
                (r.final_goal_distance_m - r.mission_distance_m).abs() < 0.5,
                "{r:?}"
            );
        }
    }

    /// A vehicle that holds still stalls for the whole episode: past fly's
    /// give-up time it counts as no_progress under the wire's rules; the
    /// reactive rule's arrivals without a long stall are its fly successes.
    #[test]
    fn records_carry_the_longest_stall_that_fly_would_give_up_on() {
        let mut cfg = config();
        let make = || Box::new(Reactive::for_env(&cfg.env)) as Box<dyn Controller>;
        let flown = evaluate(&cfg, make, &|| {}).unwrap();
        let report = summarize(&cfg, "r", "r", &flown);
        for row in report.envs.iter().chain([&report.average]) {
            let fly = row.fly_success_rate.unwrap();
            assert!(fly <= row.success_rate, "{row:?}");
        }
        cfg.env.max_time_s = 80.0;
        let held = hover(&cfg);
        for r in &held {
            assert_eq!(r.longest_stall_s, Some(80.0), "{r:?}");
        }
        let report = summarize(&cfg, "h", "h", &held);
        assert_eq!(report.average.fly_no_progress_rate, Some(1.0));
        assert_eq!(report.average.fly_success_rate, Some(0.0));
        assert!(report.table().contains("fly_60s"), "{}", report.table());
        cfg.env.max_time_s = 50.0;
        let report = summarize(&cfg, "h", "h", &hover(&cfg));
        assert_eq!(
            report.average.fly_no_progress_rate,
            Some(0.0),
            "50 s is within 60 s"
        );
    }

    #[test]
    fn bad_rows_and_counts_are_refused() {
        let e = scenarios("I,V", &[]).unwrap_err().to_string();
        assert!(e.contains('V'), "{e}");
        assert!(check_episodes(0)
            .unwrap_err()
            .to_string()
            .contains("--episodes"));
        assert!(check_episodes(MAX_EPISODES + 1).is_err());
        assert_eq!(check_episodes(7).unwrap(), 7);
        let e = scenarios("", &["no/such.toml".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no/such.toml"), "{e}");
    }
}
