//! The `navbridge` binary: `world` and `eval` on good and bad input.
//! Bad input must exit with code 2 and a message that says what and where.

use std::path::Path;
use std::process::{Command, Output};

fn navbridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn expect_usage_error(args: &[&str], needles: &[&str]) {
    let o = navbridge(args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "args {args:?}: stderr {err}");
    for n in needles {
        assert!(
            err.contains(n),
            "args {args:?}: {err:?} should mention {n:?}"
        );
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn world_draws_a_png() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("iv.png");
    let o = navbridge(&[
        "world",
        "--env",
        "IV",
        "--seed",
        "3",
        "--size",
        "300",
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("ENV-IV") && out.contains("coverage"), "{out}");
}

#[test]
fn bad_world_arguments_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("w.png");
    let png = png.to_str().unwrap();
    expect_usage_error(
        &["world", "--env", "V", "--png", png],
        &["unknown environment", "V"],
    );
    expect_usage_error(
        &["world", "--env", "I", "--density", "-1", "--png", png],
        &["--density"],
    );
    expect_usage_error(
        &["world", "--env", "I", "--density", "NaN", "--png", png],
        &["--density"],
    );
    expect_usage_error(
        &["world", "--env", "I", "--scale", "1e9", "--png", png],
        &["--scale"],
    );
    expect_usage_error(
        &["world", "--env", "I", "--scale", "0", "--png", png],
        &["--scale"],
    );
    expect_usage_error(
        &["world", "--env", "I", "--png", "/nonexistent-dir/w.png"],
        &["/nonexistent-dir/w.png"],
    );
    expect_usage_error(
        &["world", "--env", "I", "--seed", "-4", "--png", png],
        &["--seed"],
    );
    expect_usage_error(&["world", "--png"], &["--png"]);
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn malformed_scenarios_name_file_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("w.png");
    let png = png.to_str().unwrap();
    let good =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/sitl/env-i.toml")).unwrap();

    // (file, the built-in ENV-I with one edit, what the error must name)
    let cases = [
        (
            "syntax.toml",
            "name = \"x\"\nsize_m = [1000.0, 1000.0\n".to_string(),
            &["syntax.toml", "line 2"][..],
        ),
        (
            "negative.toml",
            good.replacen("per_km2 = 1200.0", "per_km2 = -5.0", 1),
            &["negative.toml", "line", "per_km2"],
        ),
        (
            "unknown.toml",
            good.replacen("gap_m = 4.0", "gap_m = 4.0\nspacing = 3", 1),
            &["unknown.toml", "spacing"],
        ),
        (
            "kind.toml",
            good.replacen("kind = \"tree\"", "kind = \"pyramid\"", 1),
            &["kind.toml", "pyramid"],
        ),
        (
            "interval.toml",
            good.replacen("height_m = [5.0, 16.0]", "height_m = [16.0, 5.0]", 1),
            &["interval.toml", "line", "height_m"],
        ),
        (
            "tall.toml",
            good.replacen("height_m = [5.0, 16.0]", "height_m = [5.0, 160.0]", 1),
            &["tall.toml", "height_m"],
        ),
    ];
    for (name, text, named) in cases {
        assert_ne!(text, good, "{name}: the edit must change the file");
        let file = write(dir.path(), name, &text);
        expect_usage_error(&["world", "--scenario", &file, "--png", png], named);
    }

    expect_usage_error(
        &[
            "world",
            "--scenario",
            "/no/such/scenario.toml",
            "--png",
            png,
        ],
        &["/no/such/scenario.toml"],
    );
}

#[test]
fn an_edited_copy_of_a_builtin_scenario_loads_and_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let src =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/sitl/env-iv.toml")).unwrap();
    let copy = write(dir.path(), "copy.toml", &src);
    let png = dir.path().join("a.png");
    let a = navbridge(&[
        "world",
        "--scenario",
        &copy,
        "--seed",
        "9",
        "--size",
        "200",
        "--png",
        png.to_str().unwrap(),
    ]);
    let b = navbridge(&[
        "world",
        "--env",
        "IV",
        "--seed",
        "9",
        "--size",
        "200",
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(a.status.success(), "{}", stderr(&a));
    let first = |o: &Output| {
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .next()
            .unwrap_or("")
            .to_string()
    };
    assert_eq!(first(&a), first(&b), "a copy of sitl/env-iv.toml is ENV-IV");
    // Editing the copy changes the world.
    let denser = write(
        dir.path(),
        "denser.toml",
        &src.replacen("per_km2 = 300.0", "per_km2 = 900.0", 1),
    );
    let c = navbridge(&[
        "world",
        "--scenario",
        &denser,
        "--seed",
        "9",
        "--size",
        "200",
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(c.status.success(), "{}", stderr(&c));
    assert_ne!(first(&a), first(&c));
}

#[test]
fn eval_writes_the_design_json_deterministically() {
    let dir = tempfile::tempdir().unwrap();
    let j1 = dir.path().join("a.json");
    let j2 = dir.path().join("b.json");
    let plots = dir.path().join("plots");
    let args = |j: &Path, threads: &str| {
        vec![
            "eval".to_string(),
            "--controller".into(),
            "reactive".into(),
            "--envs".into(),
            "I,IV".into(),
            "--episodes".into(),
            "6".into(),
            "--seed".into(),
            "42".into(),
            "--threads".into(),
            threads.into(),
            "--json".into(),
            j.to_str().unwrap().into(),
        ]
    };
    let records = dir.path().join("records.json");
    let mut a1 = args(&j1, "1");
    a1.extend([
        "--plot-dir".to_string(),
        plots.to_str().unwrap().into(),
        "--plots".into(),
        "1".into(),
        "--records".into(),
        records.to_str().unwrap().into(),
    ]);
    let o1 = navbridge(&a1.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o1.status.success(), "{}", stderr(&o1));
    let o2 = navbridge(
        &args(&j2, "2")
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(o2.status.success(), "{}", stderr(&o2));
    let t1 = std::fs::read_to_string(&j1).unwrap();
    assert_eq!(
        t1,
        std::fs::read_to_string(&j2).unwrap(),
        "same seed, other thread count, same numbers"
    );
    let v: serde_json::Value = serde_json::from_str(&t1).unwrap();
    assert_eq!(v["policy"], "reactive");
    assert_eq!(v["algo"], "reactive");
    assert_eq!(v["seed"], 42);
    let envs = v["envs"].as_array().unwrap();
    assert_eq!(envs.len(), 2);
    assert_eq!(envs[0]["env"], "I");
    assert_eq!(envs[1]["env"], "IV");
    for row in envs.iter().chain([&v["average"]]) {
        let mut sum = 0.0;
        for k in ["success_rate", "collision_rate", "trapped_rate"] {
            let r = row[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&r));
            sum += r;
        }
        assert!((sum - 1.0).abs() < 1e-9);
        assert!(row["mean_path_length_m"].as_f64().unwrap() > 0.0);
        assert!(row["mean_steps"].as_f64().unwrap() > 0.0);
    }
    assert_eq!(envs[0]["episodes"], 6);
    let stdout = String::from_utf8_lossy(&o1.stdout);
    assert!(
        stdout.contains("average") && stdout.contains("success"),
        "{stdout}"
    );
    let pictures: Vec<_> = std::fs::read_dir(&plots).unwrap().collect();
    assert_eq!(pictures.len(), 2, "one picture per environment");
    // --records: one record per episode, with the seed `sitl --episode-seed`
    // takes, adding up to the report's rates.
    let recs: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&records).unwrap()).unwrap();
    assert_eq!(recs.len(), 12);
    for r in &recs {
        let (row, index) = (r["row"].as_u64().unwrap(), r["index"].as_u64().unwrap());
        let seed = navbridge::seed::eval_episode_seed(42, row as usize, index as usize);
        assert_eq!(r["seed"], seed, "{r}");
    }
    let successes = recs[..6]
        .iter()
        .filter(|r| r["outcome"] == "success")
        .count();
    let rate = envs[0]["success_rate"].as_f64().unwrap();
    assert!((successes as f64 / 6.0 - rate).abs() < 1e-9);
}

#[test]
fn bad_eval_arguments_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let json = json.to_str().unwrap();
    expect_usage_error(&["eval", "--envs", "I,VII", "--json", json], &["VII"]);
    expect_usage_error(
        &["eval", "--controller", "magic", "--json", json],
        &["magic"],
    );
    expect_usage_error(
        &["eval", "--episodes", "0", "--json", json],
        &["--episodes"],
    );
    expect_usage_error(
        &["eval", "--density", "100", "--json", json],
        &["--density"],
    );
    expect_usage_error(
        &[
            "eval",
            "--episodes",
            "1",
            "--json",
            "/nonexistent-dir/r.json",
        ],
        &["/nonexistent-dir/r.json"],
    );
    expect_usage_error(
        &["eval", "--threads", "0", "--episodes", "1", "--json", json],
        &["--threads"],
    );
    let bad_cfg = write(dir.path(), "env.toml", "dt_s = -1.0\n");
    expect_usage_error(
        &[
            "eval",
            "--config",
            &bad_cfg,
            "--episodes",
            "1",
            "--json",
            json,
        ],
        &["dt_s"],
    );
    let typo = write(dir.path(), "typo.toml", "[reward]\nstep_penalty = -0.5\n");
    expect_usage_error(
        &["eval", "--config", &typo, "--episodes", "1", "--json", json],
        &["typo.toml", "step_penalty"],
    );
    expect_usage_error(
        &["eval", "--execution", "median", "--json", json],
        &["median"],
    );
    expect_usage_error(
        &[
            "eval",
            "--controller",
            "reactive",
            "--execution",
            "sample",
            "--json",
            json,
        ],
        &["--execution", "--policy"],
    );
    expect_usage_error(
        &["eval", "--controller", "policy", "--json", json],
        &["--controller", "--policy"],
    );
    expect_usage_error(
        &[
            "eval",
            "--controller",
            "reactive",
            "--record-in-card",
            "--json",
            json,
        ],
        &["--record-in-card", "--policy"],
    );
    expect_usage_error(
        &[
            "eval",
            "--controller",
            "reactive",
            "--memory-steps",
            "8",
            "--json",
            json,
        ],
        &["--memory-steps", "needs a policy"],
    );
    expect_usage_error(
        &["eval", "--memory-steps", "1", "--json", json],
        &["--memory-steps", "at least 2"],
    );
    expect_usage_error(
        &[
            "eval",
            "--policy",
            "policies/frsvg0.safetensors",
            "--memory-steps",
            "8",
            "--record-in-card",
            "--json",
            json,
        ],
        &["--memory-steps", "--record-in-card"],
    );
    expect_usage_error(
        &[
            "eval",
            "--policy",
            "policies/frsvg0.safetensors",
            "--governor",
            "--record-in-card",
            "--json",
            json,
        ],
        &["--governor", "--record-in-card"],
    );
    expect_usage_error(&["eval", "--json"], &["--json"]);
}

/// Runs `eval` on `missions` under px4-like, seed 7, with `extra`: its
/// stdout and its JSON report.
fn eval_px4_like(
    dir: &std::path::Path,
    name: &str,
    missions: &[&str],
    extra: &[&str],
) -> (String, serde_json::Value) {
    let j = dir.join(name);
    let js = j.to_str().unwrap().to_string();
    let mut args = vec!["eval", "--seed", "7", "--realism", "px4-like"];
    args.extend_from_slice(&["--no-efficiency", "--json", &js]);
    args.extend_from_slice(missions);
    args.extend_from_slice(extra);
    let o = navbridge(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&j).unwrap();
    (
        String::from_utf8_lossy(&o.stdout).to_string(),
        serde_json::from_str::<serde_json::Value>(&text).unwrap(),
    )
}

fn mean_steps(r: &serde_json::Value) -> f64 {
    r["average"]["mean_steps"].as_f64().unwrap()
}

/// `--governor` caps the bundled policy's speed under px4-like: the
/// report says so, and the same missions are flown slower.
#[test]
fn the_governor_is_recorded_and_slows_the_flight() {
    let dir = tempfile::tempdir().unwrap();
    let missions = ["--envs", "II", "--episodes", "4"];
    let (out, plain) = eval_px4_like(dir.path(), "plain.json", &missions, &[]);
    assert!(!out.contains("+governor"), "{out}");
    assert!(plain.get("governed").is_none());
    let (out, governed) = eval_px4_like(dir.path(), "governed.json", &missions, &["--governor"]);
    assert!(
        out.contains("controller: frsvg0") && out.contains("+governor"),
        "{out}"
    );
    assert_eq!(governed["governed"], true);
    assert_ne!(
        mean_steps(&plain),
        mean_steps(&governed),
        "the governor changed nothing"
    );
}

/// `--escape` hands the stalled bundled policy to the mapper: the report
/// says so, and the mission it is trapped in without (ENV-III's eleventh
/// on seed 7) is flown out of. Planners and the card refuse it, in `eval`
/// and in the commands that fly over MAVLink.
#[test]
fn the_escape_is_recorded_and_frees_a_trapped_flight() {
    let dir = tempfile::tempdir().unwrap();
    let missions = ["--envs", "III", "--episodes", "11"];
    let (_, plain) = eval_px4_like(dir.path(), "plain.json", &missions, &[]);
    assert!(plain.get("escaped").is_none());
    let (out, escaped) = eval_px4_like(dir.path(), "escaped.json", &missions, &["--escape"]);
    assert!(out.contains("+escape"), "{out}");
    assert_eq!(escaped["escaped"], true);
    let trapped = |r: &serde_json::Value| r["average"]["trapped_rate"].as_f64().unwrap();
    assert!(
        trapped(&escaped) < trapped(&plain),
        "trapped {} with the escape, {} without",
        trapped(&escaped),
        trapped(&plain)
    );
    let json = dir.path().join("x.json");
    let json = json.to_str().unwrap();
    for planner in ["oracle", "mapper", "mapper-loop"] {
        expect_usage_error(
            &["eval", "--escape", "--controller", planner, "--json", json],
            &["--escape", "planner"],
        );
    }
    expect_usage_error(
        &[
            "eval",
            "--escape",
            "--policy",
            "policies/frsvg0.safetensors",
            "--record-in-card",
            "--json",
            json,
        ],
        &["--escape", "--record-in-card"],
    );
    let to = "udpout:127.0.0.1:9";
    for cmd in [
        &["fly", "--connect", to, "--goal", "10,0,5"][..],
        &["demo"],
        &["serve", "--connect", to],
    ] {
        let mut args = cmd.to_vec();
        args.extend(["--escape", "--controller", "mapper-loop"]);
        expect_usage_error(&args, &["--escape", "planner"]);
    }
}

/// Realism's bad input (docs/realism.md): exit 2, the field named, on
/// every command that takes `--realism`.
#[test]
fn bad_realism_exits_2_with_the_field_named() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let json = json.to_str().unwrap();
    for cmd in [
        &["eval", "--json", json][..],
        &["train", "--algo", "frsvg0", "--out", json],
        &["sitl", "--duration", "1"],
        &["demo"],
    ] {
        let mut args = cmd.to_vec();
        args.extend(["--realism", "storm"]);
        expect_usage_error(&args, &["--realism", "storm"]);
    }
    for (name, table, field) in [
        ("neg.toml", "range_sigma_m = -0.1", "realism.range_sigma_m"),
        ("lat.toml", "latency_ms = -1", "realism.latency_ms"),
        ("frac.toml", "beam_dropout = 1.2", "realism.beam_dropout"),
        ("wind.toml", "wind_mps = 4.0", "realism.wind_mps"),
        ("late.toml", "latency_ms = 2000", "realism.latency_ms"),
        ("preset.toml", "preset = \"storm\"", "preset"),
    ] {
        let cfg = write(dir.path(), name, &format!("[realism]\n{table}\n"));
        expect_usage_error(
            &[
                "eval",
                "--env-config",
                &cfg,
                "--episodes",
                "1",
                "--json",
                json,
            ],
            &[field],
        );
    }
}

