//! Obstacles out (`--forward-obstacles`): what the bridge's beams see goes
//! to the autopilot as OBSTACLE_DISTANCE, so that PX4's collision
//! prevention, ArduPilot's proximity library and the ground station's
//! obstacle view see it too. 72 sectors of 5 degrees in MAV_FRAME_BODY_FRD
//! (sector 0 straight ahead, clockwise), each the nearest of the level
//! beams whose azimuth falls in it; sectors no fresh beam covers are
//! UINT16_MAX ("unknown", common.xml), a beam that saw nothing in range is
//! `max_distance + 1` ("no obstacle"). The 30 and 60 degree beams above and
//! below the horizon stay out: PX4 and ArduPilot read the message as a
//! horizontal scan.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use tokio::time::Instant;

use super::connection::Connection;
use super::shutdown::Shutdown;
use super::telemetry::RangeFusion;
use crate::link::dialect::{self, MavDistanceSensor, MavFrame};
use crate::link::ranges::MIN_DISTANCE_CM;
use crate::link::Msg;
use crate::observation::NUM_BEAMS;
use crate::sensing::{beam_angles, ELEVATIONS_DEG};

/// Sectors in one message (the message's fixed array).
pub const SECTORS: usize = 72;
/// Width of a sector, degrees.
pub const INCREMENT_DEG: u8 = 5;
/// How often it is sent, Hz (vehicle time).
pub const RATE_HZ: f32 = 10.0;

/// The sector (0..72) a body azimuth in degrees (clockwise from the front)
/// falls in.
pub fn sector_of(azimuth_deg: f32) -> usize {
    let k = (azimuth_deg / f32::from(INCREMENT_DEG)).round() as i64;
    k.rem_euclid(SECTORS as i64) as usize
}

/// The 72 distances, cm, from the level beams of `ranges` updated within
/// `stale` of `now`; `max_range_m` is the sensor's range.
pub fn sectors(
    ranges: &RangeFusion,
    now: Instant,
    stale: Duration,
    max_range_m: f32,
) -> [u16; SECTORS] {
    let max_cm = max_distance_cm(max_range_m);
    let level = ELEVATIONS_DEG.iter().position(|&e| e == 0.0).unwrap_or(2);
    let mut out = [u16::MAX; SECTORS];
    for i in (0..NUM_BEAMS).filter(|i| i % ELEVATIONS_DEG.len() == level) {
        let fresh = ranges.updated[i].is_some_and(|t| now.saturating_duration_since(t) <= stale);
        if !fresh {
            continue;
        }
        let r = ranges.ranges_m[i];
        let cm = if !r.is_finite() || r >= max_range_m {
            max_cm + 1
        } else {
            (r * 100.0)
                .round()
                .clamp(f32::from(MIN_DISTANCE_CM), f32::from(max_cm)) as u16
        };
        let k = sector_of(beam_angles(i).0.to_degrees());
        // Min-pooling: UINT16_MAX (unknown) is above every distance.
        out[k] = out[k].min(cm);
    }
    out
}

/// The sensor's range in cm as OBSTACLE_DISTANCE's `max_distance` (one
/// below the largest value, which must stay free for `max_distance + 1`).
fn max_distance_cm(max_range_m: f32) -> u16 {
    (max_range_m * 100.0).round().clamp(1.0, 65533.0) as u16
}

/// OBSTACLE_DISTANCE for `distances`, stamped `time_usec` (since our boot).
pub fn message(distances: [u16; SECTORS], max_range_m: f32, time_usec: u64) -> Msg {
    Msg::OBSTACLE_DISTANCE(dialect::OBSTACLE_DISTANCE_DATA {
        time_usec,
        distances,
        min_distance: MIN_DISTANCE_CM,
        max_distance: max_distance_cm(max_range_m),
        sensor_type: MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER,
        increment: INCREMENT_DEG,
        increment_f: f32::from(INCREMENT_DEG),
        angle_offset: 0.0,
        frame: MavFrame::MAV_FRAME_BODY_FRD,
    })
}

