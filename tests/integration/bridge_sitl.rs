//! The bridge against the SITL over real UDP sockets on loopback: whole
//! missions in both autopilot flavours, a mission under 20 % loss and 200 ms
//! latency, a ground station taking over mid-flight, a .tlog, and thousands
//! of garbage datagrams at both sides. Deadlines here only guard against
//! hangs (minutes of wall time); no assertion is about how long something
//! took, and waits for the vehicle are in its simulated time. The SITL never
//! skips a tick, so a loaded machine only slows the simulation down; the
//! bridge's watchdogs, which run on wall time / time scale, get wide margins
//! ([`loaded_machine_margins`]). Async tests use tokio sockets; blocking
//! floods run in `spawn_blocking`.

use crate::support;

use std::net::UdpSocket;
use std::time::Duration;

use navbridge::bridge::{self, BridgeConfig, FlightEnd, Goal};
use navbridge::controller::Controller;
use navbridge::env::EnvConfig;
use navbridge::link::dialect::{self, MavCmd, MavResult};
use navbridge::link::{decode_all, encode_v2, Flavour, Msg};
use navbridge::reactive::Reactive;
use navbridge::sitl::{LinkFaults, Sitl, SitlConfig, SitlReport, SitlState};
use rand::{Rng, SeedableRng};
use tokio::sync::watch;

use support::{loaded_machine_margins, scenario, sim_sleep, until, HANG_GUARD};

fn reactive(env: &EnvConfig) -> Box<dyn Controller> {
    Box::new(Reactive::for_env(env))
}

struct Run {
    flight: bridge::FlightReport,
    sitl: SitlReport,
}

/// SITL on `udpin:127.0.0.1:0`, the bridge on `udpout` to it.
async fn mission(
    flavour: Flavour,
    speed: f32,
    faults: LinkFaults,
    tweak: impl FnOnce(&mut BridgeConfig),
) -> Run {
    mission_with(flavour, speed, faults, |_| {}, tweak, false).await
}

async fn mission_with(
    flavour: Flavour,
    speed: f32,
    faults: LinkFaults,
    sitl_tweak: impl FnOnce(&mut SitlConfig),
    tweak: impl FnOnce(&mut BridgeConfig),
    wait_disarmed: bool,
) -> Run {
    let mut link = support::udp(scenario());
    link.wait_disarmed = wait_disarmed;
    let sitl_tweak = |cfg: &mut SitlConfig| {
        cfg.flavour = flavour;
        cfg.speed = speed;
        cfg.link_faults = faults;
        sitl_tweak(cfg);
    };
    let run = support::fly(link, sitl_tweak, tweak, |_| {}).await;
    Run {
        flight: run.flight.expect("flight"),
        sitl: run.sitl,
    }
}

