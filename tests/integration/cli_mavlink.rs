//! The `sitl`, `fly` and `demo` commands as processes: bad input exits 2
//! with a message; SIGTERM during a flight leaves the vehicle holding and
//! exits 0. Deadlines only guard against hangs.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn navbridge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the binary runs")
}

fn expect_usage_error(args: &[&str], needles: &[&str]) {
    let o = navbridge(args);
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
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
fn fly_refuses_bad_input() {
    expect_usage_error(
        &["fly", "--connect", "bogus", "--goal", "1,2,3"],
        &["connection address"],
    );
    expect_usage_error(
        &["fly", "--connect", "udpin:0.0.0.0:99999", "--goal", "1,2,3"],
        &["port"],
    );
    expect_usage_error(
        &[
            "fly",
            "--connect",
            "serial:/dev/ttyS0:fast",
            "--goal",
            "1,2,3",
        ],
        &["baud"],
    );
    expect_usage_error(&["fly", "--goal", "1,2"], &["--goal", "3 comma-separated"]);
    expect_usage_error(
        &["fly", "--goal", "1,x,3"],
        &["--goal", "not a finite number"],
    );
    expect_usage_error(&["fly"], &["a goal is needed"]);
    expect_usage_error(
        &["fly", "--goal", "1,2,3", "--goal-global", "47,8,10"],
        &["not both"],
    );
    expect_usage_error(&["fly", "--goal-global", "95,8,10"], &["--goal-global"]);
    expect_usage_error(
        &["fly", "--goal", "1,2,3", "--takeoff-alt", "-4"],
        &["--takeoff-alt"],
    );
    expect_usage_error(
        &["fly", "--goal", "1,2,3", "--setpoint-hz", "5"],
        &["--setpoint-hz"],
    );
    expect_usage_error(
        &["fly", "--goal", "1,2,3", "--max-time", "0"],
        &["--max-time"],
    );
    expect_usage_error(
        &["fly", "--goal", "1,2,3", "--no-progress-after", "-5"],
        &["--no-progress-after"],
    );
    for margin in ["-0.1", "2", "NaN"] {
        expect_usage_error(
            &["fly", "--goal", "1,2,3", "--arrival-margin", margin],
            &["--arrival-margin", "goal radius (2 m)"],
        );
        expect_usage_error(
            &["serve", "--arrival-margin", margin],
            &["--arrival-margin", "goal radius (2 m)"],
        );
    }
    // The default margin (0.5 m) does not fit inside a smaller goal radius.
    let small = tempfile::tempdir().unwrap();
    let env = small.path().join("env.toml");
    std::fs::write(&env, "goal_radius_m = 0.4\n").unwrap();
    let env = env.to_str().unwrap();
    expect_usage_error(
        &["fly", "--goal", "1,2,3", "--env-config", env],
        &["--arrival-margin", "goal radius (0.4 m)"],
    );
    expect_usage_error(
        &["serve", "--env-config", env],
        &["--arrival-margin", "goal radius (0.4 m)"],
    );
    expect_usage_error(
        &["serve", "--prior-map", "no/such/city.geojson"],
        &["no/such/city.geojson"],
    );
    // One episode or a seed to start from, not both.
    expect_usage_error(
        &["sitl", "--seed", "1", "--episode-seed", "7"],
        &["--episode-seed", "--seed"],
    );
    expect_usage_error(
        &["fly", "--goal", "1,2,3", "--controller", "magic"],
        &["--controller", "magic"],
    );
    // A corrupt policy is refused before any connection is made.
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("bad.safetensors");
    std::fs::write(&weights, b"not weights").unwrap();
    std::fs::write(dir.path().join("bad.json"), b"{ not json").unwrap();
    expect_usage_error(
        &[
            "fly",
            "--goal",
            "1,2,3",
            "--policy",
            weights.to_str().unwrap(),
        ],
        &["bad.json", "not a policy card"],
    );
    expect_usage_error(
        &[
            "fly",
            "--goal",
            "1,2,3",
            "--record",
            "/nonexistent-dir/x.tlog",
        ],
        &["/nonexistent-dir/x.tlog"],
    );
}

#[test]
fn fly_checks_its_controller_and_outputs_before_connecting() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("f.json");
    let json = json.to_str().unwrap();
    // A rejected flag after --json leaves no empty report behind.
    expect_usage_error(
        &[
            "fly",
            "--goal",
            "1,2,3",
            "--json",
            json,
            "--setpoint-hz",
            "5",
        ],
        &["--setpoint-hz"],
    );
    assert!(!Path::new(json).exists(), "an empty report was left behind");
    // The default controller is the bundled policy, which refuses other
    // episode rules; --config still means --env-config.
    let slow = dir.path().join("slow.toml");
    std::fs::write(&slow, "dt_s = 0.5\n").unwrap();
    for flag in ["--env-config", "--config"] {
        expect_usage_error(
            &["fly", "--goal", "1,2,3", flag, slow.to_str().unwrap()],
            &["--policy", "frsvg0.safetensors", "dt_s"],
        );
    }
    expect_usage_error(
        &["fly", "--goal", "1,2,3", "--controller", "policy"],
        &["--controller", "--policy FILE"],
    );
}

