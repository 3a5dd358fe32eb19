//! Learning. The three algorithms ([`frsvg0`], [`rsvg0`], [`ddpg`]) each
//! read top to bottom in their own file: knobs, networks, one update, when
//! it happens. They share the networks and the halves of an update
//! ([`agent`]), the history replay ([`replay`]), and the harness: the
//! training loop ([`train`]), the environment workers (`workers`),
//! checkpoints (`checkpoint`), held-out validation and checkpoint
//! selection ([`validation`]), progress and metrics ([`progress`],
//! [`metrics`]), and the errors ([`error`]).

pub mod agent;
mod checkpoint;
pub mod ddpg;
pub mod error;
pub mod frsvg0;
pub mod metrics;
mod native;
pub mod progress;
mod provenance;
pub mod replay;
pub mod rsvg0;
pub mod train;
pub mod validation;
mod workers;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::env::EnvConfig;
use crate::error::InputError;
use crate::policy::net::NetConfig;
use agent::{ActorCritic, Losses, UpdateConfig};
use replay::Replay;

pub use error::LearnError;
pub use train::{train, Progress, TrainSummary};

/// What distinguishes one algorithm from another: its nets, its actor, and
/// when and from what it updates. `rng()` hands out a fresh generator per
/// update (derived from the training seed and a counter).
pub trait Algorithm: Send {
    /// "frsvg0", "rsvg0" or "ddpg".
    fn name(&self) -> &'static str;
    /// LSTM nets fed the history (true) or feed-forward nets (false).
    fn recurrent(&self) -> bool;
    /// Stochastic reparameterised actor (true) or deterministic (false).
    fn stochastic(&self) -> bool;
    /// Std of the Gaussian noise added to a deterministic actor's action.
    fn exploration_noise(&self) -> f32 {
        0.0
    }
    /// Called after `steps` more environment steps (default: no update).
    fn after_steps(
        &mut self,
        _ac: &mut ActorCritic,
        _replay: &Replay,
        _steps: usize,
        _rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        Ok(vec![])
    }
    /// Environment steps counted towards the next update (checkpointed, so
    /// that a resumed run updates when the uninterrupted one would).
    fn pending_steps(&self) -> usize {
        0
    }
    /// Restores what [`Algorithm::pending_steps`] reported.
    fn set_pending_steps(&mut self, _steps: usize) {}
    /// Called after an episode was stored (default: no update).
    fn after_episode(
        &mut self,
        _ac: &mut ActorCritic,
        _replay: &Replay,
        _rng: &mut dyn FnMut() -> ChaCha8Rng,
    ) -> candle_core::Result<Vec<Losses>> {
        Ok(vec![])
    }
}

/// When FRSVG(0) and DDPG update: once every `every` environment steps,
/// counted over all workers; the count carries across calls (and
/// checkpoints), so steps that do not fill a period wait for the next.
#[derive(Debug, Clone)]
pub struct StepSchedule {
    every: usize,
    pending: usize,
}

impl StepSchedule {
    /// A schedule with no steps pending (`every` 0 counts as 1).
    pub fn new(every: usize) -> Self {
        StepSchedule {
            every: every.max(1),
            pending: 0,
        }
    }

    /// Counts `steps` more environment steps; returns the updates now due.
    pub fn due(&mut self, steps: usize) -> usize {
        self.pending += steps;
        let n = self.pending / self.every;
        self.pending %= self.every;
        n
    }

    /// Steps counted since the last update.
    pub fn pending(&self) -> usize {
        self.pending
    }

    /// Restores a checkpointed [`StepSchedule::pending`].
    pub fn set_pending(&mut self, steps: usize) {
        self.pending = steps;
    }
}

/// The algorithms `train --algo` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// The paper's Fast Recurrent SVG(0).
    Frsvg0,
    /// Recurrent SVG(0), episode-end updates.
    Rsvg0,
    /// Feed-forward DDPG.
    Ddpg,
}

impl std::str::FromStr for Algo {
    type Err = InputError;
    fn from_str(s: &str) -> Result<Self, InputError> {
        match s.to_ascii_lowercase().as_str() {
            "frsvg0" => Ok(Algo::Frsvg0),
            "rsvg0" => Ok(Algo::Rsvg0),
            "ddpg" => Ok(Algo::Ddpg),
            _ => Err(InputError::invalid(
                "--algo",
                format!("unknown algorithm {s:?}: expected frsvg0, rsvg0 or ddpg"),
            )),
        }
    }
}

