//! Scenario files: a TOML description of one kind of world (its size, its
//! obstacle families and how missions are drawn in it). The four paper
//! environments ENV-I..IV are the files `sitl/env-*.toml`, compiled in, so the
//! file a user copies is exactly the built-in.
//!
//! Every field is checked while parsing, so a bad value is reported with the
//! file, line, column and field name that the TOML parser knows.

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize};

use crate::error::InputError;

/// The four environments of the paper (Fig. 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum EnvKind {
    /// Open forest: trees and poles, low coverage.
    I,
    /// Dense mixed forest: conifers, broadleaf trees, canopies.
    II,
    /// City blocks: buildings of many heights, walls, poles.
    III,
    /// Dense city with courtyards and U/L walls: the most coverage and traps.
    IV,
}

impl EnvKind {
    /// All four, in order.
    pub const ALL: [EnvKind; 4] = [EnvKind::I, EnvKind::II, EnvKind::III, EnvKind::IV];

    /// The built-in scenario of this environment.
    pub fn scenario(self) -> Scenario {
        let text = match self {
            EnvKind::I => include_str!("../../sitl/env-i.toml"),
            EnvKind::II => include_str!("../../sitl/env-ii.toml"),
            EnvKind::III => include_str!("../../sitl/env-iii.toml"),
            EnvKind::IV => include_str!("../../sitl/env-iv.toml"),
        };
        Scenario::from_toml_str(text, Path::new(self.file_name()))
            .expect("built-in scenario parses")
    }

    /// The file under `sitl/` that holds this environment.
    pub fn file_name(self) -> &'static str {
        match self {
            EnvKind::I => "sitl/env-i.toml",
            EnvKind::II => "sitl/env-ii.toml",
            EnvKind::III => "sitl/env-iii.toml",
            EnvKind::IV => "sitl/env-iv.toml",
        }
    }

    /// Parses a comma-separated list such as `I,II,IV`.
    pub fn parse_list(s: &str) -> Result<Vec<EnvKind>, InputError> {
        let mut out = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let e: EnvKind = part.parse()?;
            if !out.contains(&e) {
                out.push(e);
            }
        }
        if out.is_empty() {
            return Err(InputError::invalid(
                "--envs",
                "no environment named (use e.g. I,II,III,IV)",
            ));
        }
        Ok(out)
    }
}

impl fmt::Display for EnvKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            EnvKind::I => "I",
            EnvKind::II => "II",
            EnvKind::III => "III",
            EnvKind::IV => "IV",
        };
        f.write_str(s)
    }
}

impl FromStr for EnvKind {
    type Err = InputError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim().to_ascii_uppercase();
        let t = t
            .strip_prefix("ENV-")
            .or_else(|| t.strip_prefix("ENV"))
            .unwrap_or(&t);
        match t {
            "I" | "1" => Ok(EnvKind::I),
            "II" | "2" => Ok(EnvKind::II),
            "III" | "3" => Ok(EnvKind::III),
            "IV" | "4" => Ok(EnvKind::IV),
            _ => Err(InputError::invalid(
                "environment",
                format!("unknown environment {s:?}: expected one of I, II, III, IV"),
            )),
        }
    }
}

/// An obstacle family: what the generator places.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FamilyKind {
    /// Vertical cylinders on the ground: trunks, poles, towers.
    Cylinder,
    /// Vertical cones on the ground: conifers.
    Cone,
    /// A trunk (cylinder) under a canopy (ball).
    Tree,
    /// A free-floating ball at a height: canopies, overhangs, tethered balloons.
    Ball,
    /// Boxes on the ground: buildings.
    Cuboid,
    /// Long thin boxes: walls.
    Wall,
    /// Two walls at a right angle.
    LWall,
    /// Three walls: a dead end.
    UWall,
    /// Four walls with one gate: a courtyard, the deepest trap.
    Courtyard,
}

/// A closed interval `[lo, hi]`, written as a two-element TOML array.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval(pub [f32; 2]);