/// Sends OBSTACLE_DISTANCE every `period` (wall time) once the first range
/// message has come, until `shutdown`; beams older than `stale` (wall) are
/// unknown. Counts what it sent in `sent`.
pub async fn sender(
    link: Arc<Connection>,
    period: Duration,
    stale: Duration,
    max_range_m: f32,
    mut shutdown: Shutdown,
    sent: Arc<AtomicU64>,
) {
    let started = Instant::now();
    let telemetry = link.telemetry();
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = shutdown.wait() => return,
            _ = tick.tick() => {}
        }
        let now = Instant::now();
        let distances = {
            let t = telemetry.borrow();
            if t.ranges.latest.is_none() {
                continue;
            }
            sectors(&t.ranges, now, stale, max_range_m)
        };
        let usec = (now - started).as_micros() as u64;
        link.send(&message(distances, max_range_m, usec)).await;
        sent.fetch_add(1, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::ranges::decode_obstacle_distance;
    use crate::sensing::beam_index;

    #[test]
    fn level_beams_land_in_their_sectors() {
        assert_eq!(sector_of(0.0), 0);
        assert_eq!(sector_of(30.0), 6);
        assert_eq!(sector_of(90.0), 18);
        assert_eq!(sector_of(-30.0), 66);
        assert_eq!(sector_of(-90.0), 54);
        assert_eq!(sector_of(357.6), 0);
    }

    #[tokio::test(start_paused = true)]
    async fn sectors_hold_fresh_level_beams_only() {
        let mut f = RangeFusion::default();
        let t0 = Instant::now();
        for az in 0..7 {
            for el in 0..5 {
                let i = beam_index(az, el);
                f.ranges_m[i] = 1.0 + az as f32 + 0.1 * el as f32;
                f.updated[i] = Some(t0);
            }
        }
        f.ranges_m[beam_index(6, 2)] = f32::INFINITY;
        f.ranges_m[beam_index(5, 2)] = 0.02;
        f.updated[beam_index(4, 2)] = None;
        f.latest = Some(t0);
        tokio::time::advance(Duration::from_millis(100)).await;
        let s = sectors(&f, Instant::now(), Duration::from_millis(500), 10.0);
        // -90 deg: the level beam of plane 0 (1.0 m + 0.2 elevation index 2).
        assert_eq!(s[54], 120);
        assert_eq!(s[60], 220);
        assert_eq!(s[66], 320);
        assert_eq!(s[0], 420);
        assert_eq!(s[12], MIN_DISTANCE_CM, "clamped to the minimum");
        assert_eq!(s[18], 1001, "nothing in range: max_distance + 1");
        // Plane 4 (+30 deg, sector 6) never heard: unknown, as is every
        // sector without a level beam.
        let known: Vec<usize> = (0..SECTORS).filter(|&k| s[k] != u16::MAX).collect();
        assert_eq!(known, vec![0, 12, 18, 54, 60, 66]);
        let s = sectors(&f, Instant::now(), Duration::from_millis(50), 10.0);
        assert!(s.iter().all(|&v| v == u16::MAX), "all stale: {s:?}");
    }

    #[tokio::test(start_paused = true)]
    async fn what_goes_out_decodes_to_the_same_beams() {
        let mut f = RangeFusion::default();
        let now = Instant::now();
        for az in 0..7 {
            let i = beam_index(az, 2);
            f.ranges_m[i] = 2.0 + az as f32;
            f.updated[i] = Some(now);
        }
        let Msg::OBSTACLE_DISTANCE(d) =
            message(sectors(&f, now, Duration::from_secs(1), 10.0), 10.0, 0)
        else {
            unreachable!()
        };
        assert_eq!(d.frame, MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!((d.min_distance, d.max_distance), (10, 1000));
        let mut out = Vec::new();
        decode_obstacle_distance(&d, Some(1.0), &mut out);
        assert_eq!(out.len(), 7);
        for b in out {
            assert!((b.range_m - f.ranges_m[b.beam]).abs() < 0.006, "{b:?}");
        }
    }
}
