//! One vehicle, one commander (issue 10, item 2), over a shared UDP "radio"
//! ([`support::Hub`]): a spoofer on the same link sends fake HEARTBEAT,
//! LOCAL_POSITION_NED and DISTANCE_SENSOR from another system (and state
//! from another component of the vehicle's), fake COMMAND_ACKs, and
//! DO_REPOSITION from a ground station that is not allowed. The mission
//! flies as it does without the spoofer: same outcome, same events, the
//! same path within the SITL's run-to-run spread; the spoofer's commands
//! are acked DENIED. An unknown `--target-system` is bad input.

use crate::hostile;
use crate::support;

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use navbridge::bridge::{BridgeConfig, BridgeError};
use navbridge::link::dialect::{self, MavCmd, MavResult};
use navbridge::link::ranges::distance_sensor;
use navbridge::link::{encode_v2, statustext_str, Msg};
use support::{assert_success, mission, Hub};

/// What the spoofer saw of the bridge's answers.
#[derive(Debug, Default)]
struct Seen {
    denied_acks: usize,
    denied_texts: usize,
    sent: usize,
}

/// Every 50 ms until `stop`: lies from system 2 and component 1/42, and
/// every 250 ms a DO_REPOSITION 300 m south from ground station 99.
fn spoofer(hub: SocketAddr, stop: Arc<AtomicBool>) -> Seen {
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(10)))
        .unwrap();
    let mut seen = Seen::default();
    let mut buf = [0u8; 65536];
    let mut seq = 0u8;
    let mut send = |sock: &UdpSocket, sys: u8, comp: u8, m: &Msg, seen: &mut Seen| {
        let _ = sock.send_to(&encode_v2(sys, comp, seq, m), hub);
        seq = seq.wrapping_add(1);
        seen.sent += 1;
    };
    let mut k = 0u32;
    while !stop.load(Ordering::Relaxed) {
        let ms = k * 50;
        let far = Msg::LOCAL_POSITION_NED(dialect::LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms,
            x: 400.0,
            y: -300.0,
            z: -1.0,
            vx: 30.0,
            ..Default::default()
        });
        let mut hold = hostile::heartbeat();
        if let Msg::HEARTBEAT(h) = &mut hold {
            h.custom_mode = navbridge::link::Flavour::Px4.encode(navbridge::link::Mode::Hold);
            h.base_mode = dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        }
        for (sys, comp) in [(2u8, 1u8), (1, 42)] {
            send(&sock, sys, comp, &hold, &mut seen);
            send(&sock, sys, comp, &far, &mut seen);
        }
        for i in (0..35).step_by(3) {
            send(&sock, 2, 1, &distance_sensor(ms, i, 0.3, 10.0), &mut seen);
        }
        let nack = Msg::COMMAND_ACK(dialect::COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            result: MavResult::MAV_RESULT_DENIED,
            target_system: 1,
            target_component: 191,
            ..Default::default()
        });
        send(&sock, 2, 1, &nack, &mut seen);
        if k % 5 == 0 {
            let go_south = Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_DO_REPOSITION,
                param1: -1.0,
                param5: 47.395,
                param6: 8.5456,
                param7: 20.0,
                target_system: 1,
                target_component: 191,
                ..Default::default()
            });
            send(&sock, 99, 190, &go_south, &mut seen);
        }
        // Read the link for 50 ms (the hub forwards the SITL's stream too).
        let cycle = std::time::Instant::now();
        while cycle.elapsed() < Duration::from_millis(50) {
            let Ok((n, _)) = sock.recv_from(&mut buf) else {
                continue;
            };
            for (h, m) in navbridge::link::decode_all(&buf[..n]) {
                match m {
                    Msg::COMMAND_ACK(a)
                        if h.component_id == 191
                            && a.command == MavCmd::MAV_CMD_DO_REPOSITION
                            && a.result == MavResult::MAV_RESULT_DENIED =>
                    {
                        seen.denied_acks += 1
                    }
                    Msg::STATUSTEXT(s) if statustext_str(&s).contains("denied") => {
                        seen.denied_texts += 1
                    }
                    _ => {}
                }
            }
        }
        k += 1;
    }
    seen
}

/// Events without their numbers (which vary run to run).
fn shapes(events: &[String]) -> Vec<String> {
    events
        .iter()
        .map(|e| {
            e.chars()
                .filter(|c| !c.is_ascii_digit() && *c != '.' && *c != '-')
                .collect()
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spoofer_on_the_link_changes_nothing() {
    let locked = |b: &mut BridgeConfig| b.trust.target_system = Some(1);
    let hub = Hub::start();
    let clean = mission(Some(hub.addr), |_| {}, locked, |_| {}).await;
    drop(hub);
    let hub = Hub::start();
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    let at = hub.addr;
    let spy = std::thread::spawn(move || spoofer(at, s));
    let spoofed = mission(Some(hub.addr), |_| {}, locked, |_| {}).await;
    stop.store(true, Ordering::Relaxed);
    let seen = spy.join().unwrap();
    let (c, s) = (assert_success(&clean), assert_success(&spoofed));
    assert_eq!(
        shapes(&c.events),
        shapes(&s.events),
        "{:#?}\n{:#?}",
        c.events,
        s.events
    );
    assert!(!s.events.iter().any(|e| e.contains("new goal")));
    let rel = (c.path_length_m - s.path_length_m).abs() / c.path_length_m;
    assert!(
        rel < 0.1,
        "path {} m vs {} m",
        c.path_length_m,
        s.path_length_m
    );
    let sitl_rel =
        (clean.sitl.path_length_m - spoofed.sitl.path_length_m).abs() / clean.sitl.path_length_m;
    assert!(
        sitl_rel < 0.1,
        "{} vs {}",
        clean.sitl.path_length_m,
        spoofed.sitl.path_length_m
    );
    eprintln!(
        "spoofer: {seen:?}; bridge: {:?}; path {} m clean, {} m spoofed (SITL {} m, {} m)",
        s.rejected,
        c.path_length_m,
        s.path_length_m,
        clean.sitl.path_length_m,
        spoofed.sitl.path_length_m
    );
    // The lies were heard and ignored, the commands denied.
    let ignored = s
        .rejected
        .get("ignored: other system or component")
        .copied();
    assert!(ignored.unwrap_or(0) > 100, "{:?} ({seen:?})", s.rejected);
    let denied = s.rejected.get("commands denied").copied().unwrap_or(0);
    assert!(denied >= 1 && seen.denied_acks >= 1, "{denied} {seen:?}");
    assert!(seen.denied_texts >= 1, "{seen:?}");
    assert!(
        !c.rejected.contains_key("commands denied"),
        "{:?}",
        c.rejected
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_unknown_target_system_is_bad_input_naming_who_was_heard() {
    let r = mission(
        None,
        |_| {},
        |b| {
            b.trust.target_system = Some(7);
            b.connect_timeout = Duration::from_secs(8);
        },
        |_| {},
    )
    .await;
    let e = r.flight.expect_err("system 7 never answers");
    assert!(
        matches!(e, BridgeError::UnknownTarget { target: 7, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("1/1"), "{e}");
    assert!(navbridge::is_input_error(&e));
    assert_eq!(r.sitl.setpoints, 0, "nothing was commanded");
}

#[test]
fn fly_with_an_unheard_target_exits_2() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_navbridge"))
        .args(["fly", "--connect", "udpin:127.0.0.1:0", "--goal", "1,2,3"])
        .args(["--target-system", "7", "--connect-timeout", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--target-system") && err.contains("none"),
        "{err}"
    );
}
