//! Realism: what separates the paper's ideal vehicle from one that flies.
//! One model, used by `env` (and so `eval` and `train`) and the SITL: the
//! vehicle's response and action latency/loss ([`flight`]), range noise and
//! beam dropout ([`sensor`]), position and heading estimate noise with slow
//! drift ([`nav`]), and steady wind with gusts ([`wind`]).
//!
//! A configuration is a preset (`ideal`, `px4-like`, `harsh`) plus
//! overrides, the `[realism]` table of an env config file:
//!
//! ```toml
//! [realism]
//! preset = "px4-like"
//! range_sigma_m = 0.2
//! ```
//!
//! `ideal` is every knob off: the environment then runs exactly today's eq. 7
//! code path, so every earlier number is reproduced bit for bit. The values of
//! each preset and where they come from: docs/realism.md.

pub mod flight;
pub mod nav;
pub mod sensor;
pub mod wind;

use serde::{Deserialize, Serialize};

use crate::error::InputError;
use crate::vehicle::Response;

/// Longest action latency accepted, ms (beyond it a step's action would
/// arrive after the next one; the env also caps it at one step).
pub const MAX_LATENCY_MS: f32 = 1000.0;

/// A named base configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// The paper's eq. 7 vehicle and perfect sensors.
    #[default]
    Ideal,
    /// A PX4 multicopter with a small ToF/lidar ring, in light wind.
    Px4Like,
    /// The same on a bad day: worse sensors, a lossy slow link, gusts.
    Harsh,
}

impl Preset {
    /// Every preset, in order of harshness.
    pub const ALL: [Preset; 3] = [Preset::Ideal, Preset::Px4Like, Preset::Harsh];

    /// Its name as written on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Ideal => "ideal",
            Preset::Px4Like => "px4-like",
            Preset::Harsh => "harsh",
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Preset {
    type Err = InputError;
    fn from_str(s: &str) -> Result<Self, InputError> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| {
                InputError::invalid(
                    "--realism",
                    format!("unknown preset {s:?}: expected ideal, px4-like or harsh"),
                )
            })
    }
}

/// The response model's name in a `[realism]` table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ResponseKind {
    /// Eq. 7: the command at once.
    Ideal,
    /// First-order lag with limits (`lag_*` fields).
    Lag,
}

