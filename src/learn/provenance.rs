//! What a run records of where its weights came from: the segments (the
//! first run and each `--resume`, kept in the checkpoint's counters), each
//! with its commit and dirty flag, episode range, full config, curriculum
//! stages and worlds; assembled into the card's
//! [`Lineage`](crate::policy::lineage::Lineage) at the end.

use crate::learn::{Stage, TrainConfig};
use crate::policy::file;
use crate::policy::lineage::{Segment, StageSpan, WorldRecord};
use crate::world::{EnvKind, Scenario};

/// The commit this binary was built from ("unknown" when built outside a
/// git checkout) and whether its tracked files differed from it at build
/// time (None: unknown); embedded by build.rs.
pub(crate) fn build_commit() -> (String, Option<bool>) {
    let dirty = match env!("NAVBRIDGE_BUILD_DIRTY") {
        "true" => Some(true),
        "false" => Some(false),
        _ => None,
    };
    (env!("NAVBRIDGE_BUILD_COMMIT").to_string(), dirty)
}

/// A segment that starts at episode `from` under `cfg`, on `scenarios` (the
/// worlds the run loaded from it, so the hashes are of what trains).
pub(crate) fn start_segment(cfg: &TrainConfig, scenarios: &[Scenario], from: u64) -> Segment {
    let (commit, dirty) = build_commit();
    Segment {
        commit,
        dirty,
        from_episode: from,
        to_episode: from,
        config: serde_json::to_value(cfg).unwrap_or(serde_json::Value::Null),
        stages: vec![],
        worlds: worlds(cfg, scenarios),
    }
}

/// The segment of a checkpoint written before segments were recorded:
/// episodes 0..`to` under the config the checkpoint kept (its commit
/// unknown).
pub(crate) fn legacy_segment(config_toml: &str, to: u64) -> Segment {
    let cfg: Option<TrainConfig> = toml::from_str(config_toml).ok();
    let mut s = Segment {
        commit: "unknown (trained before lineage was recorded)".into(),
        dirty: None,
        from_episode: 0,
        to_episode: to,
        config: cfg
            .as_ref()
            .and_then(|c| serde_json::to_value(c).ok())
            .unwrap_or(serde_json::Value::Null),
        stages: vec![],
        worlds: cfg
            .as_ref()
            .map(|c| worlds(c, &c.worlds().unwrap_or_default()))
            .unwrap_or_default(),
    };
    if let Some(c) = &cfg {
        s.stages = stage_spans(c, 0, to);
    }
    s
}

/// Ends the current (last) segment at episode `to` under `cfg`.
pub(crate) fn close_segment(segments: &mut [Segment], cfg: &TrainConfig, to: u64) {
    if let Some(s) = segments.last_mut() {
        s.to_episode = to;
        s.stages = stage_spans(cfg, s.from_episode, to);
    }
}

/// The curriculum stages (then the full task) that fall in episodes
/// `from..to`, with their knobs.
pub(crate) fn stage_spans(cfg: &TrainConfig, from: u64, to: u64) -> Vec<StageSpan> {
    let full = Stage {
        until_episode: u64::MAX,
        density: 1.0,
        scale: 1.0,
        max_time_s: None,
    };
    let mut start = 0;
    let mut out = vec![];
    for (i, s) in cfg.curriculum.iter().chain([&full]).enumerate() {
        let (lo, hi) = (start.max(from), s.until_episode.min(to));
        if lo < hi {
            out.push(StageSpan {
                stage: i,
                from_episode: lo,
                until_episode: hi,
                density: s.density,
                scale: s.scale,
                // The limit the stage's episodes flew under (longer in a
                // world scaled up).
                max_time_s: crate::world::generate::Knobs {
                    density: s.density,
                    scale: s.scale,
                }
                .time_limit_s(s.max_time_s.unwrap_or(cfg.env.max_time_s)),
            });
        }
        start = s.until_episode;
        if start >= to {
            break;
        }
    }
    out
}

