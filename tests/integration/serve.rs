//! `navbridge serve` as a process against in-process SITLs over real UDP.
//! The soak: one daemon flies 20 consecutive missions (MISSION_START from
//! a ground station, routed by the SITL) against one SITL configuration
//! that is stopped and started again between missions, so each mission
//! follows a link drop and a reconnection; its RSS (from /proc) after
//! mission 2 and after mission 20 may differ by less than [`RSS_GROWTH_KIB`].
//! On the way: readiness and watchdog over a real NOTIFY_SOCKET datagram
//! socket, a goal refused from an unlisted ground station, SIGHUP with a
//! broken policy file refused (the old one keeps flying) and with a good
//! one accepted, and SIGTERM ending it with exit 0. Then a mission
//! uploaded to the SITL and started by a second allowed ground station, and
//! a goal (DO_REPOSITION) flown from the ground, status lines in a file.

use crate::support;

use std::io::{BufRead, BufReader};
use std::os::unix::net::UnixDatagram;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use navbridge::link::dialect::{MavCmd, MavResult};
use navbridge::link::Flavour;
use support::{ack_of, to_bridge, write_plan, Gcs, RunningSitl};

/// Simulated seconds per wall second for the SITL and the daemon.
const SPEED: f32 = 20.0;
/// Missions flown by one daemon.
const MISSIONS: u64 = 20;
/// The largest RSS growth allowed between mission 2 and mission 20, KiB.
const RSS_GROWTH_KIB: u64 = 4096;

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// VmRSS of `pid`, KiB.
fn rss_kib(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = s.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// The daemon's status lines, parsed, as they come.
struct Daemon {
    child: Child,
    lines: tokio::sync::mpsc::UnboundedReceiver<serde_json::Value>,
}

impl Daemon {
    /// The next status line whose state is `state` (guarded against hangs).
    async fn next(&mut self, state: &str) -> serde_json::Value {
        loop {
            let v = tokio::time::timeout(Duration::from_secs(120), self.lines.recv())
                .await
                .unwrap_or_else(|_| panic!("no status line {state:?}"))
                .expect("the daemon runs");
            if v["state"] == state {
                return v;
            }
        }
    }

    fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .args([sig, &self.child.id().to_string()])
            .status()
            .unwrap()
            .success();
        assert!(ok);
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `serve ARGS`, with the watchdogs of a SITL at `SPEED` (vehicle time,
/// and loose enough for a loaded machine).
fn start_daemon(args: &[String], notify: &std::path::Path) -> Daemon {
    let mut child = Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .arg("serve")
        .args(args)
        .args([
            "--time-scale",
            &SPEED.to_string(),
            "--heartbeat-timeout",
            "8",
        ])
        .args(["--stale-ranges-ms", "2000", "--trapped-after", "180"])
        .env("NOTIFY_SOCKET", notify)
        .env("WATCHDOG_USEC", "200000")
        .env(
            "RUST_LOG",
            std::env::var("SERVE_LOG").unwrap_or("warn".into()),
        )
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let (tx, lines) = tokio::sync::mpsc::unbounded_channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if let Ok(v) = serde_json::from_str(&line) {
                if tx.send(v).is_err() {
                    return;
                }
            }
        }
    });
    Daemon { child, lines }
}

