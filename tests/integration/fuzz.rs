//! Hostile values, not garbage bytes (issue 10, item 7): well-formed frames
//! of every message type `fly` reads, with NaN, ±inf, 0, max, impossible
//! ranges, zero-norm quaternions and time going backwards.
//!
//! In process, 50 000 frames (100 proptest cases of 500) go from wire bytes
//! through the decoder into the telemetry cache, the safety rules and the
//! pilot, as in `fly`: no panic, every bad value rejected and counted,
//! nothing else rejected, the cache never holds a bad value, and every
//! setpoint stays inside the vehicle limits. Then a short real-socket part:
//! a vehicle that streams hostile frames over UDP at a running `fly`, which
//! must reject them, count them and warn at most once a second.

use crate::hostile;

use std::net::UdpSocket;
use std::time::{Duration, Instant as WallInstant};

use hostile::{Builder, Frame, VEHICLE};
use nalgebra::Point3;
use navbridge::bridge::safety::{Monitor, SafetyConfig, Verdict};
use navbridge::bridge::telemetry::TelemetryCache;
use navbridge::bridge::{self, BridgeConfig, Goal, Pilot};
use navbridge::env::EnvConfig;
use navbridge::link::dialect::{self, MavResult};
use navbridge::link::signing::decode_checked;
use navbridge::link::{encode_v2, statustext_str, Flavour, Mode, Msg, SysComp};
use navbridge::reactive::Reactive;
use proptest::prelude::*;
use proptest::strategy::ValueTree;
use tokio::time::Instant;

const GOAL: Point3<f32> = Point3::new(50.0, 0.0, 5.0);

/// What the cache may hold: finite, within the documented limits.
fn assert_cache_sane(t: &TelemetryCache) {
    if let Some(k) = t.kinematics {
        let p = k.value.position;
        let v = k.value.velocity;
        assert!(p.iter().all(|x| x.is_finite() && x.abs() <= 1.0e5), "{p:?}");
        assert!(v.iter().all(|x| x.is_finite() && x.abs() <= 100.0), "{v:?}");
    }
    if let Some(h) = t.heading {
        assert!(h.value.is_finite() && h.value.abs() < 7.0, "{}", h.value);
    }
    for r in t.ranges.ranges_m {
        assert!(r.is_infinite() || (r.is_finite() && r >= 0.0), "range {r}");
    }
    if let Some([lat, lon, alt]) = t.home {
        assert!(lat.abs() <= 90.0 && lon.abs() <= 180.0 && alt.abs() <= 1.0e4);
    }
}

/// Feeds `specs` through wire → cache → rules → pilot; checks every step.
fn run_frames(specs: &[hostile::Spec]) -> Result<(), TestCaseError> {
    let env = EnvConfig::default();
    let mut pilot = Pilot::new(Box::new(Reactive::for_env(&env)), &env);
    let mut monitor = Monitor::new(SafetyConfig::default());
    monitor.engage(Flavour::Px4.encode(Mode::External));
    let mut cache = TelemetryCache::locked_to(Some(VEHICLE.system));
    let mut builder = Builder::default();
    let first = Frame {
        from: VEHICLE,
        msg: hostile::heartbeat(),
        bad: false,
    };
    let frames = std::iter::once(first).chain(specs.iter().map(|s| builder.build(s)));
    let vlim = env.vehicle.max_speed_mps + 1e-3;
    let zlim = env.vehicle.max_climb_mps + 1e-3;
    for (seq, f) in frames.enumerate() {
        let bytes = encode_v2(f.from.system, f.from.component, seq as u8, &f.msg);
        let decoded = decode_checked(&bytes, None);
        prop_assert_eq!(decoded.len(), 1, "a well-formed frame decodes");
        let (h, m) = &decoded[0];
        let rejected_before: u64 = cache.rejected.values().sum();
        let ignored_before = cache.ignored;
        let r = cache.update(SysComp::sender(h), m, Instant::now());
        let rejected = cache.rejected.values().sum::<u64>() - rejected_before;
        let kind = match m {
            Msg::LOCAL_POSITION_NED(_) => 1,
            Msg::ATTITUDE(_) => 2,
            Msg::DISTANCE_SENSOR(_) => 5,
            Msg::OBSTACLE_DISTANCE(_) => 6,
            _ => 0,
        };
        if Builder::believed(kind, f.from) {
            prop_assert_eq!(rejected, u64::from(f.bad), "{:?} -> {:?}", f, r);
            prop_assert_eq!(r.is_some(), f.bad);
        } else {
            prop_assert_eq!(rejected, 0);
            prop_assert_eq!(cache.ignored, ignored_before + 1, "{:?}", f);
        }
        assert_cache_sane(&cache);
        if let Verdict::Go = monitor.check(Instant::now(), &cache, &GOAL) {
            if let Ok(sp) = pilot.decide(&cache, &GOAL) {
                let v = sp.velocity;
                prop_assert!(v.iter().all(|x| x.is_finite()) && sp.yaw.is_finite());
                prop_assert!((v.x * v.x + v.y * v.y).sqrt() <= vlim, "{:?}", sp);
                prop_assert!(v.z.abs() <= zlim, "{:?}", sp);
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 100, ..ProptestConfig::default() })]

    /// 100 cases × 500 frames = 50 000 hostile frames.
    #[test]
    fn hostile_frames_are_rejected_counted_and_never_reach_a_setpoint(
        specs in proptest::collection::vec(hostile::spec(), 500)
    ) {
        run_frames(&specs)?;
    }
}