#[test]
fn sitl_and_demo_refuse_bad_input() {
    expect_usage_error(&["sitl", "--autopilot", "inav"], &["--autopilot", "inav"]);
    // Every transport is an endpoint now (tests/integration/tcp_serial.rs); a bad one
    // is still named.
    expect_usage_error(
        &["sitl", "--mavlink", "serial:/dev/ttyUSB0:fast"],
        &["serial:/dev/ttyUSB0:fast", "baud"],
    );
    expect_usage_error(
        &["sitl", "--mavlink", "udpout:nowhere"],
        &["connection address"],
    );
    expect_usage_error(&["sitl", "--loss", "1.5"], &["--loss"]);
    for bad in ["5", "-1,4", "5,0", "5,nan", "a,b"] {
        expect_usage_error(
            &["sitl", "--estimator-outage", bad],
            &["--estimator-outage"],
        );
    }
    expect_usage_error(&["sitl", "--speed", "0"], &["--speed"]);
    expect_usage_error(&["sitl", "--response", "springy"], &["--response"]);
    expect_usage_error(&["sitl", "--home", "47,8"], &["--home"]);
    expect_usage_error(&["sitl", "--env", "IX"], &["IX"]);
    // Every accepted spelling parses (the flag after it is what fails).
    for a in ["px4", "PX4", "ardupilot", "ArduPilot", "apm", "arducopter"] {
        expect_usage_error(&["sitl", "--autopilot", a, "--speed", "0"], &["--speed"]);
    }
    expect_usage_error(&["sitl", "--response", "lag", "--speed", "0"], &["--speed"]);
    expect_usage_error(&["demo", "--autopilot", "inav"], &["--autopilot", "inav"]);
    expect_usage_error(&["demo", "--env", "V"], &["V"]);
    expect_usage_error(
        &["demo", "--policy", "nope.safetensors"],
        &["nope.json", "No such file"],
    );
}

/// Reads lines from `r` until one contains `needle`.
fn line_with(r: &mut impl BufRead, needle: &str) -> String {
    let mut line = String::new();
    loop {
        line.clear();
        assert!(r.read_line(&mut line).unwrap() > 0, "EOF before {needle:?}");
        if line.contains(needle) {
            return line;
        }
    }
}

