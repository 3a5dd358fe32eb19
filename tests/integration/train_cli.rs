//! The `train` and `eval --policy` commands, run as real processes: bad
//! policy files exit 2, the same seed gives the same curve, a killed run
//! resumes, and a short run on an easy world beats a random policy.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_navbridge");

/// An easy task: an empty world of 224 m x 224 m (scale 0.05), missions of
/// 22-67 m, 60 s to fly them.
const EASY: &str = r#"
envs = "I"
workers = 4
threads = 2
preset = "small"
warmup_steps = 64
checkpoint_every_episodes = 4
curriculum = [{ until_episode = 1000000, density = 0.0, scale = 0.05, max_time_s = 60.0 }]
[frsvg0]
batch = 16
window = 8
burn_in = 4
update_every = 8
"#;

/// [`EASY`] validated every 4 episodes on 2 episodes of the full ENV-I,
/// shipping the best candidate.
fn validated() -> String {
    format!(
        "validate_every_episodes = 4\nvalidation_episodes = 2\nselect = \"best-validation\"\n{EASY}"
    )
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn train(dir: &Path, cfg: &Path, episodes: u64, extra: &[&str]) -> std::process::Output {
    Command::new(BIN)
        .args(["train", "--algo", "frsvg0", "--quiet", "--out"])
        .arg(dir)
        .arg("--config")
        .arg(cfg)
        .args(["--episodes", &episodes.to_string(), "--seed", "5"])
        .args(extra)
        .output()
        .unwrap()
}

/// metrics.csv without the wall-time column.
fn curve(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f.remove(3);
            f.join(",")
        })
        .collect()
}

#[test]
fn bad_policy_files_exit_2_with_a_message() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write(tmp.path(), "easy.toml", EASY);
    let run = tmp.path().join("run");
    let out = train(&run, &cfg, 4, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let good = run.join("frsvg0.safetensors");
    let eval = |policy: &Path| {
        Command::new(BIN)
            .args([
                "eval",
                "--envs",
                "I",
                "--episodes",
                "2",
                "--scale",
                "0.05",
                "--density",
                "0",
                "--policy",
            ])
            .arg(policy)
            .arg("--json")
            .arg(tmp.path().join("e.json"))
            .output()
            .unwrap()
    };
    let ok = eval(&good);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    // The report names the policy's lineage and gives every rate its interval.
    let report = json(&tmp.path().join("e.json"));
    assert_eq!(report["lineage"]["train_seed"], 5);
    assert_eq!(report["lineage"]["episodes"], 4);
    assert_eq!(report["lineage"]["segments"], 1);
    assert_eq!(report["lineage"]["selected"], "episode 4 (last)");
    let ci = &report["average"]["success_ci"];
    assert!(ci["lo"].as_f64().unwrap() <= ci["hi"].as_f64().unwrap());
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(
        stdout.contains("policy lineage: commit") && stdout.contains("train seed 5"),
        "{stdout}"
    );
    let copy = |name: &str| -> PathBuf {
        let w = tmp.path().join(format!("{name}.safetensors"));
        std::fs::copy(&good, &w).unwrap();
        std::fs::copy(
            run.join("frsvg0.json"),
            tmp.path().join(format!("{name}.json")),
        )
        .unwrap();
        w
    };
    let expect2 = |p: &Path, needle: &str| {
        let o = eval(p);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{}: {err}", p.display());
        assert!(err.contains(needle), "message lacks {needle:?}: {err}");
    };
    // Flipped bytes in the weights.
    let w = copy("flipped");
    let mut bytes = std::fs::read(&w).unwrap();
    let n = bytes.len();
    bytes[n - 5] ^= 0x55;
    std::fs::write(&w, bytes).unwrap();
    expect2(&w, "corrupt");
    // Truncated weights.
    let w = copy("truncated");
    let bytes = std::fs::read(&w).unwrap();
    std::fs::write(&w, &bytes[..bytes.len() / 2]).unwrap();
    expect2(&w, "corrupt");
    // A copy whose card has `from` replaced by `to`.
    let edited_card = |name: &str, from: &str, to: &str| -> PathBuf {
        let w = copy(name);
        let c = tmp.path().join(format!("{name}.json"));
        let text = std::fs::read_to_string(&c).unwrap();
        assert!(text.contains(from), "{from:?} not in the card");
        std::fs::write(&c, text.replace(from, to)).unwrap();
        w
    };
    // A card from another observation layout.
    let w = edited_card("layout", "\"layout_version\": 1", "\"layout_version\": 99");
    expect2(&w, "layout version");
    // A layout-1 card that claims layout 2: its 38 floats are not 41.
    let w = edited_card("wider", "\"layout_version\": 1", "\"layout_version\": 2");
    expect2(&w, "layout 2 is 41 wide");
    // A card whose sizes do not match the weights (checksum still fine).
    let w = edited_card("sizes", "\"fc1\": 64", "\"fc1\": 65");
    expect2(&w, "shape");
    // Not JSON, and no file at all.
    let w = copy("garbage");
    std::fs::write(tmp.path().join("garbage.json"), "{ not json").unwrap();
    expect2(&w, "not a policy card");
    expect2(&tmp.path().join("missing.safetensors"), "missing");
}

