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
    /// A row of buildings longer than the sensing range, with few gaps.
    Row,
    /// A perimeter block: buildings around a courtyard, with openings.
    Block,
    /// A U-shaped block: a dead end as wide as its opening (an alley when
    /// narrow, an open courtyard when wide).
    UBlock,
    /// A thicket: a disc of stems so close that their canopies merge.
    Thicket,
    /// A forest bay: a horseshoe of thicket around a clearing, a dead end.
    Bay,
    /// A floating slab: an overhang, a canopy roof, a covered passage.
    Slab,
    /// A deck on two piers: something to fly under, not over.
    Bridge,
}

impl FamilyKind {
    /// The kinds built from stems (for stem statistics).
    pub fn is_stand(self) -> bool {
        matches!(self, FamilyKind::Thicket | FamilyKind::Bay)
    }

    /// The kinds that are buildings (for built-area statistics).
    pub fn is_building(self) -> bool {
        matches!(
            self,
            FamilyKind::Cuboid | FamilyKind::Row | FamilyKind::Block | FamilyKind::UBlock
        )
    }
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

fn some_positive<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f32>, D::Error> {
    positive(d).map(Some)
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
    /// How many openings (rows: gaps; blocks: gates; U-blocks: gates in
    /// the walls besides the open side), drawn and rounded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub openings: Option<Interval>,
    /// Stems per hectare inside a thicket or bay.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "some_positive"
    )]
    pub stems_per_ha: Option<f32>,
}

/// Which optional fields a kind reads; any other one given is an error,
/// so that a field is never silently ignored.
fn fields_of(kind: FamilyKind) -> &'static [&'static str] {
    use FamilyKind::*;
    match kind {
        Cylinder | Cone | Ball => &[],
        Tree => &["canopy_m"],
        Cuboid => &["length_m"],
        Wall => &["thickness_m"],
        LWall | UWall => &["length_m", "thickness_m"],
        Courtyard => &["thickness_m", "gate_m"],
        Row => &["length_m", "gate_m", "openings"],
        Block => &["length_m", "thickness_m", "gate_m", "openings"],
        UBlock => &["length_m", "thickness_m", "gate_m", "openings"],
        Thicket => &["thickness_m", "canopy_m", "stems_per_ha"],
        Bay => &[
            "length_m",
            "thickness_m",
            "canopy_m",
            "stems_per_ha",
            "gate_m",
        ],
        Slab => &["length_m", "thickness_m"],
        Bridge => &["length_m", "thickness_m"],
    }
}

/// The optional fields a kind cannot do without.
fn required_of(kind: FamilyKind) -> &'static [&'static str] {
    use FamilyKind::*;
    match kind {
        Row => &["length_m", "gate_m", "openings"],
        Block => &["length_m", "thickness_m", "gate_m", "openings"],
        UBlock => &["length_m", "thickness_m", "gate_m"],
        Thicket => &["thickness_m", "canopy_m", "stems_per_ha"],
        Bay => &[
            "length_m",
            "thickness_m",
            "canopy_m",
            "stems_per_ha",
            "gate_m",
        ],
        Slab | Bridge => &["length_m", "thickness_m"],
        _ => &[],
    }
}

/// The narrowest opening a generated structure may have, m: twice the
/// default vehicle's diameter (0.8 m), so no courtyard, alley or bay is
/// sealed for it.
pub const MIN_OPENING_M: f32 = 1.6;

impl FamilySpec {
    /// The optional fields this spec sets, by their file names.
    fn given(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        let pairs = [
            ("length_m", self.length_m.is_some()),
            ("thickness_m", self.thickness_m.is_some()),
            ("canopy_m", self.canopy_m.is_some()),
            ("gate_m", self.gate_m.is_some()),
            ("openings", self.openings.is_some()),
            ("stems_per_ha", self.stems_per_ha.is_some()),
        ];
        for (name, set) in pairs {
            if set {
                v.push(name);
            }
        }
        v
    }