impl Algo {
    /// Its lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Algo::Frsvg0 => "frsvg0",
            Algo::Rsvg0 => "rsvg0",
            Algo::Ddpg => "ddpg",
        }
    }
}

/// Which weights a run ships (`select`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Select {
    /// The last weights of the run (what every run did before).
    #[default]
    Last,
    /// The candidate with the best held-out validation score.
    BestValidation,
}

impl Select {
    /// Its config spelling.
    pub fn name(self) -> &'static str {
        match self {
            Select::Last => "last",
            Select::BestValidation => "best-validation",
        }
    }

    fn is_last(&self) -> bool {
        *self == Select::Last
    }
}

fn is_zero_u64(v: &u64) -> bool {
    *v == 0
}

fn is_default_validation_episodes(v: &usize) -> bool {
    *v == DEFAULT_VALIDATION_EPISODES
}

/// Validation episodes per environment per candidate unless configured.
pub const DEFAULT_VALIDATION_EPISODES: usize = 100;

/// Demonstrations (the `[demos]` table, docs/learning.md): some training
/// episodes are flown by a demonstrator instead of the actor: the oracle
/// ([`crate::oracle`]), which sees the map, or the reactive baseline,
/// which sees what the actor sees. They go to the replay like every episode;
/// those that reach the goal are the ones `update.bc_coef` anchors the
/// actor to (with demonstrations on, the anchor covers only them).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Demos {
    /// Training episode k is a demonstration when k is a multiple of this
    /// (0: none).
    pub every: u64,
    /// Who flies the demonstrations.
    #[serde(skip_serializing_if = "Demonstrator::is_oracle")]
    pub by: Demonstrator,
    /// No demonstrations from this episode number on (0: no end).
    #[serde(skip_serializing_if = "is_zero_u64")]
    pub until_episode: u64,
    /// The clearance the oracle's paths keep beyond the vehicle's radius,
    /// m (default: the oracle's own, `OracleConfig::margin_m`). A wider
    /// one shows the actor flights it can copy with its rangefinders.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub margin_m: Option<f32>,
    /// Who labels the actor's own flights (DAgger, Ross et al. 2011):
    /// at every step of an episode the actor flies, this demonstrator's
    /// action for the same state, seen along the actor's flight; the
    /// `bc_coef` anchor pulls the actor towards it on those states. The
    /// reactive rule, the mapper or a policy (their actions rest on what
    /// the actor sees); none: no labels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label_by: Option<Demonstrator>,
    /// Who labels the actor's flights in the named scenarios (`"ENV-III"
    /// = "mapper-loop"`), in place of `label_by`: a teacher per world,
    /// where one labeller is best in the forests and another in the
    /// cities. The labels are training-time only; the actor never sees
    /// which world it is in.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub label_by_scenario: std::collections::BTreeMap<String, Demonstrator>,
    /// The policy file that flies or labels where `by` or `label_by` is
    /// `"policy"` (its card's lineage goes into the run's as `teacher`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub policy: Option<std::path::PathBuf>,
}

/// Who flies a demonstration (`demos.by`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Demonstrator {
    /// The oracle: plans on the whole map, tracks its path.
    #[default]
    Oracle,
    /// The reactive baseline: acts on the observation alone, so the actor
    /// can imitate it exactly.
    Reactive,
    /// The mapping baseline: plans on a map of its own readings, so what
    /// it knows is a function of the observation history.
    Mapper,
    /// A trained policy (`demos.policy`): a function of what it sees.
    Policy,
    /// The mapper braking through the velocity loop
    /// (`Mapper::braking_through_loop`): faster in the cities, more
    /// crashes in the forests.
    #[serde(rename = "mapper-loop")]
    MapperLoop,
}

impl Demonstrator {
    fn is_oracle(&self) -> bool {
        *self == Demonstrator::Oracle
    }

    /// Its name in `metrics.csv`'s `flier` column.
    pub fn name(self) -> &'static str {
        match self {
            Demonstrator::Oracle => "oracle",
            Demonstrator::Reactive => "reactive",
            Demonstrator::Mapper => "mapper",
            Demonstrator::Policy => "policy",
            Demonstrator::MapperLoop => "mapper-loop",
        }
    }
}

