//! What the rangefinders get wrong. Each return gets Gaussian noise, or is
//! an outlier (uniform in [0, max]: multipath, a bird, rain), or is lost (a
//! dark or glancing surface: no return). Each beam also dies now and then
//! for a while (a dirty window, a sensor reset): a two-state Markov chain
//! per beam with the configured long-run dead fraction and mean outage.
//!
//! A dead beam and a lost return read the maximum range: "no return" is what
//! a ToF/lidar rangefinder reports then (VL53L1X range status "signal fail",
//! TFmini strength below threshold both give no distance, which PX4 turns
//! into "out of range": no obstacle). The policy's input has no "unknown"
//! value, and max range is the dangerous reading (it looks free), so it is
//! the one to train and test against.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::Realism;
use crate::observation::NUM_BEAMS;

/// One episode's range errors.
#[derive(Debug, Clone)]
pub struct RangeNoise {
    sigma: f32,
    outliers: f32,
    dropouts: f32,
    dead_fraction: f32,
    outage_s: f32,
    dead: [bool; NUM_BEAMS],
    range_rng: ChaCha8Rng,
    beam_rng: ChaCha8Rng,
}

impl RangeNoise {
    /// Each beam starts dead with the long-run dead fraction.
    pub fn new(r: &Realism, range_rng: ChaCha8Rng, mut beam_rng: ChaCha8Rng) -> Self {
        let p = r.beam_dropout;
        let dead = std::array::from_fn(|_| p > 0.0 && beam_rng.random::<f32>() < p);
        RangeNoise {
            sigma: r.range_sigma_m,
            outliers: r.range_outlier_fraction,
            dropouts: r.range_dropout_fraction,
            dead_fraction: p,
            outage_s: r.beam_outage_s,
            dead,
            range_rng,
            beam_rng,
        }
    }

    /// Advances the beams' outages by `dt` s and corrupts `ranges` (true
    /// ranges, max range = no hit) in place.
    pub fn corrupt(&mut self, ranges: &mut [f32; NUM_BEAMS], max_range_m: f32, dt: f32) {
        self.advance_outages(dt);
        for (r, dead) in ranges.iter_mut().zip(self.dead) {
            if dead {
                *r = max_range_m;
                continue;
            }
            if *r >= max_range_m {
                continue;
            }
            let u: f32 = self.range_rng.random();
            if u < self.dropouts {
                *r = max_range_m;
            } else if u < self.dropouts + self.outliers {
                *r = self.range_rng.random_range(0.0..max_range_m);
            } else if self.sigma > 0.0 {
                let n: f32 = StandardNormal.sample(&mut self.range_rng);
                *r = (*r + n * self.sigma).clamp(0.0, max_range_m);
            }
        }
    }

    fn advance_outages(&mut self, dt: f32) {
        let p = self.dead_fraction;
        if p <= 0.0 || dt <= 0.0 {
            return;
        }
        let recover = (dt / self.outage_s).min(1.0);
        let fail = if p >= 1.0 {
            1.0
        } else {
            (p * recover / (1.0 - p)).min(1.0)
        };
        for d in self.dead.iter_mut() {
            let u: f32 = self.beam_rng.random();
            *d = if *d {
                u >= recover || p >= 1.0
            } else {
                u < fail
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realism::Preset;

    #[test]
    fn dead_fraction_noise_and_outliers_match_the_knobs() {
        let r = Realism::preset(Preset::Harsh);
        let mut n = RangeNoise::new(&r, crate::seed::rng(3, 1), crate::seed::rng(3, 2));
        let (mut maxed, mut err2, mut near, mut total) = (0usize, 0.0f64, 0usize, 0usize);
        for _ in 0..2000 {
            let mut ranges = [5.0f32; NUM_BEAMS];
            n.corrupt(&mut ranges, 10.0, 1.0);
            for v in ranges {
                total += 1;
                if v == 10.0 {
                    maxed += 1;
                } else if (v - 5.0).abs() < 1.5 {
                    near += 1;
                    err2 += ((v - 5.0) as f64).powi(2);
                }
            }
        }
        let maxed = maxed as f64 / total as f64;
        // Dead beams (20 %) plus lost returns (5 % of the live ones).
        let want = 0.2 + 0.8 * 0.05;
        assert!((maxed - want).abs() < 0.03, "max-range fraction {maxed}");
        let sd = (err2 / near as f64).sqrt();
        assert!((sd - 0.3).abs() < 0.03, "sigma {sd}");
        let off = 1.0 - maxed - near as f64 / total as f64;
        assert!(off > 0.02 && off < 0.06, "outliers {off}");
    }
}
