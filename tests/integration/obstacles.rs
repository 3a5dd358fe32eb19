//! Obstacles out: `fly --forward-obstacles` against the SITL over real UDP
//! on loopback. The SITL records every OBSTACLE_DISTANCE beside the true
//! ranges of the level beams when it arrived; the sectors must match the
//! world. The same flight checks that setpoints streamed for more than a
//! second before OFFBOARD was asked for. Deadlines only guard against
//! hangs; waits for the vehicle are in its simulated time.

use crate::support;

use std::path::Path;

use navbridge::bridge::{obstacles, FlightEnd};
use navbridge::env::EnvConfig;
use navbridge::link::dialect::{MavDistanceSensor, MavFrame};
use navbridge::link::Flavour;
use navbridge::world::Scenario;

/// The sector each level beam (azimuth -90..90 by 30) lands in.
const LEVEL_SECTORS: [usize; 7] = [54, 60, 66, 0, 6, 12, 18];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarded_obstacles_match_the_world() {
    let cluttered = Scenario::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/cluttered.toml"
    )))
    .unwrap();
    let run = support::fly(
        support::udp(cluttered),
        |c| c.flavour = Flavour::Px4,
        |b| b.forward_obstacles = true,
        |_| {},
    )
    .await;
    let (flight, sitl) = (run.flight.expect("flight"), run.sitl);
    let max_range = EnvConfig::default().sensor.range_m;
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
