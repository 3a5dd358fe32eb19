//! The training harness (no algorithm here): `workers` environments step
//! in lockstep on `threads` threads with one batched actor step for all of
//! them; finished episodes go to the replay; the algorithm decides when to
//! update; metrics, checkpoints and the final policy file go to the output
//! directory.
//!
//! Determinism: episode k of a run has seed `training_episode_seed(seed, k)`
//! (even; evaluation seeds are odd), episodes are numbered in slot order,
//! action noise comes from a generator seeded by the episode, and update i
//! draws from a generator seeded by (seed, i). With candle on one thread
//! the same seed gives the same curve.
//!
//! Checkpoints (`DIR/checkpoint/`): networks, Adam moments, replay and
//! counters, written to a fresh directory that then replaces the old one,
//! so a kill at any moment leaves one whole checkpoint. `--resume` reloads
//! it; episodes that were in flight are lost (at most `workers` of them),
//! as is everything since the last checkpoint.

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{Device, Tensor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::env::{Env, EnvError, Outcome};
use crate::error::InputError;
use crate::eval::{self, training_episode_seed, EvalConfig};
use crate::learn::agent::{normal, ActorCritic, Losses};
use crate::learn::metrics::{self, EpisodeRow};
use crate::learn::replay::{Episode, Replay};
use crate::learn::{Stage, TrainConfig};
use crate::observation::Observation;
use crate::policy::file::{self, EvaluationCard, PolicyCard, PolicyError, TrainingCard};
use crate::policy::net::{LstmState, ACT_DIM};
use crate::policy::Policy;
use crate::seed;
use crate::vehicle::Action;
use crate::world::generate::Knobs;
use crate::world::{EnvKind, Scenario};

/// Stream of the per-episode action noise.
const ACT_STREAM: u64 = seed::stream::TRAIN + (1 << 28);
/// Stream of the per-update generators.
const UPDATE_STREAM: u64 = seed::stream::TRAIN + (2 << 28);

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// Bad configuration or files.
    #[error(transparent)]
    Input(#[from] InputError),
    /// Policy file trouble.
    #[error(transparent)]
    Policy(#[from] PolicyError),
    /// The environment failed.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A tensor operation failed.
    #[error("tensor error: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Training diverged.
    #[error("training diverged: {0}")]
    Diverged(String),
}

/// What the progress callback sees.
#[derive(Debug, Clone, Default)]
pub struct Progress {
    /// Finished episodes.
    pub episodes: u64,
    /// Target episodes.
    pub target_episodes: u64,
    /// Environment steps.
    pub env_steps: u64,
    /// Updates.
    pub updates: u64,
    /// Environment steps per second over this run.
    pub steps_per_s: f64,
    /// Success rate over the last 100 episodes.
    pub success_rate: f64,
    /// Collision rate over the last 100 episodes.
    pub collision_rate: f64,
    /// Mean return over the last 100 episodes.
    pub mean_return: f64,
    /// Latest losses.
    pub losses: Losses,
    /// Curriculum stage.
    pub stage: usize,
}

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

/// Counters saved with a checkpoint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
struct Counters {
    episodes: u64,
    next_episode: u64,
    env_steps: u64,
    updates: u64,
    rng_draws: u64,
    wall_s: f64,
    recent: Vec<(Outcome, f32)>,
    config_toml: String,
}

/// One environment slot.
struct Slot {
    env: Env,
    stage: usize,
    index: u64,
    episode: Episode,
    obs: Observation,
    prev: Action,
    ret: f32,
    noise: rand_chacha::ChaCha8Rng,
    fresh: bool,
}

fn stage_of(stages: &[Stage], episodes: u64) -> usize {
    stages
        .iter()
        .position(|s| episodes < s.until_episode)
        .unwrap_or(stages.len())
}

fn make_env(cfg: &TrainConfig, scenarios: &[Scenario], stage: usize) -> Result<Env, LearnError> {
    let mut env_cfg = cfg.env.clone();
    let knobs = match cfg.curriculum.get(stage) {
        Some(s) => {
            if let Some(t) = s.max_time_s {
                env_cfg.max_time_s = t;
            }
            Knobs {
                density: s.density,
                scale: s.scale,
            }
        }
        None => Knobs::default(),
    };
    Ok(Env::new(env_cfg, scenarios.to_vec(), knobs)?)
}

impl Slot {
    fn start(&mut self, index: u64, train_seed: u64) -> Result<(), EnvError> {
        let s = training_episode_seed(train_seed, index);
        self.obs = self.env.reset(s)?;
        self.index = index;
        self.episode = Episode::start(self.obs.0);
        self.prev = [0.0; ACT_DIM];
        self.ret = 0.0;
        self.noise = seed::rng(s, ACT_STREAM);
        self.fresh = true;
        Ok(())
    }
}

fn git_commit() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_else(|| "unknown".into())
}

fn werr(path: &Path) -> impl Fn(std::io::Error) -> InputError + '_ {
    move |source| InputError::Write {
        path: path.to_path_buf(),
        source,
    }
}

