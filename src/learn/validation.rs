//! Held-out validation during training and the choice of the shipped
//! weights. At a checkpoint every `validate_every_episodes` episodes (and
//! at the end) the actor flies `validation_episodes` episodes per
//! environment of the full task (not the curriculum stage), with its mean
//! action, on validation seeds (`seed::validation_episode_seed`: even, so
//! never an evaluation episode, and apart from the training episodes).
//! Each such candidate goes to `validation.json` in the run directory
//! (rewritten atomically: per-environment counts, rates with Wilson
//! intervals, env steps, wall time, the weights' hash), and the best one's
//! weights to `validation-best.safetensors`, so that `select =
//! "best-validation"` can ship it and anyone can check the choice.
//!
//! Determinism: validation draws from no training generator, so a run
//! with validation trains exactly as the same run without it; its scores
//! do not depend on the thread count (the eval harness's guarantee).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::controller::Aids;
use crate::env::Outcome;
use crate::error::InputError;
use crate::eval::{self, EnvSummary, EpisodeRecord, EvalConfig};
use crate::fsutil;
use crate::learn::error::LearnError;
use crate::learn::{Select, TrainConfig};
use crate::policy::file::{self, PolicyCard};
use crate::policy::lineage::{CandidateScore, Selection, ValidationRecord};
use crate::policy::Policy;
use crate::seed;
use crate::world::generate::Knobs;
use crate::world::Scenario;

/// The candidates' file in the run directory.
pub const FILE: &str = "validation.json";
/// The best candidate's actor weights in the run directory.
pub const BEST_WEIGHTS: &str = "validation-best.safetensors";

/// How validation seeds are made, in words (recorded in the file and card).
pub const SEEDS: &str = "seed::validation_episode_seed(validation_seed, env_index, episode_index): derive(validation_seed, VALIDATE stream + (env_index << 24) + episode_index) with the lowest bit cleared (even: never an evaluation seed, which is odd; a stream apart from the training seeds)";

/// `validation.json`: every candidate of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationFile {
    /// How the episodes' seeds are made ([`SEEDS`]).
    pub seeds: String,
    /// The config's `validation_seed`.
    pub validation_seed: u64,
    /// Episodes per environment per candidate.
    pub episodes_per_env: usize,
    /// A candidate every this many training episodes (and the last).
    pub every_episodes: u64,
    /// The candidates in episode order.
    pub candidates: Vec<Candidate>,
}

/// One validated checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Candidate {
    /// Training episodes finished.
    pub episode: u64,
    /// Environment steps trained.
    pub env_steps: u64,
    /// Updates made.
    pub updates: u64,
    /// Wall time of the run so far, s (validation included).
    pub wall_s: f64,
    /// FNV-1a 64 (hex) of the actor's safetensors bytes.
    pub weights_fnv1a64: String,
    /// One row per environment.
    pub envs: Vec<CandidateRow>,
    /// Their mean (each row weighs the same).
    pub average: CandidateRow,
    /// When the run ships the actor's average (`update.actor_average_rate`):
    /// the online actor of the same moment on the same episodes, so that the
    /// two compare paired. It plays no part in the choice.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub online: Option<OnlineScore>,
}

/// The online actor's validation beside an averaged candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnlineScore {
    /// FNV-1a 64 (hex) of the online actor's safetensors bytes.
    pub weights_fnv1a64: String,
    /// One row per environment.
    pub envs: Vec<CandidateRow>,
    /// Their mean.
    pub average: CandidateRow,
}

/// A validation row: the eval report's row plus the outcome counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CandidateRow {
    /// Rates, Wilson intervals, means.
    #[serde(flatten)]
    pub summary: EnvSummary,
    /// Episodes that reached the target.
    pub successes: usize,
    /// Episodes that collided.
    pub collisions: usize,
    /// Episodes that ran out of time.
    pub trapped: usize,
    /// Episodes that believed they had arrived outside the goal radius.
    #[serde(default)]
    pub short: usize,
}

impl CandidateRow {
    fn of(summary: EnvSummary, records: &[&EpisodeRecord]) -> Self {
        let count = |o: Outcome| records.iter().filter(|r| r.outcome == o).count();
        CandidateRow {
            successes: count(Outcome::Success),
            collisions: count(Outcome::Collision),
            trapped: count(Outcome::Trapped),
            short: count(Outcome::Short),
            summary,
        }
    }
}