/// Reads every datagram that reaches `sock`, as systemd does; what came
/// so far is in the returned list.
fn drain(sock: UnixDatagram) -> std::sync::Arc<std::sync::Mutex<Vec<String>>> {
    let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let out = std::sync::Arc::clone(&got);
    std::thread::spawn(move || {
        let mut buf = [0u8; 512];
        while let Ok(n) = sock.recv(&mut buf) {
            out.lock()
                .unwrap()
                .push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    });
    got
}

/// Whether `want` was among the notifications.
fn notified(got: &std::sync::Mutex<Vec<String>>, want: &str) -> bool {
    got.lock().unwrap().iter().any(|d| d == want)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_missions_with_link_drops_reloads_and_flat_memory() {
    let dir = tempfile::tempdir().unwrap();
    let notify_path = dir.path().join("notify");
    let notify = drain(UnixDatagram::bind(&notify_path).unwrap());
    let policy = dir.path().join("frsvg0.safetensors");
    for ext in ["safetensors", "json"] {
        let from = concat!(env!("CARGO_MANIFEST_DIR"), "/policies/frsvg0.");
        std::fs::copy(
            format!("{from}{ext}"),
            dir.path().join(format!("frsvg0.{ext}")),
        )
        .unwrap();
    }
    let good_policy = std::fs::read(&policy).unwrap();
    let port = free_udp_port();
    let gcs = Gcs::bind().await;
    let endpoints = [format!("udpout:127.0.0.1:{port}"), gcs.endpoint()];
    let sitl = RunningSitl::start(Flavour::Px4, SPEED, &endpoints).await;
    let plan = write_plan(dir.path(), Flavour::Px4, &sitl.mission, 0.0, 21);
    let args: Vec<String> = [
        "--connect",
        &format!("udpin:127.0.0.1:{port}"),
        "--mission",
        plan.to_str().unwrap(),
        "--policy",
        policy.to_str().unwrap(),
        "--backoff-max",
        "2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut daemon = start_daemon(&args, &notify_path);
    let mut sitl = Some(sitl);
    let mut rss = Vec::new();
    for n in 1..=MISSIONS {
        let s = match sitl.take() {
            Some(s) => s,
            None => {
                gcs.forget_peer();
                RunningSitl::start(Flavour::Px4, SPEED, &endpoints).await
            }
        };
        daemon.next("idle").await;
        if n == 1 {
            assert!(notified(&notify, "READY=1"));
            // A goal from an unlisted ground station is refused.
            gcs.clear();
            gcs.send_as(
                77,
                &to_bridge(
                    MavCmd::MAV_CMD_DO_REPOSITION,
                    [-1.0, 1.0, 0.0, f32::NAN, 47.4, 8.5, 5.0],
                ),
            )
            .await;
            let r = gcs
                .wait_for(ack_of(MavCmd::MAV_CMD_DO_REPOSITION, 191))
                .await;
            assert_eq!(r, MavResult::MAV_RESULT_DENIED);
        }
        if n == 5 {
            std::fs::write(&policy, b"not a policy").unwrap();
            daemon.signal("-HUP");
            let v = daemon.next("reload_refused").await;
            assert!(v["detail"].as_str().unwrap().contains("frsvg0"), "{v}");
        }
        if n == 6 {
            std::fs::write(&policy, &good_policy).unwrap();
            daemon.signal("-HUP");
            daemon.next("reloaded").await;
        }
        gcs.clear();
        gcs.send_as(255, &to_bridge(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]))
            .await;
        let r = gcs
            .wait_for(ack_of(MavCmd::MAV_CMD_MISSION_START, 191))
            .await;
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
        daemon.next("flying").await;
        let done = daemon.next("idle").await;
        assert_eq!(done["flights"], n, "{done}");
        assert_eq!(done["outcome"], "success", "mission {n}: {done}");
        if n == 2 || n == MISSIONS {
            rss.push(rss_kib(daemon.child.id()));
        }
        let mut s = s;
        s.until(|st| !st.armed).await;
        let report = s.stop().await;
        assert!(
            report.reached_goal && report.collision.is_none(),
            "mission {n}: {report:?}"
        );
        if n < MISSIONS {
            let lost = daemon.next("link_lost").await;
            assert!(
                lost["detail"].as_str().unwrap().contains("silent"),
                "{lost}"
            );
        }
    }
    assert!(notified(&notify, "WATCHDOG=1"), "watchdog pings");
    let (at2, at20) = (rss[0], rss[1]);
    eprintln!("serve RSS: after mission 2 {at2} KiB, after mission {MISSIONS} {at20} KiB");
    assert!(
        at20 < at2 + RSS_GROWTH_KIB,
        "RSS grew from {at2} to {at20} KiB"
    );
    daemon.signal("-TERM");
    daemon.next("stopping").await;
    let status = daemon.child.wait().unwrap();
    assert!(status.success(), "{status}");
    assert!(notified(&notify, "STOPPING=1"));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serve_flies_an_uploaded_mission_then_a_goal_from_the_ground_station() {
    let dir = tempfile::tempdir().unwrap();
    let notify_path = dir.path().join("notify");
    let _notify = drain(UnixDatagram::bind(&notify_path).unwrap());
    let port = free_udp_port();
    let gcs = Gcs::bind().await;
    let endpoints = [format!("udpout:127.0.0.1:{port}"), gcs.endpoint()];
    let mut sitl = RunningSitl::start(Flavour::Px4, SPEED, &endpoints).await;
    let status = dir.path().join("status.jsonl");
    let args: Vec<String> = [
        "--connect",
        &format!("udpin:127.0.0.1:{port}"),
        "--controller",
        "reactive",
        // The escape's map and handover across the mission's legs and a
        // new goal from the ground (docs/deploy.md, "The mapper's escape").
        "--escape",
        "--gcs-sysid",
        "200",
        "--gcs-sysid",
        "255",
        "--status-file",
        status.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut daemon = start_daemon(&args, &notify_path);
    // Status lines go to the file: follow it.
    let (tx, lines) = tokio::sync::mpsc::unbounded_channel();
    daemon.lines = lines;
    std::thread::spawn({
        let status = status.clone();
        move || {
            let mut seen = 0;
            loop {
                let text = std::fs::read_to_string(&status).unwrap_or_default();
                // Complete lines only (the last may still be written).
                let done = text.rfind('\n').map_or("", |i| &text[..i]);
                for line in done.lines().skip(seen) {
                    seen += 1;
                    if tx.send(serde_json::from_str(line).unwrap()).is_err() {
                        return;
                    }
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    });
    daemon.next("idle").await;
    // A mission uploaded to the autopilot: take off, the goal, return home.
    let m = sitl.mission.clone();
    let g = m.goal_local;
    let items = [
        support::item(
            Flavour::Px4,
            0,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            (0.0, 0.0),
            m.takeoff_alt_m,
            0.0,
        ),
        support::item(
            Flavour::Px4,
            1,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            (g.x, g.y),
            g.z,
            1.0,
        ),
        support::item(
            Flavour::Px4,
            2,
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH,
            (0.0, 0.0),
            0.0,
            0.0,
        ),
    ];
    let up = gcs.upload(&items).await;
    assert_eq!(
        up,
        navbridge::link::dialect::MavMissionResult::MAV_MISSION_ACCEPTED
    );
    gcs.send_as(200, &to_bridge(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]))
        .await;
    daemon.next("flying").await;
    let done = daemon.next("idle").await;
    assert_eq!(done["outcome"], "success", "{done}");
    sitl.until(|s| !s.armed).await;
    let home = sitl.mission.origin;
    let at = sitl.state.borrow().position;
    assert!(
        (at - home).xy().norm() < 3.0,
        "landed {:.1} m from home",
        (at - home).xy().norm()
    );
    // Then a goal (DO_REPOSITION, altitude above home) while on the ground.
    let (lat, lon) = Flavour::Px4.local_to_global(support::HOME, f64::from(g.x), f64::from(g.y));
    gcs.clear();
    let goal = [-1.0, 1.0, 0.0, f32::NAN, lat as f32, lon as f32, g.z];
    gcs.send_as(255, &to_bridge(MavCmd::MAV_CMD_DO_REPOSITION, goal))
        .await;
    let r = gcs
        .wait_for(ack_of(MavCmd::MAV_CMD_DO_REPOSITION, 191))
        .await;
    assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED);
    daemon.next("flying").await;
    let done = daemon.next("idle").await;
    assert_eq!(
        (done["outcome"].as_str(), done["flights"].as_u64()),
        (Some("success"), Some(2)),
        "{done}"
    );
    let report = sitl.stop().await;
    assert!(
        report.reached_goal && report.collision.is_none(),
        "{report:?}"
    );
    daemon.signal("-INT");
    daemon.next("stopping").await;
    assert!(daemon.child.wait().unwrap().success());
}

#[test]
fn bad_serve_input_exits_2_with_the_reason() {
    let cases: [(&[&str], &str); 4] = [
        (
            &["--policy", "/nonexistent/p.safetensors"],
            "/nonexistent/p.",
        ),
        (&["--backoff-max", "0"], "--backoff-max"),
        (&["--connect", "carrier-pigeon:1"], "carrier-pigeon"),
        (
            &["--status-file", "/nonexistent/dir/status.jsonl"],
            "/nonexistent/dir",
        ),
    ];
    for (args, want) in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_navbridge"))
            .arg("serve")
            .args(args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err} should name {want}");
    }
}
