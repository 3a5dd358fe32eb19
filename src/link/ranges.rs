//! The 35 beams on the wire (design.md, "MAVLink edge"): one DISTANCE_SENSOR
//! per beam with `id` = beam index, orientation CUSTOM and the beam's
//! quaternion in body FRD, distances in cm; a reading at or beyond
//! `max_distance` means nothing in range. Ordinary rangefinders with a
//! standard rotation and OBSTACLE_DISTANCE sectors update every beam inside
//! their field of view. The SITL encodes with the same functions the bridge
//! decodes with, so they cannot drift apart.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::dialect::{self, MavDistanceSensor, MavFrame, MavSensorOrientation};
use super::Msg;
use crate::observation::NUM_BEAMS;
use crate::sensing::{beam_angles, beam_body_frd, beam_quaternion, ELEVATIONS_DEG};

/// Field of view assumed for a standard-rotation rangefinder that reports
/// none, degrees (full angle).
pub const DEFAULT_FOV_DEG: f32 = 30.0;

/// The shortest distance our range messages claim to measure, cm.
pub const MIN_DISTANCE_CM: u16 = 10;

/// One beam's new reading, m (`f32::INFINITY` = nothing in range).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamReading {
    /// Beam index 0..35.
    pub beam: usize,
    /// Range, m; infinite when the sensor saw nothing within its range.
    pub range_m: f32,
}

/// DISTANCE_SENSOR for beam `i` at `range_m`, with the sensor's
/// `max_range_m` (a reading at the maximum means "nothing in range").
pub fn distance_sensor(time_boot_ms: u32, i: usize, range_m: f32, max_range_m: f32) -> Msg {
    let max_cm = (max_range_m * 100.0).round().clamp(1.0, 65535.0) as u16;
    let cur = if range_m.is_finite() {
        (range_m * 100.0).round().clamp(0.0, f32::from(max_cm)) as u16
    } else {
        max_cm
    };
    Msg::DISTANCE_SENSOR(dialect::DISTANCE_SENSOR_DATA {
        time_boot_ms,
        min_distance: MIN_DISTANCE_CM,
        max_distance: max_cm,
        current_distance: cur,
        mavtype: MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER,
        id: i as u8,
        orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_CUSTOM,
        covariance: 0,
        horizontal_fov: 0.0,
        vertical_fov: 0.0,
        quaternion: beam_quaternion(i),
        signal_quality: 0,
    })
}

/// OBSTACLE_DISTANCE for the horizontal ring: sector `k` at `-90 + 30 k`
/// degrees holds the level beam of azimuth plane `k`; the rest are unknown.
pub fn obstacle_distance(time_usec: u64, ranges_m: &[f32; NUM_BEAMS], max_range_m: f32) -> Msg {
    let max_cm = (max_range_m * 100.0).round().clamp(1.0, 65534.0) as u16;
    let mut distances = [u16::MAX; 72];
    for (k, d) in distances.iter_mut().take(7).enumerate() {
        let r = ranges_m[crate::sensing::beam_index(k, 2)];
        *d = if r >= max_range_m {
            max_cm + 1
        } else {
            (r * 100.0).round().clamp(0.0, f32::from(max_cm)) as u16
        };
    }
    Msg::OBSTACLE_DISTANCE(dialect::OBSTACLE_DISTANCE_DATA {
        time_usec,
        distances,
        min_distance: MIN_DISTANCE_CM,
        max_distance: max_cm,
        sensor_type: MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER,
        increment: 30,
        increment_f: 30.0,
        angle_offset: -90.0,
        frame: MavFrame::MAV_FRAME_BODY_FRD,
    })
}