impl Demos {
    /// Neither demonstrations nor labels: nothing for the card to record.
    fn is_off(&self) -> bool {
        self.every == 0 && self.labellers().next().is_none()
    }

    /// How the demonstrating oracle plans.
    pub fn oracle(&self) -> crate::oracle::OracleConfig {
        let mut c = crate::oracle::OracleConfig::default();
        if let Some(m) = self.margin_m {
            c.margin_m = m;
        }
        c
    }

    /// Whether a policy file flies or labels.
    pub fn uses_policy(&self) -> bool {
        (self.every > 0 && self.by == Demonstrator::Policy)
            || self.labellers().any(|l| l == Demonstrator::Policy)
    }

    /// Every labeller named, `label_by` and those per scenario.
    fn labellers(&self) -> impl Iterator<Item = Demonstrator> + '_ {
        self.label_by
            .into_iter()
            .chain(self.label_by_scenario.values().copied())
    }

    /// Who labels the actor's flights in scenario `name`.
    pub fn labeller_in(&self, name: &str) -> Option<Demonstrator> {
        self.label_by_scenario.get(name).copied().or(self.label_by)
    }

    /// Refuses a per-scenario labeller for a scenario the run does not fly.
    pub fn check_scenarios(&self, names: &[&str]) -> Result<(), InputError> {
        match self
            .label_by_scenario
            .keys()
            .find(|k| !names.contains(&k.as_str()))
        {
            Some(k) => Err(InputError::invalid(
                "demos.label_by_scenario",
                format!(
                    "{k:?} is not one of the run's scenarios ({})",
                    names.join(", ")
                ),
            )),
            None => Ok(()),
        }
    }

    fn validated(&self) -> Result<(), InputError> {
        match (self.uses_policy(), &self.policy) {
            (true, None) => {
                return Err(InputError::invalid(
                    "demos.policy",
                    "`by` or `label_by` is \"policy\", but no policy file is named",
                ))
            }
            (false, Some(p)) => {
                return Err(InputError::invalid(
                    "demos.policy",
                    format!(
                        "{} is named, but neither `by` (with `every`) nor `label_by` is \"policy\"",
                        p.display()
                    ),
                ))
            }
            _ => {}
        }
        if self.labellers().any(|l| l == Demonstrator::Oracle) {
            return Err(InputError::invalid(
                "demos.label_by",
                "the oracle cannot label: its actions rest on the whole map, and its \
                 path follower does not follow another's flight; use \"reactive\" or \"mapper\"",
            ));
        }
        match self.margin_m {
            Some(m) if !(m.is_finite() && (0.0..=5.0).contains(&m)) => Err(InputError::invalid(
                "demos.margin_m",
                format!("{m} m is not a clearance in [0, 5] m"),
            )),
            _ => Ok(()),
        }
    }

    /// Whether training episode `index` is flown by the demonstrator.
    pub fn flies(&self, index: u64) -> bool {
        self.every > 0
            && index % self.every == 0
            && (self.until_episode == 0 || index < self.until_episode)
    }
}

/// A curriculum stage: easier worlds until an episode count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage {
    /// The stage lasts while fewer episodes than this have finished.
    pub until_episode: u64,
    /// Obstacle density multiplier.
    #[serde(default = "one")]
    pub density: f32,
    /// Area multiplier (missions shrink with its square root).
    #[serde(default = "one")]
    pub scale: f32,
    /// Episode time limit, s (default: the env's).
    #[serde(default)]
    pub max_time_s: Option<f32>,
}

fn one() -> f32 {
    1.0
}

