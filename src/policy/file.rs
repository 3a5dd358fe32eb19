//! The frozen policy file: `NAME.safetensors` (the actor's weights, PyTorch
//! names) plus `NAME.json`, the card that says what the weights are for.
//! Loading checks the card against the weights and against this build
//! (observation layout, sizes, checksum) and refuses anything that does not
//! fit, with a message that names the file and the field.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::eval::EnvSummary;
use crate::observation::{Layout, Normalisation};
pub use crate::policy::lineage::{Lineage, LineageSummary};
use crate::policy::memory;
use crate::policy::net::{NetConfig, ACT_DIM};
use crate::vehicle::VehicleConfig;

/// Card format tag.
pub const CARD_FORMAT: &str = "navbridge-policy";
/// Card format version.
pub const CARD_VERSION: u32 = 1;

/// Why a policy file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// A file cannot be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The card is not valid JSON of the expected shape.
    #[error("{path}: not a policy card: {message}")]
    Card {
        /// The card.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// Card and weights, or card and this build, disagree.
    #[error("{path}: {what}")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What disagrees.
        what: String,
    },
    /// The weights file is damaged.
    #[error("{path}: corrupt weights: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// Details.
        message: String,
    },
    /// The card was made for other episode rules than this run's.
    #[error("invalid --policy: {path}: trained with {what} = {card}, but this run uses {run}")]
    NotForEnv {
        /// The weights file.
        path: PathBuf,
        /// Which constant differs.
        what: &'static str,
        /// Its value in the card.
        card: String,
        /// Its value in this run.
        run: String,
    },
    /// A tensor operation failed (not the user's fault).
    #[error("tensor error: {0}")]
    Tensor(#[from] candle_core::Error),
}

impl PolicyError {
    /// Whether the error is about the input files (exit code 2).
    pub fn is_input(&self) -> bool {
        !matches!(self, PolicyError::Tensor(_))
    }
}

impl crate::error::Blame for PolicyError {
    fn is_input(&self) -> bool {
        PolicyError::is_input(self)
    }
}

/// The observation contract a policy was trained with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationCard {
    /// The observation layout it reads ([`Layout::version`]).
    pub layout_version: u32,
    /// Observation width: its layout's.
    pub obs_dim: usize,
    /// Normalisation.
    pub normalisation: Normalisation,
}

/// What an action channel means physically.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActionScales {
    /// Heading change at full steering, rad/s.
    pub max_turn_rate_rps: f32,
    /// Speed change at full throttle, m/s².
    pub max_accel_mps2: f32,
    /// Vertical speed at full climb, m/s.
    pub max_climb_mps: f32,
    /// Top speed, m/s.
    pub max_speed_mps: f32,
}

impl From<&VehicleConfig> for ActionScales {
    fn from(v: &VehicleConfig) -> Self {
        ActionScales {
            max_turn_rate_rps: v.max_turn_rate_rps,
            max_accel_mps2: v.max_accel_mps2,
            max_climb_mps: v.max_climb_mps,
            max_speed_mps: v.max_speed_mps,
        }
    }
}

/// How the policy was trained (`Default`: not trained, no config).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingCard {
    /// The resolved training configuration.
    pub config: serde_json::Value,
    /// Training seed.
    pub seed: u64,
    /// Episodes trained.
    pub episodes: u64,
    /// Environment steps trained.
    pub env_steps: u64,
    /// Gradient updates made.
    pub updates: u64,
    /// Wall time of training, s (summed over resumed runs).
    pub wall_time_s: f64,
}