/// Defines [`Realism`] (every knob resolved) and [`RealismSpec`] (a preset
/// plus optional overrides, the TOML table) from one field list, so the
/// two cannot drift apart. Written as a macro because serde has no
/// "struct of options with a base" derive.
macro_rules! knobs {
    ($($(#[doc = $doc:literal])* $name:ident: $ty:ty,)*) => {
        /// Every realism knob, resolved (preset plus overrides).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct Realism {
            /// The preset the values started from.
            pub preset: Preset,
            $($(#[doc = $doc])* pub $name: $ty,)*
        }

        /// A `[realism]` table: a preset (default `ideal`) and overrides.
        #[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
        #[serde(default, deny_unknown_fields)]
        pub struct RealismSpec {
            /// The base: `ideal`, `px4-like` or `harsh`.
            #[serde(skip_serializing_if = "Option::is_none")]
            pub preset: Option<Preset>,
            $($(#[doc = $doc])*
            #[serde(skip_serializing_if = "Option::is_none")]
            pub $name: Option<$ty>,)*
        }

        impl RealismSpec {
            /// The preset's values with the overrides applied.
            pub fn resolve(&self) -> Realism {
                let mut r = Realism::preset(self.preset.unwrap_or_default());
                $(if let Some(v) = self.$name { r.$name = v; })*
                r
            }

            /// A table that resolves to exactly `r` (every knob pinned).
            pub fn pinned(r: &Realism) -> RealismSpec {
                RealismSpec {
                    preset: Some(r.preset),
                    $($name: Some(r.$name),)*
                }
            }

            /// Whether nothing is set (an absent table).
            pub fn is_empty(&self) -> bool {
                self.preset.is_none() $(&& self.$name.is_none())*
            }
        }

        impl Realism {
            /// Every knob blended on its own between `a` (level 0), `b`
            /// (level 1) and `c` (level 2) at the level `level()` draws.
            fn blend(a: &Realism, b: &Realism, c: &Realism, mut level: impl FnMut() -> f32) -> Realism {
                Realism {
                    preset: b.preset,
                    $($name: Knob::blend(a.$name, b.$name, c.$name, level()),)*
                }
            }

            /// The knobs that are numbers, by field name (for checks).
            fn numbers(&self) -> Vec<(&'static str, f32)> {
                let mut v = Vec::new();
                $(if let Some(x) = Knob::number(&self.$name) {
                    v.push((stringify!($name), x));
                })*
                v
            }
        }
    };
}

/// A knob's value as a number, if it is one (for the checks), and its
/// blend between three presets (for domain randomisation).
trait Knob: Copy {
    fn number(&self) -> Option<f32>;
    /// The value at `level` on the scale a (0), b (1), c (2).
    fn blend(a: Self, b: Self, c: Self, level: f32) -> Self;
}

impl Knob for f32 {
    fn number(&self) -> Option<f32> {
        Some(*self)
    }
    fn blend(a: f32, b: f32, c: f32, level: f32) -> f32 {
        if level <= 1.0 {
            a + (b - a) * level.max(0.0)
        } else {
            b + (c - b) * (level - 1.0).min(1.0)
        }
    }
}

impl Knob for ResponseKind {
    fn number(&self) -> Option<f32> {
        None
    }
    fn blend(a: Self, b: Self, c: Self, level: f32) -> Self {
        match level {
            l if l < 0.5 => a,
            l if l < 1.5 => b,
            _ => c,
        }
    }
}

/// Domain randomisation (`randomise_realism` in a train config,
/// docs/realism.md): the knobs of the episode of `episode_seed`, each drawn
/// on its own, uniformly on a scale where 0 is `ideal`, 1 `px4-like` and
/// 2 `harsh` (linear in between; the response is eq. 7 below 0.5). The
/// median episode is px4-like on every knob and harsh is the range's edge.
pub fn randomised(episode_seed: u64) -> Realism {
    use rand::Rng;
    let mut rng = crate::seed::rng(episode_seed, crate::seed::stream::RANDOMISE);
    Realism::blend(
        &Realism::preset(Preset::Ideal),
        &Realism::preset(Preset::Px4Like),
        &Realism::preset(Preset::Harsh),
        || rng.random_range(0.0..2.0),
    )
}

knobs! {
    /// How the vehicle follows the command: `ideal` (eq. 7) or `lag`.
    response: ResponseKind,
    /// Lag model: velocity loop time constant, s.
    lag_tau_s: f32,
    /// Lag model: horizontal and vertical acceleration limit, m/s².
    lag_max_accel_mps2: f32,
    /// Lag model: yaw rate limit, rad/s.
    lag_max_yaw_rate_rps: f32,
    /// Delay between the policy's decision and its effect on the vehicle,
    /// vehicle time, ms (0 to [`MAX_LATENCY_MS`], at most one env step).
    latency_ms: f32,
    /// Fraction of steps whose action is lost on the link: the autopilot
    /// keeps flying the previous setpoint.
    action_loss: f32,
    /// Gaussian range noise on every return, standard deviation, m.
    range_sigma_m: f32,
    /// Fraction of returns replaced by an outlier, uniform in [0, max range].
    range_outlier_fraction: f32,
    /// Fraction of returns lost (read max range: no return).
    range_dropout_fraction: f32,
    /// Long-run fraction of time a beam is dead (reads max range).
    beam_dropout: f32,
    /// Mean length of a beam's outage, s.
    beam_outage_s: f32,
    /// Noise on the position estimate (σ per axis, correlated over 1 s), m.
    position_sigma_m: f32,
    /// Random-walk drift of the position estimate, per axis, m/√s.
    position_drift_m_per_sqrt_s: f32,
    /// Noise on the heading estimate (σ, correlated over 1 s), rad.
    heading_sigma_rad: f32,
    /// Random-walk drift of the heading estimate, rad/√s.
    heading_drift_rad_per_sqrt_s: f32,
    /// Steady horizontal wind, m/s (direction drawn per episode).
    wind_mps: f32,
    /// Gusts: standard deviation of the wind's fluctuation per horizontal axis, m/s.
    gust_mps: f32,
    /// Gusts: correlation time, s.
    gust_tau_s: f32,
}

impl Default for Realism {
    fn default() -> Self {
        Realism::preset(Preset::Ideal)
    }
}

impl Realism {
    /// The velocity loop that the bridge's own safety rules assume for
    /// every vehicle (the mapper-loop's stopping table and dynamic window,
    /// the speed governor): PX4's default, px4-like's lag and latency,
    /// whatever the env's realism. The bridge cannot know a vehicle's
    /// tuning, and `fly`'s env has no realism of its own.
    pub fn assumed_loop() -> Self {
        Realism::preset(Preset::Px4Like)
    }

    /// A preset's values (docs/realism.md gives each one's source).
    pub fn preset(preset: Preset) -> Self {
        let deg = |d: f32| d.to_radians();
        let ideal = Realism {
            preset,
            response: ResponseKind::Ideal,
            lag_tau_s: 0.5,
            lag_max_accel_mps2: 3.0,
            lag_max_yaw_rate_rps: std::f32::consts::FRAC_PI_2,
            latency_ms: 0.0,
            action_loss: 0.0,
            range_sigma_m: 0.0,
            range_outlier_fraction: 0.0,
            range_dropout_fraction: 0.0,
            beam_dropout: 0.0,
            beam_outage_s: 2.0,
            position_sigma_m: 0.0,
            position_drift_m_per_sqrt_s: 0.0,
            heading_sigma_rad: 0.0,
            heading_drift_rad_per_sqrt_s: 0.0,
            wind_mps: 0.0,
            gust_mps: 0.0,
            gust_tau_s: 3.0,
        };
        match preset {
            Preset::Ideal => ideal,
            Preset::Px4Like => Realism {
                response: ResponseKind::Lag,
                latency_ms: 50.0,
                range_sigma_m: 0.1,
                range_outlier_fraction: 0.01,
                range_dropout_fraction: 0.01,
                beam_dropout: 0.05,
                position_sigma_m: 0.1,
                position_drift_m_per_sqrt_s: 0.02,
                heading_sigma_rad: deg(1.0),
                heading_drift_rad_per_sqrt_s: deg(0.1),
                wind_mps: 1.0,
                gust_mps: 0.3,
                ..ideal
            },
            Preset::Harsh => Realism {
                response: ResponseKind::Lag,
                lag_tau_s: 0.8,
                lag_max_accel_mps2: 2.0,
                latency_ms: 300.0,
                action_loss: 0.05,
                range_sigma_m: 0.3,
                range_outlier_fraction: 0.05,
                range_dropout_fraction: 0.05,
                beam_dropout: 0.2,
                position_sigma_m: 0.5,
                position_drift_m_per_sqrt_s: 0.1,
                heading_sigma_rad: deg(3.0),
                heading_drift_rad_per_sqrt_s: deg(0.5),
                wind_mps: 1.5,
                gust_mps: 1.0,
                ..ideal
            },
        }
    }

    /// Whether every knob is off: the env then runs its eq. 7 path untouched.
    /// (The lag's constants, the outage length and the gusts' correlation
    /// time only shape knobs that are off; `lag_tau_s` also shapes the
    /// gusts' rejection, off without gusts.)
    pub fn is_ideal(&self) -> bool {
        const SHAPES: [&str; 5] = [
            "lag_tau_s",
            "lag_max_accel_mps2",
            "lag_max_yaw_rate_rps",
            "beam_outage_s",
            "gust_tau_s",
        ];
        self.response == ResponseKind::Ideal
            && self
                .numbers()
                .iter()
                .all(|(n, v)| SHAPES.contains(n) || *v == 0.0)
    }

    /// The response model these knobs describe.
    pub fn response(&self) -> Response {
        match self.response {
            ResponseKind::Ideal => Response::Ideal,
            ResponseKind::Lag => Response::Lag {
                tau_s: self.lag_tau_s,
                max_accel_mps2: self.lag_max_accel_mps2,
                max_yaw_rate_rps: self.lag_max_yaw_rate_rps,
            },
        }
    }

    /// Checks every knob; `top_speed_mps` is the vehicle's, `dt_s` the env
    /// step. Errors name the field as `realism.FIELD`.
    pub fn validated(self, top_speed_mps: f32, dt_s: f32) -> Result<Self, InputError> {
        let field = |n: &str| format!("realism.{n}");
        for (name, v) in self.numbers() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(InputError::invalid(
                    field(name),
                    format!("must be a finite non-negative number, got {v}"),
                ));
            }
        }
        for (name, v) in [
            ("action_loss", self.action_loss),
            ("range_outlier_fraction", self.range_outlier_fraction),
            ("range_dropout_fraction", self.range_dropout_fraction),
            ("beam_dropout", self.beam_dropout),
        ] {
            if v > 1.0 {
                return Err(InputError::invalid(
                    field(name),
                    format!("{v} is a fraction outside [0, 1]"),
                ));
            }
        }
        let positive = [
            // The loop's time constant also sets how it fights gusts.
            (
                "lag_tau_s",
                self.lag_tau_s,
                self.response == ResponseKind::Lag || self.gust_mps > 0.0,
            ),
            (
                "lag_max_accel_mps2",
                self.lag_max_accel_mps2,
                self.response == ResponseKind::Lag,
            ),
            (
                "lag_max_yaw_rate_rps",
                self.lag_max_yaw_rate_rps,
                self.response == ResponseKind::Lag,
            ),
            ("beam_outage_s", self.beam_outage_s, self.beam_dropout > 0.0),
            ("gust_tau_s", self.gust_tau_s, self.gust_mps > 0.0),
        ];
        for (name, v, needed) in positive {
            if needed && v <= 0.0 {
                return Err(InputError::invalid(field(name), "must be positive"));
            }
        }
        let max_latency = MAX_LATENCY_MS.min(dt_s * 1000.0);
        if self.latency_ms > max_latency {
            return Err(InputError::invalid(
                field("latency_ms"),
                format!(
                    "{} ms is over the maximum {max_latency} ms ({MAX_LATENCY_MS} ms, and at most one env step)",
                    self.latency_ms
                ),
            ));
        }
        if self.wind_mps + self.gust_mps > top_speed_mps {
            return Err(InputError::invalid(
                field("wind_mps"),
                format!(
                    "wind {} m/s plus gusts {} m/s is over the vehicle's top speed {top_speed_mps} m/s",
                    self.wind_mps, self.gust_mps
                ),
            ));
        }
        Ok(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(toml: &str) -> Result<Realism, String> {
        let spec: RealismSpec = toml::from_str(toml).map_err(|e| e.to_string())?;
        spec.resolve()
            .validated(3.0, 1.0)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn presets_meet_the_issue_floors_and_validate() {
        for p in Preset::ALL {
            Realism::preset(p).validated(3.0, 1.0).unwrap();
        }
        assert!(Realism::preset(Preset::Ideal).is_ideal());
        let px4 = Realism::preset(Preset::Px4Like);
        assert!(!px4.is_ideal());
        assert_eq!(px4.response, ResponseKind::Lag);
        assert!(px4.range_sigma_m >= 0.1 && px4.range_outlier_fraction > 0.0);
        assert!(px4.beam_dropout >= 0.05 && px4.latency_ms >= 50.0);
        let h = Realism::preset(Preset::Harsh);
        assert!(h.range_sigma_m >= 0.3 && h.beam_dropout >= 0.2);
        assert!(h.action_loss >= 0.05 && h.latency_ms >= 300.0 && h.gust_mps > 0.0);
    }

    #[test]
    fn randomised_episodes_span_ideal_to_harsh_around_px4_like() {
        assert_eq!(randomised(7), randomised(7), "the seed decides");
        assert_ne!(randomised(7), randomised(8));
        let draws: Vec<Realism> = (0..2000).map(randomised).collect();
        for r in &draws {
            r.clone().validated(3.0, 1.0).unwrap();
        }
        let mut lat: Vec<f32> = draws.iter().map(|r| r.latency_ms).collect();
        lat.sort_unstable_by(f32::total_cmp);
        let median = lat[lat.len() / 2];
        assert!((40.0..60.0).contains(&median), "median latency {median}");
        assert!(
            lat[0] < 5.0 && lat[lat.len() - 1] > 290.0,
            "the whole range"
        );
        let ideal = draws
            .iter()
            .filter(|r| r.response == ResponseKind::Ideal)
            .count();
        assert!((400..600).contains(&ideal), "a quarter fly eq. 7: {ideal}");
        // Knobs are drawn on their own: latency does not decide the noise.
        let both_high = draws
            .iter()
            .filter(|r| r.latency_ms > 175.0 && r.range_sigma_m > 0.2)
            .count();
        assert!((60..200).contains(&both_high), "{both_high}");
    }

    #[test]
    fn a_table_is_a_preset_plus_overrides() {
        let r = check("preset = \"px4-like\"\nrange_sigma_m = 0.2\n").unwrap();
        assert_eq!(r.preset, Preset::Px4Like);
        assert_eq!(r.range_sigma_m, 0.2);
        assert_eq!(r.latency_ms, 50.0);
        assert!(check("").unwrap().is_ideal());
        // The lag's constants alone do not make the ideal response realistic.
        assert!(check("lag_tau_s = 0.9\n").unwrap().is_ideal());
        assert!(!check("response = \"lag\"\n").unwrap().is_ideal());
    }

    #[test]
    fn bad_knobs_are_named() {
        for (toml, field) in [
            ("preset = \"wild\"", "preset"),
            ("range_sigma_m = -0.1", "realism.range_sigma_m"),
            ("latency_ms = -5", "realism.latency_ms"),
            ("position_sigma_m = -1", "realism.position_sigma_m"),
            ("beam_dropout = 1.5", "realism.beam_dropout"),
            ("action_loss = 2", "realism.action_loss"),
            (
                "range_outlier_fraction = -0.5",
                "realism.range_outlier_fraction",
            ),
            ("wind_mps = 2.5\ngust_mps = 1", "realism.wind_mps"),
            ("latency_ms = 1500", "realism.latency_ms"),
            ("response = \"lag\"\nlag_tau_s = 0", "realism.lag_tau_s"),
            ("gust_mps = 0.5\nlag_tau_s = 0", "realism.lag_tau_s"),
            ("range_sigmaa_m = 1", "range_sigmaa_m"),
        ] {
            let e = check(toml).unwrap_err();
            assert!(e.contains(field), "{toml}: {e}");
        }
        let e = "storm".parse::<Preset>().unwrap_err().to_string();
        assert!(e.contains("--realism") && e.contains("storm"), "{e}");
        // Latency is capped at one env step.
        let r = Realism {
            latency_ms: 600.0,
            ..Realism::default()
        };
        assert!(r
            .validated(3.0, 0.5)
            .unwrap_err()
            .to_string()
            .contains("latency_ms"));
    }
}
