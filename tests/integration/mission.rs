//! Missions against the SITL over real UDP: a QGroundControl .plan flown
//! by `fly`'s flight code (take off, waypoint with a loiter, return home
//! and land) with MISSION_CURRENT and MISSION_ITEM_REACHED reaching a
//! ground station through the SITL's routing; a mission uploaded to an
//! ArduPilot-flavoured SITL over the mission protocol and downloaded by the
//! bridge; and malformed mission files refused with exit code 2 naming the
//! line and field.

use crate::support;

use std::process::Command;
use std::time::Duration;

use navbridge::bridge::mission::MissionSource;
use navbridge::bridge::{self, BridgeConfig, FlightEnd, Goal};
use navbridge::link::dialect::{MavCmd, MavMissionResult};
use navbridge::link::{Flavour, Msg};
use navbridge::mission::Mission;
use navbridge::reactive::Reactive;
use support::{item, write_plan, Gcs, RunningSitl, HANG_GUARD};

const SPEED: f32 = 10.0;

/// A bridge on `udpout` to the SITL's first endpoint, with margins for a
/// loaded machine (as tests/integration/bridge_sitl.rs).
fn bridge_cfg(sitl: &RunningSitl, mission: MissionSource) -> BridgeConfig {
    let port = sitl.local[0].port();
    let mut b = BridgeConfig::new(
        format!("udpout:127.0.0.1:{port}").parse().unwrap(),
        Goal::Local(nalgebra::Point3::origin()),
    );
    b.mission = Some(mission);
    b.time_scale = SPEED;
    b.connect_timeout = Duration::from_secs(20);
    b.safety.stale_ranges = Duration::from_secs(2);
    b.safety.heartbeat_timeout = Duration::from_secs(8);
    b.safety.stale_state = Duration::from_secs(3);
    b.safety.no_progress_after = Duration::from_secs(180);
    b
}