fn save_checkpoint(
    out: &Path,
    ac: &ActorCritic,
    replay: &Replay,
    c: &Counters,
) -> Result<(), LearnError> {
    let dir = out.join("checkpoint");
    let fresh = out.join("checkpoint.new");
    let old = out.join("checkpoint.old");
    let _ = std::fs::remove_dir_all(&fresh);
    std::fs::create_dir_all(&fresh).map_err(werr(&fresh))?;
    let bytes = file::safetensors_bytes(&ac.state()?)?;
    std::fs::write(fresh.join("state.safetensors"), bytes).map_err(werr(&fresh))?;
    let mut w = std::io::BufWriter::new(
        std::fs::File::create(fresh.join("replay.bin")).map_err(werr(&fresh))?,
    );
    replay.write_to(&mut w).map_err(werr(&fresh))?;
    drop(w);
    let json = serde_json::to_string_pretty(c).map_err(|e| LearnError::Diverged(e.to_string()))?;
    std::fs::write(fresh.join("counters.json"), json).map_err(werr(&fresh))?;
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(&dir, &old).map_err(werr(&dir))?;
    }
    std::fs::rename(&fresh, &dir).map_err(werr(&dir))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

fn load_checkpoint(out: &Path, ac: &mut ActorCritic) -> Result<(Replay, Counters), LearnError> {
    let dir = [out.join("checkpoint"), out.join("checkpoint.old")]
        .into_iter()
        .find(|d| d.join("counters.json").exists())
        .ok_or_else(|| {
            InputError::invalid("--resume", format!("no checkpoint in {}", out.display()))
        })?;
    let bad = |m: String| InputError::Parse {
        path: dir.clone(),
        message: m,
    };
    let text =
        std::fs::read_to_string(dir.join("counters.json")).map_err(|source| InputError::Read {
            path: dir.join("counters.json"),
            source,
        })?;
    let c: Counters = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    let bytes =
        std::fs::read(dir.join("state.safetensors")).map_err(|source| InputError::Read {
            path: dir.join("state.safetensors"),
            source,
        })?;
    let t = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
        .map_err(|e| bad(e.to_string()))?;
    ac.restore(&t, c.updates).map_err(|e| {
        bad(format!(
            "checkpoint does not fit the configured networks: {e}"
        ))
    })?;
    let path = dir.join("replay.bin");
    let rerr = |source| InputError::Read {
        path: path.clone(),
        source,
    };
    let f = std::fs::File::open(&path).map_err(rerr)?;
    let size = f.metadata().map_err(rerr)?.len();
    let replay = Replay::read_from(&mut std::io::BufReader::new(f), size)
        .map_err(|e| bad(format!("replay: {e}")))?;
    Ok((replay, c))
}

