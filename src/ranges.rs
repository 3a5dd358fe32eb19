//! What the mapper reads from one scan beyond its numbers: a level beam
//! that is dead (it reads no return in front of a surface its elevation
//! neighbours both hit), and how often obstacles thin enough to hide
//! between the beams (stems, posts) have stood in the scan lately.
//!
//! Why: realism's beam outages make a beam read the maximum range for
//! seconds (docs/realism.md), which looks free; flying fast at a wall that
//! only the dead forward beam would have read is what crashed the
//! mapper-loop in the cities when it flew faster. And the speed a stopping
//! rule may fly depends on what can appear late between the 30° beams:
//! stems can, walls cannot (docs/results.md, "Dead beams read from their
//! neighbours, and an allowance that follows the stems").

use crate::observation::{Normalisation, Observation};
use crate::sensing::{beam_index, AZIMUTHS_DEG, ELEVATIONS_DEG, LEVEL_ELEVATION};

/// Two elevation neighbours whose horizontal distances differ by at most
/// this stand on one vertical surface, m (range noise under px4-like is
/// σ 0.1 m; 1 m read canopy over undergrowth as a wall in the forests).
pub const SAME_WALL_M: f32 = 0.3;
/// A reading within this of the maximum range is no return, m.
const NO_RETURN_M: f32 = 0.05;
/// A level reading at least this much short of the maximum range is a
/// hit for [`sees_thin_obstacle`], m.
const THIN_HIT_SHORT_M: f32 = 0.5;
/// A level hit with both azimuth neighbours reading at least this much
/// farther is a thin obstacle, m.
pub const THIN_BEYOND_M: f32 = 2.0;
/// Steps the stem rate averages over (an exponential average).
pub const STEM_WINDOW_STEPS: f32 = 20.0;
/// At or below this stem rate the scan is open (walls, few posts); at or
/// above [`STEMS_RATE`] it is among stems. Measured per step over 30
/// missions a world (tuning seed 7): 10-90 % of the cities' rates
/// 0.07-0.33, the forests' 0.16-0.68; the pair is the best of three on
/// tuning seeds 7 and 8.
pub const OPEN_RATE: f32 = 0.22;
/// See [`OPEN_RATE`].
pub const STEMS_RATE: f32 = 0.32;

/// `obs` with each dead-looking level beam reading the surface its ±30°
/// elevation neighbours hit: a level beam with no return whose two
/// neighbours at the same azimuth both hit, at horizontal distances within
/// [`SAME_WALL_M`], reads the nearer of them. A vertical surface that
/// both of them hit crosses the level beam too, unless the beam is dead.
pub fn with_dead_level_beams_read(norm: &Normalisation, obs: &Observation) -> Observation {
    let mut out = *obs;
    let max = norm.range_max_m;
    let (below, above) = (LEVEL_ELEVATION - 1, LEVEL_ELEVATION + 1);
    let horizontal = |e: usize| ELEVATIONS_DEG[e].to_radians().cos();
    for az in 0..AZIMUTHS_DEG.len() {
        let r = |e: usize| norm.range_m(obs, beam_index(az, e));
        let returned = |m: f32| m < max - NO_RETURN_M;
        if returned(r(LEVEL_ELEVATION)) || !returned(r(below)) || !returned(r(above)) {
            continue;
        }
        let (low, high) = (r(below) * horizontal(below), r(above) * horizontal(above));
        if (low - high).abs() <= SAME_WALL_M {
            out.0[beam_index(az, LEVEL_ELEVATION)] = low.min(high) / max;
        }
    }
    out
}

/// Whether a level beam hits something that both its azimuth neighbours
/// read at least [`THIN_BEYOND_M`] beyond (an edge beam needs only its one
/// neighbour): a stem or a post, or a corner seen end on.
pub fn sees_thin_obstacle(norm: &Normalisation, obs: &Observation) -> bool {
    let n = AZIMUTHS_DEG.len();
    let level = |az: usize| norm.range_m(obs, beam_index(az, LEVEL_ELEVATION));
    let max = norm.range_max_m;
    (0..n).any(|az| {
        let r = level(az);
        let beyond = |other: Option<usize>| other.is_none_or(|o| level(o) >= r + THIN_BEYOND_M);
        r < max - THIN_HIT_SHORT_M
            && beyond(az.checked_sub(1))
            && beyond((az + 1 < n).then_some(az + 1))
    })
}

