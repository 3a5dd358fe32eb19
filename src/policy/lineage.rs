//! A trained policy's lineage, recorded in its card (`lineage`): every
//! training segment (the first run and each `--resume`) with its commit,
//! dirty flag, episode range, full config, curriculum stages and worlds;
//! the held-out validation with its seeds and candidates; and how the
//! shipped weights were chosen. Cards from before it have none and still
//! load; [`LineageSummary`] is what `eval` reports either way.

use serde::{Deserialize, Serialize};

/// The whole lineage of a trained policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lineage {
    /// Training seed (network initialisation, episodes, noise, updates).
    pub train_seed: u64,
    /// Episodes of the whole run, all segments together.
    pub episodes: u64,
    /// The segments in order: the first run, then each `--resume`.
    pub segments: Vec<Segment>,
    /// The held-out validation, when the run validated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation: Option<ValidationRecord>,
    /// How the shipped weights were chosen.
    pub selection: Selection,
    /// The policy the actor started from (`init_policy`), when the run
    /// fine-tuned one instead of starting from fresh weights.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parent: Option<Parent>,
    /// The policy that flew demonstrations or labelled the actor's flights
    /// (`demos.policy`), recorded as a parent is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teacher: Option<Parent>,
}

/// A policy file a run read: the one a fine-tuning run's actor started
/// from (`parent`), or the one that demonstrated or labelled (`teacher`).
/// Its file, the hash of its weights and its whole card (with its own
/// lineage).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Parent {
    /// The weights file as the config named it.
    pub path: String,
    /// FNV-1a 64 (hex) of the weights the actor was loaded from.
    pub weights_fnv1a64: String,
    /// The parent's card as it was read.
    pub card: serde_json::Value,
}

/// One stretch of training run by one process: a fresh run or a resume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// `git rev-parse --short=12 HEAD` where it ran ("unknown" outside a
    /// checkout or for segments from before lineage was recorded).
    pub commit: String,
    /// Whether tracked files differed from that commit (None: unknown).
    pub dirty: Option<bool>,
    /// First episode it trained (episodes are numbered from 0).
    pub from_episode: u64,
    /// It trained the episodes before this one.
    pub to_episode: u64,
    /// The full resolved training config it ran under (environment,
    /// update, curriculum, every algorithm knob; null when unknown).
    pub config: serde_json::Value,
    /// The curriculum stages that fell inside its episode range, then the
    /// full task.
    pub stages: Vec<StageSpan>,
    /// The worlds its episodes were drawn from.
    pub worlds: Vec<WorldRecord>,
}

/// A curriculum stage (or the full task) over an episode range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageSpan {
    /// Stage index (the number of curriculum stages = the full task).
    pub stage: usize,
    /// First episode of the range.
    pub from_episode: u64,
    /// The range ends before this episode.
    pub until_episode: u64,
    /// Obstacle density multiplier.
    pub density: f32,
    /// Area multiplier.
    pub scale: f32,
    /// Episode time limit, s.
    pub max_time_s: f32,
}

/// A world (scenario) training drew episodes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldRecord {
    /// Scenario name ("ENV-I", ...).
    pub name: String,
    /// Where it came from (the built-in file's path).
    pub source: String,
    /// FNV-1a 64 (hex) of the scenario's canonical JSON (every parsed
    /// field; comments and layout of the TOML do not count).
    pub content_fnv1a64: String,
}

/// The held-out validation of a run and its candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationRecord {
    /// How the validation episodes' seeds are made.
    pub seeds: String,
    /// The config's `validation_seed`.
    pub validation_seed: u64,
    /// Episodes per environment per candidate.
    pub episodes_per_env: usize,
    /// A candidate every this many training episodes (and the last).
    pub every_episodes: u64,
    /// The run directory's file with every candidate's per-environment
    /// counts (relative to the run directory).
    pub file: String,
    /// FNV-1a 64 (hex) of that file as the card was written.
    pub file_fnv1a64: String,
    /// Each candidate's averages, in episode order.
    pub candidates: Vec<CandidateScore>,
}

/// A candidate's validation averages (the file has the per-environment rows).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CandidateScore {
    /// Training episodes finished when it was validated.
    pub episode: u64,
    /// Mean success rate over the environments.
    pub success_rate: f64,
    /// Mean collision rate.
    pub collision_rate: f64,
    /// Mean trapped rate.
    pub trapped_rate: f64,
    /// FNV-1a 64 (hex) of its actor weights (safetensors bytes).
    pub weights_fnv1a64: String,
}

/// Which weights were shipped and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Selection {
    /// The config's `select`: "last" or "best-validation".
    pub rule: String,
    /// Training episodes finished when the shipped weights were taken.
    pub episode: u64,
    /// In words, with the score that decided it.
    pub reason: String,
}

/// What `eval` reports of a policy's lineage: enough to find its run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LineageSummary {
    /// Commit of the last training segment (the card's `commit`).
    pub commit: String,
    /// Whether that checkout was dirty (absent when not recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dirty: Option<bool>,
    /// Training seed.
    pub train_seed: u64,
    /// Episodes trained.
    pub episodes: u64,
    /// Training segments (absent when not recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segments: Option<usize>,
    /// Episode the shipped weights were taken at, and the rule (absent
    /// when not recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub selected: Option<String>,
}

impl LineageSummary {
    /// One line for the eval table.
    pub fn line(&self) -> String {
        let mut s = format!(
            "policy lineage: commit {}{}, train seed {}, {} episodes",
            self.commit,
            match self.dirty {
                Some(true) => " (dirty)",
                _ => "",
            },
            self.train_seed,
            self.episodes
        );
        if let Some(n) = self.segments {
            s.push_str(&format!(" in {n} segment(s)"));
        }
        if let Some(sel) = &self.selected {
            s.push_str(&format!(", shipped: {sel}"));
        }
        s
    }
}
