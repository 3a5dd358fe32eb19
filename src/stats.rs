//! Statistics the reports share: the Wilson score interval of a rate.
//!
//! Hand-written: it is four lines of arithmetic with a fixed z, and the
//! statistics crates we looked at (statrs) offer distributions, not this
//! interval; the tests pin it to published values.

use serde::{Deserialize, Serialize};

/// z of a two-sided 95 % interval (the normal distribution's 97.5 % quantile).
pub const Z95: f64 = 1.959_963_984_540_054;

/// A confidence interval of a rate, both ends in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// The Wilson score 95 % interval of `hits` out of `n` trials (Wilson 1927;
/// Agresti & Coull 1998). Unlike the normal approximation it stays inside
/// [0, 1] and is not empty at 0 or n hits. `n` = 0 says nothing: [0, 1].
/// `hits` above `n` is clamped to `n`.
pub fn wilson95(hits: u64, n: u64) -> Interval {
    if n == 0 {
        return Interval { lo: 0.0, hi: 1.0 };
    }
    let (k, n) = (hits.min(n) as f64, n as f64);
    let p = k / n;
    let z2 = Z95 * Z95;
    let denom = 1.0 + z2 / n;
    let centre = (p + z2 / (2.0 * n)) / denom;
    let half = Z95 / denom * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt();
    // At 0 or n hits the ends are exactly 0 or 1 (rounding leaves 1e-16).
    let lo = if k == 0.0 { 0.0 } else { centre - half };
    let hi = if k == n { 1.0 } else { centre + half };
    Interval {
        lo: lo.max(0.0),
        hi: hi.min(1.0),
    }
}

/// [`wilson95`] of a rate measured over `n` trials (the hit count is the
/// rate times `n`, rounded: reports store rates, not counts).
pub fn wilson95_of_rate(rate: f64, n: u64) -> Interval {
    wilson95((rate * n as f64).round().max(0.0) as u64, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(i: Interval, lo: f64, hi: f64) {
        assert!(
            (i.lo - lo).abs() < 5e-5 && (i.hi - hi).abs() < 5e-5,
            "{i:?} vs [{lo}, {hi}]"
        );
    }

    /// Reference values from statsmodels 0.15.0
    /// `proportion_confint(k, n, method="wilson")`: 0/10 [0, 0.27753],
    /// 10/10 [0.72247, 1], 50/100 [0.40383, 0.59617], 1/10 [0.01788, 0.40415].
    #[test]
    fn wilson_matches_published_values() {
        close(wilson95(0, 10), 0.0, 0.27753);
        close(wilson95(10, 10), 0.72247, 1.0);
        close(wilson95(50, 100), 0.40383, 0.59617);
        close(wilson95(1, 10), 0.01788, 0.40415);
    }

    #[test]
    fn edge_cases_stay_inside_the_unit_interval() {
        assert_eq!(wilson95(0, 0), Interval { lo: 0.0, hi: 1.0 });
        assert_eq!(wilson95(12, 10), wilson95(10, 10));
        assert_eq!((wilson95(0, 7).lo, wilson95(7, 7).hi), (0.0, 1.0));
        let i = wilson95_of_rate(0.9825, 2000);
        assert!(i.lo < 0.9825 && 0.9825 < i.hi && i.hi <= 1.0);
        // 1965/2000, the SB3 table's FRSVG(0) average: [97.6, 98.7] %
        // there (scipy) and in statsmodels ([0.97576, 0.98739]).
        assert_eq!(
            ((1000.0 * i.lo).round(), (1000.0 * i.hi).round()),
            (976.0, 987.0)
        );
    }
}