/// The candidates of a run's validation.json without their wall times.
fn candidates(dir: &Path) -> Vec<serde_json::Value> {
    let v = json(&dir.join("validation.json"));
    v["candidates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let mut c = c.clone();
            c.as_object_mut().unwrap().remove("wall_s");
            c
        })
        .collect()
}

/// A validated run's files: every candidate with its counts in
/// validation.json, the best one shipped, the card's lineage naming it.
fn check_validated_run(dir: &Path, episodes: u64) {
    let file = json(&dir.join("validation.json"));
    assert!(file["seeds"]
        .as_str()
        .unwrap()
        .contains("validation_episode_seed"));
    let cands = file["candidates"].as_array().unwrap();
    let eps: Vec<u64> = cands
        .iter()
        .map(|c| c["episode"].as_u64().unwrap())
        .collect();
    assert!(eps.windows(2).all(|w| w[0] < w[1]), "{eps:?}");
    assert_eq!(
        eps.last(),
        Some(&episodes),
        "the last weights are a candidate"
    );
    for c in cands {
        let row = &c["envs"][0];
        assert_eq!(
            (row["env"].as_str(), row["episodes"].as_u64()),
            (Some("I"), Some(2))
        );
        let n: u64 = ["successes", "collisions", "trapped"]
            .iter()
            .map(|k| row[k].as_u64().unwrap())
            .sum();
        assert_eq!(n, 2, "{row}");
        assert!(row["success_ci"]["hi"].as_f64().unwrap() > 0.0);
    }
    let card = json(&dir.join("frsvg0.json"));
    let l = &card["lineage"];
    let sel = &l["selection"];
    assert_eq!(sel["rule"], "best-validation");
    let chosen = cands
        .iter()
        .find(|c| c["episode"] == sel["episode"])
        .expect("the shipped candidate is in the file");
    let best = cands
        .iter()
        .map(|c| c["average"]["success_rate"].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert_eq!(chosen["average"]["success_rate"].as_f64(), Some(best));
    assert_eq!(card["weights_fnv1a64"], chosen["weights_fnv1a64"]);
    assert_eq!(card["training"]["episodes"], sel["episode"]);
    assert_eq!(l["episodes"].as_u64(), Some(episodes));
    let v = &l["validation"];
    let bytes = std::fs::read(dir.join("validation.json")).unwrap();
    assert_eq!(
        v["file_fnv1a64"].as_str().unwrap(),
        format!("{:016x}", navbridge::policy::file::fnv1a64(&bytes))
    );
    assert_eq!(v["candidates"].as_array().unwrap().len(), cands.len());
    let seg = &l["segments"][0];
    assert_eq!(seg["from_episode"], 0);
    assert_eq!(seg["config"]["validate_every_episodes"], 4);
    assert_eq!(seg["worlds"][0]["name"], "ENV-I");
    assert_eq!(seg["stages"][0]["scale"].as_f64(), Some(0.05));
}

/// `[update] actor_average_rate`: the run trains as the plain one (the
/// same curve), each candidate's `online` score is the plain run's
/// candidate (its weights' hash and its rates), and the validated and
/// shipped weights are the average's, not the online actor's.
#[test]
fn an_averaged_run_validates_the_average_beside_the_online_actor() {
    let tmp = tempfile::tempdir().unwrap();
    let plain_cfg = write(tmp.path(), "plain.toml", &validated());
    let avg_cfg = write(
        tmp.path(),
        "avg.toml",
        &format!("{}[update]\nactor_average_rate = 0.2\n", validated()),
    );
    let (plain, avg) = (tmp.path().join("plain"), tmp.path().join("avg"));
    for (d, cfg) in [(&plain, &plain_cfg), (&avg, &avg_cfg)] {
        let o = train(d, cfg, 8, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(curve(&plain), curve(&avg), "averaging changed training");
    let (p, a) = (candidates(&plain), candidates(&avg));
    assert_eq!((p.len(), a.len()), (2, 2), "episodes 4 and 8");
    for (p, a) in p.iter().zip(&a) {
        assert!(p.get("online").is_none(), "{p}");
        let online = &a["online"];
        assert_eq!(online["weights_fnv1a64"], p["weights_fnv1a64"]);
        assert_eq!(online["average"], p["average"]);
        // Before the first update the average is the online actor.
        if a["updates"].as_u64().unwrap() > 0 {
            assert_ne!(a["weights_fnv1a64"], p["weights_fnv1a64"], "{a}");
        }
    }
    assert!(
        a[1]["updates"].as_u64().unwrap() > 0,
        "no update by episode 8"
    );
    assert_ne!(
        std::fs::read(plain.join("frsvg0.safetensors")).unwrap(),
        std::fs::read(avg.join("frsvg0.safetensors")).unwrap(),
        "the averaged run shipped the online actor"
    );
}

#[test]
fn same_seed_same_curve_and_a_killed_run_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = write(tmp.path(), "easy.toml", &validated());
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for d in [&a, &b] {
        let o = train(d, &cfg, 12, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let ca = curve(&a);
    assert_eq!(ca.len(), 13);
    let updates: u64 = ca[12].split(',').nth(2).unwrap().parse().unwrap();
    assert!(updates > 20, "the curve must include updates: {}", ca[12]);
    assert_eq!(ca, curve(&b), "same seed, different curves");
    assert_eq!(
        std::fs::read(a.join("frsvg0.safetensors")).unwrap(),
        std::fs::read(b.join("frsvg0.safetensors")).unwrap()
    );
    check_validated_run(&a, 12);
    assert_eq!(
        candidates(&a),
        candidates(&b),
        "same seed, other validation"
    );
    assert_eq!(candidates(&a).len(), 3, "episodes 4, 8, 12");

    // Kill a run once its first checkpoint is on disk, then resume it.
    let c = tmp.path().join("c");
    let mut child = Command::new(BIN)
        .args(["train", "--algo", "frsvg0", "--quiet", "--out"])
        .arg(&c)
        .arg("--config")
        .arg(&cfg)
        .args(["--episodes", "100000", "--seed", "5"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    while !c.join("checkpoint/counters.json").exists() {
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert!(child.try_wait().unwrap().is_none(), "training exited early");
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let counters: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("checkpoint/counters.json")).unwrap())
            .unwrap();
    let done = counters["episodes"].as_u64().unwrap();
    assert!(done >= 4);
    let o = train(&c, &cfg, done + 6, &["--resume"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = curve(&c);
    assert_eq!(
        rows.len() as u64,
        done + 6 + 1,
        "episodes 1..{} once each",
        done + 6
    );
    let eps: Vec<u64> = rows[1..]
        .iter()
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(eps, (1..=done + 6).collect::<Vec<_>>());
    // The resumed run started from the checkpoint, not from scratch: its
    // update counter continues.
    let last = candidates(&c).last().unwrap().clone();
    assert_eq!(last["episode"].as_u64(), Some(done + 6));
    assert!(last["updates"].as_u64().unwrap() > counters["updates"].as_u64().unwrap());
    let card = json(&c.join("frsvg0.json"));
    assert_eq!(card["lineage"]["episodes"].as_u64(), Some(done + 6));
    assert!(card["lineage"]["segments"][1]["commit"].is_string());
    let segs: Vec<(u64, u64)> = card["lineage"]["segments"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let e = |k: &str| s[k].as_u64().unwrap();
            (e("from_episode"), e("to_episode"))
        })
        .collect();
    assert_eq!(
        segs,
        [(0, done), (done, done + 6)],
        "the resume is a segment"
    );
    check_validated_run(&c, done + 6);
    // A validation to ship the best candidate from is required.
    let bad = write(
        tmp.path(),
        "bad.toml",
        &format!("select = \"best-validation\"\n{EASY}"),
    );
    let o = train(&tmp.path().join("bad"), &bad, 4, &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("select"));
    // Resuming where there is no checkpoint is bad input.
    let o = train(&tmp.path().join("none"), &cfg, 5, &["--resume"]);
    assert_eq!(o.status.code(), Some(2));
}

/// Trains two episodes of `config` in `dir/good`, which must succeed, and
/// returns the policy's card.
fn card_of_a_short_run(dir: &Path, config: &str) -> serde_json::Value {
    let good = write(dir, "good.toml", config);
    let out = train(&dir.join("good"), &good, 2, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    json(&dir.join("good/frsvg0.json"))
}

/// A labeller per scenario trains where the scenario is the run's, and a
/// scenario the run does not fly is refused before anything is written
/// but the run directory.
#[test]
fn a_labeller_per_scenario_is_checked_against_the_run_s_worlds() {
    let tmp = tempfile::tempdir().unwrap();
    let with = |scenario: &str| {
        format!("{EASY}\n[demos]\nlabel_by = \"reactive\"\n[demos.label_by_scenario]\n\"{scenario}\" = \"mapper-loop\"\n")
    };
    let bad = write(tmp.path(), "bad.toml", &with("ENV-V"));
    let out = train(&tmp.path().join("bad"), &bad, 2, &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("demos.label_by_scenario") && err.contains("ENV-V"),
        "{err}"
    );
    assert!(!tmp.path().join("bad/metrics.csv").exists());
    let card = card_of_a_short_run(tmp.path(), &with("ENV-I"));
    let demos = &card["training"]["config"]["demos"];
    assert_eq!(
        demos["label_by_scenario"]["ENV-I"], "mapper-loop",
        "{demos}"
    );
}

/// `governor = true` trains under the speed governor and the card's
/// lineage says so; anything but a bool is refused, the field named.
#[test]
fn a_governed_run_is_recorded_in_the_card() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = write(
        tmp.path(),
        "bad.toml",
        &format!("governor = \"yes\"\n{EASY}"),
    );
    let out = train(&tmp.path().join("bad"), &bad, 2, &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("governor"), "{err}");
    let card = card_of_a_short_run(tmp.path(), &format!("governor = true\n{EASY}"));
    assert_eq!(card["training"]["config"]["governor"], true, "{card}");
}
