//! Steady wind plus gusts, and what of them reaches the vehicle's ground
//! velocity. The wind acts on the airframe through its drag (a change of
//! wind Δw accelerates the vehicle at [`DRAG_PER_S`]·Δw, not at once by
//! Δw), and the velocity loop fights that: its proportional term at
//! 1 / `lag_tau_s` (PX4's MPC_XY_VEL_P_ACC) and its integrator at
//! [`VEL_I_PER_S2`] (PX4's MPC_XY_VEL_I_ACC), which absorbs a steady wind.
//! So a steady wind alone is rejected (the episode starts with the loop
//! settled in it, as a hovering PX4 is), and gusts are felt, with either
//! response model: at most `DRAG_PER_S / (1 / lag_tau_s + DRAG_PER_S)` of
//! a gust's speed, about a fifth (docs/realism.md, "Wind").

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::Realism;

/// The airframe's linear drag per unit mass, 1/s: how fast a change of the
/// air's velocity becomes a change of the vehicle's. Faessler, Franchi and
/// Scaramuzza (2018) identified 0.39-0.54 1/s for the rotor drag of their
/// quadrotor; we take the middle.
pub const DRAG_PER_S: f32 = 0.45;
/// The velocity loop's integral gain, m/s² per m of velocity error
/// integrated, 1/s²: PX4's MPC_XY_VEL_I_ACC default.
pub const VEL_I_PER_S2: f32 = 0.4;

/// One episode's wind.
#[derive(Debug, Clone)]
pub struct Wind {
    steady: Vector3<f32>,
    gust: Vector3<f32>,
    /// Ground-velocity error the wind has caused and the loop not yet
    /// removed, m/s.
    error: Vector3<f32>,
    /// The integrator's acceleration against the wind's drag, m/s².
    integral: Vector3<f32>,
    /// The loop's proportional gain, 1/s.
    gain_p: f32,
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
            error: Vector3::zeros(),
            integral: Vector3::zeros(),
            gain_p: 1.0 / r.lag_tau_s,
            sigma: r.gust_mps,
            tau_s: r.gust_tau_s,
            rng,
        };
        if w.sigma > 0.0 {
            w.gust = w.normal2() * w.sigma;
        }
        // Settled: the integrator holds the drag of the wind at the start.
        w.integral = w.velocity() * DRAG_PER_S;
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

    /// Advances `h` seconds (exact Ornstein-Uhlenbeck step of the gusts,
    /// then one semi-implicit step of the loop's error, stable for any `h`)
    /// and returns the ground-velocity error: wind not yet rejected.
    pub fn advance(&mut self, h: f32) -> Vector3<f32> {
        if self.sigma > 0.0 {
            let a = (-h / self.tau_s).exp();
            let kick = self.normal2() * (self.sigma * (1.0 - a * a).sqrt());
            self.gust = self.gust * a + kick;
        }
        // d error/dt = drag·(wind − error) − P·error − integral,
        // d integral/dt = I·error.
        let push = self.velocity() * DRAG_PER_S - self.integral;
        self.error = (self.error + push * h) / (1.0 + h * (DRAG_PER_S + self.gain_p));
        self.integral += self.error * (VEL_I_PER_S2 * h);
        self.error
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

    #[test]
    fn a_step_of_wind_is_felt_through_drag_and_then_integrated_away() {
        // px4-like's loop (τ 0.5 s), calm, then the wind steps to 1 m/s.
        let r = Realism::preset(Preset::Px4Like);
        let mut w = Wind::new(
            &Realism {
                wind_mps: 0.0,
                gust_mps: 0.0,
                ..r
            },
            crate::seed::rng(3, 4),
        );
        w.steady = Vector3::new(1.0, 0.0, 0.0);
        let (h, mut peak, mut drift) = (0.01f32, 0.0f32, 0.0f32);
        for _ in 0..4000 {
            let e = w.advance(h);
            peak = peak.max(e.x);
            drift += e.x * h;
        }
        // Bounded by drag / (P + drag) = 0.45 / 2.45 of the step.
        assert!((0.14..0.184).contains(&peak), "peak {peak}");
        // The displacement the loop lets through: drag / I = 1.125 s × 1 m/s.
        assert!(
            (drift - DRAG_PER_S / VEL_I_PER_S2).abs() < 0.03,
            "drift {drift}"
        );
        assert!(w.advance(h).norm() < 0.01, "the integrator absorbs it");
    }
}