impl Candidate {
    /// Better than `other` by the selection rule: higher mean success,
    /// then fewer collisions, then (a tie) the later candidate. The rates
    /// are compared to 1e-9: a mean of per-world rates carries round-off
    /// (0.11 against 0.11000000000000001 for the same 11 collisions in
    /// 100), which must not break a tie.
    fn beats(&self, other: &Candidate) -> bool {
        let key = |c: &Candidate| {
            let a = &c.average.summary;
            let nano = |r: f64| (r * 1e9).round() as i64;
            (nano(a.success_rate), -nano(a.collision_rate), c.episode)
        };
        key(self) > key(other)
    }

    fn score(&self) -> CandidateScore {
        let a = &self.average.summary;
        CandidateScore {
            episode: self.episode,
            success_rate: a.success_rate,
            collision_rate: a.collision_rate,
            trapped_rate: a.trapped_rate,
            weights_fnv1a64: self.weights_fnv1a64.clone(),
        }
    }
}

/// Where a candidate comes from: the run's counters when it was taken.
pub(crate) struct At {
    pub episode: u64,
    pub env_steps: u64,
    pub updates: u64,
    pub wall_s: f64,
}

/// The run's validation: episodes, schedule, file.
pub(crate) struct Validator {
    eval: EvalConfig,
    /// Fly the candidates under the speed governor (`governor = true`).
    governed: bool,
    every: u64,
    dir: PathBuf,
    file: ValidationFile,
}

impl Validator {
    /// The validator of a run per `cfg` (None: it does not validate),
    /// with the candidates up to `episodes` that `out` holds on `resume`.
    pub fn new(
        cfg: &TrainConfig,
        scenarios: &[Scenario],
        out: &Path,
        resume: bool,
        episodes: u64,
    ) -> Result<Option<Self>, LearnError> {
        let Some((per_env, every)) = cfg.validation_plan() else {
            return Ok(None);
        };
        let eval = EvalConfig {
            scenarios: scenarios.to_vec(),
            episodes: per_env,
            seed: cfg.validation_seed,
            knobs: Knobs::default(),
            env: cfg.env.clone(),
            keep_trajectories: 0,
            prior: None,
        };
        let mut file = ValidationFile {
            seeds: SEEDS.into(),
            validation_seed: cfg.validation_seed,
            episodes_per_env: per_env,
            every_episodes: every,
            candidates: vec![],
        };
        let path = out.join(FILE);
        if resume && path.exists() {
            let before = read(&path)?;
            if (before.validation_seed, before.episodes_per_env)
                == (file.validation_seed, file.episodes_per_env)
            {
                file.candidates = before.candidates;
                file.candidates.retain(|c| c.episode <= episodes);
            } else {
                tracing::warn!(
                    "{}: validation seed or episodes changed on resume: earlier candidates dropped",
                    path.display()
                );
            }
        } else if !resume {
            let _ = std::fs::remove_file(&path);
            let _ = std::fs::remove_file(out.join(BEST_WEIGHTS));
        }
        Ok(Some(Validator {
            eval,
            governed: cfg.governor,
            every,
            dir: out.to_path_buf(),
            file,
        }))
    }

    /// Whether a candidate is due after `episodes` episodes.
    pub fn due(&self, episodes: u64) -> bool {
        let last = self.file.candidates.last().map_or(0, |c| c.episode);
        episodes > last && episodes - last >= self.every
    }

    /// Whether the candidate at `episodes` is already recorded.
    pub fn has(&self, episodes: u64) -> bool {
        self.file.candidates.iter().any(|c| c.episode == episodes)
    }

    /// Validates the actor `tensors` (with `card`) as the candidate `at`:
    /// flies the episodes, keeps its weights if it is the best so far,
    /// rewrites the file. `online`, when the candidate is an average, is
    /// the online actor, flown on the same episodes and recorded beside it.
    pub fn validate(
        &mut self,
        card: &PolicyCard,
        tensors: &HashMap<String, Tensor>,
        online: Option<&HashMap<String, Tensor>>,
        at: At,
        pool: &rayon::ThreadPool,
    ) -> Result<&Candidate, LearnError> {
        let bytes = file::safetensors_bytes(tensors)?;
        let records = self.fly(card, tensors, pool)?;
        let mut candidate = self.candidate(&records, at, &bytes);
        candidate.online = online
            .map(|o| self.online_score(card, o, pool))
            .transpose()?;
        let best = self.best().is_none_or(|b| candidate.beats(b));
        if best {
            fsutil::write_atomic(&self.dir.join(BEST_WEIGHTS), &bytes)?;
        }
        self.file
            .candidates
            .retain(|c| c.episode != candidate.episode);
        self.file.candidates.push(candidate);
        self.write()?;
        Ok(self.file.candidates.last().expect("just pushed"))
    }