/// Everything `navbridge train` reads (a TOML file; every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Algorithm.
    pub algo: Algo,
    /// Training seed: weights, episodes, noise.
    pub seed: u64,
    /// Episodes to train (in total, counting resumed runs).
    pub episodes: u64,
    /// Network preset: default, small or paper.
    pub preset: String,
    /// Environments, comma separated (each episode draws one).
    pub envs: String,
    /// Scenario files (TOML, see sitl/) trained on instead of `envs`, for
    /// example the sparse worlds of `sitl/sparse/`; relative paths are
    /// read from the working directory, as `eval --scenario` reads them.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub scenarios: Vec<std::path::PathBuf>,
    /// Environments stepped in lockstep (one batched actor step for all).
    pub workers: usize,
    /// Threads that step them.
    pub threads: usize,
    /// Replay capacity, steps.
    pub replay_capacity_steps: usize,
    /// No updates before the replay holds this many steps.
    pub warmup_steps: usize,
    /// Checkpoint after every this many finished episodes.
    pub checkpoint_every_episodes: u64,
    /// Episodes per environment of a validation of the last weights at the
    /// end (0: none; only without `validate_every_episodes`). It used to fly
    /// the evaluation seeds of `eval --seed SEED`; it now flies validation
    /// seeds, like every candidate.
    pub eval_episodes: usize,
    /// Validate a candidate every this many episodes, at a checkpoint, and
    /// at the end (0: no validation during training).
    #[serde(skip_serializing_if = "is_zero_u64")]
    pub validate_every_episodes: u64,
    /// Validation episodes per environment per candidate (full task, mean action).
    #[serde(skip_serializing_if = "is_default_validation_episodes")]
    pub validation_episodes: usize,
    /// Seed of the validation episodes (`seed::validation_episode_seed`):
    /// its own, so that runs of different training seeds are scored alike.
    #[serde(skip_serializing_if = "is_zero_u64")]
    pub validation_seed: u64,
    /// Domain randomisation: every training episode draws its own realism
    /// knobs between ideal and harsh around px4-like
    /// ([`crate::realism::randomised`]); validation flies `env.realism`.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub randomise_realism: bool,
    /// Fine-tuning: the actor (and its target) start from this policy
    /// file's weights instead of fresh ones, the critic from fresh ones
    /// (see `update.actor_delay_updates`); the file's card becomes the
    /// lineage's parent. Read from the working directory; a resumed run
    /// keeps its checkpoint's weights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_policy: Option<std::path::PathBuf>,
    /// Oracle demonstrations mixed into the training episodes.
    #[serde(skip_serializing_if = "Demos::is_off")]
    pub demos: Demos,
    /// The actor's memory horizon, steps (`policy::memory`): the workers
    /// and validation fly with it and the card records it, so every
    /// command flies the policy so. Unset: the whole episode, as before.
    /// Typically `frsvg0.burn_in + frsvg0.window`, the history a replayed
    /// window gives the actor.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub memory_steps: Option<usize>,
    /// Train under the speed governor ([`crate::governor`]): every action
    /// flown (the actor's, a demonstrator's) passes it, the replay keeps
    /// the governed action, and validation flies governed, as `--governor`
    /// flies the policy.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub governor: bool,
    /// Which weights to ship: "last" or "best-validation".
    #[serde(skip_serializing_if = "Select::is_last")]
    pub select: Select,
    /// Curriculum stages, in order; after the last, the full task.
    pub curriculum: Vec<Stage>,
    /// Environment constants.
    pub env: EnvConfig,
    /// The shared update's hyperparameters.
    pub update: UpdateConfig,
    /// FRSVG(0) knobs.
    pub frsvg0: frsvg0::Config,
    /// RSVG(0) knobs.
    pub rsvg0: rsvg0::Config,
    /// DDPG knobs.
    pub ddpg: ddpg::Config,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            algo: Algo::Frsvg0,
            seed: 0,
            episodes: 3000,
            preset: "default".into(),
            envs: "I,II,III,IV".into(),
            scenarios: vec![],
            workers: 8,
            threads: 2,
            replay_capacity_steps: 200_000,
            warmup_steps: 2_000,
            checkpoint_every_episodes: 50,
            eval_episodes: 0,
            validate_every_episodes: 0,
            validation_episodes: DEFAULT_VALIDATION_EPISODES,
            validation_seed: 0,
            randomise_realism: false,
            init_policy: None,
            demos: Demos::default(),
            memory_steps: None,
            governor: false,
            select: Select::Last,
            curriculum: vec![],
            env: EnvConfig::default(),
            update: UpdateConfig::default(),
            frsvg0: frsvg0::Config::default(),
            rsvg0: rsvg0::Config::default(),
            ddpg: ddpg::Config::default(),
        }
    }
}

impl TrainConfig {
    /// The network sizes for this algorithm.
    pub fn net(&self) -> Result<NetConfig, InputError> {
        NetConfig::preset(&self.preset, self.algo != Algo::Ddpg)
            .map(|n| n.reading(self.env.observation_layout))
            .ok_or_else(|| {
                InputError::invalid(
                    "preset",
                    format!(
                        "unknown preset {:?}: expected default, small or paper",
                        self.preset
                    ),
                )
            })
    }