/// The card: `NAME.json` next to `NAME.safetensors`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyCard {
    /// Always [`CARD_FORMAT`].
    pub format: String,
    /// Always [`CARD_VERSION`].
    pub format_version: u32,
    /// "frsvg0", "rsvg0" or "ddpg".
    pub algorithm: String,
    /// Network sizes.
    pub network: NetConfig,
    /// Number of actor parameters.
    pub parameters: usize,
    /// Observation contract.
    pub observation: ObservationCard,
    /// Policy step, s.
    pub dt_s: f32,
    /// The memory horizon it flies with, steps ([`super::memory`]); absent:
    /// the whole episode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory_steps: Option<usize>,
    /// Action scales.
    pub action_scales: ActionScales,
    /// Training record.
    pub training: TrainingCard,
    /// Git commit of the code that trained it ("unknown" outside a checkout).
    pub commit: String,
    /// FNV-1a 64 of the weights file, hex.
    pub weights_fnv1a64: String,
    /// Evaluation summary (average over environments), if evaluated.
    #[serde(default)]
    pub evaluation: Option<EvaluationCard>,
    /// Where the weights came from: segments, stages, worlds, validation,
    /// selection (absent in cards from before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lineage: Option<Lineage>,
}

impl PolicyCard {
    /// The card of a `network` made for `env` (observation contract, dt,
    /// action scales taken from it), not yet evaluated; the weights hash is
    /// filled in by [`save`].
    pub fn new(
        algorithm: &str,
        network: &NetConfig,
        env: &crate::env::EnvConfig,
        training: TrainingCard,
        commit: String,
    ) -> Self {
        PolicyCard {
            format: CARD_FORMAT.into(),
            format_version: CARD_VERSION,
            algorithm: algorithm.into(),
            network: network.clone(),
            parameters: network.actor_parameters(),
            observation: ObservationCard {
                layout_version: env.observation_layout.version(),
                obs_dim: env.observation_layout.width(),
                normalisation: env.normalisation.clone(),
            },
            dt_s: env.dt_s,
            memory_steps: None,
            action_scales: ActionScales::from(&env.vehicle),
            training,
            commit,
            weights_fnv1a64: String::new(),
            evaluation: None,
            lineage: None,
        }
    }

    /// What `eval` reports of where this policy came from: the lineage's
    /// when recorded, else the older card's commit, seed and episodes;
    /// None for an untrained card (no training config).
    pub fn lineage_summary(&self) -> Option<LineageSummary> {
        if self.training.config.is_null() {
            return None;
        }
        let mut s = LineageSummary {
            commit: self.commit.clone(),
            dirty: None,
            train_seed: self.training.seed,
            episodes: self.training.episodes,
            segments: None,
            selected: None,
        };
        if let Some(l) = &self.lineage {
            s.dirty = l.segments.last().and_then(|g| g.dirty);
            s.segments = Some(l.segments.len());
            s.selected = Some(format!(
                "episode {} ({})",
                l.selection.episode, l.selection.rule
            ));
        }
        Some(s)
    }

    /// Checks that the policy in `path` with this card was made for the
    /// episodes of `env` (time step, normalisation, action scales): flying
    /// it elsewhere is bad input, not a silent misfit.
    pub fn check_env(&self, path: &Path, env: &crate::env::EnvConfig) -> Result<(), PolicyError> {
        let unfit = |what, card: String, run: String| PolicyError::NotForEnv {
            path: path.to_path_buf(),
            what,
            card,
            run,
        };
        if (self.dt_s - env.dt_s).abs() > 1e-6 {
            return Err(unfit("dt_s", self.dt_s.to_string(), env.dt_s.to_string()));
        }
        if self.observation.normalisation != env.normalisation {
            return Err(unfit(
                "observation normalisation",
                format!("{:?}", self.observation.normalisation),
                format!("{:?}", env.normalisation),
            ));
        }
        let scales = ActionScales::from(&env.vehicle);
        if self.action_scales != scales {
            return Err(unfit(
                "action scales",
                format!("{:?}", self.action_scales),
                format!("{scales:?}"),
            ));
        }
        Ok(())
    }
}