impl Interval {
    /// The smallest value a draw may take.
    pub fn lo(&self) -> f32 {
        self.0[0]
    }
    /// The largest value a draw may take.
    pub fn hi(&self) -> f32 {
        self.0[1]
    }
    /// The midpoint, for sizes that are not drawn.
    pub fn mid(&self) -> f32 {
        0.5 * (self.0[0] + self.0[1])
    }
}

impl<'de> Deserialize<'de> for Interval {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = <[f32; 2]>::deserialize(d)?;
        if !v.iter().all(|x| x.is_finite()) {
            return Err(serde::de::Error::custom(
                "interval bounds must be finite numbers",
            ));
        }
        if v[0] < 0.0 || v[1] < v[0] {
            return Err(serde::de::Error::custom(format!(
                "interval [{}, {}] must satisfy 0 <= lo <= hi",
                v[0], v[1]
            )));
        }
        Ok(Interval(v))
    }
}

fn positive<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
    let v = f32::deserialize(d)?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!(
            "must be a positive finite number, got {v}"
        )))
    }
}

fn non_negative<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
    let v = f32::deserialize(d)?;
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!(
            "must be a non-negative finite number, got {v}"
        )))
    }
}

fn size_pair<'de, D: Deserializer<'de>>(d: D) -> Result<[f32; 2], D::Error> {
    let v = <[f32; 2]>::deserialize(d)?;
    if v.iter()
        .all(|x| x.is_finite() && *x >= 10.0 && *x <= 50_000.0)
    {
        Ok(v)
    } else {
        Err(serde::de::Error::custom(format!(
            "size must be two lengths in [10, 50000] m, got [{}, {}]",
            v[0], v[1]
        )))
    }
}

/// One family of obstacles and how to place it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FamilySpec {
    /// What to place.
    pub kind: FamilyKind,
    /// How many per square kilometre (before the density multiplier).
    #[serde(deserialize_with = "non_negative")]
    pub per_km2: f32,
    /// Horizontal size, m: radius of round things, side of buildings, arm
    /// length of walls and compounds.
    pub size_m: Interval,
    /// Height, m (for balls: altitude of the centre).
    pub height_m: Interval,
    /// Second horizontal side of buildings (default: `size_m`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_m: Option<Interval>,
    /// Wall thickness, m (walls and compounds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub thickness_m: Option<Interval>,
    /// Canopy radius of trees, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub canopy_m: Option<Interval>,
    /// Gate width of courtyards, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate_m: Option<Interval>,
    /// Free gap kept between this family's footprints and every other
    /// already placed footprint, m (spacing).
    #[serde(deserialize_with = "non_negative")]
    pub gap_m: f32,
    /// Align with the axes (a street grid) instead of a random yaw.
    #[serde(default)]
    pub aligned: bool,
}

/// How missions are drawn in a world of this scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionSpec {
    /// Straight-line distance from start to target, m (scaled by the square
    /// root of the scale multiplier).
    pub distance_m: Interval,
    /// Altitude of the start and of the target, m.
    pub altitude_m: Interval,
    /// Free radius required around start and target, m.
    #[serde(deserialize_with = "positive")]
    pub clearance_m: f32,
    /// Redraw missions the oracle cannot solve (docs/oracle.md); off by
    /// default, so that worlds without it draw exactly as before.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub solvable: bool,
}

impl Default for MissionSpec {
    fn default() -> Self {
        MissionSpec {
            distance_m: Interval([100.0, 300.0]),
            altitude_m: Interval([3.0, 20.0]),
            clearance_m: 3.0,
            solvable: false,
        }
    }
}

/// A whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Name shown in tables and pictures.
    pub name: String,
    /// Ground extent along north and east, m.
    #[serde(deserialize_with = "size_pair")]
    pub size_m: [f32; 2],
    /// Ceiling altitude, m.
    #[serde(deserialize_with = "positive")]
    pub ceiling_m: f32,
    /// How missions are drawn.
    #[serde(default)]
    pub mission: MissionSpec,
    /// Obstacle families, placed in this order (earlier ones first).
    #[serde(default, rename = "family")]
    pub families: Vec<FamilySpec>,
}

