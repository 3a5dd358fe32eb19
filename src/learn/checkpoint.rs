//! Checkpoints (`DIR/checkpoint/`): all four networks with their Adam
//! moments, the replay, and the counters a resumed run continues from;
//! written to a fresh directory that then replaces the old one.

use std::path::Path;

use candle_core::Device;
use serde::{Deserialize, Serialize};

use crate::env::Outcome;
use crate::error::InputError;
use crate::learn::agent::ActorCritic;
use crate::learn::error::LearnError;
use crate::learn::replay::Replay;
use crate::policy::file;

/// Counters saved with a checkpoint.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub(crate) struct Counters {
    pub episodes: u64,
    pub next_episode: u64,
    pub env_steps: u64,
    pub updates: u64,
    pub rng_draws: u64,
    pub wall_s: f64,
    pub recent: Vec<(Outcome, f32)>,
    pub config_toml: String,
}

fn werr(path: &Path) -> impl Fn(std::io::Error) -> InputError + '_ {
    move |source| InputError::Write {
        path: path.to_path_buf(),
        source,
    }
}

fn rerr(path: &Path) -> impl Fn(std::io::Error) -> InputError + '_ {
    move |source| InputError::Read {
        path: path.to_path_buf(),
        source,
    }
}

/// Saves a checkpoint into `out/checkpoint/`.
pub(crate) fn save(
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
    let path = fresh.join("counters.json");
    let json = serde_json::to_string_pretty(c).map_err(|source| LearnError::Json {
        what: "checkpoint counters",
        path: path.clone(),
        source,
    })?;
    std::fs::write(&path, json).map_err(werr(&fresh))?;
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(&dir, &old).map_err(werr(&dir))?;
    }
    std::fs::rename(&fresh, &dir).map_err(werr(&dir))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// Loads the checkpoint under `out` into `ac`.
pub(crate) fn load(out: &Path, ac: &mut ActorCritic) -> Result<(Replay, Counters), LearnError> {
    let dir = [out.join("checkpoint"), out.join("checkpoint.old")]
        .into_iter()
        .find(|d| d.join("counters.json").exists())
        .ok_or_else(|| {
            InputError::invalid("--resume", format!("no checkpoint in {}", out.display()))
        })?;
    let bad = |path: &Path, message: String| InputError::Parse {
        path: path.to_path_buf(),
        message,
    };
    let path = dir.join("counters.json");
    let text = std::fs::read_to_string(&path).map_err(rerr(&path))?;
    let c: Counters = serde_json::from_str(&text).map_err(|e| bad(&path, e.to_string()))?;
    let path = dir.join("state.safetensors");
    let bytes = std::fs::read(&path).map_err(rerr(&path))?;
    let t = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
        .map_err(|e| bad(&path, e.to_string()))?;
    ac.restore(&t, c.updates).map_err(|e| {
        bad(
            &path,
            format!("checkpoint does not fit the configured networks: {e}"),
        )
    })?;
    let path = dir.join("replay.bin");
    let f = std::fs::File::open(&path).map_err(rerr(&path))?;
    let size = f.metadata().map_err(rerr(&path))?.len();
    let replay = Replay::read_from(&mut std::io::BufReader::new(f), size)
        .map_err(|e| bad(&path, format!("replay: {e}")))?;
    Ok((replay, c))
}
