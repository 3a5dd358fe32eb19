//! Obstacles out: `fly --forward-obstacles` against the SITL over real UDP
//! on loopback. The SITL records every OBSTACLE_DISTANCE beside the true
//! ranges of the level beams when it arrived; the sectors must match the
//! world. The same flight checks that setpoints streamed for more than a
//! second before OFFBOARD was asked for. Deadlines only guard against
//! hangs; waits for the vehicle are in its simulated time.

use std::path::Path;
use std::time::Duration;

use navbridge::bridge::{self, obstacles, BridgeConfig, FlightEnd, Goal};
use navbridge::link::dialect::{MavDistanceSensor, MavFrame};
use navbridge::link::Flavour;
use navbridge::reactive::Reactive;
use navbridge::sitl::{Sitl, SitlConfig};
use navbridge::world::Scenario;

const HANG_GUARD: Duration = Duration::from_secs(300);

fn scenario() -> Scenario {
    Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/cluttered.toml"
    )))
    .unwrap()
}

/// The sector each level beam (azimuth -90..90 by 30) lands in.
const LEVEL_SECTORS: [usize; 7] = [54, 60, 66, 0, 6, 12, 18];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarded_obstacles_match_the_world() {
    let speed = 4.0;
    let mut cfg = SitlConfig::new(scenario(), 1);
    cfg.flavour = Flavour::Px4;
    cfg.endpoints = vec!["udpin:127.0.0.1:0".parse().unwrap()];
    cfg.speed = speed;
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
    b.time_scale = speed;
    b.connect_timeout = Duration::from_secs(20);
    b.forward_obstacles = true;
    // Wide watchdogs: a loaded machine slows the SITL, never the mission.
    b.safety.stale_ranges = Duration::from_secs(2);
    b.safety.heartbeat_timeout = Duration::from_secs(8);
    b.safety.stale_state = Duration::from_secs(3);
    b.safety.trapped_after = Duration::from_secs(180);
    let env = b.env.clone();
    let max_range = env.sensor.range_m;
    let flight = bridge::fly(
        b,
        Box::new(Reactive::for_env(&env)),
        tokio::time::sleep(HANG_GUARD),
    )
    .await
    .expect("flight");
    let until = state.borrow().sim_time_s + 0.4;
    tokio::time::timeout(HANG_GUARD, state.wait_for(|s| s.sim_time_s >= until))
        .await
        .unwrap()
        .unwrap();
    stop.send(()).unwrap();
    let sitl = task.await.unwrap();
    // The flight itself is other tests' business; this one needs it to
    // have flown a while in control.
    assert!(
        matches!(flight.outcome, FlightEnd::Mission(_)),
        "{flight:#?}"
    );

    // PX4 wants more than a second of setpoints before OFFBOARD.
    let lead = flight.engage_lead_s.expect("engaged");
    assert!(lead >= 1.0, "setpoints led OFFBOARD by {lead} s");

    // About 10 Hz of vehicle time, from the first range message to the end.
    let log = &sitl.obstacles;
    assert!(flight.obstacle_messages_sent > 0);
    assert!(
        log.received as f64 >= 0.5 * 10.0 * sitl.sim_time_s.min(100.0) * 0.5,
        "{} OBSTACLE_DISTANCE in {:.0} s",
        log.received,
        sitl.sim_time_s
    );
    assert!(log.received <= flight.obstacle_messages_sent);
    let (mut compared, mut close) = (0usize, 0usize);
    // The same over the sectors whose true range was within the sensor's.
    let (mut near, mut near_close) = (0usize, 0usize);
    for s in &log.samples {
        let d = &s.message;
        assert_eq!(d.frame, MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!(d.sensor_type, MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER);
        assert_eq!((d.increment, d.increment_f, d.angle_offset), (5, 5.0, 0.0));
        assert_eq!(d.max_distance, (max_range * 100.0) as u16);
        assert_eq!(d.min_distance, 10);
        for (k, &v) in d.distances.iter().enumerate() {
            if !LEVEL_SECTORS.contains(&k) {
                assert_eq!(v, u16::MAX, "sector {k} has no level beam");
            }
        }
        for (az, &k) in LEVEL_SECTORS.iter().enumerate() {
            let v = d.distances[k];
            if v == u16::MAX {
                continue; // not heard recently: unknown, allowed
            }
            compared += 1;
            let seen = if v > d.max_distance {
                max_range
            } else {
                f32::from(v) / 100.0
            };
            let truth = s.truth_m[az].min(max_range);
            // The vehicle moves (at most 3 m/s) and turns between the scan
            // the bridge heard and the moment this arrived.
            let ok = (seen - truth).abs() <= 1.0;
            close += usize::from(ok);
            if s.truth_m[az].is_finite() {
                near += 1;
                near_close += usize::from(ok);
            }
        }
    }
    println!(
        "{}: {} OBSTACLE_DISTANCE received of {} sent in {:.0} s simulated; {close} of {compared} sectors within 1 m of the truth, {near_close} of the {near} with something in range",
        flight.outcome, log.received, flight.obstacle_messages_sent, sitl.sim_time_s
    );
    assert!(compared > 7 * log.samples.len() / 2, "{compared} compared");
    assert!(
        close as f64 >= 0.9 * compared as f64,
        "{close} of {compared} sectors within 1 m of the truth"
    );
    // Obstacles were in range, and those sectors match too.
    assert!(near >= 50, "{near} sectors with something in range");
    assert!(
        near_close as f64 >= 0.8 * near as f64,
        "{near_close} of {near} sectors in range within 1 m"
    );
    assert!(log.summary().contains("OBSTACLE_DISTANCE"));
    // The sectors the bridge sends are what `obstacles` computes.
    assert_eq!(obstacles::SECTORS, 72);
}