    /// The worlds an episode draws from: the scenario files when given,
    /// else the built-in environments of `envs`.
    pub fn worlds(&self) -> Result<Vec<crate::world::Scenario>, InputError> {
        crate::eval::scenarios(&self.envs, &self.scenarios)
    }

    /// The algorithm object.
    pub fn algorithm(&self) -> Box<dyn Algorithm> {
        match self.algo {
            Algo::Frsvg0 => Box::new(frsvg0::Frsvg0::new(self.frsvg0.clone())),
            Algo::Rsvg0 => Box::new(rsvg0::Rsvg0::new(self.rsvg0.clone())),
            Algo::Ddpg => Box::new(ddpg::Ddpg::new(self.ddpg.clone())),
        }
    }

    /// Checks values that would make training meaningless.
    pub fn validated(self) -> Result<Self, InputError> {
        let env = self.env.clone().validated()?;
        self.net()?;
        self.worlds()?;
        let pos = |what: &str, v: usize| {
            if v == 0 {
                Err(InputError::invalid(what, "must be at least 1"))
            } else {
                Ok(())
            }
        };
        pos("workers", self.workers)?;
        pos("threads", self.threads)?;
        pos("replay_capacity_steps", self.replay_capacity_steps)?;
        pos("frsvg0.batch", self.frsvg0.batch)?;
        pos("frsvg0.window", self.frsvg0.window)?;
        pos("frsvg0.update_every", self.frsvg0.update_every)?;
        pos("rsvg0.batch", self.rsvg0.batch)?;
        pos("ddpg.batch", self.ddpg.batch)?;
        pos("ddpg.update_every", self.ddpg.update_every)?;
        crate::policy::memory::check_horizon(self.memory_steps, self.net()?.recurrent)
            .map_err(|m| InputError::invalid("memory_steps", m))?;
        if self.episodes == 0 {
            return Err(InputError::invalid("episodes", "must be at least 1"));
        }
        let u = &self.update;
        if !(0.0..=1.0).contains(&u.gamma)
            || !(0.0..=1.0).contains(&u.tau)
            || u.actor_lr <= 0.0
            || u.critic_lr <= 0.0
        {
            return Err(InputError::invalid(
                "update",
                "gamma and tau must be in [0, 1], learning rates positive",
            ));
        }
        if !(u.bc_coef.is_finite() && u.bc_coef >= 0.0) {
            return Err(InputError::invalid(
                "update.bc_coef",
                format!("{} is not a finite non-negative weight", u.bc_coef),
            ));
        }
        if !(u.actor_average_rate.is_finite() && (0.0..=1.0).contains(&u.actor_average_rate)) {
            return Err(InputError::invalid(
                "update.actor_average_rate",
                format!("{} is not a rate in [0, 1]", u.actor_average_rate),
            ));
        }
        self.check_validation()?;
        self.demos.validated()?;
        if u.engine == agent::Engine::Native && self.algo == Algo::Ddpg {
            return Err(InputError::invalid(
                "update.engine",
                "\"native\" runs the recurrent nets of frsvg0 and rsvg0; ddpg's are feed-forward (use \"candle\")",
            ));
        }
        let mut last = 0;
        for (i, s) in self.curriculum.iter().enumerate() {
            if s.until_episode <= last && i > 0 {
                return Err(InputError::invalid(
                    format!("curriculum[{i}].until_episode"),
                    "must increase",
                ));
            }
            last = s.until_episode;
            crate::world::generate::Knobs {
                density: s.density,
                scale: s.scale,
            }
            .validated()?;
            if let Some(t) = s.max_time_s {
                if !(t.is_finite() && t > 0.0) {
                    return Err(InputError::invalid(
                        format!("curriculum[{i}].max_time_s"),
                        "must be positive",
                    ));
                }
            }
        }
        Ok(TrainConfig { env, ..self })
    }

    /// Validation and selection settings that cannot work together.
    fn check_validation(&self) -> Result<(), InputError> {
        let validating = self.validate_every_episodes > 0;
        if validating && self.validation_episodes == 0 {
            return Err(InputError::invalid(
                "validation_episodes",
                "must be at least 1 when validate_every_episodes is set",
            ));
        }
        if validating && self.eval_episodes > 0 {
            return Err(InputError::invalid(
                "eval_episodes",
                "the end-of-run validation is validation_episodes when validate_every_episodes is set: drop eval_episodes",
            ));
        }
        if self.select == Select::BestValidation && !validating {
            return Err(InputError::invalid(
                "select",
                "\"best-validation\" needs validate_every_episodes of at least 1",
            ));
        }
        Ok(())
    }