/// Flies `b` with the reactive controller (a hang guard on top).
async fn fly_reactive(b: BridgeConfig) -> bridge::FlightReport {
    let env = b.env.clone();
    bridge::fly(
        b,
        Box::new(Reactive::for_env(&env)),
        tokio::time::sleep(HANG_GUARD),
    )
    .await
    .expect("flight")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_plan_file_flies_waypoint_loiter_and_home() {
    let gcs = Gcs::bind().await;
    let mut sitl = RunningSitl::start(
        Flavour::Px4,
        SPEED,
        &["udpin:127.0.0.1:0".into(), gcs.endpoint()],
    )
    .await;
    let dir = tempfile::tempdir().unwrap();
    let plan = Mission::load(&write_plan(
        dir.path(),
        Flavour::Px4,
        &sitl.mission,
        2.0,
        20,
    ))
    .unwrap();
    let b = bridge_cfg(&sitl, MissionSource::Plan(plan));
    let r = fly_reactive(b).await;
    assert_eq!(r.outcome, FlightEnd::SUCCESS, "{r:#?}");
    let m = r.mission.clone().expect("mission progress in the report");
    assert_eq!(
        (m.total, m.reached.clone(), m.complete),
        (3, vec![1, 2], true)
    );
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["mission"]["reached"], serde_json::json!([1, 2]));
    // Landed at home after the return (the SITL disarms on touchdown).
    let home = sitl.mission.origin;
    sitl.until(|s| !s.armed).await;
    let at = sitl.state.borrow().position;
    assert!(
        (at - home).xy().norm() < 3.0,
        "landed {:.1} m from home",
        (at - home).xy().norm()
    );
    let report = sitl.stop().await;
    assert!(
        report.reached_goal && report.collision.is_none(),
        "{report:?}"
    );
    // The ground station heard the bridge's progress through the SITL.
    let reached = gcs.all(|f, m| match m {
        Msg::MISSION_ITEM_REACHED(r) if f.component == 191 => Some(r.seq),
        _ => None,
    });
    assert_eq!(reached, vec![1, 2]);
    let current = gcs.all(|f, m| match m {
        Msg::MISSION_CURRENT(c) if f.component == 191 => Some(c.seq),
        _ => None,
    });
    assert!(current.contains(&1) && current.contains(&2), "{current:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_mission_uploaded_to_the_autopilot_is_downloaded_and_flown() {
    let gcs = Gcs::bind().await;
    let sitl = RunningSitl::start(
        Flavour::ArduPilot,
        SPEED,
        &["udpin:127.0.0.1:0".into(), gcs.endpoint()],
    )
    .await;
    let g = sitl.mission.goal_local;
    let alt = sitl.mission.takeoff_alt_m;
    // ArduPilot's item 0 is home; then take off, fly to the goal, land there.
    let items = [
        item(
            Flavour::ArduPilot,
            0,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            (0.0, 0.0),
            0.0,
            0.0,
        ),
        item(
            Flavour::ArduPilot,
            1,
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            (0.0, 0.0),
            alt,
            0.0,
        ),
        item(
            Flavour::ArduPilot,
            2,
            MavCmd::MAV_CMD_NAV_WAYPOINT,
            (g.x, g.y),
            g.z,
            0.0,
        ),
        item(
            Flavour::ArduPilot,
            3,
            MavCmd::MAV_CMD_NAV_LAND,
            (g.x, g.y),
            0.0,
            0.0,
        ),
    ];
    assert_eq!(
        gcs.upload(&items).await,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    let b = bridge_cfg(&sitl, MissionSource::Autopilot);
    let r = fly_reactive(b).await;
    assert_eq!(r.outcome, FlightEnd::SUCCESS, "{r:#?}");
    let m = r.mission.expect("progress");
    assert_eq!((m.total, m.reached, m.complete), (3, vec![2, 3], true));
    let mut sitl = sitl;
    sitl.until(|s| !s.armed).await;
    let at = sitl.state.borrow().position;
    let goal = sitl.mission.spec.goal;
    assert!(
        (at - goal).xy().norm() < 3.0,
        "landed {:.1} m from the goal",
        (at - goal).xy().norm()
    );
    let report = sitl.stop().await;
    assert!(
        report.reached_goal && report.collision.is_none(),
        "{report:?}"
    );
}

/// `navbridge ARGS`: exit code and stderr.
fn navbridge(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn malformed_missions_exit_2_naming_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("bad.plan");
    let good = r#"{"fileType": "Plan", "mission": {"items": [
  {"type": "SimpleItem", "command": 22, "frame": 3, "params": [0, 0, 0, null, 0, 0, 5]},
  {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, null, 147.4, 8.5, 5]}
]}}"#;
    std::fs::write(&plan, good).unwrap();
    let wpl = dir.path().join("bad.waypoints");
    std::fs::write(&wpl, "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.3\t8.5\t488\t1\n1\t0\t3\t16\t0\t0\t0\t0\t47.3\t8.5\n").unwrap();
    let cases = [
        (plan.to_str().unwrap(), "line 3: item 1, field latitude"),
        (wpl.to_str().unwrap(), "line 3: 10 tab-separated fields"),
        ("/nonexistent/m.plan", "cannot read /nonexistent/m.plan"),
    ];
    for (file, want) in cases {
        for cmd in ["fly", "serve"] {
            let (code, err) =
                navbridge(&[cmd, "--connect", "udpin:127.0.0.1:0", "--mission", file]);
            assert_eq!(code, Some(2), "{cmd} {file}: {err}");
            assert!(err.contains(want), "{cmd}: {err} should contain {want}");
        }
    }
    let (code, err) = navbridge(&[
        "fly",
        "--mission",
        plan.to_str().unwrap(),
        "--goal",
        "1,2,3",
    ]);
    assert_eq!(code, Some(2), "{err}");
}
