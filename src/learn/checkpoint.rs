//! Checkpoints (`DIR/checkpoint/`): all four networks with their Adam
//! moments, the replay, and the counters a resumed run needs to continue
//! exactly where the saved one was.
//!
//! Crash safety: a save writes the generation's tensor and replay files
//! under fresh names (`state-G.safetensors`, `replay-G.bin`), then commits
//! by renaming `counters.json.tmp` onto `counters.json` (one atomic rename),
//! and only then deletes the previous generation's files. `counters.json`
//! names its generation, so a kill at any moment leaves `counters.json`
//! pointing at complete files: the old generation before the rename, the
//! new one after. A checkpoint written by the older two-directory scheme
//! (`checkpoint.new/` swapped in through `checkpoint.old/`) still loads.

use std::io::Write;
use std::path::{Path, PathBuf};

use candle_core::Device;
use serde::{Deserialize, Serialize};

use crate::env::Outcome;
use crate::error::InputError;
use crate::learn::agent::{ActorCritic, Losses};
use crate::learn::error::LearnError;
use crate::learn::replay::Replay;
use crate::policy::file;
use crate::policy::lineage::{Parent, Segment};

/// The commit record.
const COUNTERS: &str = "counters.json";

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
    /// Environment steps the update schedule has counted towards its next
    /// update (absent in older checkpoints: 0).
    #[serde(default)]
    pub pending_steps: usize,
    /// The losses the next metrics rows repeat until the next update.
    #[serde(default)]
    pub losses: Losses,
    /// Episode numbers the workers were flying, in slot order; a resumed
    /// run restarts them (absent in older checkpoints: start afresh).
    #[serde(default)]
    pub in_flight: Vec<u64>,
    /// Save count; names this checkpoint's files (0: the older fixed names).
    #[serde(default)]
    pub generation: u64,
    /// The run's segments so far (the first run, then each resume), the
    /// card's lineage (absent in older checkpoints: one is made up from
    /// `config_toml` on resume).
    #[serde(default)]
    pub segments: Vec<Segment>,
    /// The policy the actor started from (`init_policy`), for the lineage.
    #[serde(default)]
    pub parent: Option<Parent>,
    /// The policy that demonstrates or labels (`demos.policy`), for the
    /// lineage; a resume refuses one whose weights changed.
    #[serde(default)]
    pub teacher: Option<Parent>,
    /// Floats per observation in the replay file (absent in checkpoints
    /// from before layout 2: 38; every save writes today's `OBS_DIM`).
    #[serde(default = "layout_1_width")]
    pub replay_obs_width: usize,
}

fn layout_1_width() -> usize {
    crate::observation::Layout::Goal.width()
}

fn state_file(generation: u64) -> String {
    match generation {
        0 => "state.safetensors".into(),
        g => format!("state-{g}.safetensors"),
    }
}

fn replay_file(generation: u64) -> String {
    match generation {
        0 => "replay.bin".into(),
        g => format!("replay-{g}.bin"),
    }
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

/// Writes `bytes` to `path` and flushes them to the disk.
fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), InputError> {
    let mut f = std::fs::File::create(path).map_err(werr(path))?;
    f.write_all(bytes).map_err(werr(path))?;
    f.sync_all().map_err(werr(path))
}

/// Saves a checkpoint into `out/checkpoint/` as generation
/// `c.generation + 1` and sets `c.generation` to it.
pub(crate) fn save(
    out: &Path,
    ac: &ActorCritic,
    replay: &Replay,
    c: &mut Counters,
) -> Result<(), LearnError> {
    let dir = out.join("checkpoint");
    let next = Counters {
        generation: c.generation + 1,
        ..c.clone()
    };
    write_files(&dir, ac, replay, next.generation)?;
    commit(&dir, &next)?;
    c.generation = next.generation;
    prune(out, next.generation);
    Ok(())
}

/// Writes a generation's tensor and replay files (nothing refers to them yet).
fn write_files(
    dir: &Path,
    ac: &ActorCritic,
    replay: &Replay,
    generation: u64,
) -> Result<(), LearnError> {
    std::fs::create_dir_all(dir).map_err(werr(dir))?;
    let state = dir.join(state_file(generation));
    write_synced(&state, &file::safetensors_bytes(&ac.state()?)?)?;
    let path = dir.join(replay_file(generation));
    let mut w = std::io::BufWriter::new(std::fs::File::create(&path).map_err(werr(&path))?);
    replay.write_to(&mut w).map_err(werr(&path))?;
    let f = w.into_inner().map_err(|e| werr(&path)(e.into_error()))?;
    f.sync_all().map_err(werr(&path))?;
    Ok(())
}

