//! The training loop, the paper's Algorithm 1 without the algorithm: the
//! workers act in their environments ([`workers`](super::workers)),
//! finished episodes go to the replay, the algorithm decides when to update
//! ([`Algorithm`]), and metrics ([`progress`](super::progress)), checkpoints
//! ([`checkpoint`](super::checkpoint)) and the final policy file go to the
//! output directory.
//!
//! Determinism: update i draws from a generator seeded by (seed, i); with
//! candle on one thread the same seed gives the same curve (the episode
//! seeds are the workers' business).
//!
//! Resume: `--resume` reloads the checkpoint (saved crash-safe, see
//! [`checkpoint`](super::checkpoint)) with the update schedule's pending
//! steps, the latest losses and the episodes in flight. Those episodes
//! restart from their beginning, so a resumed run repeats the
//! uninterrupted one exactly when every worker was at an episode start at
//! the checkpoint (always with one worker). Otherwise the in-flight
//! episodes (at most `workers`) are flown again from their start, where
//! the uninterrupted run went on with them; and a kill loses everything
//! since the last checkpoint.

use std::path::{Path, PathBuf};

use crate::error::InputError;
use crate::learn::agent::{ActorCritic, Losses};
use crate::learn::checkpoint::{self, Counters};
use crate::learn::metrics;
use crate::learn::progress::{remember, Reporter};
use crate::learn::provenance;
use crate::learn::replay::{Episode, Replay};
use crate::learn::validation::{self, At, Validator};
use crate::learn::workers::{stage_of, Workers};
use crate::learn::{Algorithm, Select, TrainConfig};
use crate::policy::file::{self, PolicyCard, TrainingCard};
use crate::policy::lineage::{Lineage, Parent};
use crate::policy::net::NetConfig;
use crate::policy::Policy;
use crate::seed;
use crate::world::Scenario;

pub use crate::learn::error::LearnError;
pub use crate::learn::progress::Progress;

/// The end of a training run.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// The policy file written.
    pub policy: PathBuf,
    /// Its card.
    pub card: PolicyCard,
    /// Final progress.
    pub progress: Progress,
}

/// Trains per `cfg`, writing to `out`. With `resume`, continues from the
/// checkpoint there. `on_progress` is called after every vector step
/// that finished an episode (for a progress bar).
pub fn train(
    cfg: TrainConfig,
    out: &Path,
    resume: bool,
    on_progress: &mut dyn FnMut(&Progress),
) -> Result<TrainSummary, LearnError> {
    let cfg = cfg.validated()?;
    std::fs::create_dir_all(out).map_err(werr(out))?;
    let net = cfg.net()?;
    let scenarios: Vec<Scenario> = cfg.worlds()?;
    let names: Vec<&str> = scenarios.iter().map(|s| s.name.as_str()).collect();
    cfg.demos.check_scenarios(&names)?;
    let (mut learner, mut c) = Learner::prepare(&cfg, &net, &scenarios, out, resume)?;
    let teacher = load_teacher(&cfg, &mut c)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|source| LearnError::ThreadPool {
            threads: cfg.threads,
            source,
        })?;
    let mut validator = Validator::new(&cfg, &scenarios, out, resume, c.episodes)?;
    // The card a candidate flies with (its checks need one; not written).
    let vcard = run_card(
        &cfg,
        learner.algo.name(),
        &net,
        TrainingCard::default(),
        String::new(),
    );
    let in_flight = std::mem::take(&mut c.in_flight);
    let mut workers = Workers::start(
        &cfg,
        &scenarios,
        &pool,
        c.episodes,
        &in_flight,
        &mut c.next_episode,
        teacher.as_ref(),
    )?;
    let mut report = Reporter::new(out, learner.algo.name(), &c);
    let (stochastic, noise) = (learner.algo.stochastic(), learner.algo.exploration_noise());
    let mut last_checkpoint = c.episodes;
    let mut progress = Progress::default();
    // A resumed run whose checkpoint was due for a validation it did not
    // live to finish validates it now (same weights, same score).
    if let Some(v) = validator.as_mut() {
        if v.due(c.episodes) {
            validate(v, &vcard, &learner, &c, report.wall_s(), &pool)?;
        }
    }

    while c.episodes < cfg.episodes {
        let finished = workers.step(&learner.ac, stochastic, noise)?;
        c.env_steps += workers.len() as u64;
        learner.after_steps(workers.len())?;
        for f in &finished {
            if c.episodes >= cfg.episodes {
                break;
            }
            let (episode, flown) = workers.take(f.slot);
            learner.store(episode)?;
            c.episodes += 1;
            if flown.demo.is_none() {
                remember(&mut c.recent, f.outcome, flown.ret);
            }
            report.row(&c, learner.ac.updates, &flown, f.outcome, learner.losses);
        }
        learner.check_finite()?;
        let stage = stage_of(&cfg.curriculum, c.episodes);
        workers.restart(&finished, stage, &mut c.next_episode)?;
        if finished.is_empty() {
            continue;
        }
        learner.sync(&mut c, &workers, report.wall_s(), &cfg);
        progress = report.progress(&c, cfg.episodes, learner.losses, stage);
        on_progress(&progress);
        let due = c.episodes - last_checkpoint >= cfg.checkpoint_every_episodes;
        let validating = validator.as_ref().is_some_and(|v| v.due(c.episodes));
        if due || validating || c.episodes >= cfg.episodes {
            report.flush()?;
            checkpoint::save(out, &learner.ac, &learner.replay, &mut c)?;
            let _ = report.plot();
            last_checkpoint = c.episodes;
        }
        if let Some(v) = validator.as_mut().filter(|_| validating) {
            validate(v, &vcard, &learner, &c, report.wall_s(), &pool)?;
        }
    }
    report.flush()?;
    learner.sync(&mut c, &workers, report.wall_s(), &cfg);
    checkpoint::save(out, &learner.ac, &learner.replay, &mut c)?;
    report.plot()?;
    if let Some(v) = validator.as_mut().filter(|v| !v.has(c.episodes)) {
        validate(v, &vcard, &learner, &c, report.wall_s(), &pool)?;
    }
    let (policy, card) = write_policy(&cfg, &net, &learner, &c, out, validator.as_ref())?;
    Ok(TrainSummary {
        policy,
        card,
        progress,
    })
}

