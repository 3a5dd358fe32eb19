//! The policy's observation: the one function that turns ranges and the goal
//! geometry into the normalised vector a controller sees, whether the ranges
//! came from the simulator's ray casts or from DISTANCE_SENSOR messages.
//!
//! The vector ([`OBS_DIM`] = 41 floats) is the newest layout; layouts only
//! ever append, so a policy of an older [`Layout`] reads the first
//! [`Layout::width`] floats of it and flies unchanged:
//!
//! | index  | value                                   | normalised to              | layout |
//! |--------|-----------------------------------------|----------------------------|--------|
//! | 0..35  | beam ranges psi (sensing.rs order)      | range / range_max in [0, 1]| 1 |
//! | 35     | d7, distance to the goal                | d / (d + distance_scale) in [0, 1) | 1 |
//! | 36     | phi_v, vertical angle to the goal       | phi_v / π in [-0.5, 0.5]   | 1 |
//! | 37     | phi_h, goal bearing minus heading       | phi_h / π in [-1, 1]       | 1 |
//! | 38     | velocity forward (along the heading)    | v / velocity_scale in [-2, 2] | 2 |
//! | 39     | velocity to the right                   | v / velocity_scale in [-2, 2] | 2 |
//! | 40     | velocity up                             | v / velocity_scale in [-2, 2] | 2 |
//! | 41     | headroom: the operating ceiling minus the altitude | h / headroom_scale in [-1, 1] | 3 |
//!
//! Layout 2 exists because under a velocity loop's lag (px4-like) the
//! vehicle's motion is not what the policy last asked for, and every
//! autopilot reports it (LOCAL_POSITION_NED); layout 3 because the
//! operating band's ceiling is a fence no beam sees (the vehicle's
//! altitude and the mission's ceiling are known on every vehicle);
//! docs/learning.md.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::vehicle::wrap_angle;

/// Range beams per scan: 7 azimuths x 5 elevations (see `sensing`).
pub const NUM_BEAMS: usize = 35;
/// Width of the observation vector: the newest layout's.
pub const OBS_DIM: usize = NUM_BEAMS + 7;

/// Which prefix of the observation a network reads; recorded in policy
/// cards as `layout_version` and chosen for training by
/// `env.observation_layout`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(try_from = "u32", into = "u32")]
pub enum Layout {
    /// Ranges and the goal vector (38 floats): every policy before layout 2.
    #[default]
    Goal,
    /// Layout 1 and the vehicle's body-frame velocity (41 floats).
    Velocity,
    /// Layout 2 and the headroom below the operating ceiling (42 floats).
    Headroom,
}

impl Layout {
    /// The newest layout: the one [`Observation`] holds in full.
    pub const NEWEST: Layout = Layout::Headroom;

    /// Every layout, oldest first.
    pub const ALL: [Layout; 3] = [Layout::Goal, Layout::Velocity, Layout::Headroom];

    /// The number recorded in cards and configs.
    pub fn version(self) -> u32 {
        match self {
            Layout::Goal => 1,
            Layout::Velocity => 2,
            Layout::Headroom => 3,
        }
    }

    /// Floats of the observation that this layout reads.
    pub fn width(self) -> usize {
        match self {
            Layout::Goal => NUM_BEAMS + 3,
            Layout::Velocity => NUM_BEAMS + 6,
            Layout::Headroom => NUM_BEAMS + 7,
        }
    }

    /// The layout of `version`, if this build knows it.
    pub fn from_version(version: u32) -> Option<Layout> {
        Layout::ALL.into_iter().find(|l| l.version() == version)
    }
}

impl TryFrom<u32> for Layout {
    type Error = String;

    fn try_from(v: u32) -> Result<Self, Self::Error> {
        Layout::from_version(v).ok_or_else(|| {
            format!(
                "observation layout {v} is not one this build knows (1 to {})",
                Layout::NEWEST.version()
            )
        })
    }
}

impl From<Layout> for u32 {
    fn from(l: Layout) -> u32 {
        l.version()
    }
}

/// Why a reading cannot become an observation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObservationError {
    /// A range is NaN, infinite or negative.
    #[error("beam {beam}: range {value} m is not a finite non-negative number")]
    BadRange {
        /// Beam index.
        beam: usize,
        /// The value received.
        value: f32,
    },
    /// Position, heading or goal is not finite.
    #[error("{what} is not finite")]
    NotFinite {
        /// Which input.
        what: &'static str,
    },
}