/// An exponential average over [`STEM_WINDOW_STEPS`] of the steps whose
/// scan shows a thin obstacle ([`sees_thin_obstacle`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StemRate(f32);

impl Default for StemRate {
    /// Half the steps: among stems until the scans have shown otherwise.
    fn default() -> Self {
        StemRate(0.5)
    }
}

impl StemRate {
    /// Counts one step's scan.
    pub fn see(&mut self, thin: bool) {
        let x = if thin { 1.0 } else { 0.0 };
        self.0 += (x - self.0) / STEM_WINDOW_STEPS;
    }

    /// How much of the way from open to among stems: 0 at or below
    /// [`OPEN_RATE`], 1 at or above [`STEMS_RATE`], linear between.
    pub fn among_stems(&self) -> f32 {
        ((self.0 - OPEN_RATE) / (STEMS_RATE - OPEN_RATE)).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::OBS_DIM;

    fn scan(set: &[(usize, usize, f32)]) -> (Normalisation, Observation) {
        let norm = Normalisation::default();
        let mut obs = Observation([0.0; OBS_DIM]);
        for az in 0..AZIMUTHS_DEG.len() {
            for el in 0..ELEVATIONS_DEG.len() {
                obs.0[beam_index(az, el)] = 1.0;
            }
        }
        for &(az, el, m) in set {
            obs.0[beam_index(az, el)] = m / norm.range_max_m;
        }
        (norm, obs)
    }

    #[test]
    fn a_dead_level_beam_between_two_hits_on_one_wall_reads_the_wall() {
        let d = 5.0 / 30f32.to_radians().cos();
        let (norm, obs) = scan(&[(3, 1, d), (3, 3, d + 0.1)]);
        let read = with_dead_level_beams_read(&norm, &obs);
        let level = norm.range_m(&read, beam_index(3, LEVEL_ELEVATION));
        assert!((level - 5.0).abs() < 0.01, "{level}");
        // The other azimuths had nothing to infer from.
        let other = norm.range_m(&read, beam_index(2, LEVEL_ELEVATION));
        assert_eq!(other, norm.range_max_m);
    }

    #[test]
    fn hits_at_different_distances_or_a_level_return_are_left_alone() {
        // Canopy above at 5 m, undergrowth below at 6 m: not one wall.
        let (norm, obs) = scan(&[(3, 1, 6.0 / 0.866), (3, 3, 5.0 / 0.866)]);
        assert_eq!(with_dead_level_beams_read(&norm, &obs), obs);
        // The level beam returned: nothing is dead.
        let (norm, obs) = scan(&[(3, 1, 5.8), (3, 2, 7.0), (3, 3, 5.8)]);
        assert_eq!(with_dead_level_beams_read(&norm, &obs), obs);
    }

    #[test]
    fn a_stem_stands_alone_and_a_wall_does_not() {
        let (norm, stem) = scan(&[(3, LEVEL_ELEVATION, 6.0)]);
        assert!(sees_thin_obstacle(&norm, &stem));
        let wall: Vec<_> = (0..7).map(|az| (az, LEVEL_ELEVATION, 6.0)).collect();
        let (norm, wall) = scan(&wall);
        assert!(!sees_thin_obstacle(&norm, &wall));
        let (norm, open) = scan(&[]);
        assert!(!sees_thin_obstacle(&norm, &open));
    }

    #[test]
    fn the_stem_rate_falls_in_the_open_and_rises_among_stems() {
        let mut rate = StemRate::default();
        assert_eq!(rate.among_stems(), 1.0);
        for _ in 0..30 {
            rate.see(false);
        }
        assert_eq!(rate.among_stems(), 0.0, "{rate:?}");
        for _ in 0..30 {
            rate.see(true);
        }
        assert_eq!(rate.among_stems(), 1.0, "{rate:?}");
    }
}