/// The learning side: networks, replay, algorithm, and the generators each
/// update draws from.
struct Learner {
    ac: ActorCritic,
    algo: Box<dyn Algorithm>,
    replay: Replay,
    /// No updates before the replay holds this many steps.
    warmup: usize,
    seed: u64,
    /// Update generators handed out so far.
    draws: u64,
    /// The latest update's losses.
    losses: Losses,
}

impl Learner {
    /// Fresh networks and replay, or the checkpoint's under `out` with
    /// `resume`; writes the resolved `config.toml`.
    fn prepare(
        cfg: &TrainConfig,
        net: &NetConfig,
        scenarios: &[Scenario],
        out: &Path,
        resume: bool,
    ) -> Result<(Self, Counters), LearnError> {
        let config_toml =
            toml::to_string(cfg).map_err(|e| InputError::invalid("config", e.to_string()))?;
        let mut algo = cfg.algorithm();
        let mut ac = ActorCritic::new(
            net,
            algo.stochastic(),
            cfg.update.clone(),
            seed::network_seed(cfg.seed),
        )?;
        let (mut replay, mut c) = if resume {
            let (r, mut c) = checkpoint::load(out, &mut ac)?;
            if c.segments.is_empty() {
                c.segments
                    .push(provenance::legacy_segment(&c.config_toml, c.episodes));
            }
            metrics::truncate(&out.join("metrics.csv"), c.episodes)?;
            algo.set_pending_steps(c.pending_steps);
            tracing::info!(
                episodes = c.episodes,
                steps = c.env_steps,
                "resumed from checkpoint"
            );
            (r, c)
        } else {
            let _ = std::fs::remove_file(out.join("metrics.csv"));
            let mut c = Counters::default();
            if let Some(path) = &cfg.init_policy {
                c.parent = Some(start_from_policy(&mut ac, path, algo.stochastic())?);
            }
            (Replay::new(cfg.replay_capacity_steps), c)
        };
        replay.anchor_experts_only(cfg.demos.every > 0);
        replay.batch_width(ac.net.obs_dim);
        c.config_toml = config_toml.clone();
        c.segments
            .push(provenance::start_segment(cfg, scenarios, c.episodes));
        let path = out.join("config.toml");
        std::fs::write(&path, &config_toml).map_err(werr(&path))?;
        let learner = Learner {
            ac,
            algo,
            replay,
            warmup: cfg.warmup_steps.max(1),
            seed: cfg.seed,
            draws: c.rng_draws,
            losses: c.losses,
        };
        Ok((learner, c))
    }