/// The worlds a config trains on (`scenarios`, loaded from its scenario
/// files, else its built-in environments), each named by its source and
/// with the hash of its parsed content.
fn worlds(cfg: &TrainConfig, scenarios: &[Scenario]) -> Vec<WorldRecord> {
    let sources: Vec<String> = if cfg.scenarios.is_empty() {
        EnvKind::parse_list(&cfg.envs)
            .unwrap_or_default()
            .into_iter()
            .map(|k| format!("{} (built in)", k.file_name()))
            .collect()
    } else {
        cfg.scenarios
            .iter()
            .map(|p| p.display().to_string())
            .collect()
    };
    scenarios
        .iter()
        .zip(sources)
        .map(|(s, source)| {
            let json = serde_json::to_vec(&s).unwrap_or_default();
            WorldRecord {
                name: s.name.clone(),
                source,
                content_fnv1a64: file::fnv1a64_hex(&json),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_spans_cut_the_curriculum_to_a_segment() {
        let cfg: TrainConfig = toml::from_str(
            "curriculum = [{ until_episode = 10, density = 0.0, scale = 0.05, max_time_s = 60.0 }, { until_episode = 30, density = 0.5 }]",
        )
        .unwrap();
        let all = stage_spans(&cfg, 0, 50);
        let ranges: Vec<(usize, u64, u64)> = all
            .iter()
            .map(|s| (s.stage, s.from_episode, s.until_episode))
            .collect();
        assert_eq!(ranges, [(0, 0, 10), (1, 10, 30), (2, 30, 50)]);
        assert_eq!((all[0].max_time_s, all[1].max_time_s), (60.0, 300.0));
        assert_eq!((all[2].density, all[2].scale), (1.0, 1.0));
        let resumed = stage_spans(&cfg, 20, 25);
        assert_eq!(resumed.len(), 1);
        assert_eq!((resumed[0].stage, resumed[0].from_episode), (1, 20));
        assert!(stage_spans(&cfg, 7, 7).is_empty());
    }

    #[test]
    fn worlds_are_named_and_hashed_and_a_legacy_checkpoint_gets_a_segment() {
        let two = TrainConfig {
            envs: "I,IV".into(),
            ..TrainConfig::default()
        };
        let w = worlds(&two, &two.worlds().unwrap());
        assert_eq!(w.len(), 2);
        assert_eq!(w[0].name, "ENV-I");
        assert_ne!(w[0].content_fnv1a64, w[1].content_fnv1a64);
        assert_eq!(
            w,
            worlds(&two, &two.worlds().unwrap()),
            "the hash is stable"
        );
        let sparse = TrainConfig {
            scenarios: vec!["sitl/sparse/env-i.toml".into()],
            ..two
        };
        let f = worlds(&sparse, &sparse.worlds().unwrap());
        assert_eq!(f.len(), 1, "the files replace envs");
        assert_eq!(f[0].source, "sitl/sparse/env-i.toml");
        assert_ne!(f[0].content_fnv1a64, w[0].content_fnv1a64, "another world");
        let cfg = TrainConfig::default();
        let s = legacy_segment(&toml::to_string(&cfg).unwrap(), 40);
        assert_eq!((s.from_episode, s.to_episode, s.dirty), (0, 40, None));
        assert_eq!(s.config, serde_json::to_value(&cfg).unwrap());
        assert_eq!(s.worlds.len(), 4);
        assert_eq!(
            legacy_segment("not toml [", 3).config,
            serde_json::Value::Null
        );
    }

    /// The card's commit is the one the binary was built from: a commit of
    /// this repository (the tests run from a checkout; CI's is clean).
    #[test]
    fn the_build_commit_is_a_commit_of_this_repository() {
        let (commit, dirty) = build_commit();
        let out = std::process::Command::new("git")
            .args(["cat-file", "-t", &commit])
            .output()
            .expect("git runs");
        assert_eq!(
            String::from_utf8_lossy(&out.stdout).trim(),
            "commit",
            "{commit} is not a commit here"
        );
        assert!(dirty.is_some(), "built in a checkout, so dirty is known");
    }
}