impl Scenario {
    /// Parses a scenario document; `path` names it in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, InputError> {
        let s: Scenario = toml::from_str(text).map_err(|e| InputError::Parse {
            path: path.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        s.check(path)?;
        Ok(s)
    }

    /// Reads and parses a scenario file.
    pub fn load(path: &Path) -> Result<Self, InputError> {
        let text = std::fs::read_to_string(path).map_err(|source| InputError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Scenario::from_toml_str(&text, path)
    }

    fn check(&self, path: &Path) -> Result<(), InputError> {
        let bad = |field: String, why: String| InputError::Parse {
            path: path.to_path_buf(),
            message: format!("field `{field}`: {why}"),
        };
        let m = &self.mission;
        if m.altitude_m.hi() + m.clearance_m > self.ceiling_m {
            return Err(bad(
                "mission.altitude_m".into(),
                format!(
                    "altitudes up to {} m plus clearance do not fit under the ceiling at {} m",
                    m.altitude_m.hi(),
                    self.ceiling_m
                ),
            ));
        }
        if m.altitude_m.lo() < m.clearance_m {
            return Err(bad(
                "mission.altitude_m".into(),
                format!(
                    "lowest altitude must be at least clearance_m = {}",
                    m.clearance_m
                ),
            ));
        }
        let diag = (self.size_m[0].powi(2) + self.size_m[1].powi(2)).sqrt();
        if m.distance_m.lo() <= 0.0 || m.distance_m.hi() > 0.9 * diag {
            return Err(bad(
                "mission.distance_m".into(),
                format!("distances must be positive and below 90 % of the world's diagonal ({diag:.0} m)"),
            ));
        }
        for (i, f) in self.families.iter().enumerate() {
            let at = |name: &str| format!("family[{i}].{name}");
            if f.size_m.lo() <= 0.0 {
                return Err(bad(at("size_m"), "sizes must be positive".into()));
            }
            if f.height_m.lo() <= 0.0 || f.height_m.hi() > self.ceiling_m {
                return Err(bad(
                    at("height_m"),
                    format!("heights must be in (0, ceiling_m = {}]", self.ceiling_m),
                ));
            }
            if f.per_km2 > 100_000.0 {
                return Err(bad(
                    at("per_km2"),
                    format!("{} per km² is absurd (at most 100000)", f.per_km2),
                ));
            }
            if f.size_m.hi() > 0.5 * self.size_m[0].min(self.size_m[1]) {
                return Err(bad(
                    at("size_m"),
                    "an obstacle may not be larger than half the world".into(),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_names_parse() {
        assert_eq!("iv".parse::<EnvKind>().unwrap(), EnvKind::IV);
        assert_eq!("ENV-II".parse::<EnvKind>().unwrap(), EnvKind::II);
        assert_eq!("3".parse::<EnvKind>().unwrap(), EnvKind::III);
        assert!("V".parse::<EnvKind>().is_err());
        assert_eq!(
            EnvKind::parse_list("I, IV,I").unwrap(),
            vec![EnvKind::I, EnvKind::IV]
        );
        assert!(EnvKind::parse_list(",").is_err());
    }

    #[test]
    fn builtins_round_trip() {
        for e in EnvKind::ALL {
            let s = e.scenario();
            let text = toml::to_string_pretty(&s).expect("scenario serialises");
            let again = Scenario::from_toml_str(&text, Path::new("x")).unwrap();
            assert_eq!(s, again);
        }
    }

    #[test]
    fn bad_field_reports_line_and_field() {
        let text = "name = \"x\"\nsize_m = [1000.0, 1000.0]\nceiling_m = 100.0\n\n[[family]]\nkind = \"cone\"\nper_km2 = -3.0\nsize_m = [1.0, 2.0]\nheight_m = [5.0, 9.0]\ngap_m = 1.0\n";
        let err = Scenario::from_toml_str(text, Path::new("my.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("my.toml"), "{err}");
        assert!(err.contains("line 7"), "{err}");
        assert!(err.contains("per_km2"), "{err}");
    }
}