    /// Validation episodes per environment per candidate, and how often
    /// (None: the run does not validate).
    pub fn validation_plan(&self) -> Option<(usize, u64)> {
        if self.validate_every_episodes > 0 {
            Some((self.validation_episodes, self.validate_every_episodes))
        } else if self.eval_episodes > 0 {
            Some((self.eval_episodes, u64::MAX))
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(cfg: TrainConfig, field: &str) {
        let e = cfg.validated().unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
        assert!(crate::error::Blame::is_input(&e));
    }

    #[test]
    fn scenario_files_replace_the_built_in_worlds_and_a_missing_one_is_named() {
        let sparse = TrainConfig {
            scenarios: vec!["sitl/sparse/env-iv.toml".into()],
            ..TrainConfig::default()
        };
        let w = sparse.clone().validated().unwrap().worlds().unwrap();
        assert_eq!(w.len(), 1);
        assert_ne!(
            w[0],
            crate::world::EnvKind::IV.scenario(),
            "the sparse file"
        );
        refused(
            TrainConfig {
                scenarios: vec!["sitl/sparse/env-v.toml".into()],
                ..sparse
            },
            "sitl/sparse/env-v.toml",
        );
    }

    #[test]
    fn validation_settings_that_cannot_work_are_refused() {
        let ok = TrainConfig {
            validate_every_episodes: 50,
            select: Select::BestValidation,
            ..TrainConfig::default()
        };
        assert_eq!(
            ok.clone().validated().unwrap().validation_plan(),
            Some((100, 50))
        );
        refused(
            TrainConfig {
                validate_every_episodes: 0,
                ..ok.clone()
            },
            "select",
        );
        refused(
            TrainConfig {
                validation_episodes: 0,
                ..ok.clone()
            },
            "validation_episodes",
        );
        refused(
            TrainConfig {
                eval_episodes: 10,
                ..ok.clone()
            },
            "eval_episodes",
        );
        let end_only = TrainConfig {
            eval_episodes: 10,
            ..TrainConfig::default()
        };
        assert_eq!(end_only.validation_plan(), Some((10, u64::MAX)));
        assert_eq!(TrainConfig::default().validation_plan(), None);
    }

    /// A config without the new fields writes what it wrote before, and an
    /// unknown `select` is refused by name.
    #[test]
    fn old_configs_are_written_as_before_and_bad_select_is_named() {
        let text = toml::to_string(&TrainConfig::default()).unwrap();
        for key in [
            "validate_every_episodes",
            "validation_episodes",
            "validation_seed",
            "select",
        ] {
            assert!(!text.contains(key), "{key} in {text}");
        }
        let cfg: TrainConfig =
            toml::from_str("validate_every_episodes = 5\nselect = \"best-validation\"").unwrap();
        assert_eq!(cfg.select, Select::BestValidation);
        let e = toml::from_str::<TrainConfig>("select = \"best\"").unwrap_err();
        assert!(e.to_string().contains("best-validation"), "{e}");
    }

    /// The fine-tuning knobs stay out of default configs and cards, and a
    /// negative or non-finite anchor weight is refused, naming the field.
    #[test]
    fn fine_tuning_knobs_are_checked_and_stay_out_by_default() {
        let text = toml::to_string(&TrainConfig::default()).unwrap();
        for k in [
            "init_policy",
            "actor_delay_updates",
            "bc_coef",
            "demos",
            "actor_average_rate",
        ] {
            assert!(!text.contains(k), "{k} in {text}");
        }
        for bad in [-1.0, f32::NAN, f32::INFINITY] {
            let mut cfg = TrainConfig::default();
            cfg.update.bc_coef = bad;
            let e = cfg.validated().unwrap_err();
            assert!(e.to_string().contains("update.bc_coef"), "{e}");
            assert!(crate::error::Blame::is_input(&e), "{e}");
        }
        for bad in [-1e-4, 1.5, f64::NAN] {
            let mut cfg = TrainConfig::default();
            cfg.update.actor_average_rate = bad;
            let e = cfg.validated().unwrap_err();
            assert!(e.to_string().contains("update.actor_average_rate"), "{e}");
        }
        for bad in [-0.5, 6.0, f32::NAN] {
            let mut cfg = TrainConfig::default();
            cfg.demos.margin_m = Some(bad);
            let e = cfg.validated().unwrap_err();
            assert!(e.to_string().contains("demos.margin_m"), "{e}");
        }
        let cfg: TrainConfig = toml::from_str("[demos]\nevery = 3\nmargin_m = 1.5\n").unwrap();
        assert_eq!(cfg.demos.oracle().margin_m, 1.5);
        assert!(cfg.demos.flies(0) && !cfg.demos.flies(1) && cfg.demos.flies(3));
        assert_eq!(cfg.demos.by, Demonstrator::Oracle);
        let cfg: TrainConfig = toml::from_str("[demos]\nevery = 2\nby = \"reactive\"\n").unwrap();
        assert_eq!(cfg.demos.by, Demonstrator::Reactive);
        let cfg: TrainConfig = toml::from_str("[demos]\nevery = 2\nby = \"mapper\"\n").unwrap();
        assert_eq!(cfg.demos.by, Demonstrator::Mapper);
        let cfg: TrainConfig = toml::from_str("[demos]\nlabel_by = \"mapper\"\n").unwrap();
        assert_eq!(cfg.demos.label_by, Some(Demonstrator::Mapper));
        assert!(!cfg.demos.flies(0), "labels alone fly no demonstrations");
        let mut cfg = cfg.validated().unwrap();
        cfg.demos.label_by = Some(Demonstrator::Oracle);
        let e = cfg.validated().unwrap_err();
        assert!(e.to_string().contains("demos.label_by"), "{e}");
        for text in [
            "[demos]\nlabel_by = \"policy\"\n",
            "[demos]\nevery = 2\nby = \"policy\"\n",
            "[demos]\npolicy = \"p.safetensors\"\n",
        ] {
            let cfg: TrainConfig = toml::from_str(text).unwrap();
            let e = cfg.validated().unwrap_err();
            assert!(e.to_string().contains("demos.policy"), "{text}: {e}");
        }
        let text = "[demos]\nlabel_by = \"policy\"\npolicy = \"p.safetensors\"\n";
        let cfg: TrainConfig = toml::from_str(text).unwrap();
        assert!(cfg.demos.uses_policy());
        cfg.validated().unwrap();
        let e = toml::from_str::<TrainConfig>("[demos]\nby = \"pilot\"\n").unwrap_err();
        assert!(e.to_string().contains("unknown variant `pilot`"), "{e}");
        let e = toml::from_str::<TrainConfig>("[demos]\nevry = 3\n").unwrap_err();
        assert!(e.to_string().contains("evry"), "{e}");
    }

    #[test]
    fn a_labeller_per_scenario_replaces_label_by_there_and_is_checked() {
        let text = "[demos]\nlabel_by = \"reactive\"\n[demos.label_by_scenario]\n\"ENV-III\" = \"mapper-loop\"\n";
        let cfg: TrainConfig = toml::from_str(text).unwrap();
        let d = &cfg.demos;
        assert_eq!(d.labeller_in("ENV-III"), Some(Demonstrator::MapperLoop));
        assert_eq!(d.labeller_in("ENV-I"), Some(Demonstrator::Reactive));
        assert!(!d.uses_policy());
        d.check_scenarios(&["ENV-I", "ENV-III"]).unwrap();
        let e = d.check_scenarios(&["ENV-I", "ENV-II"]).unwrap_err();
        let e = e.to_string();
        assert!(
            e.contains("demos.label_by_scenario") && e.contains("ENV-III"),
            "{e}"
        );
        cfg.clone().validated().unwrap();
        // The oracle cannot label here either, and a policy here needs its file.
        for (labeller, field) in [("oracle", "demos.label_by"), ("policy", "demos.policy")] {
            let e = toml::from_str::<TrainConfig>(&text.replace("mapper-loop", labeller))
                .unwrap()
                .validated()
                .unwrap_err();
            assert!(e.to_string().contains(field), "{labeller}: {e}");
        }
        let e = toml::from_str::<TrainConfig>(&text.replace("mapper-loop", "bird")).unwrap_err();
        assert!(e.to_string().contains("bird"), "{e}");
    }
}