#[test]
fn an_arrival_margin_outside_the_goal_radius_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let json = json.to_str().unwrap();
    for (name, body) in [
        ("neg.toml", "arrival_margin_m = -0.1\n"),
        ("wide.toml", "goal_radius_m = 2.0\narrival_margin_m = 2.0\n"),
        ("nan.toml", "arrival_margin_m = nan\n"),
    ] {
        let cfg = write(dir.path(), name, body);
        expect_usage_error(
            &["eval", "--env-config", &cfg, "--json", json],
            &["env.arrival_margin_m", name],
        );
    }
}

#[test]
fn an_env_config_file_changes_the_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let short = write(dir.path(), "short.toml", "max_time_s = 5.0\n");
    let o = navbridge(&[
        "eval",
        "--controller",
        "reactive",
        "--env-config",
        &short,
        "--envs",
        "I",
        "--episodes",
        "4",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Five seconds are too short for any mission of 150 m or more.
    assert_eq!(v["envs"][0]["trapped_rate"], 1.0);
    assert_eq!(v["envs"][0]["mean_steps"], 5.0);
}

#[test]
fn eval_flies_the_bundled_policy_by_default() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let o = navbridge(&[
        "eval",
        "--envs",
        "I",
        "--episodes",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("controller: frsvg0"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["algo"], "frsvg0");
    assert_eq!(v["policy"], "policies/frsvg0.safetensors");
}

/// The bundled policy is built into the binary: `eval` flies it from a
/// directory without `policies/`, with the same numbers as the file.
#[test]
fn the_bundled_policy_flies_from_any_directory() {
    let dir = tempfile::tempdir().unwrap();
    let run = |cwd: &Path, extra: &[&str]| {
        let json = dir.path().join(format!("r{}.json", extra.len()));
        let o = Command::new(env!("CARGO_BIN_EXE_navbridge"))
            .current_dir(cwd)
            .args(["eval", "--envs", "IV", "--episodes", "2", "--json"])
            .arg(&json)
            .args(extra)
            .output()
            .expect("the binary runs");
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read(&json).unwrap()
    };
    let built_in = run(dir.path(), &[]);
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/frsvg0.safetensors");
    let from_file = run(
        Path::new(env!("CARGO_MANIFEST_DIR")),
        &["--policy", "policies/frsvg0.safetensors"],
    );
    assert!(file.exists());
    assert_eq!(built_in, from_file);
}

#[test]
fn a_policy_refuses_an_env_it_was_not_made_for() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    let json = json.to_str().unwrap();
    let slow = write(dir.path(), "slow.toml", "dt_s = 0.5\n");
    // The bundled default and a named file alike.
    expect_usage_error(
        &["eval", "--env-config", &slow, "--json", json],
        &["--policy", "frsvg0.safetensors", "dt_s"],
    );
    expect_usage_error(
        &[
            "eval",
            "--policy",
            "policies/ddpg.safetensors",
            "--config",
            &slow,
            "--json",
            json,
        ],
        &["--policy", "ddpg.safetensors", "dt_s"],
    );
}

#[test]
fn a_rejected_eval_leaves_no_json_behind() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("r.json");
    // --threads is checked after the report's path.
    expect_usage_error(
        &[
            "eval",
            "--controller",
            "reactive",
            "--threads",
            "0",
            "--json",
            json.to_str().unwrap(),
        ],
        &["--threads"],
    );
    assert!(!json.exists(), "an empty report was left behind");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

#[test]
fn scenarios_with_one_name_stay_separate_rows() {
    let dir = tempfile::tempdir().unwrap();
    let short = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/short.toml"
    ))
    .unwrap();
    let a = write(dir.path(), "a.toml", &short);
    let b = write(
        dir.path(),
        "b.toml",
        &short.replacen("per_km2 = 400.0", "per_km2 = 800.0", 1),
    );
    let json = dir.path().join("r.json");
    let o = navbridge(&[
        "eval",
        "--controller",
        "reactive",
        "--scenario",
        &a,
        "--scenario",
        &b,
        "--episodes",
        "2",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let envs = v["envs"].as_array().unwrap();
    assert_eq!(envs.len(), 2);
    for row in envs {
        assert_eq!(row["env"], "short");
        assert_eq!(row["episodes"], 2, "rows merged by name: {row}");
    }
    assert_eq!(v["average"]["episodes"], 4);
}

#[test]
fn record_in_card_records_how_it_evaluated() {
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for ext in ["safetensors", "json"] {
        std::fs::copy(
            root.join(format!("policies/frsvg0.{ext}")),
            dir.path().join(format!("p.{ext}")),
        )
        .unwrap();
    }
    let short = write(dir.path(), "short.toml", "max_time_s = 8.0\n");
    let json = dir.path().join("r.json");
    let o = navbridge(&[
        "eval",
        "--policy",
        dir.path().join("p.safetensors").to_str().unwrap(),
        "--record-in-card",
        "--envs",
        "II",
        "--episodes",
        "2",
        "--seed",
        "5",
        "--density",
        "0.5",
        "--scale",
        "0.75",
        "--execution",
        "sample",
        "--env-config",
        &short,
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let card: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("p.json")).unwrap()).unwrap();
    let e = &card["evaluation"];
    assert_eq!(e["seed"], 5);
    let setup = &e["setup"];
    assert_eq!(setup["density"], 0.5, "{e}");
    assert_eq!(setup["scale"], 0.75);
    assert_eq!(setup["execution"], "sample");
    assert_eq!(setup["env"]["max_time_s"], 8.0);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        report["time_limit_s"], 8.0,
        "a smaller world keeps its limit"
    );
    // The card still loads.
    let again = navbridge(&[
        "eval",
        "--policy",
        dir.path().join("p.safetensors").to_str().unwrap(),
        "--envs",
        "II",
        "--episodes",
        "1",
        "--env-config",
        &short,
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(again.status.success(), "{}", stderr(&again));
}

#[test]
fn train_flags_are_typed() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out = out.to_str().unwrap();
    expect_usage_error(
        &["train", "--algo", "sac", "--out", out],
        &["--algo", "sac"],
    );
    let typo = write(dir.path(), "t.toml", "episodez = 3\n");
    for flag in ["--train-config", "--config"] {
        expect_usage_error(
            &["train", "--algo", "frsvg0", flag, &typo, "--out", out],
            &["t.toml", "episodez"],
        );
    }
    // A scenario file to train on that is not there, or not a scenario.
    expect_usage_error(
        &[
            "train",
            "--algo",
            "frsvg0",
            "--scenario",
            "no/such.toml",
            "--out",
            out,
        ],
        &["no/such.toml"],
    );
    let listed = write(dir.path(), "s.toml", "scenarios = [\"no/such.toml\"]\n");
    expect_usage_error(
        &[
            "train", "--algo", "frsvg0", "--config", &listed, "--out", out,
        ],
        &["no/such.toml"],
    );
    expect_usage_error(
        &[
            "train",
            "--algo",
            "frsvg0",
            "--scenario",
            &typo,
            "--out",
            out,
        ],
        &["t.toml"],
    );
}

/// The oracle flies in `eval` and reports path efficiency and altitudes;
/// it refuses the places it has no map, and an unsolvable scenario file is
/// bad input that names the file and the field.
#[test]
fn the_oracle_flies_in_eval_only_and_unsolvable_scenarios_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("oracle.json");
    let json = json.to_str().unwrap();
    let o = navbridge(&[
        "eval",
        "--controller",
        "oracle",
        "--envs",
        "I",
        "--episodes",
        "3",
        "--json",
        json,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("controller: oracle") && out.contains("efficiency"),
        "{out}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    let row = &r["envs"][0];
    assert_eq!(row["success_rate"], 1.0, "{r}");
    let eff = row["path_efficiency"].as_f64().unwrap();
    assert!(
        eff > 0.9 && eff < 1.05,
        "the oracle flies its own path: {eff}"
    );
    let med = row["altitude_median_m"].as_f64().unwrap();
    assert!((3.0..=20.0).contains(&med), "{med}");
    assert!(row["altitude_p95_m"].as_f64().unwrap() >= med);
    expect_usage_error(
        &[
            "eval",
            "--controller",
            "oracle",
            "--policy",
            "p.safetensors",
            "--json",
            json,
        ],
        &["--policy", "oracle"],
    );
    expect_usage_error(
        &["demo", "--controller", "oracle"],
        &["--controller", "oracle"],
    );
    expect_usage_error(
        &[
            "fly",
            "--controller",
            "oracle",
            "--connect",
            "udpout:127.0.0.1:9",
            "--goal",
            "10,0,5",
        ],
        &["--controller", "oracle"],
    );
    expect_usage_error(
        &[
            "eval",
            "--controller",
            "reactive",
            "--scenario",
            "tests/data/unsolvable.toml",
            "--episodes",
            "1",
            "--no-efficiency",
            "--json",
            json,
        ],
        &["tests/data/unsolvable.toml", "mission.solvable"],
    );
}

/// Eval seed 7's first four ENV-IV missions for the mapper-loop: the
/// fourth starts in a courtyard whose gate it does not find on its ranges.
const COURTYARD_MISSIONS: [&str; 6] = [
    "--envs",
    "IV",
    "--episodes",
    "4",
    "--controller",
    "mapper-loop",
];

/// `--known-buildings` shows the mapper each episode's buildings: the
/// report says so, and the courtyard mission it is trapped in without
/// (ENV-IV's fourth on seed 7) is flown. A prior map file that `sitl`
/// writes holds its mission's buildings in the local frame (the start, the
/// origin, in none of them); a bad one stops `fly` with exit 2, naming the
/// building, before it connects, and `sitl` refuses a path it cannot write.
#[test]
fn known_buildings_are_recorded_free_a_courtyard_and_a_bad_prior_map_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let missions = COURTYARD_MISSIONS;
    let (_, plain) = eval_px4_like(dir.path(), "plain.json", &missions, &[]);
    assert!(plain.get("known_buildings").is_none());
    let (_, known) = eval_px4_like(dir.path(), "known.json", &missions, &["--known-buildings"]);
    assert_eq!(known["known_buildings"], true);
    let rate = |r: &serde_json::Value, k: &str| r["average"][k].as_f64().unwrap();
    assert_eq!(rate(&plain, "trapped_rate"), 0.25, "{plain}");
    assert_eq!(rate(&known, "success_rate"), 1.0, "{known}");

    let prior = dir.path().join("prior.json");
    let o = navbridge(&[
        "sitl",
        "--env",
        "IV",
        "--seed",
        "3",
        "--mavlink",
        "udpout:127.0.0.1:9",
        "--duration",
        "0.2",
        "--prior-map",
        prior.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let map = navbridge::prior::PriorMap::load(&prior).unwrap();
    assert!(
        map.buildings.len() > 100,
        "{} buildings",
        map.buildings.len()
    );
    // The start (the local origin) and the goal keep the missions' 3 m of
    // clearance from every building: in another frame they would not.
    let out = String::from_utf8_lossy(&o.stdout);
    let goal: Vec<f32> = out
        .split("--goal ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .expect("a fly with: line")
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    for p in [[0.0, 0.0], [goal[0], goal[1]]] {
        for k in 0..16 {
            let a = k as f32 * std::f32::consts::TAU / 16.0;
            let q = [p[0] + 2.5 * a.cos(), p[1] + 2.5 * a.sin()];
            assert!(
                !map.buildings.iter().any(|b| b.contains(q)),
                "{q:?} in a building"
            );
        }
    }

    let bad = write(
        dir.path(),
        "bad.json",
        r#"{"buildings": [{"footprint": [[0, 0], [10, 0], [10, 10]]}, {"footprint": [[0, 0], [1, 1]]}]}"#,
    );
    let bad_geojson = write(
        dir.path(),
        "bad.geojson",
        r#"{"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [[[8.5, 47.3], [8.6, 95.0], [8.6, 47.4], [8.5, 47.3]]]}}"#,
    );
    let fly = ["fly", "--connect", "udpout:127.0.0.1:9", "--goal", "10,0,5"];
    for (file, needles) in [
        (
            bad.as_str(),
            &["bad.json", "buildings[1].footprint", "2 corners"][..],
        ),
        (
            bad_geojson.as_str(),
            &[
                "bad.geojson",
                "geometry.coordinates[0][1]",
                "[longitude, latitude]",
            ][..],
        ),
        ("no/such/prior.json", &["no/such/prior.json"][..]),
    ] {
        let mut args = fly.to_vec();
        args.extend(["--prior-map", file]);
        expect_usage_error(&args, needles);
    }
    expect_usage_error(
        &[
            "sitl",
            "--env",
            "IV",
            "--prior-map",
            "no/such/dir/prior.json",
            "--duration",
            "0.2",
        ],
        &["no/such/dir/prior.json"],
    );
}

/// A map with every building missing is no map: the courtyard mission is
/// trapped again, and the report records how wrong the map was; one 5 m
/// off is moved to the walls seen and frees it. A map
/// offset by 5 m written by `sitl` keeps every building's shape, moved by
/// the same 5 m; out-of-range or orphaned error flags exit 2 naming them.
#[test]
fn a_wrong_prior_map_is_recorded_flown_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let missions = [&COURTYARD_MISSIONS[..], &["--known-buildings"]].concat();
    let (_, none) = eval_px4_like(
        dir.path(),
        "none.json",
        &missions,
        &["--prior-missing", "1"],
    );
    assert_eq!(none["prior_error"]["missing"], 1.0, "{none}");
    assert_eq!(
        none["average"]["trapped_rate"].as_f64(),
        Some(0.25),
        "{none}"
    );
    // 5 m off, the map lies across the courtyard's gate until the mapper
    // moves it to the walls it sees (prior::align): before it did, this
    // mission was trapped.
    let (_, off) = eval_px4_like(dir.path(), "off.json", &missions, &["--prior-offset", "5"]);
    assert_eq!(off["prior_error"]["offset_m"], 5.0, "{off}");
    assert_eq!(off["average"]["success_rate"].as_f64(), Some(1.0), "{off}");

    let sitl_map = |name: &str, extra: &[&str]| {
        let path = dir.path().join(name);
        let mut args = vec!["sitl", "--env", "IV", "--seed", "3", "--mavlink"];
        args.extend(["udpout:127.0.0.1:9", "--duration", "0.2", "--prior-map"]);
        args.push(path.to_str().unwrap());
        args.extend_from_slice(extra);
        let o = navbridge(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        navbridge::prior::PriorMap::load(&path).unwrap()
    };
    let exact = sitl_map("exact.json", &[]);
    let off = sitl_map("off.json", &["--prior-offset", "5"]);
    assert_eq!(exact.buildings.len(), off.buildings.len());
    let shift = |i: usize, k: usize| {
        let (p, q) = (
            off.buildings[i].footprint[k],
            exact.buildings[i].footprint[k],
        );
        [p[0] - q[0], p[1] - q[1]]
    };
    let d = shift(0, 0);
    assert!((d[0].hypot(d[1]) - 5.0).abs() < 1e-3, "{d:?}");
    for i in 0..exact.buildings.len() {
        for k in 0..exact.buildings[i].footprint.len() {
            let s = shift(i, k);
            assert!((s[0] - d[0]).abs() < 1e-3 && (s[1] - d[1]).abs() < 1e-3);
        }
    }

    let json = dir.path().join("x.json");
    let mut eval = vec!["eval", "--json", json.to_str().unwrap()];
    eval.extend(["--envs", "IV", "--episodes", "1", "--controller"]);
    for (extra, needles) in [
        (
            &["mapper-loop", "--prior-offset", "2"][..],
            &["--prior-offset", "needs --known-buildings"][..],
        ),
        (
            &["mapper-loop", "--known-buildings", "--prior-offset", "-1"],
            &["--prior-offset", "-1 m is outside [0, 50]"],
        ),
        (
            &["mapper-loop", "--known-buildings", "--prior-missing", "1.5"],
            &["--prior-missing", "1.5 is outside [0, 1]"],
        ),
    ] {
        let mut args = eval.to_vec();
        args.extend_from_slice(extra);
        expect_usage_error(&args, needles);
    }
    expect_usage_error(
        &[
            "sitl",
            "--env",
            "IV",
            "--prior-missing",
            "0.5",
            "--duration",
            "0.2",
        ],
        &["--prior-missing", "needs --prior-map"],
    );
}

/// `--guide` needs `--escape` (exit 2 on every command that flies), and
/// a guided run's report and controller name say so.
#[test]
fn the_guide_needs_the_escape_and_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("x.json");
    let json = json.to_str().unwrap();
    let to = "udpout:127.0.0.1:9";
    for cmd in [
        &["eval", "--json", json][..],
        &["fly", "--connect", to, "--goal", "10,0,5"],
        &["demo"],
        &["serve", "--connect", to],
    ] {
        let mut args = cmd.to_vec();
        args.push("--guide");
        expect_usage_error(&args, &["--guide", "--escape"]);
    }
    let missions = ["--envs", "III", "--episodes", "2"];
    let (out, guided) = eval_px4_like(
        dir.path(),
        "guided.json",
        &missions,
        &["--escape", "--guide"],
    );
    assert!(out.contains("+escape+guide"), "{out}");
    assert_eq!(guided["guided"], true);
    let (_, escaped) = eval_px4_like(dir.path(), "escaped.json", &missions, &["--escape"]);
    assert!(escaped.get("guided").is_none());
}
