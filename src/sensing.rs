//! The range sensor ring: 35 beams in 7 azimuth planes x 5 elevations,
//! relative to the heading (design.md), and the scan of a world.
//!
//! Beam `i` has azimuth index `i / 5` (-90, -60, -30, 0, 30, 60, 90 deg,
//! positive to the right) and elevation index `i % 5` (-60, -30, 0, 30, 60
//! deg, positive up). Beam 17 looks straight ahead.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::observation::{RangeScan, NUM_BEAMS};
use crate::world::{Scratch, World};

/// Azimuths of the 7 vertical planes, degrees, positive clockwise (right).
pub const AZIMUTHS_DEG: [f32; 7] = [-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0];
/// Elevations within each plane, degrees, positive up.
pub const ELEVATIONS_DEG: [f32; 5] = [-60.0, -30.0, 0.0, 30.0, 60.0];
/// Index of the level elevation (0°) within each plane.
pub const LEVEL_ELEVATION: usize = 2;
const _: () = assert!(ELEVATIONS_DEG[LEVEL_ELEVATION] == 0.0);
/// Index of the forward, level beam.
pub const FORWARD_BEAM: usize = beam_index(3, LEVEL_ELEVATION);

/// Index of the beam at azimuth index `az` (0..7), elevation index `el` (0..5).
pub const fn beam_index(az: usize, el: usize) -> usize {
    az * ELEVATIONS_DEG.len() + el
}

/// Azimuth and elevation of beam `i`, radians.
pub fn beam_angles(i: usize) -> (f32, f32) {
    (
        AZIMUTHS_DEG[i / ELEVATIONS_DEG.len()].to_radians(),
        ELEVATIONS_DEG[i % ELEVATIONS_DEG.len()].to_radians(),
    )
}

/// Beam `i` as a unit vector in body FRD (forward, right, down).
pub fn beam_body_frd(i: usize) -> Vector3<f32> {
    let (az, el) = beam_angles(i);
    Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin())
}

/// The rotation from body forward to beam `i`, as a quaternion `[w, x, y,
/// z]` in body FRD: yaw by the azimuth, then pitch up by the elevation. This
/// is what goes into DISTANCE_SENSOR.quaternion.
pub fn beam_quaternion(i: usize) -> [f32; 4] {
    let (az, el) = beam_angles(i);
    let (sy, cy) = (0.5 * az).sin_cos();
    let (sp, cp) = (0.5 * el).sin_cos();
    // q = q_yaw(az) * q_pitch(el), roll 0 (aerospace ZYX).
    [cy * cp, -sy * sp, cy * sp, sy * cp]
}

/// `(cos, sin)` of the 5 elevations, computed once.
fn elevation_trig() -> &'static [(f32, f32); ELEVATIONS_DEG.len()] {
    static TRIG: std::sync::OnceLock<[(f32, f32); ELEVATIONS_DEG.len()]> =
        std::sync::OnceLock::new();
    TRIG.get_or_init(|| {
        std::array::from_fn(|e| {
            let el = ELEVATIONS_DEG[e].to_radians();
            (el.cos(), el.sin())
        })
    })
}

/// The sensor's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Maximum range of every beam, m (no hit reads this).
    pub range_m: f32,
    /// Radius of each beam's footprint, m (0 = thin rays); see
    /// `world::beam`. Default: the vehicle's size, so that what the vehicle
    /// would hit along a beam shows on that beam.
    pub beam_radius_m: f32,
}

impl Default for SensorConfig {
    fn default() -> Self {
        SensorConfig {
            range_m: 10.0,
            beam_radius_m: 0.5,
        }
    }
}

impl SensorConfig {
    /// World-frame unit vectors of the 35 beams for a level vehicle at
    /// `heading` (x north, y east, z up).
    ///
    /// Hot path (once per step): the trigonometry is done once per azimuth
    /// plane (7 bearings) and once per process for the 5 elevations, instead
    /// of once per beam; every value is computed by the same expression as
    /// per beam, so the directions are bit for bit the same.
    pub fn beam_directions(heading: f32) -> [Vector3<f32>; NUM_BEAMS] {
        let elevations = elevation_trig();
        let bearings: [(f32, f32); AZIMUTHS_DEG.len()] = std::array::from_fn(|a| {
            let bearing = heading + AZIMUTHS_DEG[a].to_radians();
            (bearing.cos(), bearing.sin())
        });
        std::array::from_fn(|i| {
            let (cb, sb) = bearings[i / ELEVATIONS_DEG.len()];
            let (ce, se) = elevations[i % ELEVATIONS_DEG.len()];
            Vector3::new(ce * cb, ce * sb, se)
        })
    }

    /// Casts the 35 beams in `world` from `position` at `heading`.
    pub fn scan(
        &self,
        world: &World,
        position: &Point3<f32>,
        heading: f32,
        scratch: &mut Scratch,
    ) -> RangeScan {
        let dirs = Self::beam_directions(heading);
        let mut ranges = [self.range_m; NUM_BEAMS];
        world.scan_footprint(
            position,
            &dirs,
            self.range_m,
            self.beam_radius_m,
            &mut ranges,
            scratch,
        );
        RangeScan::from_simulation(ranges, self.range_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Quaternion, UnitQuaternion};

    #[test]
    fn layout_matches_design() {
        assert_eq!(FORWARD_BEAM, 17);
        assert_eq!(
            beam_angles(0),
            ((-90f32).to_radians(), (-60f32).to_radians())
        );
        assert_eq!(beam_angles(34), (90f32.to_radians(), 60f32.to_radians()));
        assert_eq!(beam_index(3, 2), 17);
        let f = beam_body_frd(FORWARD_BEAM);
        assert!((f - Vector3::x()).norm() < 1e-6);
        // Beam 32 (az +90, el 0): straight right.
        assert!((beam_body_frd(beam_index(6, 2)) - Vector3::y()).norm() < 1e-6);
        // Elevation +60 points up, i.e. negative down in FRD.
        assert!(beam_body_frd(beam_index(3, 4)).z < -0.8);
    }

    #[test]
    fn quaternions_rotate_forward_onto_each_beam() {
        for i in 0..NUM_BEAMS {
            let [w, x, y, z] = beam_quaternion(i);
            let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
            let v = q * Vector3::x();
            assert!((v - beam_body_frd(i)).norm() < 1e-5, "beam {i}: {v:?}");
        }
    }

    #[test]
    fn cached_trigonometry_gives_the_same_directions_bit_for_bit() {
        for k in -40..=40 {
            let heading = k as f32 * 0.0797;
            let d = SensorConfig::beam_directions(heading);
            for (i, di) in d.iter().enumerate() {
                let (az, el) = beam_angles(i);
                let bearing = heading + az;
                let want =
                    Vector3::new(el.cos() * bearing.cos(), el.cos() * bearing.sin(), el.sin());
                assert_eq!(*di, want, "heading {heading}, beam {i}");
            }
        }
    }

    #[test]
    fn world_directions_follow_heading() {
        let d = SensorConfig::beam_directions(std::f32::consts::FRAC_PI_2);
        // Heading east: forward beam points east, the +90 beam points south.
        assert!((d[FORWARD_BEAM] - Vector3::y()).norm() < 1e-6);
        assert!((d[beam_index(6, 2)] - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-6);
    }
}