    /// The online actor `tensors` flown on the same episodes.
    fn online_score(
        &self,
        card: &PolicyCard,
        tensors: &HashMap<String, Tensor>,
        pool: &rayon::ThreadPool,
    ) -> Result<OnlineScore, LearnError> {
        let (envs, average) = self.rows(&self.fly(card, tensors, pool)?);
        Ok(OnlineScore {
            weights_fnv1a64: file::fnv1a64_hex(&file::safetensors_bytes(tensors)?),
            envs,
            average,
        })
    }

    /// Flies the validation episodes with the actor `tensors`.
    fn fly(
        &self,
        card: &PolicyCard,
        tensors: &HashMap<String, Tensor>,
        pool: &rayon::ThreadPool,
    ) -> Result<Vec<EpisodeRecord>, LearnError> {
        let policy = Policy::from_tensors(card.clone(), tensors.clone())?;
        let vseed = self.eval.seed;
        let seeds = |e, i| seed::validation_episode_seed(vseed, e, i);
        let jobs = eval::jobs(&self.eval);
        let records = pool.install(|| {
            eval::evaluate_seeded(
                &self.eval,
                &jobs,
                &seeds,
                || {
                    let aids = Aids {
                        escape: false,
                        governor: self.governed,
                        guide: false,
                    };
                    aids.wrap(Box::new(policy.clone()), &self.eval.env)
                },
                &|| {},
            )
        })?;
        Ok(records)
    }

    /// The per-environment rows and their mean.
    fn rows(&self, records: &[EpisodeRecord]) -> (Vec<CandidateRow>, CandidateRow) {
        let report = eval::summarize(&self.eval, "candidate", "candidate", records);
        let rows: Vec<CandidateRow> = report
            .envs
            .into_iter()
            .enumerate()
            .map(|(row, s)| {
                let rs: Vec<&EpisodeRecord> = records.iter().filter(|r| r.row == row).collect();
                CandidateRow::of(s, &rs)
            })
            .collect();
        let all: Vec<&EpisodeRecord> = records.iter().collect();
        (rows, CandidateRow::of(report.average, &all))
    }

    fn candidate(&self, records: &[EpisodeRecord], at: At, bytes: &[u8]) -> Candidate {
        let (envs, average) = self.rows(records);
        Candidate {
            episode: at.episode,
            env_steps: at.env_steps,
            updates: at.updates,
            wall_s: at.wall_s,
            weights_fnv1a64: file::fnv1a64_hex(bytes),
            envs,
            average,
            online: None,
        }
    }

    /// The best candidate so far by the selection rule.
    pub fn best(&self) -> Option<&Candidate> {
        self.file
            .candidates
            .iter()
            .fold(None, |best: Option<&Candidate>, c| match best {
                Some(b) if !c.beats(b) => Some(b),
                _ => Some(c),
            })
    }

    /// The best candidate's weights, checked against its recorded hash.
    pub fn best_tensors(&self) -> Result<(Candidate, HashMap<String, Tensor>), LearnError> {
        let best = self.best().cloned().ok_or_else(|| {
            InputError::invalid(
                "select",
                "\"best-validation\" but no candidate was validated",
            )
        })?;
        let path = self.dir.join(BEST_WEIGHTS);
        let bytes = std::fs::read(&path).map_err(|source| InputError::Read {
            path: path.clone(),
            source,
        })?;
        let sum = file::fnv1a64_hex(&bytes);
        let bad = |message: String| InputError::Parse {
            path: path.clone(),
            message,
        };
        if sum != best.weights_fnv1a64 {
            return Err(bad(format!(
                "weights hash {sum} is not the best candidate's (episode {}: {})",
                best.episode, best.weights_fnv1a64
            ))
            .into());
        }
        let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
            .map_err(|e| bad(e.to_string()))?;
        Ok((best, tensors))
    }

    /// The card's record: seeds, file and its hash, every candidate's score.
    pub fn record(&self) -> Result<ValidationRecord, LearnError> {
        let path = self.dir.join(FILE);
        let bytes = std::fs::read(&path).map_err(|source| InputError::Read {
            path: path.clone(),
            source,
        })?;
        Ok(ValidationRecord {
            seeds: self.file.seeds.clone(),
            validation_seed: self.file.validation_seed,
            episodes_per_env: self.file.episodes_per_env,
            every_episodes: self.file.every_episodes,
            file: FILE.into(),
            file_fnv1a64: file::fnv1a64_hex(&bytes),
            candidates: self.file.candidates.iter().map(Candidate::score).collect(),
        })
    }