/// 35 ranges in metres, each in `[0, max_range]`, that know nothing about
/// where they came from. Build one from the simulator, or from MAVLink range
/// messages with [`RangeScan::from_measurements`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeScan {
    ranges_m: [f32; NUM_BEAMS],
    max_range_m: f32,
}

impl RangeScan {
    /// Checks measured ranges: NaN, infinite or negative values are refused
    /// (never silently replaced); values beyond `max_range_m` read as "no
    /// obstacle in range".
    pub fn from_measurements(
        ranges_m: [f32; NUM_BEAMS],
        max_range_m: f32,
    ) -> Result<Self, ObservationError> {
        if !(max_range_m.is_finite() && max_range_m > 0.0) {
            return Err(ObservationError::NotFinite {
                what: "maximum range",
            });
        }
        for (beam, &value) in ranges_m.iter().enumerate() {
            if !value.is_finite() || value < 0.0 {
                return Err(ObservationError::BadRange { beam, value });
            }
        }
        Ok(RangeScan {
            ranges_m: ranges_m.map(|r| r.min(max_range_m)),
            max_range_m,
        })
    }

    /// Ranges from the simulator's ray casts (finite by construction).
    pub(crate) fn from_simulation(ranges_m: [f32; NUM_BEAMS], max_range_m: f32) -> Self {
        debug_assert!(ranges_m.iter().all(|r| r.is_finite() && *r >= 0.0));
        RangeScan {
            ranges_m: ranges_m.map(|r| r.clamp(0.0, max_range_m)),
            max_range_m,
        }
    }

    /// The ranges, m.
    pub fn ranges_m(&self) -> &[f32; NUM_BEAMS] {
        &self.ranges_m
    }

    /// The sensor's maximum range, m.
    pub fn max_range_m(&self) -> f32 {
        self.max_range_m
    }

    /// The nearest reading, m.
    pub fn min_range_m(&self) -> f32 {
        self.ranges_m
            .iter()
            .copied()
            .fold(self.max_range_m, f32::min)
    }
}

/// The goal relative to the vehicle: the paper's xi = [d7, phi_v, phi_h].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalVector {
    /// Straight-line distance, m.
    pub distance_m: f32,
    /// Elevation of the goal seen from the vehicle, rad, in [-π/2, π/2].
    pub vertical_rad: f32,
    /// Goal bearing minus heading, rad, wrapped to (-π, π]; positive means
    /// the goal is to the right.
    pub horizontal_rad: f32,
}

impl GoalVector {
    /// The goal vector from `position` at `heading` to `goal` (world frame:
    /// x north, y east, z up).
    pub fn new(
        position: &Point3<f32>,
        heading: f32,
        goal: &Point3<f32>,
    ) -> Result<Self, ObservationError> {
        if !position.iter().all(|v| v.is_finite()) {
            return Err(ObservationError::NotFinite { what: "position" });
        }
        if !goal.iter().all(|v| v.is_finite()) {
            return Err(ObservationError::NotFinite { what: "goal" });
        }
        if !heading.is_finite() {
            return Err(ObservationError::NotFinite { what: "heading" });
        }
        let d = goal - position;
        let horizontal = (d.x * d.x + d.y * d.y).sqrt();
        Ok(GoalVector {
            distance_m: d.norm(),
            vertical_rad: d.z.atan2(horizontal),
            horizontal_rad: if horizontal > 1e-6 {
                wrap_angle(d.y.atan2(d.x) - heading)
            } else {
                0.0
            },
        })
    }

    /// The goal this vector points at from `position` at `heading`:
    /// [`GoalVector::new`] undone (exact up to rounding, as the
    /// observation's goal is built from the same pose).
    pub fn target_from(&self, position: &Point3<f32>, heading: f32) -> Point3<f32> {
        let (up, level) = self.vertical_rad.sin_cos();
        let (e, n) = (heading + self.horizontal_rad).sin_cos();
        let horizontal = self.distance_m * level;
        position + Vector3::new(n * horizontal, e * horizontal, self.distance_m * up)
    }
}