/// An evaluation recorded in the card.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationCard {
    /// Evaluation seed.
    pub seed: u64,
    /// Per-environment rows.
    pub envs: Vec<EnvSummary>,
    /// Their mean.
    pub average: EnvSummary,
    /// What else decided the numbers (absent in cards from before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub setup: Option<EvaluationSetup>,
}

/// The conditions of an evaluation besides its seed, so that a recorded
/// result can be reproduced from the card alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvaluationSetup {
    /// Obstacle density multiplier.
    pub density: f32,
    /// Area multiplier.
    pub scale: f32,
    /// How the policy acted: "mean" or "sample".
    pub execution: String,
    /// The resolved environment configuration the episodes ran under.
    pub env: serde_json::Value,
}

/// [`fnv1a64`] as the 16 hex digits that cards, validation files and
/// lineages record.
pub fn fnv1a64_hex(bytes: &[u8]) -> String {
    format!("{:016x}", fnv1a64(bytes))
}

/// FNV-1a, 64 bit: a dependency-free checksum that catches damaged files.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The card path for a weights path (`x.safetensors` -> `x.json`).
pub fn card_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

/// The weights path for a policy path given either as `x.safetensors`,
/// `x.json` or `x`.
pub fn weights_path(path: &Path) -> PathBuf {
    match path.extension().and_then(|e| e.to_str()) {
        Some("safetensors") => path.to_path_buf(),
        Some("json") => path.with_extension("safetensors"),
        _ => {
            let mut p = path.as_os_str().to_owned();
            p.push(".safetensors");
            PathBuf::from(p)
        }
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PolicyError + '_ {
    move |source| PolicyError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path` atomically (temporary file + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PolicyError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(io(path))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Serialises named tensors to safetensors bytes (sorted by name, so the
/// same weights give the same bytes).
pub fn safetensors_bytes(tensors: &HashMap<String, Tensor>) -> Result<Vec<u8>, PolicyError> {
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    let mut views = Vec::with_capacity(names.len());
    let datas: Vec<Vec<u8>> = names
        .iter()
        .map(|n| {
            let v: Vec<f32> = tensors[*n].flatten_all()?.to_vec1()?;
            Ok(v.iter().flat_map(|x| x.to_le_bytes()).collect())
        })
        .collect::<Result<_, candle_core::Error>>()?;
    for (n, d) in names.iter().zip(&datas) {
        let view = safetensors::tensor::TensorView::new(
            safetensors::Dtype::F32,
            tensors[*n].dims().to_vec(),
            d,
        )
        .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        views.push((n.as_str(), view));
    }
    safetensors::serialize(views, None)
        .map_err(|e| PolicyError::Tensor(candle_core::Error::Msg(e.to_string())))
}

/// Writes a policy: weights, then the card (with the weights' checksum).
pub fn save(
    weights: &Path,
    tensors: &HashMap<String, Tensor>,
    card: &PolicyCard,
) -> Result<PolicyCard, PolicyError> {
    let bytes = safetensors_bytes(tensors)?;
    let mut card = card.clone();
    card.weights_fnv1a64 = fnv1a64_hex(&bytes);
    write_atomic(weights, &bytes)?;
    write_card(&card_path(weights), &card)?;
    Ok(card)
}

/// Writes a card alone (e.g. to record an evaluation).
pub fn write_card(path: &Path, card: &PolicyCard) -> Result<(), PolicyError> {
    let text = serde_json::to_string_pretty(card).map_err(|e| PolicyError::Card {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    write_atomic(path, text.as_bytes())
}

/// Reads and checks a card on its own.
pub fn read_card(path: &Path) -> Result<PolicyCard, PolicyError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    parse_card(&text, path)
}

/// Checks a card's text (`path` names it in errors).
pub fn parse_card(text: &str, path: &Path) -> Result<PolicyCard, PolicyError> {
    let card: PolicyCard = serde_json::from_str(text).map_err(|e| PolicyError::Card {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mismatch = |what: String| PolicyError::Mismatch {
        path: path.to_path_buf(),
        what,
    };
    if card.format != CARD_FORMAT || card.format_version != CARD_VERSION {
        return Err(mismatch(format!(
            "card format {:?} v{} is not {CARD_FORMAT:?} v{CARD_VERSION}",
            card.format, card.format_version
        )));
    }
    let Some(layout) = Layout::from_version(card.observation.layout_version) else {
        return Err(mismatch(format!(
            "observation layout version {} but this build knows 1 to {}",
            card.observation.layout_version,
            Layout::NEWEST.version()
        )));
    };
    let width = layout.width();
    if card.observation.obs_dim != width || card.network.obs_dim != width {
        return Err(mismatch(format!(
            "observation width {} (network {}) but layout {} is {width} wide",
            card.observation.obs_dim,
            card.network.obs_dim,
            layout.version()
        )));
    }
    if card.network.act_dim != ACT_DIM {
        return Err(mismatch(format!(
            "action width {} but this build's is {ACT_DIM}",
            card.network.act_dim
        )));
    }
    let n = &card.network;
    if [n.fc1, n.fc2, n.core].iter().any(|&s| s == 0 || s > 8192) {
        return Err(mismatch(format!(
            "network sizes {}/{}/{} outside [1, 8192]",
            n.fc1, n.fc2, n.core
        )));
    }
    if n.prev_action_input != n.recurrent {
        return Err(mismatch("prev_action_input must equal recurrent".into()));
    }
    memory::check_horizon(card.memory_steps, n.recurrent)
        .map_err(|m| mismatch(format!("memory_steps: {m}")))?;
    Ok(card)
}

/// Reads a policy: the card, the weights, and every check between them.
/// Returns the card and the actor's tensors (plain tensors, not variables).
pub fn load(path: &Path) -> Result<(PolicyCard, HashMap<String, Tensor>), PolicyError> {
    let weights = weights_path(path);
    let card = read_card(&card_path(&weights))?;
    let bytes = std::fs::read(&weights).map_err(io(&weights))?;
    from_bytes(card, &bytes, weights)
}

/// [`load`] for weights already in memory (`weights` names them in errors):
/// the checksum, every tensor's name, shape, type and finiteness.
pub fn from_bytes(
    card: PolicyCard,
    bytes: &[u8],
    weights: PathBuf,
) -> Result<(PolicyCard, HashMap<String, Tensor>), PolicyError> {
    let sum = fnv1a64_hex(bytes);
    if sum != card.weights_fnv1a64 {
        return Err(PolicyError::Corrupt {
            path: weights,
            message: format!(
                "checksum {sum} differs from the card's {}",
                card.weights_fnv1a64
            ),
        });
    }
    let tensors = candle_core::safetensors::load_buffer(bytes, &Device::Cpu).map_err(|e| {
        PolicyError::Corrupt {
            path: weights.clone(),
            message: e.to_string(),
        }
    })?;
    let expected = card.network.actor_shapes();
    let mismatch = |what: String| PolicyError::Mismatch {
        path: weights.clone(),
        what,
    };
    for (name, shape) in &expected {
        let t = tensors.get(name).ok_or_else(|| {
            mismatch(format!(
                "tensor {name} missing (card says {:?})",
                card.network
            ))
        })?;
        if t.dims() != shape.as_slice() {
            return Err(mismatch(format!(
                "tensor {name} has shape {:?}, the card says {shape:?}",
                t.dims()
            )));
        }
        if t.dtype() != candle_core::DType::F32 {
            return Err(mismatch(format!(
                "tensor {name} is {:?}, expected f32",
                t.dtype()
            )));
        }
        let finite = t
            .flatten_all()?
            .to_vec1::<f32>()?
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            return Err(PolicyError::Corrupt {
                path: weights.clone(),
                message: format!("tensor {name} has non-finite values"),
            });
        }
    }
    if let Some(extra) = tensors
        .keys()
        .find(|k| !expected.iter().any(|(n, _)| n == *k))
    {
        return Err(mismatch(format!(
            "unexpected tensor {extra} for network {:?}",
            card.network
        )));
    }
    Ok((card, tensors))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::EnvConfig;

    fn card(env: &EnvConfig) -> PolicyCard {
        let net = NetConfig::preset("small", true).unwrap();
        PolicyCard::new("frsvg0", &net, env, TrainingCard::default(), "test".into())
    }

    #[test]
    fn a_card_fits_its_own_env_and_names_what_differs_elsewhere() {
        let env = EnvConfig::default();
        let card = card(&env);
        card.check_env(Path::new("p.safetensors"), &env).unwrap();
        let other = EnvConfig {
            dt_s: 2.0 * env.dt_s,
            ..env.clone()
        };
        let e = card
            .check_env(Path::new("p.safetensors"), &other)
            .unwrap_err();
        assert!(e.is_input());
        let msg = e.to_string();
        assert!(
            msg.contains("--policy") && msg.contains("p.safetensors") && msg.contains("dt_s"),
            "{msg}"
        );
        let mut other = env.clone();
        other.vehicle.max_speed_mps += 1.0;
        let msg = card
            .check_env(Path::new("p"), &other)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("action scales"), "{msg}");
    }

    /// The sparse-era bundled card predates the lineage: it loads, and
    /// `eval` still gets its commit, seed and episodes.
    #[test]
    fn cards_without_a_lineage_still_load() {
        let text = include_str!("../../results/sparse-bundled/frsvg0.json");
        assert!(!text.contains("\"lineage\""));
        let card = parse_card(text, Path::new("results/sparse-bundled/frsvg0.json")).unwrap();
        assert!(card.lineage.is_none());
        let s = card.lineage_summary().unwrap();
        assert_eq!(
            (s.commit.as_str(), s.train_seed, s.episodes),
            (
                card.commit.as_str(),
                card.training.seed,
                card.training.episodes
            )
        );
        assert!(s.episodes > 0 && s.segments.is_none());
        assert!(s.line().contains(&card.commit), "{}", s.line());
        // An untrained card has no lineage to report.
        assert!(card_for_test().lineage_summary().is_none());
    }

    fn card_for_test() -> PolicyCard {
        card(&EnvConfig::default())
    }

    #[test]
    fn cards_without_an_evaluation_setup_still_load() {
        let json = r#"{"seed": 0, "envs": [], "average": {"episodes": 0, "success_rate": 0.0,
            "collision_rate": 0.0, "trapped_rate": 0.0, "mean_path_length_m": 0.0,
            "mean_steps": 0.0, "mean_return": 0.0}}"#;
        let e: EvaluationCard = serde_json::from_str(json).unwrap();
        assert!(e.setup.is_none());
    }

    /// A horizon is written only when set; a card that sets one the
    /// network cannot have is refused, naming the field.
    #[test]
    fn a_memory_horizon_is_recorded_and_checked() {
        let mut card = card_for_test();
        let plain = serde_json::to_string(&card).unwrap();
        assert!(!plain.contains("memory_steps"), "{plain}");
        card.memory_steps = Some(32);
        let text = serde_json::to_string(&card).unwrap();
        assert_eq!(
            parse_card(&text, Path::new("c.json")).unwrap().memory_steps,
            Some(32)
        );
        card.memory_steps = Some(1);
        let text = serde_json::to_string(&card).unwrap();
        let msg = parse_card(&text, Path::new("c.json"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("c.json") && msg.contains("memory_steps") && msg.contains("at least 2"),
            "{msg}"
        );
        card.memory_steps = Some(8);
        card.network = NetConfig::preset("small", false).unwrap();
        let text = serde_json::to_string(&card).unwrap();
        let msg = parse_card(&text, Path::new("c.json"))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("memory_steps") && msg.contains("no recurrent state"),
            "{msg}"
        );
    }
}