/// The commit: `counters.json` now names generation `c.generation`.
fn commit(dir: &Path, c: &Counters) -> Result<(), LearnError> {
    let path = dir.join(COUNTERS);
    let c = Counters {
        replay_obs_width: crate::observation::OBS_DIM,
        ..c.clone()
    };
    let json = serde_json::to_string_pretty(&c).map_err(|source| LearnError::Json {
        what: "checkpoint counters",
        path: path.clone(),
        source,
    })?;
    let tmp = dir.join(format!("{COUNTERS}.tmp"));
    write_synced(&tmp, json.as_bytes())?;
    std::fs::rename(&tmp, &path).map_err(werr(&path))?;
    Ok(())
}

/// Deletes what earlier or interrupted saves left (best effort: a leftover
/// costs disk space, never correctness).
fn prune(out: &Path, generation: u64) {
    let keep = [
        COUNTERS.to_string(),
        state_file(generation),
        replay_file(generation),
    ];
    let dir = out.join("checkpoint");
    if let Ok(entries) = std::fs::read_dir(&dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if !keep.contains(&name) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    for old in ["checkpoint.new", "checkpoint.old"] {
        let _ = std::fs::remove_dir_all(out.join(old));
    }
}

/// The directory whose `counters.json` is the latest commit: `checkpoint/`,
/// or `checkpoint.old/` where the older scheme was killed mid-swap.
fn committed_dir(out: &Path) -> Result<PathBuf, InputError> {
    [out.join("checkpoint"), out.join("checkpoint.old")]
        .into_iter()
        .find(|d| d.join(COUNTERS).exists())
        .ok_or_else(|| {
            InputError::invalid("--resume", format!("no checkpoint in {}", out.display()))
        })
}

/// Loads the latest committed checkpoint under `out` into `ac`.
pub(crate) fn load(out: &Path, ac: &mut ActorCritic) -> Result<(Replay, Counters), LearnError> {
    let dir = committed_dir(out)?;
    let bad = |path: &Path, message: String| InputError::Parse {
        path: path.to_path_buf(),
        message,
    };
    let path = dir.join(COUNTERS);
    let text = std::fs::read_to_string(&path).map_err(rerr(&path))?;
    let c: Counters = serde_json::from_str(&text).map_err(|e| bad(&path, e.to_string()))?;
    let path = dir.join(state_file(c.generation));
    let bytes = std::fs::read(&path).map_err(rerr(&path))?;
    let t = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)
        .map_err(|e| bad(&path, e.to_string()))?;
    ac.restore(&t, c.updates).map_err(|e| {
        bad(
            &path,
            format!("checkpoint does not fit the configured networks: {e}"),
        )
    })?;
    let path = dir.join(replay_file(c.generation));
    let f = std::fs::File::open(&path).map_err(rerr(&path))?;
    let size = f.metadata().map_err(rerr(&path))?.len();
    let replay = Replay::read_from(&mut std::io::BufReader::new(f), size, c.replay_obs_width)
        .map_err(|e| bad(&path, format!("replay: {e}")))?;
    Ok((replay, c))
}

#[cfg(test)]
mod tests {
    //! A kill is simulated by running a save's steps only up to the kill
    //! point, leaving the files exactly as the killed process would.

    use super::*;
    use crate::learn::agent::UpdateConfig;
    use crate::learn::replay::Episode;
    use crate::observation::OBS_DIM;
    use crate::policy::net::NetConfig;

    fn nets(seed: u64) -> ActorCritic {
        let net = NetConfig::preset("small", true).unwrap();
        ActorCritic::new(&net, true, UpdateConfig::default(), seed).unwrap()
    }

    fn replay(steps: usize) -> Replay {
        let mut r = Replay::new(1000);
        let mut ep = Episode::start([0.25; OBS_DIM]);
        for t in 0..steps {
            ep.push([0.1; 3], t as f32, [0.5; OBS_DIM], Outcome::Running);
        }
        r.push(ep);
        r
    }

    fn counters(episodes: u64) -> Counters {
        Counters {
            episodes,
            pending_steps: 3,
            in_flight: vec![episodes, episodes + 1],
            ..Counters::default()
        }
    }