    /// Lets the algorithm update after `steps` more environment steps.
    fn after_steps(&mut self, steps: usize) -> candle_core::Result<()> {
        if self.replay.steps() < self.warmup {
            return Ok(());
        }
        let mut rng = update_rngs(self.seed, &mut self.draws);
        let l = self
            .algo
            .after_steps(&mut self.ac, &self.replay, steps, &mut rng)?;
        drop(rng);
        self.remember(&l);
        Ok(())
    }

    /// Stores a finished episode, then lets the algorithm update.
    fn store(&mut self, episode: Episode) -> candle_core::Result<()> {
        self.replay.push(episode);
        if self.replay.steps() < self.warmup {
            return Ok(());
        }
        let mut rng = update_rngs(self.seed, &mut self.draws);
        let l = self
            .algo
            .after_episode(&mut self.ac, &self.replay, &mut rng)?;
        drop(rng);
        self.remember(&l);
        Ok(())
    }

    /// Keeps the latest update's losses for metrics and checkpoints.
    fn remember(&mut self, losses: &[Losses]) {
        if let Some(last) = losses.last() {
            self.losses = *last;
        }
    }

    /// Fails once a loss is NaN or infinite.
    fn check_finite(&self) -> Result<(), LearnError> {
        if self.losses.critic.is_finite() && self.losses.actor.is_finite() {
            return Ok(());
        }
        Err(LearnError::Diverged {
            updates: self.ac.updates,
            losses: self.losses,
        })
    }

    /// Copies what a checkpoint needs from the learner and workers into `c`.
    fn sync(&self, c: &mut Counters, workers: &Workers, wall_s: f64, cfg: &TrainConfig) {
        provenance::close_segment(&mut c.segments, cfg, c.episodes);
        c.wall_s = wall_s;
        c.updates = self.ac.updates;
        c.rng_draws = self.draws;
        c.losses = self.losses;
        c.pending_steps = self.algo.pending_steps();
        c.in_flight = workers.in_flight();
    }
}

/// Validates the learner's actor as a candidate at `c`'s counters.
fn validate(
    v: &mut Validator,
    card: &PolicyCard,
    learner: &Learner,
    c: &Counters,
    wall_s: f64,
    pool: &rayon::ThreadPool,
) -> Result<(), LearnError> {
    let at = At {
        episode: c.episodes,
        env_steps: c.env_steps,
        updates: learner.ac.updates,
        wall_s,
    };
    let tensors = learner.ac.shipped_actor_tensors()?;
    let online = (learner.ac.cfg.actor_average_rate > 0.0)
        .then(|| learner.ac.actor_tensors())
        .transpose()?;
    let done = v.validate(card, &tensors, online.as_ref(), at, pool)?;
    tracing::info!(
        episode = done.episode,
        success = done.average.summary.success_rate,
        collision = done.average.summary.collision_rate,
        online = done.online.as_ref().map(|o| o.average.summary.success_rate),
        "validated a candidate"
    );
    Ok(())
}

/// Writes the policy file the config selects and its card with the
/// lineage: the last weights, or the best validated candidate's (whose
/// `training` counts are then the candidate's; the lineage has the run's).
fn write_policy(
    cfg: &TrainConfig,
    net: &NetConfig,
    learner: &Learner,
    c: &Counters,
    out: &Path,
    validator: Option<&Validator>,
) -> Result<(PathBuf, PolicyCard), LearnError> {
    let name = learner.algo.name();
    let mut training = TrainingCard {
        config: serde_json::to_value(cfg)
            .map_err(|e| InputError::invalid("config", e.to_string()))?,
        seed: cfg.seed,
        episodes: c.episodes,
        env_steps: c.env_steps,
        updates: learner.ac.updates,
        wall_time_s: c.wall_s,
    };
    let tensors = match (cfg.select, validator) {
        (Select::BestValidation, Some(v)) => {
            let (best, tensors) = v.best_tensors()?;
            training.episodes = best.episode;
            training.env_steps = best.env_steps;
            training.updates = best.updates;
            training.wall_time_s = best.wall_s;
            tensors
        }
        _ => learner.ac.shipped_actor_tensors()?,
    };
    let commit = c
        .segments
        .last()
        .map_or_else(|| "unknown".into(), |s| s.commit.clone());
    let mut card = run_card(cfg, name, net, training, commit);
    card.lineage = Some(Lineage {
        train_seed: cfg.seed,
        episodes: c.episodes,
        segments: c.segments.clone(),
        validation: validator.map(Validator::record).transpose()?,
        selection: validation::selection(cfg.select, c.episodes, validator),
        parent: c.parent.clone(),
        teacher: c.teacher.clone(),
    });
    let path = out.join(format!("{name}.safetensors"));
    let card = file::save(&path, &tensors, &card)?;
    Ok((path, card))
}