/// The real-socket part: a fake vehicle (heartbeat, then hostile frames
/// only, for at least 2 s) on UDP; `fly` waits for usable telemetry, which
/// never comes, until the test stops it. It must reject and count the
/// hostile frames and warn at most once a second (wall time, so the bound
/// grows with a slow machine, never shrinks).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hostile_vehicle_over_udp_is_rejected_with_rate_limited_warnings() {
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = vehicle.local_addr().unwrap().port();
    let mut b = BridgeConfig::new(
        format!("udpout:127.0.0.1:{port}").parse().unwrap(),
        Goal::Local(GOAL),
    );
    b.connect_timeout = Duration::from_secs(60);
    b.trust.target_system = Some(1);
    let env = b.env.clone();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let fly = tokio::spawn(bridge::fly(
        b,
        Box::new(Reactive::for_env(&env)),
        async move {
            let _ = stopped.await;
        },
    ));
    let heard = tokio::task::spawn_blocking(move || hostile_vehicle(vehicle))
        .await
        .unwrap();
    let Heard {
        sent,
        texts,
        wall,
        denied,
    } = heard;
    stop.send(()).unwrap();
    let report = fly.await.unwrap().expect("interrupted, not failed");
    assert_eq!(
        report.outcome,
        bridge::FlightEnd::Interrupted,
        "{report:#?}"
    );
    let rejected: u64 = report
        .rejected
        .iter()
        .filter(|(k, _)| k.contains('.'))
        .map(|(_, v)| v)
        .sum();
    // Loopback UDP may drop a few under load; none is accepted.
    assert!(
        rejected <= sent && rejected as f64 >= 0.9 * sent as f64,
        "{rejected} of {sent} rejected: {:?}",
        report.rejected
    );
    let bound = wall.as_secs_f64().ceil() as usize + 1;
    assert!(texts.len() >= 2, "warnings keep coming: {texts:?}");
    assert!(
        texts.len() <= bound,
        "{} warnings in {:.1} s: {texts:?}",
        texts.len(),
        wall.as_secs_f64()
    );
    assert!(
        texts
            .iter()
            .all(|t| t.starts_with("navbridge: bad ") || t.starts_with("navbridge: denied")),
        "{texts:?}"
    );
    // The NaN goals: each acked DENIED and counted.
    assert!(denied >= 4, "{denied} DENIED acks");
    let counted = report.rejected.get("commands denied").copied();
    assert_eq!(counted, Some(denied), "{:?}", report.rejected);
}

/// What the fake vehicle heard back.
struct Heard {
    /// Hostile frames sent.
    sent: u64,
    /// The bridge's warnings ("bad ..." and "denied ...").
    texts: Vec<String>,
    /// How long the stream took (wall).
    wall: Duration,
    /// DENIED acks to the NaN goals.
    denied: u64,
}

impl Heard {
    fn read(&mut self, sock: &UdpSocket, buf: &mut [u8]) {
        while let Ok((n, _)) = sock.recv_from(buf) {
            for (_, m) in decode_checked(&buf[..n], None) {
                match m {
                    Msg::STATUSTEXT(s) => {
                        let t = statustext_str(&s);
                        if t.contains("bad ") || t.contains("denied") {
                            self.texts.push(t);
                        }
                    }
                    Msg::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_DENIED => {
                        self.denied += 1
                    }
                    _ => {}
                }
            }
        }
    }
}

/// Streams a heartbeat and 2000 hostile LOCAL_POSITION_NED / ATTITUDE /
/// DISTANCE_SENSOR frames (every one bad) to the bridge, and every 400 a
/// DO_REPOSITION with a NaN latitude from ground station 255, reading the
/// bridge's STATUSTEXTs and acks.
fn hostile_vehicle(sock: UdpSocket) -> Heard {
    sock.set_read_timeout(Some(Duration::from_millis(5)))
        .unwrap();
    let mut buf = [0u8; 2048];
    let (_, peer) = loop {
        if let Ok(x) = sock.recv_from(&mut buf) {
            break x;
        }
    };
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let mut heard = Heard {
        sent: 0,
        texts: Vec::new(),
        wall: Duration::ZERO,
        denied: 0,
    };
    let nan_goal = Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        command: dialect::MavCmd::MAV_CMD_DO_REPOSITION,
        param5: f32::NAN,
        param6: 8.5,
        param7: 10.0,
        target_system: 1,
        target_component: 191,
        ..Default::default()
    });
    let start = WallInstant::now();
    let mut seq = 0u8;
    for k in 0..2000u32 {
        if k % 50 == 0 {
            sock.send_to(&encode_v2(1, 1, seq, &hostile::heartbeat()), peer)
                .unwrap();
            seq = seq.wrapping_add(1);
        }
        if k % 400 == 0 {
            sock.send_to(&encode_v2(255, 190, 0, &nan_goal), peer)
                .unwrap();
        }
        let v = hostile::bad_f32().new_tree(&mut runner).unwrap().current();
        let spec = hostile::Spec {
            kind: [1u8, 2, 5][k as usize % 3],
            sender: 0,
            field: (k / 3 % 4) as u8,
            value: hostile::Value::Bad(v),
            back_ms: 0,
        };
        let f = Builder::default().build(&spec);
        assert!(f.bad);
        sock.send_to(&encode_v2(1, 1, seq, &f.msg), peer).unwrap();
        seq = seq.wrapping_add(1);
        heard.sent += 1;
        // At least 2 s of stream: at least two warnings are due.
        std::thread::sleep(Duration::from_millis(1));
        if k % 20 == 0 {
            heard.read(&sock, &mut buf);
        }
    }
    // What was already on its way.
    std::thread::sleep(Duration::from_millis(200));
    heard.read(&sock, &mut buf);
    heard.wall = start.elapsed();
    heard
}