/// The body-FRD axis of a standard sensor rotation, if it is one we map.
fn standard_axis(o: MavSensorOrientation) -> Option<Vector3<f32>> {
    use MavSensorOrientation as O;
    let yaw = |deg: f32| {
        let r = deg.to_radians();
        Some(Vector3::new(r.cos(), r.sin(), 0.0))
    };
    match o {
        O::MAV_SENSOR_ROTATION_NONE => yaw(0.0),
        O::MAV_SENSOR_ROTATION_YAW_45 => yaw(45.0),
        O::MAV_SENSOR_ROTATION_YAW_90 => yaw(90.0),
        O::MAV_SENSOR_ROTATION_YAW_135 => yaw(135.0),
        O::MAV_SENSOR_ROTATION_YAW_180 => yaw(180.0),
        O::MAV_SENSOR_ROTATION_YAW_225 => yaw(225.0),
        O::MAV_SENSOR_ROTATION_YAW_270 => yaw(270.0),
        O::MAV_SENSOR_ROTATION_YAW_315 => yaw(315.0),
        O::MAV_SENSOR_ROTATION_PITCH_90 => Some(Vector3::new(0.0, 0.0, -1.0)),
        O::MAV_SENSOR_ROTATION_PITCH_270 => Some(Vector3::new(0.0, 0.0, 1.0)),
        _ => None,
    }
}

/// The reading of a DISTANCE_SENSOR in metres (infinite when at or beyond
/// its maximum, `None` when the message is unusable).
fn reading_m(d: &dialect::DISTANCE_SENSOR_DATA) -> Option<f32> {
    if d.max_distance == 0 {
        return None;
    }
    if d.current_distance >= d.max_distance {
        return Some(f32::INFINITY);
    }
    Some(f32::from(d.current_distance.max(d.min_distance)) / 100.0)
}

/// The beams a DISTANCE_SENSOR updates, pushed onto `out`.
pub fn decode_distance_sensor(d: &dialect::DISTANCE_SENSOR_DATA, out: &mut Vec<BeamReading>) {
    let Some(range_m) = reading_m(d) else { return };
    if d.orientation == MavSensorOrientation::MAV_SENSOR_ROTATION_CUSTOM {
        let [w, x, y, z] = d.quaternion;
        let n = (w * w + x * x + y * y + z * z).sqrt();
        if n.is_finite() && n > 0.5 {
            let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
            let axis = q * Vector3::x();
            // The beam it is (within 5 degrees), else every beam in its FOV.
            let fov = if d.horizontal_fov > 0.0 {
                d.horizontal_fov.to_degrees()
            } else {
                10.0
            };
            push_within(&axis, fov, range_m, out);
        } else if (d.id as usize) < NUM_BEAMS {
            out.push(BeamReading {
                beam: d.id as usize,
                range_m,
            });
        }
        return;
    }
    if let Some(axis) = standard_axis(d.orientation) {
        let fov = if d.horizontal_fov > 0.0 {
            d.horizontal_fov.to_degrees()
        } else {
            DEFAULT_FOV_DEG
        };
        push_within(&axis, fov, range_m, out);
    }
}

fn push_within(axis: &Vector3<f32>, fov_deg: f32, range_m: f32, out: &mut Vec<BeamReading>) {
    let cos_half = (0.5 * fov_deg.clamp(1.0, 180.0) + 0.01).to_radians().cos();
    for i in 0..NUM_BEAMS {
        if beam_body_frd(i).dot(axis) >= cos_half {
            out.push(BeamReading { beam: i, range_m });
        }
    }
}

/// How an OBSTACLE_DISTANCE's angles are measured (common.xml: `frame`,
/// "Defaults to MAV_FRAME_GLOBAL, which is north aligned. For body-mounted
/// sensors use MAV_FRAME_BODY_FRD").
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SectorFrame {
    /// Angles from the vehicle's front, clockwise.
    Body,
    /// Angles from north, clockwise: rotated by the vehicle's heading.
    North,
}

/// The frame of an OBSTACLE_DISTANCE, `None` for one we cannot place. PX4
/// names the same three (PX4-Autopilot `msg/ObstacleDistance.msg`: GLOBAL
/// and LOCAL_NED north-aligned, BODY_FRD front-aligned).
pub fn sector_frame(frame: MavFrame) -> Option<SectorFrame> {
    match frame {
        MavFrame::MAV_FRAME_BODY_FRD => Some(SectorFrame::Body),
        MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_LOCAL_NED => Some(SectorFrame::North),
        _ => None,
    }
}