/// The card of this run's actor: made for its env, flown with its memory
/// horizon.
fn run_card(
    cfg: &TrainConfig,
    name: &str,
    net: &NetConfig,
    training: TrainingCard,
    commit: String,
) -> PolicyCard {
    let mut card = PolicyCard::new(name, net, &cfg.env, training, commit);
    card.memory_steps = cfg.memory_steps;
    card
}

/// The policy that demonstrates or labels (`demos.policy`), loaded once
/// for every slot; its record goes into the lineage, and a resumed run
/// refuses a file whose weights are not the ones it started with.
fn load_teacher(cfg: &TrainConfig, c: &mut Counters) -> Result<Option<Policy>, LearnError> {
    let Some(path) = cfg.demos.policy.as_ref() else {
        return Ok(None);
    };
    let teacher = Policy::load(path)?;
    let record = parent_record(path, teacher.card());
    if let Some(was) = &c.teacher {
        if was.weights_fnv1a64 != record.weights_fnv1a64 {
            return Err(InputError::invalid(
                "demos.policy",
                format!(
                    "{}: its weights ({}) are not the ones this run started with ({})",
                    path.display(),
                    record.weights_fnv1a64,
                    was.weights_fnv1a64
                ),
            )
            .into());
        }
    }
    tracing::info!(policy = %path.display(), "a policy demonstrates or labels");
    c.teacher = Some(record);
    Ok(Some(teacher))
}

/// Loads the actor of the policy file at `path` into `ac` (`init_policy`)
/// and returns the lineage's record of it; a file whose network or kind of
/// actor differs from the run's is refused, naming the field.
fn start_from_policy(
    ac: &mut ActorCritic,
    path: &Path,
    stochastic: bool,
) -> Result<Parent, LearnError> {
    let (card, tensors) = file::load(path)?;
    let refuse =
        |why: String| InputError::invalid("init_policy", format!("{}: {why}", path.display()));
    if card.network != ac.net {
        return Err(refuse(format!(
            "its network {:?} is not this run's {:?} (set `preset` and \
             `env.observation_layout` to match)",
            card.network, ac.net
        ))
        .into());
    }
    if (card.algorithm != "ddpg") != stochastic {
        return Err(refuse(format!(
            "a {} actor cannot start a {} run",
            card.algorithm,
            if stochastic {
                "stochastic"
            } else {
                "deterministic"
            }
        ))
        .into());
    }
    ac.load_actor(&tensors).map_err(|e| refuse(e.to_string()))?;
    tracing::info!(policy = %path.display(), "actor starts from a policy file");
    Ok(parent_record(path, &card))
}

/// The lineage's record of a policy file a run read (a parent or a
/// teacher): the path as named, its weights' hash, its whole card.
fn parent_record(path: &Path, card: &PolicyCard) -> Parent {
    Parent {
        path: path.display().to_string(),
        weights_fnv1a64: card.weights_fnv1a64.clone(),
        card: serde_json::to_value(card).unwrap_or(serde_json::Value::Null),
    }
}

fn werr(path: &Path) -> impl Fn(std::io::Error) -> InputError + '_ {
    move |source| InputError::Write {
        path: path.to_path_buf(),
        source,
    }
}

/// The per-update generators: update i (counted over the whole run, so a
/// resumed run goes on where it stopped) draws from one seeded by (seed, i).
fn update_rngs(seed: u64, draws: &mut u64) -> impl FnMut() -> rand_chacha::ChaCha8Rng + '_ {
    move || {
        *draws += 1;
        seed::update(seed, *draws)
    }
}