/// The vehicle's velocity in its own frame: what layout 2 appends.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyVelocity {
    /// Along the heading, m/s.
    pub forward_mps: f32,
    /// To the right of the heading, m/s.
    pub right_mps: f32,
    /// Up, m/s.
    pub up_mps: f32,
}

impl BodyVelocity {
    /// The world-frame velocity `v` (north, east, up) seen from `heading`.
    pub fn from_world(v: &Vector3<f32>, heading: f32) -> Result<Self, ObservationError> {
        if !(v.iter().all(|x| x.is_finite()) && heading.is_finite()) {
            return Err(ObservationError::NotFinite { what: "velocity" });
        }
        let (s, c) = heading.sin_cos();
        Ok(BodyVelocity {
            forward_mps: v.x * c + v.y * s,
            right_mps: -v.x * s + v.y * c,
            up_mps: v.z,
        })
    }

    /// The world-frame velocity (north, east, up) that reads as this from
    /// `heading`: [`BodyVelocity::from_world`] undone.
    pub fn to_world(&self, heading: f32) -> Vector3<f32> {
        let (s, c) = heading.sin_cos();
        Vector3::new(
            self.forward_mps * c - self.right_mps * s,
            self.forward_mps * s + self.right_mps * c,
            self.up_mps,
        )
    }
}

/// How observations are normalised; recorded in every policy card.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Normalisation {
    /// Ranges are divided by this, m (the sensor's range).
    pub range_max_m: f32,
    /// The goal distance d maps to d / (d + distance_scale_m).
    pub distance_scale_m: f32,
    /// Layout 2's velocities are divided by this, m/s (the vehicle's top
    /// speed by default); absent in cards from before layout 2.
    pub velocity_scale_mps: f32,
    /// Layout 3's headroom is divided by this, m (20: a mission at 3-20 m
    /// under a 30 m ceiling reads 0.5-1); absent in cards from before
    /// layout 3.
    pub headroom_scale_m: f32,
}

impl Default for Normalisation {
    fn default() -> Self {
        Normalisation {
            range_max_m: 10.0,
            distance_scale_m: 100.0,
            velocity_scale_mps: 3.0,
            headroom_scale_m: 20.0,
        }
    }
}

/// The normalised observation vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation(pub [f32; OBS_DIM]);

impl Normalisation {
    /// Builds the observation: the one place where normalisation happens.
    /// `headroom_m` is the operating ceiling minus the altitude (negative
    /// above it; a non-finite one reads as no headroom).
    pub fn observe(
        &self,
        scan: &RangeScan,
        goal: &GoalVector,
        velocity: &BodyVelocity,
        headroom_m: f32,
    ) -> Observation {
        let mut o = [0.0f32; OBS_DIM];
        for (dst, r) in o.iter_mut().zip(scan.ranges_m()) {
            *dst = (r / self.range_max_m).clamp(0.0, 1.0);
        }
        let d = goal.distance_m.max(0.0);
        o[NUM_BEAMS] = d / (d + self.distance_scale_m);
        o[NUM_BEAMS + 1] = (goal.vertical_rad / std::f32::consts::PI).clamp(-0.5, 0.5);
        o[NUM_BEAMS + 2] = (goal.horizontal_rad / std::f32::consts::PI).clamp(-1.0, 1.0);
        let v = [velocity.forward_mps, velocity.right_mps, velocity.up_mps];
        for (dst, v) in o[NUM_BEAMS + 3..NUM_BEAMS + 6].iter_mut().zip(v) {
            *dst = (v / self.velocity_scale_mps).clamp(-2.0, 2.0);
        }
        let h = headroom_m / self.headroom_scale_m;
        o[NUM_BEAMS + 6] = if h.is_finite() {
            h.clamp(-1.0, 1.0)
        } else {
            -1.0
        };
        Observation(o)
    }

    /// Range of beam `i` in metres, read back from an observation.
    pub fn range_m(&self, obs: &Observation, i: usize) -> f32 {
        obs.0[i] * self.range_max_m
    }

    /// The vehicle's own velocity, read back from an observation.
    pub fn velocity(&self, obs: &Observation) -> BodyVelocity {
        let v = |k: usize| obs.0[NUM_BEAMS + 3 + k] * self.velocity_scale_mps;
        BodyVelocity {
            forward_mps: v(0),
            right_mps: v(1),
            up_mps: v(2),
        }
    }

