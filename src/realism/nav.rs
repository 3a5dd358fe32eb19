//! The position and heading estimate: the truth plus noise plus a slowly
//! drifting bias (a random walk), as a GNSS/INS or visual-inertial estimate
//! drifts. The noise is not white: an estimator's output is filtered, so it
//! is a first-order Gauss-Markov process with correlation time
//! [`NOISE_TAU_S`] and the configured σ, the same whether it is sampled once
//! per env step or at the SITL's telemetry rates. The policy's goal vector is built from the estimate;
//! the beams are cast from the true pose (the sensors are on the vehicle).

use nalgebra::{Point3, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::Realism;

/// Correlation time of the estimate's noise, s.
pub const NOISE_TAU_S: f32 = 1.0;

/// One episode's estimation errors.
#[derive(Debug, Clone)]
pub struct NavNoise {
    bias: Vector3<f32>,
    heading_bias: f32,
    noise: Option<(Vector3<f32>, f32)>,
    sigma: f32,
    drift: f32,
    heading_sigma: f32,
    heading_drift: f32,
    /// Seconds since the first estimate: how long the bias has walked.
    elapsed_s: f32,
    rng: ChaCha8Rng,
}

impl NavNoise {
    /// No bias yet; noise from `rng`.
    pub fn new(r: &Realism, rng: ChaCha8Rng) -> Self {
        NavNoise {
            bias: Vector3::zeros(),
            heading_bias: 0.0,
            noise: None,
            sigma: r.position_sigma_m,
            drift: r.position_drift_m_per_sqrt_s,
            heading_sigma: r.heading_sigma_rad,
            heading_drift: r.heading_drift_rad_per_sqrt_s,
            elapsed_s: 0.0,
            rng,
        }
    }

    /// Whether the position estimate differs from the truth at all.
    pub fn is_noisy(&self) -> bool {
        self.sigma > 0.0 || self.drift > 0.0
    }

    /// The 1-σ horizontal and vertical accuracy of the estimate now, m:
    /// what a consistent estimator reports (ESTIMATOR_STATUS's
    /// `pos_horiz_accuracy`, the root of the two axes' variances): the
    /// noise's variance plus the bias's, which grows with the time walked.
    pub fn accuracy_m(&self) -> (f32, f32) {
        let per_axis = self.sigma * self.sigma + self.drift * self.drift * self.elapsed_s;
        ((2.0 * per_axis).sqrt(), per_axis.sqrt())
    }

    fn n(&mut self) -> f32 {
        StandardNormal.sample(&mut self.rng)
    }

    fn n3(&mut self) -> Vector3<f32> {
        Vector3::new(self.n(), self.n(), self.n())
    }

    /// The estimate of the pose `(position, heading)`, `dt` seconds after
    /// the previous one (0 for the first).
    pub fn estimate(
        &mut self,
        position: &Point3<f32>,
        heading: f32,
        dt: f32,
    ) -> (Point3<f32>, f32) {
        self.elapsed_s += dt.max(0.0);
        let walk = dt.max(0.0).sqrt();
        let db = self.n3() * (self.drift * walk);
        self.bias += db;
        self.heading_bias += self.n() * self.heading_drift * walk;
        let (fresh, fresh_h) = (self.n3(), self.n());
        let (noise, hnoise) = match self.noise {
            None => (fresh * self.sigma, fresh_h * self.heading_sigma),
            Some((n, h)) => {
                let a = (-dt.max(0.0) / NOISE_TAU_S).exp();
                let k = (1.0 - a * a).sqrt();
                (
                    n * a + fresh * (self.sigma * k),
                    h * a + fresh_h * (self.heading_sigma * k),
                )
            }
        };
        self.noise = Some((noise, hnoise));
        (
            position + self.bias + noise,
            crate::vehicle::wrap_angle(heading + self.heading_bias + hnoise),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realism::Preset;

    #[test]
    fn the_bias_drifts_slowly_and_the_same_seed_gives_the_same_estimate() {
        let r = Realism::preset(Preset::Harsh);
        let p = Point3::new(1.0, 2.0, 3.0);
        let mut a = NavNoise::new(&r, crate::seed::rng(5, 9));
        let mut b = NavNoise::new(&r, crate::seed::rng(5, 9));
        let mut far = 0.0f32;
        for _ in 0..300 {
            let (ea, ha) = a.estimate(&p, 0.5, 1.0);
            assert_eq!((ea, ha), b.estimate(&p, 0.5, 1.0));
            far = far.max((ea - p).norm());
        }
        // 300 s at 0.1 m/√s: a bias of a few metres, not tens.
        assert!(far > 0.5 && far < 15.0, "{far}");
        // The accuracy claimed: √(2 (0.5² + 0.1² · 300)) m across, √(0.5² + 3) m up.
        let (h, v) = a.accuracy_m();
        assert!((h - 6.5f32.sqrt()).abs() < 1e-3, "{h}");
        assert!((v - 3.25f32.sqrt()).abs() < 1e-3, "{v}");
    }

    /// Across many episodes, the claimed accuracy is the spread of the
    /// horizontal error: the estimator is consistent.
    #[test]
    fn the_claimed_accuracy_is_the_error_s_spread() {
        let r = Realism::preset(Preset::Harsh);
        let p = Point3::new(0.0, 0.0, 10.0);
        let mut sq = 0.0f64;
        let mut claimed = 0.0;
        let n = 2000;
        for episode in 0..n {
            let mut nav = NavNoise::new(&r, crate::seed::rng(11, episode));
            let mut e = p;
            for _ in 0..100 {
                e = nav.estimate(&p, 0.0, 1.0).0;
            }
            let d = e - p;
            sq += f64::from(d.x * d.x + d.y * d.y);
            claimed = nav.accuracy_m().0;
        }
        let spread = (sq / f64::from(n as u32)).sqrt() as f32;
        assert!(
            (spread / claimed - 1.0).abs() < 0.1,
            "{spread} against {claimed}"
        );
    }
}