#[test]
fn sigterm_leaves_the_vehicle_holding_and_exits_0() {
    let mut sitl = Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args([
            "sitl",
            "--seed",
            "1",
            "--speed",
            "4",
            "--mavlink",
            "udpin:127.0.0.1:0",
            "--duration",
            "120",
        ])
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(sitl.stdout.take().unwrap());
    let fly_args = line_with(&mut out, "fly with:");
    let fly_args: Vec<String> = fly_args
        .split("fly with:")
        .nth(1)
        .unwrap()
        .split_whitespace()
        .map(String::from)
        .collect();
    let addr = line_with(&mut out, "SITL (system 1, component 1) on");
    let addr = addr.trim().rsplit(' ').next().unwrap().to_string();
    let mut err = BufReader::new(sitl.stderr.take().unwrap());
    let mut fly = Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args([
            "fly",
            "--connect",
            &format!("udpout:{addr}"),
            "--time-scale",
            "4",
            "--controller",
            "reactive",
        ])
        .args(&fly_args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait until the SITL says the bridge took OFFBOARD, then SIGTERM the bridge.
    line_with(&mut err, "Mode OFFBOARD");
    std::thread::sleep(Duration::from_millis(500));
    let pid = fly.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let deadline = Instant::now() + Duration::from_secs(30);
    let status = loop {
        if let Some(s) = fly.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "the bridge did not exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut report = String::new();
    std::io::Read::read_to_string(&mut fly.stdout.take().unwrap(), &mut report).unwrap();
    assert_eq!(status.code(), Some(0), "{report}");
    assert!(report.contains("outcome: interrupted"), "{report}");
    // The SITL switched to HOLD at the bridge's request.
    line_with(&mut err, "Mode HOLD");
    let _ = sitl.kill();
    let _ = sitl.wait();
}

#[test]
fn the_demo_succeeds_with_the_reactive_controller() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("demo.png");
    // The default mission (seed 1) on the sparse ENV-I, which the reactive
    // controller flies (the recalibrated ENV-I traps it in about a third of
    // its missions); the controller named because the default is the
    // bundled policy.
    let out = demo_succeeds(&[
        "--controller",
        "reactive",
        "--scenario",
        concat!(env!("CARGO_MANIFEST_DIR"), "/sitl/sparse/env-i.toml"),
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(out.contains("controller: reactive"), "{out}");
    assert!(
        out.contains("demo: SUCCESS") && out.contains("goal reached"),
        "{out}"
    );
    assert!(std::fs::metadata(&png).unwrap().len() > 10_000);
}

/// `navbridge demo ARGS`, asserted to exit 0: its standard output.
fn demo_succeeds(args: &[&str]) -> String {
    let o = navbridge(&[&["demo"], args].concat());
    let out = String::from_utf8_lossy(&o.stdout).into_owned();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

/// `--escape` flies over MAVLink as in `eval`: the bundled policy with the
/// mapper beside it, its map placed by the telemetry's pose, flies the
/// default mission to the goal.
#[test]
fn the_demo_flies_the_escape_over_the_wire() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("demo.png");
    let out = demo_succeeds(&["--escape", "--png", png.to_str().unwrap()]);
    assert!(
        out.contains("controller: frsvg0") && out.contains("+escape"),
        "{out}"
    );
    assert!(out.contains("demo: SUCCESS"), "{out}");
}

#[test]
fn the_default_demo_flies_the_bundled_policy() {
    // README's main job: no flags but the picture's path.
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("demo.png");
    let out = demo_succeeds(&["--png", png.to_str().unwrap()]);
    assert!(out.contains("controller: frsvg0"), "{out}");
    assert!(out.contains("demo: SUCCESS"), "{out}");
    assert!(png.exists());
}

/// `demo --known-buildings` hands the mission's buildings to the bridge,
/// which shows them to the mapper-loop before it flies an ENV-IV mission.
#[test]
fn the_demo_shows_the_buildings_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("demo.png");
    let o = Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(["demo", "--env", "IV", "--controller", "mapper-loop"])
        .args(["--known-buildings", "--png", png.to_str().unwrap()])
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert_eq!(o.status.code(), Some(0), "{out}\n{err}");
    let shown: usize = err
        .split("prior map: ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no prior map in the log: {err}"));
    assert!(shown > 100, "{shown} buildings");
    assert!(out.contains("demo: SUCCESS"), "{out}");
}

/// A SITL serving ENV-IV's mission of seed 3 about `home`, and the
/// `fly with:` arguments and address it prints.
fn sitl_at(home: &str) -> (std::process::Child, Vec<String>, String) {
    let mut sitl = Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(["sitl", "--env", "IV", "--seed", "3", "--speed", "4"])
        .args(["--mavlink", "udpin:127.0.0.1:0", "--duration", "120"])
        .args(["--home", home])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(sitl.stdout.take().unwrap());
    let fly_args = line_with(&mut out, "fly with:");
    let fly_args = fly_args.split("fly with:").nth(1).unwrap();
    let fly_args = fly_args.split_whitespace().map(String::from).collect();
    let addr = line_with(&mut out, "SITL (system 1, component 1) on");
    let addr = addr.trim().rsplit(' ').next().unwrap().to_string();
    std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
    (sitl, fly_args, addr)
}

/// `fly` against `addr` with the prior map `prior`, its stderr piped.
fn fly_with_prior(addr: &str, fly_args: &[String], prior: &Path) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(["fly", "--connect", &format!("udpout:{addr}")])
        .args(["--time-scale", "4", "--controller", "mapper-loop"])
        .args(["--prior-map", prior.to_str().unwrap()])
        .args(fly_args)
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The buildings that `sitl` writes as GeoJSON in longitude and latitude
/// are placed by `fly` about the HOME_POSITION it hears where the local
/// file of the same mission puts them (to the centimetre); about the home
/// of a SITL 111 km north the map is refused, exit 2, before take-off.
#[test]
fn a_geojson_prior_map_is_placed_about_the_home_the_bridge_hears() {
    const HOME: &str = "47.397742,8.545594,488";
    let dir = tempfile::tempdir().unwrap();
    let (local, global) = (dir.path().join("p.json"), dir.path().join("p.geojson"));
    for p in [&local, &global] {
        let o = navbridge(&[
            "sitl",
            "--env",
            "IV",
            "--seed",
            "3",
            "--home",
            HOME,
            "--mavlink",
            "udpout:127.0.0.1:9",
            "--duration",
            "0.2",
            "--prior-map",
            p.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let expected = navbridge::prior::PriorMap::load(&local)
        .unwrap()
        .nearest_m();

    let (mut sitl, fly_args, addr) = sitl_at(HOME);
    let mut fly = fly_with_prior(&addr, &fly_args, &global);
    let mut err = BufReader::new(fly.stderr.take().unwrap());
    let line = line_with(&mut err, "prior map placed about home");
    let _ = fly.kill();
    let _ = fly.wait();
    let _ = sitl.kill();
    let _ = sitl.wait();
    let nearest: f32 = line
        .split("the nearest ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(
        (nearest - expected).abs() < 0.02,
        "{nearest} m against {expected} m: {line}"
    );

    let (mut far, fly_args, addr) = sitl_at("48.397742,8.545594,488");
    let mut fly = fly_with_prior(&addr, &fly_args, &global);
    let mut text = String::new();
    std::io::Read::read_to_string(&mut fly.stderr.take().unwrap(), &mut text).unwrap();
    let status = fly.wait().unwrap();
    let _ = far.kill();
    let _ = far.wait();
    assert_eq!(status.code(), Some(2), "{text}");
    assert!(
        text.contains("p.geojson") && text.contains("km from the vehicle's home"),
        "{text}"
    );
}