    /// `obs` with the goal's bearing replaced by `horizontal_rad` (from
    /// the heading): how the mapper aims the reactive rule at a waypoint.
    pub fn with_goal_bearing(&self, obs: &Observation, horizontal_rad: f32) -> Observation {
        let mut o = *obs;
        o.0[NUM_BEAMS + 2] = (horizontal_rad / std::f32::consts::PI).clamp(-1.0, 1.0);
        o
    }

    /// The goal vector read back from an observation.
    pub fn goal(&self, obs: &Observation) -> GoalVector {
        let n = obs.0[NUM_BEAMS].min(0.999_999);
        GoalVector {
            distance_m: self.distance_scale_m * n / (1.0 - n),
            vertical_rad: obs.0[NUM_BEAMS + 1] * std::f32::consts::PI,
            horizontal_rad: obs.0[NUM_BEAMS + 2] * std::f32::consts::PI,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn bad_ranges_are_refused_with_the_beam() {
        let mut r = [5.0; NUM_BEAMS];
        r[12] = f32::NAN;
        let e = RangeScan::from_measurements(r, 10.0).unwrap_err();
        assert!(
            matches!(e, ObservationError::BadRange { beam: 12, value } if value.is_nan()),
            "{e}"
        );
        r[12] = -1.0;
        assert!(RangeScan::from_measurements(r, 10.0).is_err());
        r[12] = 1e9;
        let s = RangeScan::from_measurements(r, 10.0).unwrap();
        assert_eq!(s.ranges_m()[12], 10.0);
    }

    #[test]
    fn goal_vector_signs() {
        let p = Point3::new(0.0, 0.0, 10.0);
        // Goal due east, vehicle facing north: to the right (+90 deg), below.
        let g = GoalVector::new(&p, 0.0, &Point3::new(0.0, 100.0, 0.0)).unwrap();
        assert!((g.horizontal_rad - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
        assert!(g.vertical_rad < 0.0);
        assert!(GoalVector::new(&p, f32::NAN, &p).is_err());
    }

    #[test]
    fn the_goal_is_found_again_from_its_vector() {
        let p = Point3::new(12.0, -40.0, 9.0);
        for (heading, goal) in [
            (0.3, Point3::new(250.0, 130.0, 15.0)),
            (-2.9, Point3::new(-80.0, -390.0, 4.0)),
            (1.6, Point3::new(12.0, -40.0, 20.0)),
        ] {
            let n = Normalisation::default();
            let obs = n.observe(
                &RangeScan::from_measurements([4.0; NUM_BEAMS], 10.0).unwrap(),
                &GoalVector::new(&p, heading, &goal).unwrap(),
                &BodyVelocity::default(),
                10.0,
            );
            let back = n.goal(&obs).target_from(&p, heading);
            assert!((back - goal).norm() < 0.05, "{goal} came back as {back}");
        }
    }

    #[test]
    fn decode_inverts_encode() {
        let n = Normalisation::default();
        let scan = RangeScan::from_measurements([4.0; NUM_BEAMS], 10.0).unwrap();
        let g = GoalVector {
            distance_m: 250.0,
            vertical_rad: 0.3,
            horizontal_rad: -2.0,
        };
        let o = n.observe(&scan, &g, &BodyVelocity::default(), 5.0);
        let back = n.goal(&o);
        assert!((back.distance_m - 250.0).abs() < 0.01);
        assert!((back.horizontal_rad + 2.0).abs() < 1e-5);
        assert!((n.range_m(&o, 3) - 4.0).abs() < 1e-6);
    }

    #[test]
    fn velocity_is_in_the_vehicle_frame_and_appended_after_layout_1() {
        // Facing east, flying north-east and climbing: forward and to the left.
        let v = BodyVelocity::from_world(&Vector3::new(3.0, 3.0, 1.0), std::f32::consts::FRAC_PI_2)
            .unwrap();
        assert!((v.forward_mps - 3.0).abs() < 1e-5, "{v:?}");
        assert!((v.right_mps + 3.0).abs() < 1e-5, "{v:?}");
        assert_eq!(v.up_mps, 1.0);
        let e = BodyVelocity::from_world(&Vector3::new(f32::NAN, 0.0, 0.0), 0.0).unwrap_err();
        assert_eq!(e, ObservationError::NotFinite { what: "velocity" });
        let n = Normalisation::default();
        let scan = RangeScan::from_measurements([4.0; NUM_BEAMS], 10.0).unwrap();
        let g = GoalVector::new(&Point3::origin(), 0.0, &Point3::new(50.0, 0.0, 0.0)).unwrap();
        let still = n.observe(&scan, &g, &BodyVelocity::default(), 30.0);
        let moving = n.observe(&scan, &g, &v, 30.0);
        let w1 = Layout::Goal.width();
        assert_eq!(
            still.0[..w1],
            moving.0[..w1],
            "layout 1 does not see the velocity"
        );
        let want = [1.0, -1.0, 1.0 / 3.0];
        for (got, want) in moving.0[w1..w1 + 3].iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{:?}", &moving.0[w1..]);
        }
        assert_eq!(Layout::NEWEST.width(), OBS_DIM);
    }

    #[test]
    fn headroom_is_appended_after_layout_2_scaled_and_bounded() {
        let n = Normalisation::default();
        let scan = RangeScan::from_measurements([4.0; NUM_BEAMS], 10.0).unwrap();
        let g = GoalVector::new(&Point3::origin(), 0.0, &Point3::new(50.0, 0.0, 0.0)).unwrap();
        let v = BodyVelocity {
            forward_mps: 2.0,
            ..BodyVelocity::default()
        };
        let w2 = Layout::Velocity.width();
        let at = |h: f32| n.observe(&scan, &g, &v, h);
        assert_eq!(
            at(5.0).0[..w2],
            at(50.0).0[..w2],
            "layout 2 does not see it"
        );
        assert_eq!(Layout::Headroom.width(), w2 + 1);
        for (h, want) in [
            (5.0, 0.25),
            (20.0, 1.0),
            (500.0, 1.0),
            (-4.0, -0.2),
            (-90.0, -1.0),
        ] {
            assert!((at(h).0[w2] - want).abs() < 1e-6, "headroom {h} m");
        }
        assert_eq!(at(f32::NAN).0[w2], -1.0);
    }

    #[test]
    fn layouts_round_trip_and_unknown_ones_are_named() {
        for l in Layout::ALL {
            assert_eq!(Layout::try_from(l.version()), Ok(l));
        }
        assert_eq!(Layout::default(), Layout::Goal);
        let e = Layout::try_from(4).unwrap_err();
        assert!(e.contains("observation layout 4"), "{e}");
        assert!(e.contains("1 to 3"), "{e}");
    }

    proptest! {
        #[test]
        fn observation_stays_in_bounds(
            ranges in proptest::array::uniform32(0.0f32..1e6),
            extra in proptest::array::uniform3(0.0f32..1e6),
            px in -1e5f32..1e5, py in -1e5f32..1e5, pz in -1e3f32..1e3,
            gx in -1e5f32..1e5, gy in -1e5f32..1e5, gz in -1e3f32..1e3,
            heading in -100.0f32..100.0,
            headroom in -1e4f32..1e4,
        ) {
            let mut r = [0.0f32; NUM_BEAMS];
            r[..32].copy_from_slice(&ranges);
            r[32..].copy_from_slice(&extra);
            let scan = RangeScan::from_measurements(r, 10.0).unwrap();
            let g = GoalVector::new(&Point3::new(px, py, pz), heading, &Point3::new(gx, gy, gz)).unwrap();
            let v = BodyVelocity::from_world(&Vector3::new(px, py, pz), heading).unwrap();
            let o = Normalisation::default().observe(&scan, &g, &v, headroom);
            for v in &o.0[..NUM_BEAMS] { prop_assert!((0.0..=1.0).contains(v)); }
            prop_assert!((0.0..1.0).contains(&o.0[NUM_BEAMS]));
            prop_assert!((-0.5..=0.5).contains(&o.0[NUM_BEAMS + 1]));
            prop_assert!((-1.0..=1.0).contains(&o.0[NUM_BEAMS + 2]));
            for v in &o.0[NUM_BEAMS + 3..NUM_BEAMS + 6] { prop_assert!((-2.0..=2.0).contains(v)); }
            prop_assert!((-1.0..=1.0).contains(&o.0[NUM_BEAMS + 6]));
            prop_assert!(o.0.iter().all(|v| v.is_finite()));
        }
    }
}