    /// The first actor weight, to tell two networks apart.
    fn fingerprint(ac: &ActorCritic) -> Vec<f32> {
        let t = ac.actor_tensors().unwrap();
        let mut keys: Vec<&String> = t.keys().collect();
        keys.sort();
        t[keys[0]].flatten_all().unwrap().to_vec1().unwrap()
    }

    /// Loads what `out` holds, as `train --resume` would.
    fn resume(out: &Path) -> (Replay, Counters, Vec<f32>) {
        // The integration test reads this file right after a kill.
        assert!(out.join("checkpoint/counters.json").exists());
        let mut ac = nets(99);
        let (r, c) = load(out, &mut ac).unwrap();
        (r, c, fingerprint(&ac))
    }

    #[test]
    fn a_kill_before_the_commit_keeps_the_previous_checkpoint() {
        let out = tempfile::tempdir().unwrap();
        let (ac1, ac2) = (nets(1), nets(2));
        let mut c = counters(4);
        save(out.path(), &ac1, &replay(5), &mut c).unwrap();
        // The next save is killed after its files and half its counters.
        let dir = out.path().join("checkpoint");
        write_files(&dir, &ac2, &replay(9), c.generation + 1).unwrap();
        std::fs::write(dir.join("counters.json.tmp"), "{\"episo").unwrap();
        let (r, back, w) = resume(out.path());
        assert_eq!((back.episodes, back.pending_steps), (4, 3));
        assert_eq!(back.in_flight, vec![4, 5]);
        assert_eq!(r.steps(), 5);
        assert_eq!(w, fingerprint(&ac1));
        // The resumed run's next save clears the leftovers.
        let mut c = back;
        save(out.path(), &ac2, &replay(9), &mut c).unwrap();
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            ["counters.json", "replay-2.bin", "state-2.safetensors"]
        );
    }

    #[test]
    fn a_kill_after_the_commit_loads_the_new_checkpoint() {
        let out = tempfile::tempdir().unwrap();
        let (ac1, ac2) = (nets(1), nets(2));
        let mut c = counters(4);
        save(out.path(), &ac1, &replay(5), &mut c).unwrap();
        // Killed after the rename, before the old files were deleted.
        let dir = out.path().join("checkpoint");
        let next = Counters {
            generation: c.generation + 1,
            ..counters(8)
        };
        write_files(&dir, &ac2, &replay(9), next.generation).unwrap();
        commit(&dir, &next).unwrap();
        let (r, back, w) = resume(out.path());
        assert_eq!((back.episodes, back.generation), (8, 2));
        assert_eq!(r.steps(), 9);
        assert_eq!(w, fingerprint(&ac2));
    }

    #[test]
    fn the_older_schemes_kill_between_renames_still_resumes() {
        // Files as the two-directory scheme left them between its renames:
        // the previous checkpoint in checkpoint.old/, the new one in
        // checkpoint.new/, no checkpoint/.
        let out = tempfile::tempdir().unwrap();
        let ac1 = nets(1);
        for (name, episodes) in [("checkpoint.old", 4), ("checkpoint.new", 8)] {
            let dir = out.path().join(name);
            write_files(&dir, &ac1, &replay(5), 0).unwrap();
            commit(&dir, &counters(episodes)).unwrap();
        }
        let mut ac = nets(99);
        let (_, mut c) = load(out.path(), &mut ac).unwrap();
        assert_eq!(c.episodes, 4);
        save(out.path(), &ac, &replay(5), &mut c).unwrap();
        assert!(!out.path().join("checkpoint.old").exists());
        assert!(!out.path().join("checkpoint.new").exists());
        assert_eq!(resume(out.path()).1.episodes, 4);
    }

    #[test]
    fn a_corrupt_replay_is_an_input_error_naming_the_file() {
        let out = tempfile::tempdir().unwrap();
        let mut c = counters(4);
        save(out.path(), &nets(1), &replay(5), &mut c).unwrap();
        let path = out.path().join("checkpoint/replay-1.bin");
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[16..24].copy_from_slice(&9_000_000u64.to_le_bytes());
        std::fs::write(&path, bytes).unwrap();
        let e = load(out.path(), &mut nets(99)).unwrap_err();
        assert!(matches!(e, LearnError::Input(InputError::Parse { .. })));
        let msg = e.to_string();
        assert!(
            msg.contains("replay-1.bin") && msg.contains("9000000"),
            "{msg}"
        );
    }
}