fn assert_success(r: &Run) {
    assert_eq!(r.flight.outcome, FlightEnd::SUCCESS, "{:#?}", r.flight);
    assert!(
        r.sitl.reached_goal,
        "the simulator agrees the goal was reached: {:?}",
        r.sitl.collision
    );
    assert!(r.sitl.collision.is_none());
    assert!(r.flight.controller_steps > 5);
    assert!(r.flight.path_length_m > 20.0, "{}", r.flight.path_length_m);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn px4_mission_over_udp() {
    let dir = tempfile::tempdir().unwrap();
    let tlog = dir.path().join("flight.tlog");
    let t = tlog.clone();
    let r = mission(Flavour::Px4, 4.0, LinkFaults::default(), move |b| {
        b.record = Some(t)
    })
    .await;
    assert_success(&r);
    assert_eq!(r.flight.autopilot, "px4");
    // The ideal vehicle's estimate is exact, and its estimator says so.
    assert_eq!(r.flight.estimator.message, Some("ESTIMATOR_STATUS"));
    assert_eq!(r.flight.estimator.max_horiz_accuracy_m, Some(0.0));
    // The .tlog: [u64 big-endian µs][frame]..., every frame decodes.
    let bytes = std::fs::read(&tlog).unwrap();
    let mut off = 0;
    let mut frames = 0;
    let mut kinds = std::collections::BTreeSet::new();
    while off + 8 < bytes.len() {
        let ts = u64::from_be_bytes(bytes[off..off + 8].try_into().unwrap());
        assert!(ts > 1_600_000_000_000_000, "timestamp {ts}");
        let len = if bytes[off + 8] == 0xFD {
            12 + bytes[off + 9] as usize
        } else {
            8 + bytes[off + 9] as usize
        };
        let frame = &bytes[off + 8..off + 8 + len];
        let msgs = decode_all(frame);
        assert_eq!(msgs.len(), 1, "frame at {off}");
        kinds.insert(format!("{:?}", std::mem::discriminant(&msgs[0].1)));
        if let Msg::SET_POSITION_TARGET_LOCAL_NED(_) = msgs[0].1 {
            frames += 1;
        }
        off += 8 + len;
    }
    assert_eq!(off, bytes.len(), "no trailing bytes");
    assert!(frames > 50, "setpoints recorded: {frames}");
    assert!(kinds.len() > 8, "sent and received kinds recorded");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_mission_over_udp() {
    // With the goal given as latitude/longitude (--goal-global).
    let home = SitlConfig::new(scenario(), 1).home_global;
    let r = mission(Flavour::ArduPilot, 4.0, LinkFaults::default(), move |b| {
        let Goal::Local(g) = b.goal else {
            unreachable!()
        };
        let (lat, lon) = Flavour::ArduPilot.local_to_global(home, f64::from(g.x), f64::from(g.y));
        b.goal = Goal::Global { lat, lon, alt: g.z };
    })
    .await;
    assert_success(&r);
    assert_eq!(r.flight.autopilot, "ardupilot");
    assert_eq!(r.flight.estimator.message, Some("EKF_STATUS_REPORT"));
    assert_eq!(r.flight.estimator.horiz_accuracy_m, None, "no metres");
    assert_eq!(r.flight.estimator.disowned_steps, 0);
}

/// The SITL's estimator disowns its horizontal position for 4 s of the
/// flight (`sitl --estimator-outage 5,4`): the bridge brakes, says why,
/// resumes when the estimator owns it again, and still arrives.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estimator_outage_brakes_the_bridge_until_it_ends() {
    let r = mission_with(
        Flavour::Px4,
        4.0,
        LinkFaults::default(),
        |s| {
            s.sensor_faults.estimator_outage = Some(navbridge::sitl::EstimatorOutage {
                from_s: 5.0,
                for_s: 4.0,
            })
        },
        |_| {},
        false,
    )
    .await;
    assert_success(&r);
    let events = r.flight.events.join("\n");
    let braked = events.find("disowns its horizontal position");
    let resumed = events.find("inputs back: resuming");
    assert!(
        matches!((braked, resumed), (Some(b), Some(r)) if b < r),
        "{events}"
    );
    let e = &r.flight.estimator;
    assert_eq!(e.message, Some("ESTIMATOR_STATUS"));
    // 4 s at one control step a second.
    assert!((2..=6).contains(&e.disowned_steps), "{e:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ardupilot_lag_response_mission_lands_on_arrival() {
    let r = mission_with(
        Flavour::ArduPilot,
        4.0,
        LinkFaults::default(),
        |s| s.response = navbridge::sitl::autopilot::Response::lag(),
        |b| b.land = true,
        true,
    )
    .await;
    assert_success(&r);
    assert!(r.flight.events.iter().any(|e| e.contains("success")));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_vehicle_is_a_lost_link() {
    let mut cfg = SitlConfig::new(scenario(), 1);
    cfg.endpoints = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    cfg.speed = 4.0;
    let sitl = Sitl::bind(cfg.validated().unwrap()).await.unwrap();
    let port = sitl.local_addrs()[0].port();
    let m = sitl.mission().clone();
    let mut state = sitl.watch();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(sitl.run(async move {
        let _ = stopped.await;
    }));
    let mut b = BridgeConfig::new(
        format!("udpout:127.0.0.1:{port}").parse().unwrap(),
        Goal::Local(m.goal_local),
    );
    b.takeoff_alt_m = Some(m.takeoff_alt_m);
    b.time_scale = 4.0;
    loaded_machine_margins(&mut b);
    let env = b.env.clone();
    let fly = tokio::spawn(bridge::fly(
        b,
        reactive(&env),
        tokio::time::sleep(HANG_GUARD),
    ));
    // Flying under the bridge's setpoints: in OFFBOARD and away from the start.
    until(&mut state, flown_away(m.origin)).await;
    // The vehicle goes silent (the SITL stops and closes its socket).
    stop.send(()).unwrap();
    let _ = task.await.unwrap();
    let report = fly.await.unwrap().unwrap();
    assert_eq!(report.outcome, FlightEnd::LinkLost, "{report:#?}");
    assert!(
        report.message.contains("link lost: no heartbeat for"),
        "{}",
        report.message
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mission_survives_20_percent_loss_and_200_ms_latency() {
    let faults = LinkFaults {
        loss: 0.2,
        latency: Duration::from_millis(200),
        duplicate: 0.0,
    };
    // Latency is vehicle time, so 4 times real time is the same flight.
    // With 20 % loss, three heartbeats in a row go missing too often for
    // the 3 s default; the deploy guide recommends 5 s on lossy radios (the
    // test's margins give 8 s).
    let r = mission(Flavour::Px4, 4.0, faults, |_| {}).await;
    assert_success(&r);
}

fn reply_port(sock: &UdpSocket) -> Vec<(mavlink::MavHeader, Msg)> {
    let mut buf = [0u8; 2048];
    match sock.recv_from(&mut buf) {
        Ok((n, _)) => decode_all(&buf[..n]),
        Err(_) => Vec::new(),
    }
}

fn garbage(rng: &mut rand_chacha::ChaCha8Rng, valid: &[u8]) -> Vec<u8> {
    match rng.random_range(0..4) {
        0 => (0..rng.random_range(0..300))
            .map(|_| rng.random())
            .collect(),
        1 => valid[..rng.random_range(0..valid.len())].to_vec(),
        2 => {
            let mut v = valid.to_vec();
            let i = rng.random_range(0..v.len());
            v[i] ^= 1 << rng.random_range(0..8);
            v
        }
        _ => {
            let mut v = vec![0xFD, rng.random(), 0, 0];
            v.extend((0..rng.random_range(0..40)).map(|_| rng.random::<u8>()));
            v
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_datagrams_do_not_crash_the_sitl() {
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut cfg = SitlConfig::new(scenario(), 2);
    cfg.endpoints = vec![format!("udpout:{}", peer.local_addr().unwrap())
        .parse()
        .unwrap()];
    let sitl = Sitl::bind(cfg.validated().unwrap()).await.unwrap();
    let sitl_addr = tokio::task::spawn_blocking({
        let peer = peer.try_clone().unwrap();
        move || loop {
            let mut buf = [0u8; 512];
            if let Ok((_, from)) = peer.recv_from(&mut buf) {
                return from;
            }
        }
    });
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(sitl.run(async move {
        let _ = stopped.await;
    }));
    let sitl_addr = sitl_addr.await.unwrap();
    let request = Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1: 148.0,
        param2: 0.0,
        param3: 0.0,
        param4: 0.0,
        param5: 0.0,
        param6: 0.0,
        param7: 0.0,
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    });
    let valid = encode_v2(255, 190, 0, &request);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let peer2 = peer.try_clone().unwrap();
    tokio::task::spawn_blocking(move || {
        for _ in 0..5000 {
            let g = garbage(&mut rng, &valid);
            let _ = peer2.send_to(&g, sitl_addr);
        }
    })
    .await
    .unwrap();
    // Still alive and answering.
    let valid = encode_v2(255, 190, 1, &request);
    let acked = tokio::task::spawn_blocking(move || {
        for _ in 0..100 {
            peer.send_to(&valid, sitl_addr).unwrap();
            for _ in 0..20 {
                for (_, m) in reply_port(&peer) {
                    if let Msg::COMMAND_ACK(a) = m {
                        if a.command == MavCmd::MAV_CMD_REQUEST_MESSAGE {
                            return a.result == MavResult::MAV_RESULT_ACCEPTED;
                        }
                    }
                }
            }
        }
        false
    })
    .await
    .unwrap();
    assert!(acked, "the SITL answers after 5000 bad datagrams");
    stop.send(()).unwrap();
    let report = task.await.unwrap();
    assert!(report.received >= 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_datagrams_do_not_crash_the_bridge() {
    // We play the vehicle on a plain socket; the bridge connects to us.
    let vehicle = UdpSocket::bind("127.0.0.1:0").unwrap();
    vehicle
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let addr = vehicle.local_addr().unwrap();
    let cfg = BridgeConfig::new(
        format!("udpout:{addr}").parse().unwrap(),
        Goal::Local(nalgebra::Point3::new(10.0, 0.0, 5.0)),
    );
    let env = cfg.env.clone();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let fly = tokio::spawn(bridge::fly(cfg, reactive(&env), async move {
        let _ = stopped.await;
    }));
    let v = vehicle.try_clone().unwrap();
    let heard_command = tokio::task::spawn_blocking(move || {
        // The bridge speaks first (its heartbeat): learn its address.
        let mut buf = [0u8; 2048];
        let (_, bridge_addr) = loop {
            if let Ok(x) = v.recv_from(&mut buf) {
                break x;
            }
        };
        let hb = Msg::HEARTBEAT(dialect::HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: dialect::MavType::MAV_TYPE_QUADROTOR,
            autopilot: dialect::MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: dialect::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: dialect::MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        });
        let valid = encode_v2(1, 1, 0, &hb);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for _ in 0..5000 {
            let g = garbage(&mut rng, &valid);
            // Garbage that happens to be a valid heartbeat is fine too.
            let _ = v.send_to(&g, bridge_addr);
        }
        // Now a real heartbeat: the bridge must react by asking for streams.
        for _ in 0..50 {
            v.send_to(&encode_v2(1, 1, 1, &hb), bridge_addr).unwrap();
            for _ in 0..5 {
                for (h, m) in reply_port(&v) {
                    if let Msg::COMMAND_LONG(c) = m {
                        if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                            && h.component_id == 191
                        {
                            return true;
                        }
                    }
                }
            }
        }
        false
    })
    .await
    .unwrap();
    assert!(
        heard_command,
        "the bridge still works after 5000 bad datagrams"
    );
    assert!(!fly.is_finished(), "the bridge is still running");
    stop.send(()).unwrap();
    let r = fly.await.expect("no panic");
    // Interrupted before the flight, or an error for missing telemetry: never a panic.
    if let Ok(report) = r {
        assert_eq!(report.outcome, FlightEnd::Interrupted);
    }
}

/// Flying under the bridge's controller: in OFFBOARD and away from the start
/// (hold setpoints alone never move it).
fn flown_away(origin: nalgebra::Point3<f32>) -> impl FnMut(&SitlState) -> bool {
    move |s| {
        let d = s.position - origin;
        s.mode == navbridge::link::Mode::External && (d.x * d.x + d.y * d.y).sqrt() > 3.0
    }
}

/// A ground station: a tokio socket the SITL sends to (`udpout`).
struct Gcs {
    sock: tokio::net::UdpSocket,
}

impl Gcs {
    async fn bind() -> Gcs {
        let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        Gcs { sock }
    }

    fn endpoint(&self) -> navbridge::link::Address {
        format!("udpout:{}", self.sock.local_addr().unwrap())
            .parse()
            .unwrap()
    }

    /// Switches the vehicle to `mode` as a pilot would (system 255).
    async fn set_mode(&self, mode: navbridge::link::Mode) {
        let mut buf = [0u8; 2048];
        let (_, sitl) = tokio::time::timeout(HANG_GUARD, self.sock.recv_from(&mut buf))
            .await
            .expect("the SITL sends to the GCS")
            .unwrap();
        let (p2, p3) = Flavour::Px4.set_mode_params(mode);
        let cmd = Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
            param1: 1.0,
            param2: p2,
            param3: p3,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        });
        self.sock
            .send_to(&encode_v2(255, 190, 0, &cmd), sitl)
            .await
            .unwrap();
    }
}

/// A PX4 SITL with a ground station beside the bridge that flies it.
struct WithGcs {
    gcs: Gcs,
    mission: navbridge::sitl::Mission,
    state: watch::Receiver<SitlState>,
    stop: tokio::sync::oneshot::Sender<()>,
    sitl: tokio::task::JoinHandle<SitlReport>,
    fly: tokio::task::JoinHandle<Result<bridge::FlightReport, bridge::BridgeError>>,
}

/// Starts the SITL at `speed` (udpin for the bridge, udpout to the GCS) and
/// the bridge.
async fn flight_with_gcs(speed: f32) -> WithGcs {
    let gcs = Gcs::bind().await;
    let mut cfg = SitlConfig::new(scenario(), 1);
    cfg.endpoints = vec!["udpin:127.0.0.1:0".parse().unwrap(), gcs.endpoint()];
    cfg.speed = speed;
    let sitl = Sitl::bind(cfg.validated().unwrap()).await.unwrap();
    let port = sitl.local_addrs()[0].port();
    let m = sitl.mission().clone();
    let state = sitl.watch();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(sitl.run(async move {
        let _ = stopped.await;
    }));
    let mut b = BridgeConfig::new(
        format!("udpout:127.0.0.1:{port}").parse().unwrap(),
        Goal::Local(m.goal_local),
    );
    b.takeoff_alt_m = Some(m.takeoff_alt_m);
    b.time_scale = speed;
    loaded_machine_margins(&mut b);
    let env = b.env.clone();
    let fly = tokio::spawn(bridge::fly(
        b,
        reactive(&env),
        tokio::time::sleep(HANG_GUARD),
    ));
    WithGcs {
        gcs,
        mission: m,
        state,
        stop,
        sitl: task,
        fly,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ground_station_mode_change_releases_the_bridge() {
    let WithGcs {
        gcs,
        mission: m,
        mut state,
        stop,
        sitl: task,
        fly,
    } = flight_with_gcs(4.0).await;
    // Once the bridge's controller flies the vehicle (so the bridge has
    // engaged; not merely when OFFBOARD shows), switch to POSCTL.
    until(&mut state, flown_away(m.origin)).await;
    gcs.set_mode(navbridge::link::Mode::Manual).await;
    let report = fly.await.unwrap().unwrap();
    assert_eq!(report.outcome, FlightEnd::Released, "{report:#?}");
    assert!(report.events.iter().any(|e| e.contains("released")));
    // The bridge never took it back: the vehicle stays in the pilot's mode.
    sim_sleep(&mut state, 2.0).await;
    assert_eq!(state.borrow().mode, navbridge::link::Mode::Manual);
    stop.send(()).unwrap();
    let _ = task.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pilot_taking_over_during_the_climb_releases_the_bridge() {
    let WithGcs {
        gcs,
        mut state,
        stop,
        sitl: task,
        fly,
        ..
    } = flight_with_gcs(2.0).await;
    until(&mut state, |s| s.mode == navbridge::link::Mode::Takeoff).await;
    gcs.set_mode(navbridge::link::Mode::Manual).await;
    let report = match fly.await.unwrap() {
        Ok(r) => r,
        Err(e) => panic!(
            "{e}: sitl mode {:?} at {:?}",
            state.borrow().mode,
            state.borrow().position
        ),
    };
    assert_eq!(report.outcome, FlightEnd::Released, "{report:#?}");
    assert!(
        report.message.contains("during the climb"),
        "{}",
        report.message
    );
    assert_eq!(report.setpoints_sent, 0, "never streamed");
    assert_eq!(state.borrow().mode, navbridge::link::Mode::Manual);
    stop.send(()).unwrap();
    let _ = task.await.unwrap();
}

/// `--latency-ms` is vehicle time: at 10 times real time a command's ack
/// comes back two latencies of simulated time later (not ten).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn latency_is_vehicle_time_at_any_speed() {
    let mut cfg = SitlConfig::new(scenario(), 1);
    cfg.endpoints = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    cfg.speed = 10.0;
    cfg.link_faults.latency = Duration::from_millis(500);
    let sitl = Sitl::bind(cfg.validated().unwrap()).await.unwrap();
    let port = sitl.local_addrs()[0].port();
    let mut state = sitl.watch();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(sitl.run(async move {
        let _ = stopped.await;
    }));
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    sock.connect(("127.0.0.1", port)).await.unwrap();
    sim_sleep(&mut state, 1.0).await;
    let cmd = Msg::COMMAND_LONG(dialect::COMMAND_LONG_DATA {
        param1: 148.0, // AUTOPILOT_VERSION
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let sent_at = state.borrow().sim_time_s;
    sock.send(&encode_v2(255, 190, 0, &cmd)).await.unwrap();
    let mut buf = [0u8; 2048];
    let acked_at = tokio::time::timeout(HANG_GUARD, async {
        loop {
            let n = sock.recv(&mut buf).await.unwrap();
            let acked = decode_all(&buf[..n]).iter().any(|(_, m)| {
                matches!(m, Msg::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_REQUEST_MESSAGE)
            });
            if acked {
                return state.borrow().sim_time_s;
            }
        }
    })
    .await
    .expect("an ack");
    let round_trip = acked_at - sent_at;
    assert!(
        (0.98..1.6).contains(&round_trip),
        "round trip {round_trip:.2} s of vehicle time, 2 x 0.5 s expected"
    );
    stop.send(()).unwrap();
    let _ = task.await.unwrap();
}

/// A controller that climbs at full rate: into the world's ceiling (60 m).
struct Climb;

impl Controller for Climb {
    fn reset(&mut self) {}
    fn act(&mut self, _: &navbridge::observation::Observation) -> navbridge::vehicle::Action {
        [0.0, -1.0, 1.0]
    }
    fn name(&self) -> String {
        "climb".into()
    }
}

/// Flies the mission of `seed` with `controller`, as `tweak` sets the bridge.
async fn flown_by(
    controller: fn(&EnvConfig) -> Box<dyn Controller>,
    flavour: Flavour,
    seed: u64,
    tweak: impl FnOnce(&mut BridgeConfig),
) -> Run {
    let mut link = support::udp(scenario());
    link.controller = controller;
    let sitl_tweak = |cfg: &mut SitlConfig| {
        cfg.flavour = flavour;
        cfg.seed = seed;
        cfg.speed = 8.0;
    };
    let run = support::fly(link, sitl_tweak, tweak, |_| {}).await;
    Run {
        flight: run.flight.expect("flight"),
        sitl: run.sitl,
    }
}

/// A crash reaches `fly` as the autopilot reports it: PX4's heartbeat says
/// FLIGHT_TERMINATION, ArduPilot says "Crash: Disarming" and disarms; both
/// end in "collision", and the simulator agrees there was one.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crash_reaches_fly_as_a_collision() {
    for flavour in [Flavour::Px4, Flavour::ArduPilot] {
        let r = flown_by(|_| Box::new(Climb), flavour, 1, |_| {}).await;
        let f = &r.flight;
        assert_eq!(
            f.outcome,
            FlightEnd::Mission(navbridge::env::Outcome::Collision),
            "{flavour:?}: {f:#?}"
        );
        assert!(f.message.starts_with("collision"), "{}", f.message);
        assert!(r.sitl.collision.is_some(), "the simulator saw it");
        let json = serde_json::to_value(f).unwrap();
        assert_eq!(json["outcome"], "collision");
    }
}

/// The harness and the wire fly the same eval episodes (the SITL drawing
/// each by its episode seed) to the same outcomes and similar paths.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_wire_agrees_with_the_harness() {
    use navbridge::env::Env;
    let env_cfg = EnvConfig::default();
    let mut env = Env::new(env_cfg.clone(), vec![scenario()], Default::default()).unwrap();
    for i in 0..3 {
        let seed = navbridge::seed::eval_episode_seed(0, 0, i);
        let spec = env.draw(seed).unwrap();
        let mut c = Reactive::for_env(&env_cfg);
        let harness = navbridge::eval::run_episode(&mut env, &mut c, spec, false, None).unwrap();
        let harness_rules = |b: &mut BridgeConfig| {
            b.safety.max_time = Some(Duration::from_secs_f32(env_cfg.max_time_s));
            b.safety.no_progress_after = Duration::from_secs(400);
        };
        let wire = flown_by(reactive, Flavour::Px4, seed, harness_rules).await;
        let word = serde_json::to_value(harness.outcome).unwrap();
        assert_eq!(
            word,
            wire.flight.outcome.word(),
            "episode {i} (seed {seed}): {:#?}",
            wire.flight
        );
        let ratio = wire.flight.path_length_m / harness.path_length_m;
        assert!(
            (0.8..1.25).contains(&ratio),
            "episode {i}: path ratio {ratio}"
        );
    }
}