    /// Checks the fields against each other and the kind; returns the
    /// field that is off and why.
    fn check(&self) -> Result<(), (&'static str, String)> {
        for f in self.given() {
            if !fields_of(self.kind).contains(&f) {
                return Err((f, format!("is not a field of kind {:?}", self.kind)));
            }
        }
        for f in required_of(self.kind) {
            if !self.given().contains(f) {
                return Err((f, format!("is required for kind {:?}", self.kind)));
            }
        }
        if let Some(g) = self.gate_m {
            if g.lo() < MIN_OPENING_M {
                return Err((
                    "gate_m",
                    format!("openings narrower than {MIN_OPENING_M} m would seal the vehicle in"),
                ));
            }
        }
        let len = self.length_m.unwrap_or(self.size_m);
        let thick = self.thickness_m.unwrap_or(Interval([0.4, 1.0]));
        let gate = self.gate_m.unwrap_or(Interval([5.0, 8.0]));
        let kind = self.kind;
        if kind == FamilyKind::Block {
            if self.openings.is_some_and(|o| o.lo() < 1.0) {
                return Err(("openings", "a block needs at least one opening".into()));
            }
            if 2.0 * thick.hi() + gate.hi() + 1.0 > self.size_m.lo().min(len.lo()) {
                return Err((
                    "thickness_m",
                    "two building depths and a gate do not fit across the smallest block".into(),
                ));
            }
        }
        if kind == FamilyKind::UBlock
            && (gate.hi() + 2.0 > self.size_m.lo() || thick.hi() + 2.0 > len.lo())
        {
            return Err((
                "gate_m",
                "the opening and the back must fit inside the smallest block".into(),
            ));
        }
        if kind == FamilyKind::Row {
            let n = self.openings.map_or(0.0, |o| o.hi());
            if (n + 1.0) * 2.0 + n * gate.hi() > len.lo() {
                return Err(("openings", "the gaps do not fit in the shortest row".into()));
            }
        }
        if matches!(kind, FamilyKind::Slab | FamilyKind::Bridge)
            && self.height_m.lo() < 2.0 * MIN_OPENING_M
        {
            return Err((
                "height_m",
                format!(
                    "the underside must be at least {} m up to fly under",
                    2.0 * MIN_OPENING_M
                ),
            ));
        }
        if kind == FamilyKind::Bridge && len.lo() < 4.0 + 2.0 * MIN_OPENING_M {
            return Err((
                "length_m",
                "the span must leave room to fly between the piers".into(),
            ));
        }
        if kind == FamilyKind::Bay && len.hi() >= self.size_m.lo() {
            return Err((
                "length_m",
                "the ring must be narrower than the bay's radius".into(),
            ));
        }
        if let Some(n) = self.stems_per_ha {
            let pitch = (1.0e4 / n).sqrt();
            if 0.5 * pitch - 2.0 * thick.hi() < MIN_OPENING_M {
                return Err((
                    "stems_per_ha",
                    format!(
                        "at {n} stems/ha the stems (radius up to {} m) would leave gaps under {MIN_OPENING_M} m",
                        thick.hi()
                    ),
                ));
            }
        }
        Ok(())
    }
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
    /// Top of the operating band, m above ground: flying above it is a
    /// collision with the fence (`None`: the world's ceiling only).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "some_positive"
    )]
    pub ceiling_agl_m: Option<f32>,
}