/// The batched actor step for all slots: actions (with exploration) and
/// the carried recurrent state.
fn act(
    ac: &ActorCritic,
    stochastic: bool,
    noise_std: f32,
    slots: &mut [Slot],
    state: &mut Option<LstmState>,
) -> candle_core::Result<Vec<Action>> {
    let n = slots.len();
    let net = &ac.net;
    let mut x = Vec::with_capacity(n * net.input_dim());
    let mut keep = Vec::with_capacity(n);
    for s in slots.iter() {
        x.extend_from_slice(&s.obs.0);
        if net.prev_action_input {
            x.extend_from_slice(&s.prev);
        }
        keep.push(if s.fresh { 0.0f32 } else { 1.0 });
    }
    let x = Tensor::from_vec(x, (n, net.input_dim()), &Device::Cpu)?;
    // New episodes start from a zero state.
    let st = match state.take() {
        Some(s) => {
            let k = Tensor::from_vec(keep, (n, 1), &Device::Cpu)?;
            Some(LstmState {
                h: s.h.broadcast_mul(&k)?,
                c: s.c.broadcast_mul(&k)?,
            })
        }
        None => None,
    };
    let out = ac.actor.step(&x, st)?;
    *state = out.state.as_ref().map(LstmState::detach);
    let mut nu = Vec::with_capacity(n * ACT_DIM);
    for s in slots.iter_mut() {
        let t = normal(&mut s.noise, &[ACT_DIM])?.to_vec1::<f32>()?;
        nu.extend_from_slice(&t);
    }
    let nu = Tensor::from_vec(nu, (n, 1, ACT_DIM), &Device::Cpu)?;
    let a = if stochastic {
        out.sample(&nu, false)?.0
    } else {
        (out.mean_action()? + (nu * noise_std as f64)?)?.clamp(-1.0, 1.0)?
    };
    let a: Vec<f32> = a.flatten_all()?.to_vec1()?;
    Ok(a.chunks_exact(ACT_DIM)
        .map(|c| [c[0], c[1], c[2]])
        .collect())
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
    let config_toml =
        toml::to_string(&cfg).map_err(|e| InputError::invalid("config", e.to_string()))?;
    let net = cfg.net()?;
    let mut algo = cfg.algorithm();
    let mut ac = ActorCritic::new(
        &net,
        algo.stochastic(),
        cfg.update.clone(),
        seed::derive(cfg.seed, UPDATE_STREAM),
    )?;
    let (mut replay, mut c) = if resume {
        let (r, c) = load_checkpoint(out, &mut ac)?;
        metrics::truncate(&out.join("metrics.csv"), c.episodes)?;
        tracing::info!(
            episodes = c.episodes,
            steps = c.env_steps,
            "resumed from checkpoint"
        );
        (r, c)
    } else {
        let _ = std::fs::remove_file(out.join("metrics.csv"));
        (Replay::new(cfg.replay_capacity_steps), Counters::default())
    };
    c.config_toml = config_toml.clone();
    std::fs::write(out.join("config.toml"), &config_toml)
        .map_err(werr(&out.join("config.toml")))?;

    let scenarios: Vec<Scenario> = EnvKind::parse_list(&cfg.envs)?
        .into_iter()
        .map(EnvKind::scenario)
        .collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| LearnError::Diverged(e.to_string()))?;
    let stage = stage_of(&cfg.curriculum, c.episodes);
    let mut slots: Vec<Slot> = (0..cfg.workers)
        .map(|_| {
            Ok(Slot {
                env: make_env(&cfg, &scenarios, stage)?,
                stage,
                index: 0,
                episode: Episode::start([0.0; crate::observation::OBS_DIM]),
                obs: Observation([0.0; crate::observation::OBS_DIM]),
                prev: [0.0; ACT_DIM],
                ret: 0.0,
                noise: seed::rng(0, ACT_STREAM),
                fresh: true,
            })
        })
        .collect::<Result<_, LearnError>>()?;
    for s in slots.iter_mut() {
        s.start(c.next_episode, cfg.seed)?;
        c.next_episode += 1;
    }
    let started = Instant::now();
    let wall_before = c.wall_s;
    let steps_before = c.env_steps;
    let mut state: Option<LstmState> = None;
    let mut losses = Losses::default();
    let mut rows = Vec::new();
    let csv = out.join("metrics.csv");
    let mut last_ckpt = c.episodes;
    let (stochastic, noise) = (algo.stochastic(), algo.exploration_noise());
    let mut progress = Progress::default();

    while c.episodes < cfg.episodes {
        let actions = act(&ac, stochastic, noise, &mut slots, &mut state)?;
        let results: Vec<Result<crate::env::StepResult, EnvError>> = pool.install(|| {
            slots
                .par_iter_mut()
                .zip(actions.par_iter())
                .map(|(s, a)| s.env.step(*a))
                .collect()
        });
        let mut finished = Vec::new();
        for (i, (s, r)) in slots.iter_mut().zip(results).enumerate() {
            let r = r?;
            let a = actions[i];
            s.episode.push(a, r.reward, r.observation.0, r.outcome);
            s.ret += r.reward;
            s.obs = r.observation;
            s.prev = a;
            s.fresh = false;
            if r.outcome.is_done() {
                finished.push((i, r.outcome));
            }
        }
        c.env_steps += slots.len() as u64;
        let mut draws = c.rng_draws;
        let mut rng = || {
            draws += 1;
            seed::rng(seed::derive(cfg.seed, draws), UPDATE_STREAM)
        };
        if replay.steps() >= cfg.warmup_steps.max(1) {
            let l = algo.after_steps(&mut ac, &replay, slots.len(), &mut rng)?;
            if let Some(last) = l.last() {
                losses = *last;
            }
        }
        for &(i, outcome) in &finished {
            if c.episodes >= cfg.episodes {
                break;
            }
            let s = &mut slots[i];
            let ep = std::mem::replace(&mut s.episode, Episode::start(s.obs.0));
            let steps = ep.len();
            replay.push(ep);
            c.episodes += 1;
            c.recent.push((outcome, s.ret));
            if c.recent.len() > 100 {
                c.recent.remove(0);
            }
            if replay.steps() >= cfg.warmup_steps.max(1) {
                let l = algo.after_episode(&mut ac, &replay, &mut rng)?;
                if let Some(last) = l.last() {
                    losses = *last;
                }
            }
            rows.push(EpisodeRow {
                episode: c.episodes,
                env_steps: c.env_steps,
                updates: ac.updates,
                wall_s: wall_before + started.elapsed().as_secs_f64(),
                stage: s.stage,
                env: crate::eval::row_name(&s.env.scenarios()[s.env.spec().scenario]),
                outcome,
                steps,
                return_: s.ret,
                losses,
            });
        }
        c.rng_draws = draws;
        if !losses.critic.is_finite() || !losses.actor.is_finite() {
            return Err(LearnError::Diverged(format!(
                "non-finite loss after {} updates: {losses:?}",
                ac.updates
            )));
        }
        // Start new episodes in the finished slots (in slot order, so the
        // numbering does not depend on threads); a new curriculum stage
        // brings new environments.
        let stage = stage_of(&cfg.curriculum, c.episodes);
        for &(i, _) in &finished {
            let s = &mut slots[i];
            if s.stage != stage {
                s.env = make_env(&cfg, &scenarios, stage)?;
                s.stage = stage;
            }
            s.index = c.next_episode;
            c.next_episode += 1;
        }
        let train_seed = cfg.seed;
        let restarted: Vec<usize> = finished.iter().map(|f| f.0).collect();
        pool.install(|| {
            slots
                .par_iter_mut()
                .enumerate()
                .filter(|(i, _)| restarted.contains(i))
                .try_for_each(|(_, s)| {
                    let idx = s.index;
                    s.start(idx, train_seed)
                })
        })?;
        if !finished.is_empty() {
            c.wall_s = wall_before + started.elapsed().as_secs_f64();
            c.updates = ac.updates;
            let n = c.recent.len().max(1) as f64;
            progress = Progress {
                episodes: c.episodes,
                target_episodes: cfg.episodes,
                env_steps: c.env_steps,
                updates: ac.updates,
                steps_per_s: (c.env_steps - steps_before) as f64
                    / started.elapsed().as_secs_f64().max(1e-9),
                success_rate: c.recent.iter().filter(|r| r.0 == Outcome::Success).count() as f64
                    / n,
                collision_rate: c
                    .recent
                    .iter()
                    .filter(|r| r.0 == Outcome::Collision)
                    .count() as f64
                    / n,
                mean_return: c.recent.iter().map(|r| r.1 as f64).sum::<f64>() / n,
                losses,
                stage,
            };
            on_progress(&progress);
            if c.episodes - last_ckpt >= cfg.checkpoint_every_episodes || c.episodes >= cfg.episodes
            {
                metrics::append(&csv, &rows)?;
                rows.clear();
                save_checkpoint(out, &ac, &replay, &c)?;
                let _ = metrics::plot_curve(&csv, &out.join("learning_curve.png"), algo.name());
                last_ckpt = c.episodes;
            }
        }
    }
    metrics::append(&csv, &rows)?;
    c.wall_s = wall_before + started.elapsed().as_secs_f64();
    c.updates = ac.updates;
    save_checkpoint(out, &ac, &replay, &c)?;
    metrics::plot_curve(&csv, &out.join("learning_curve.png"), algo.name())?;

    // The final policy file and its card.
    let tensors = ac.actor_tensors()?;
    let card = PolicyCard::new(
        algo.name(),
        &net,
        &cfg.env,
        TrainingCard {
            config: serde_json::to_value(&cfg)
                .map_err(|e| InputError::invalid("config", e.to_string()))?,
            seed: cfg.seed,
            episodes: c.episodes,
            env_steps: c.env_steps,
            updates: ac.updates,
            wall_time_s: c.wall_s,
        },
        git_commit(),
    );
    let path = out.join(format!("{}.safetensors", algo.name()));
    let mut card = file::save(&path, &tensors, &card)?;
    if cfg.eval_episodes > 0 {
        let ecfg = EvalConfig {
            scenarios: scenarios.clone(),
            episodes: cfg.eval_episodes,
            seed: cfg.seed,
            knobs: Knobs::default(),
            env: cfg.env.clone(),
            keep_trajectories: 0,
        };
        let policy = Policy::from_tensors(card.clone(), tensors.clone())?;
        let records =
            pool.install(|| eval::evaluate(&ecfg, || Box::new(policy.clone()), &|| {}))?;
        let report = eval::summarize(&ecfg, &path.display().to_string(), algo.name(), &records);
        card.evaluation = Some(EvaluationCard {
            seed: ecfg.seed,
            envs: report.envs,
            average: report.average,
        });
        file::write_card(&file::card_path(&path), &card)?;
    }
    Ok(TrainSummary {
        policy: path,
        card,
        progress,
    })
}
