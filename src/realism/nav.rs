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
            rng,
        }
    }

    /// Whether the position estimate differs from the truth at all.
    pub fn is_noisy(&self) -> bool {
        self.sigma > 0.0 || self.drift > 0.0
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
    }
}