impl Default for MissionSpec {
    fn default() -> Self {
        MissionSpec {
            distance_m: Interval([100.0, 300.0]),
            altitude_m: Interval([3.0, 20.0]),
            clearance_m: 3.0,
            solvable: false,
            ceiling_agl_m: None,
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
        s.check(path, text)?;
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

    /// The top of the operating band: the fence, or the world's ceiling.
    pub fn band_top_m(&self) -> f32 {
        self.mission.ceiling_agl_m.unwrap_or(self.ceiling_m)
    }

    fn check(&self, path: &Path, text: &str) -> Result<(), InputError> {
        let bad = |field: String, line: Option<usize>, why: String| InputError::Parse {
            path: path.to_path_buf(),
            message: match line {
                Some(l) => format!("line {l}, field `{field}`: {why}"),
                None => format!("field `{field}`: {why}"),
            },
        };
        let m = &self.mission;
        let in_mission = |f: &str| line_of(text, "[mission]", 0, f);
        if let Some(top) = m.ceiling_agl_m {
            if top > self.ceiling_m {
                return Err(bad(
                    "mission.ceiling_agl_m".into(),
                    in_mission("ceiling_agl_m"),
                    format!(
                        "{top} m is above the world's ceiling_m = {}",
                        self.ceiling_m
                    ),
                ));
            }
        }
        let top = self.band_top_m();
        if m.altitude_m.hi() + m.clearance_m > top {
            return Err(bad(
                "mission.altitude_m".into(),
                in_mission("altitude_m"),
                format!(
                    "altitudes up to {} m plus clearance do not fit under the band's top at {top} m",
                    m.altitude_m.hi(),
                ),
            ));
        }
        if m.altitude_m.lo() < m.clearance_m {
            return Err(bad(
                "mission.altitude_m".into(),
                in_mission("altitude_m"),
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
                in_mission("distance_m"),
                format!("distances must be positive and below 90 % of the world's diagonal ({diag:.0} m)"),
            ));
        }
        for (i, f) in self.families.iter().enumerate() {
            let at = |name: &str, why: String| {
                bad(
                    format!("family[{i}].{name}"),
                    line_of(text, "[[family]]", i, name),
                    why,
                )
            };
            if f.size_m.lo() <= 0.0 {
                return Err(at("size_m", "sizes must be positive".into()));
            }
            if f.height_m.lo() <= 0.0 || f.height_m.hi() > self.ceiling_m {
                return Err(at(
                    "height_m",
                    format!("heights must be in (0, ceiling_m = {}]", self.ceiling_m),
                ));
            }
            if f.per_km2 > 100_000.0 {
                return Err(at(
                    "per_km2",
                    format!("{} per km² is absurd (at most 100000)", f.per_km2),
                ));
            }
            let extent = f.size_m.hi().max(f.length_m.map_or(0.0, |l| l.hi()));
            if extent > 0.5 * self.size_m[0].min(self.size_m[1]) {
                return Err(at(
                    "size_m",
                    "an obstacle may not be larger than half the world".into(),
                ));
            }
            f.check().map_err(|(name, why)| at(name, why))?;
        }
        Ok(())
    }
}

/// The 1-based line of `field` in the `nth` section headed `header` of
/// `text` (or of the header itself when the field is not written there),
/// for errors found after parsing. `None` when there is no such section
/// (a scenario serialised from memory).
fn line_of(text: &str, header: &str, nth: usize, field: &str) -> Option<usize> {
    let mut seen = 0;
    let mut start = None;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.starts_with('[') {
            if start.is_some() {
                break;
            }
            if t == header {
                if seen == nth {
                    start = Some(i + 1);
                }
                seen += 1;
            }
            continue;
        }
        if start.is_some() {
            let key = t.split('=').next().unwrap_or("").trim();
            if key == field {
                return Some(i + 1);
            }
        }
    }
    start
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

    /// A scenario with one family `body` (TOML lines) and mission lines.
    fn one(mission: &str, body: &str) -> Result<Scenario, String> {
        let text = format!(
            "name = \"x\"\nsize_m = [1000.0, 1000.0]\nceiling_m = 100.0\n\n[mission]\ndistance_m = [150.0, 400.0]\naltitude_m = [3.0, 20.0]\nclearance_m = 3.0\n{mission}\n[[family]]\n{body}\ngap_m = 5.0\n"
        );
        Scenario::from_toml_str(&text, Path::new("s.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn new_families_are_checked_field_by_field_with_their_line() {
        let block = "kind = \"block\"\nper_km2 = 10.0\nsize_m = [50.0, 90.0]\nlength_m = [50.0, 90.0]\nthickness_m = [10.0, 14.0]\ngate_m = [4.0, 8.0]\nopenings = [1.0, 2.0]\nheight_m = [30.0, 60.0]";
        assert!(one("", block).is_ok());
        let cases = [
            // (mission lines, family lines, field named, line named)
            ("", block.replace("gate_m = [4.0, 8.0]", "gate_m = [1.0, 8.0]"), "gate_m", "line 16"),
            ("", block.replace("openings = [1.0, 2.0]", "openings = [0.0, 2.0]"), "openings", "line 17"),
            ("", block.replace("thickness_m = [10.0, 14.0]", "thickness_m = [10.0, 30.0]"), "thickness_m", "line 15"),
            ("", block.replace("gate_m = [4.0, 8.0]\n", ""), "gate_m", "line 10"),
            ("", format!("{block}\ncanopy_m = [1.0, 2.0]"), "canopy_m", "line 19"),
            ("", "kind = \"thicket\"\nper_km2 = 5.0\nsize_m = [10.0, 20.0]\nthickness_m = [0.2, 0.4]\ncanopy_m = [2.0, 3.0]\nheight_m = [8.0, 12.0]\nstems_per_ha = 900.0".into(), "stems_per_ha", "line 17"),
            ("", "kind = \"thicket\"\nper_km2 = 5.0\nsize_m = [10.0, 20.0]\nthickness_m = [0.2, 0.4]\ncanopy_m = [2.0, 3.0]\nheight_m = [8.0, 12.0]\nstems_per_ha = -9.0".into(), "stems_per_ha", "line 17"),
            ("", "kind = \"slab\"\nper_km2 = 5.0\nsize_m = [10.0, 20.0]\nlength_m = [10.0, 20.0]\nthickness_m = [1.0, 2.0]\nheight_m = [1.0, 12.0]".into(), "height_m", "line 16"),
            ("ceiling_agl_m = 15.0", block.to_string(), "altitude_m", "line 7"),
            ("ceiling_agl_m = 150.0", block.to_string(), "ceiling_agl_m", "line 9"),
            ("ceiling_agl_m = -1.0", block.to_string(), "ceiling_agl_m", "line 9"),
        ];
        for (mission, body, field, line) in cases {
            let e = one(mission, &body).expect_err(&body);
            assert!(
                e.contains("s.toml") && e.contains(field) && e.contains(line),
                "{field}: {e}"
            );
        }
    }

    #[test]
    fn band_top_is_the_fence_or_the_ceiling() {
        let block =
            "kind = \"cylinder\"\nper_km2 = 10.0\nsize_m = [0.2, 0.3]\nheight_m = [3.0, 6.0]";
        assert_eq!(
            one("ceiling_agl_m = 30.0", block).unwrap().band_top_m(),
            30.0
        );
        assert_eq!(one("", block).unwrap().band_top_m(), 100.0);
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
