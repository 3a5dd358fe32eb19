//! Steady wind plus gusts, and what of it reaches the vehicle's ground
//! velocity. The velocity loop tracks a ground-velocity command and its
//! integrator absorbs the wind; what it has not absorbed yet (the change of
//! the wind over the last [`REJECTION_S`]) pushes the vehicle. So a steady
//! wind alone is rejected (the episode starts with the loop settled in it, as
//! a hovering PX4 is), and gusts are felt, with either response model.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::Realism;

/// Time constant with which the velocity loop absorbs a change of wind, s.
pub const REJECTION_S: f32 = 1.0;

/// One episode's wind.
#[derive(Debug, Clone)]
pub struct Wind {
    steady: Vector3<f32>,
    gust: Vector3<f32>,
    absorbed: Vector3<f32>,
    sigma: f32,
    tau_s: f32,
    rng: ChaCha8Rng,
}

impl Wind {
    /// The steady wind's direction and the first gust drawn from `rng`.
    pub fn new(r: &Realism, mut rng: ChaCha8Rng) -> Self {
        let dir = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let steady = Vector3::new(dir.cos(), dir.sin(), 0.0) * r.wind_mps;
        let mut w = Wind {
            steady,
            gust: Vector3::zeros(),
            absorbed: steady,
            sigma: r.gust_mps,
            tau_s: r.gust_tau_s,
            rng,
        };
        if w.sigma > 0.0 {
            w.gust = w.normal2() * w.sigma;
        }
        w
    }

    /// Whether there is any wind at all.
    pub fn is_calm(&self) -> bool {
        self.steady == Vector3::zeros() && self.sigma == 0.0
    }

    /// The wind now (world frame, m/s).
    pub fn velocity(&self) -> Vector3<f32> {
        self.steady + self.gust
    }

    fn normal2(&mut self) -> Vector3<f32> {
        let x: f32 = StandardNormal.sample(&mut self.rng);
        let y: f32 = StandardNormal.sample(&mut self.rng);
        Vector3::new(x, y, 0.0)
    }

    /// Advances `h` seconds (exact Ornstein-Uhlenbeck step of the gusts)
    /// and returns the ground-velocity error: wind not yet rejected.
    pub fn advance(&mut self, h: f32) -> Vector3<f32> {
        if self.sigma > 0.0 {
            let a = (-h / self.tau_s).exp();
            let kick = self.normal2() * (self.sigma * (1.0 - a * a).sqrt());
            self.gust = self.gust * a + kick;
        }
        let w = self.velocity();
        self.absorbed += (w - self.absorbed) * (h / REJECTION_S).min(1.0);
        w - self.absorbed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::realism::Preset;

    #[test]
    fn steady_wind_is_rejected_and_gusts_are_felt_with_their_sigma() {
        let calm_gusts = Realism {
            wind_mps: 2.0,
            ..Realism::default()
        };
        let mut w = Wind::new(&calm_gusts, crate::seed::rng(1, 2));
        assert!((w.velocity().norm() - 2.0).abs() < 1e-5);
        assert_eq!(w.advance(0.05), Vector3::zeros());
        let r = Realism::preset(Preset::Harsh);
        let mut w = Wind::new(&r, crate::seed::rng(1, 2));
        let n = 20_000;
        let (mut var, mut felt) = (0.0f64, 0.0f64);
        for _ in 0..n {
            felt += w.advance(0.05).norm() as f64;
            var += (w.gust.x as f64).powi(2);
        }
        let sd = (var / n as f64).sqrt();
        assert!((sd - r.gust_mps as f64).abs() < 0.25, "gust sd {sd}");
        assert!(felt / n as f64 > 0.05, "gusts must push the vehicle");
    }
}