    fn write(&self) -> Result<(), LearnError> {
        let path = self.dir.join(FILE);
        let text = serde_json::to_string_pretty(&self.file).map_err(|source| LearnError::Json {
            what: "validation candidates",
            path: path.clone(),
            source,
        })?;
        fsutil::write_atomic(&path, text.as_bytes())?;
        Ok(())
    }
}

/// Reads a `validation.json`.
pub fn read(path: &Path) -> Result<ValidationFile, InputError> {
    let text = std::fs::read_to_string(path).map_err(|source| InputError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| InputError::Parse {
        path: path.to_path_buf(),
        message: e.to_string(),
    })
}

/// Why the shipped weights are the ones they are.
pub(crate) fn selection(
    rule: Select,
    last_episode: u64,
    validator: Option<&Validator>,
) -> Selection {
    let score = |c: &Candidate| {
        let a = &c.average.summary;
        format!(
            "validation success {:.2} %, collision {:.2} %, trapped {:.2} % over {} episodes",
            100.0 * a.success_rate,
            100.0 * a.collision_rate,
            100.0 * a.trapped_rate,
            a.episodes
        )
    };
    let v = validator.map(|v| (v.file.candidates.len(), v.best()));
    match (rule, v) {
        (Select::BestValidation, Some((n, Some(best)))) => Selection {
            rule: rule.name().into(),
            episode: best.episode,
            reason: format!(
                "the best of {n} validated candidates (highest mean success, then fewest collisions, then the later): episode {}, {}",
                best.episode,
                score(best)
            ),
        },
        _ => {
            let last = validator.and_then(|v| v.file.candidates.last());
            let tail = match last {
                Some(c) if c.episode == last_episode => format!("; {}", score(c)),
                _ => String::new(),
            };
            Selection {
                rule: Select::Last.name().into(),
                episode: last_episode,
                reason: format!("the last weights of the run, episode {last_episode}{tail}"),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn candidate(episode: u64, success: f64, collision: f64) -> Candidate {
        let row = CandidateRow {
            summary: EnvSummary {
                env: String::new(),
                episodes: 10,
                success_rate: success,
                collision_rate: collision,
                trapped_rate: 1.0 - success - collision,
                short_rate: 0.0,
                mean_path_length_m: 0.0,
                mean_steps: 0.0,
                mean_return: 0.0,
                success_ci: None,
                collision_ci: None,
                trapped_ci: None,
                short_ci: None,
                path_efficiency: None,
                altitude_median_m: None,
                altitude_p95_m: None,
                redraws: 0,
                collisions_by: Default::default(),
                fly_success_rate: None,
                fly_no_progress_rate: None,
            },
            successes: 0,
            collisions: 0,
            trapped: 0,
            short: 0,
        };
        Candidate {
            episode,
            env_steps: 0,
            updates: 0,
            wall_s: 0.0,
            weights_fnv1a64: String::new(),
            envs: vec![],
            average: row,
            online: None,
        }
    }

    #[test]
    fn the_rule_prefers_success_then_fewer_collisions_then_the_later() {
        let a = candidate(10, 0.9, 0.05);
        assert!(candidate(20, 0.95, 0.05).beats(&a));
        assert!(!candidate(20, 0.85, 0.0).beats(&a));
        assert!(candidate(20, 0.9, 0.02).beats(&a));
        assert!(!candidate(20, 0.9, 0.08).beats(&a));
        assert!(candidate(20, 0.9, 0.05).beats(&a));
        assert!(!a.beats(&candidate(20, 0.9, 0.05)));
        // The same 11 collisions in 100, as two means of four rates give
        // them (results/mloop2-s7/: episode 400 kept over 800 by it).
        let mean = |r: [f64; 4]| r.iter().sum::<f64>() / 4.0;
        let early = candidate(400, 0.68, mean([0.04, 0.28, 0.08, 0.04]));
        let late = candidate(800, 0.68, mean([0.08, 0.2, 0.16, 0.0]));
        assert_ne!(
            early.average.summary.collision_rate,
            late.average.summary.collision_rate
        );
        assert!(late.beats(&early), "a tie goes to the later candidate");
    }
}