/// The level beams an OBSTACLE_DISTANCE updates, pushed onto `out`. A
/// north-aligned message (MAV_FRAME_GLOBAL, the field's default, or
/// MAV_FRAME_LOCAL_NED) is turned into the body frame by `heading_rad` (the
/// vehicle's yaw, clockwise from north); without a heading it updates
/// nothing, nor does a message in any other frame.
pub fn decode_obstacle_distance(
    d: &dialect::OBSTACLE_DISTANCE_DATA,
    heading_rad: Option<f32>,
    out: &mut Vec<BeamReading>,
) {
    let inc = if d.increment_f > 0.0 {
        d.increment_f
    } else {
        f32::from(d.increment)
    };
    if !(inc.is_finite() && inc > 0.0) || d.max_distance == 0 || !d.angle_offset.is_finite() {
        return;
    }
    // Body azimuth + `rotate_deg` = the message's angle.
    let rotate_deg = match sector_frame(d.frame) {
        Some(SectorFrame::Body) => 0.0,
        Some(SectorFrame::North) => match heading_rad.filter(|h| h.is_finite()) {
            Some(h) => h.to_degrees(),
            None => return,
        },
        None => return,
    };
    let level = ELEVATIONS_DEG.iter().position(|&e| e == 0.0).unwrap_or(2);
    for i in (0..NUM_BEAMS).filter(|i| i % ELEVATIONS_DEG.len() == level) {
        let angle = (beam_angles(i).0.to_degrees() + rotate_deg).rem_euclid(360.0);
        let k = ((angle - d.angle_offset) / inc).round();
        let k = k.rem_euclid(360.0 / inc).round() as usize;
        if k >= d.distances.len() {
            continue;
        }
        // Only sectors whose centre is within half an increment of the beam.
        let centre = d.angle_offset + k as f32 * inc;
        let off = ((centre - angle + 540.0).rem_euclid(360.0) - 180.0).abs();
        if off > 0.5 * inc + 0.01 {
            continue;
        }
        let v = d.distances[k];
        if v == u16::MAX {
            continue;
        }
        let range_m = if v > d.max_distance {
            f32::INFINITY
        } else {
            f32::from(v.max(d.min_distance)) / 100.0
        };
        out.push(BeamReading { beam: i, range_m });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_beam_round_trips_through_distance_sensor() {
        let mut out = Vec::new();
        for i in 0..NUM_BEAMS {
            let Msg::DISTANCE_SENSOR(d) = distance_sensor(0, i, 3.21 + i as f32 * 0.1, 10.0) else {
                unreachable!()
            };
            out.clear();
            decode_distance_sensor(&d, &mut out);
            assert_eq!(out.len(), 1, "beam {i}: {out:?}");
            assert_eq!(out[0].beam, i);
            assert!((out[0].range_m - (3.21 + i as f32 * 0.1)).abs() < 0.006);
        }
        let Msg::DISTANCE_SENSOR(d) = distance_sensor(0, 5, 10.0, 10.0) else {
            unreachable!()
        };
        out.clear();
        decode_distance_sensor(&d, &mut out);
        assert!(out[0].range_m.is_infinite());
    }

    #[test]
    fn standard_rotations_update_the_beams_they_see() {
        let Msg::DISTANCE_SENSOR(mut d) = distance_sensor(0, 0, 2.0, 10.0) else {
            unreachable!()
        };
        d.orientation = MavSensorOrientation::MAV_SENSOR_ROTATION_NONE;
        d.quaternion = [0.0; 4];
        let mut out = Vec::new();
        decode_distance_sensor(&d, &mut out);
        assert_eq!(
            out,
            vec![BeamReading {
                beam: crate::sensing::FORWARD_BEAM,
                range_m: 2.0
            }]
        );
        d.orientation = MavSensorOrientation::MAV_SENSOR_ROTATION_YAW_90;
        out.clear();
        decode_distance_sensor(&d, &mut out);
        assert_eq!(
            out.iter().map(|b| b.beam).collect::<Vec<_>>(),
            vec![crate::sensing::beam_index(6, 2)]
        );
    }

    #[test]
    fn obstacle_distance_ring_round_trips() {
        let mut r = [10.0; NUM_BEAMS];
        for k in 0..7 {
            r[crate::sensing::beam_index(k, 2)] = 1.0 + k as f32;
        }
        r[crate::sensing::beam_index(6, 2)] = 10.0;
        let Msg::OBSTACLE_DISTANCE(d) = obstacle_distance(0, &r, 10.0) else {
            unreachable!()
        };
        let mut out = Vec::new();
        decode_obstacle_distance(&d, None, &mut out);
        assert_eq!(out.len(), 7);
        for b in &out[..6] {
            assert!((b.range_m - r[b.beam]).abs() < 0.01, "{b:?}");
        }
        assert!(out[6].range_m.is_infinite());
    }

    /// A message whose sector `k` (of 72, 5 degrees each, offset 0) reads
    /// `cm`, every other sector unknown, in `frame`.
    fn one_sector(k: usize, cm: u16, frame: MavFrame) -> dialect::OBSTACLE_DISTANCE_DATA {
        let mut distances = [u16::MAX; 72];
        distances[k] = cm;
        dialect::OBSTACLE_DISTANCE_DATA {
            time_usec: 0,
            distances,
            min_distance: 10,
            max_distance: 1000,
            sensor_type: MavDistanceSensor::MAV_DISTANCE_SENSOR_LASER,
            increment: 5,
            increment_f: 5.0,
            angle_offset: 0.0,
            frame,
        }
    }

    fn beams(d: &dialect::OBSTACLE_DISTANCE_DATA, heading: Option<f32>) -> Vec<BeamReading> {
        let mut out = Vec::new();
        decode_obstacle_distance(d, heading, &mut out);
        out
    }

    #[test]
    fn a_north_aligned_sector_is_rotated_by_the_heading() {
        // Something due east (90 deg from north) at 4 m.
        for frame in [MavFrame::MAV_FRAME_GLOBAL, MavFrame::MAV_FRAME_LOCAL_NED] {
            let d = one_sector(18, 400, frame);
            // Facing north: it is on the right (azimuth +90).
            let b = beams(&d, Some(0.0));
            assert_eq!(b.len(), 1, "{frame:?}: {b:?}");
            assert_eq!(b[0].beam, crate::sensing::beam_index(6, 2));
            assert!((b[0].range_m - 4.0).abs() < 1e-6);
            // Facing east: straight ahead.
            let b = beams(&d, Some(90f32.to_radians()));
            assert_eq!(b[0].beam, crate::sensing::FORWARD_BEAM, "{frame:?}");
            // Facing 120 deg: 30 deg to the left.
            let b = beams(&d, Some(120f32.to_radians()));
            assert_eq!(b[0].beam, crate::sensing::beam_index(2, 2), "{frame:?}");
            // Facing south: on the left (azimuth -90).
            let b = beams(&d, Some(180f32.to_radians()));
            assert_eq!(b[0].beam, crate::sensing::beam_index(0, 2), "{frame:?}");
            // Facing west: behind, no beam sees it.
            assert!(beams(&d, Some(270f32.to_radians())).is_empty());
            // No heading yet: it cannot be placed.
            assert!(beams(&d, None).is_empty());
        }
    }

    #[test]
    fn a_body_frd_sector_ignores_the_heading() {
        let d = one_sector(18, 400, MavFrame::MAV_FRAME_BODY_FRD);
        for heading in [None, Some(0.0), Some(2.0), Some(-1.0)] {
            let b = beams(&d, heading);
            assert_eq!(b.len(), 1);
            assert_eq!(b[0].beam, crate::sensing::beam_index(6, 2), "{heading:?}");
        }
    }

    #[test]
    fn other_frames_update_nothing() {
        for frame in [MavFrame::MAV_FRAME_LOCAL_ENU, MavFrame::MAV_FRAME_MISSION] {
            assert!(beams(&one_sector(0, 400, frame), Some(0.0)).is_empty());
        }
    }
}
