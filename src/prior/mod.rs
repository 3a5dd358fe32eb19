//! What a vehicle may know of a place before it flies there: the
//! buildings' footprints, as OpenStreetMap or a city's GIS gives them,
//! in the flight's local frame. The mapper marks them on its map before
//! its first reading ([`crate::mapper::Mapper`]), so it plans round a
//! courtyard's walls to its gate without searching for it; every other
//! controller ignores them. `eval --known-buildings` gives each episode
//! its world's buildings, `sitl --prior-map FILE` writes its mission's,
//! `fly --prior-map FILE` reads them (docs/prior-map.md).
//!
//! The file is JSON: `{"buildings": [{"footprint": [[n, e], ...]}, ...]}`,
//! each footprint a simple polygon of at least three corners, metres north
//! and east of the local origin (the frame of `fly --goal`), with the
//! courtyards open to the sky as `"holes"`; or GeoJSON in longitude and
//! latitude, placed in the local frame once the vehicle's home is known
//! ([`geo`]).

pub mod align;
pub mod geo;

use std::path::Path;

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::InputError;
use crate::link::Flavour;
use crate::world::World;

/// The largest `--prior-offset`, m: past a block's width the map describes
/// another street.
pub const MAX_OFFSET_M: f32 = 50.0;

/// How wrong a map of the buildings is, as a real one is: registered a few
/// metres off the vehicle's frame (OpenStreetMap's outlines are traced
/// over imagery offset by 1-5 m), and missing what was built since. Drawn
/// per episode from its seed, so the same seed gives the same wrong map
/// (`eval --prior-offset`, `--prior-missing`; `sitl` the same).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorError {
    /// The whole map's offset, m, in a direction drawn per episode.
    #[serde(default)]
    pub offset_m: f32,
    /// The chance that a building (or a part of one) is not on the map,
    /// drawn per building and episode.
    #[serde(default)]
    pub missing: f32,
}

impl PriorError {
    /// Whether it leaves the map as it is.
    pub fn is_exact(&self) -> bool {
        self.offset_m == 0.0 && self.missing == 0.0
    }

    /// Itself where a map is shown (`shown`, by what the caller calls
    /// `shown_by`), checked ([`Self::check`], `names` the caller's for
    /// offset and missing); a wrong map that nothing shows is refused.
    pub fn for_map(
        self,
        shown: bool,
        shown_by: &str,
        names: [&str; 2],
    ) -> Result<Option<Self>, InputError> {
        self.check(names[0], names[1])?;
        if !shown && !self.is_exact() {
            let name = if self.offset_m != 0.0 {
                names[0]
            } else {
                names[1]
            };
            return Err(InputError::invalid(
                name,
                format!("needs {shown_by} (it makes that map wrong)"),
            ));
        }
        Ok(shown.then_some(self))
    }

    /// An offset in `[0, MAX_OFFSET_M]` and a fraction in `[0, 1]`; the
    /// error names the flag (`offset`, `missing`: the caller's names).
    pub fn check(&self, offset: &str, missing: &str) -> Result<(), InputError> {
        if !(self.offset_m.is_finite() && (0.0..=MAX_OFFSET_M).contains(&self.offset_m)) {
            return Err(InputError::invalid(
                offset,
                format!("{} m is outside [0, {MAX_OFFSET_M}]", self.offset_m),
            ));
        }
        if !(self.missing.is_finite() && (0.0..=1.0).contains(&self.missing)) {
            return Err(InputError::invalid(
                missing,
                format!("{} is outside [0, 1]", self.missing),
            ));
        }
        Ok(())
    }

    /// `map` as wrong as this says, for the episode of `episode_seed`.
    pub fn apply(&self, map: PriorMap, episode_seed: u64) -> PriorMap {
        if self.is_exact() {
            return map;
        }
        let mut rng = crate::seed::rng(episode_seed, crate::seed::stream::PRIOR);
        let bearing = rng.random_range(0.0..std::f32::consts::TAU);
        let shift = [self.offset_m * bearing.cos(), self.offset_m * bearing.sin()];
        let buildings = map
            .buildings
            .into_iter()
            .filter(|_| rng.random::<f32>() >= self.missing)
            .map(|mut b| {
                for p in std::iter::once(&mut b.footprint)
                    .chain(&mut b.holes)
                    .flatten()
                {
                    p[0] += shift[0];
                    p[1] += shift[1];
                }
                b
            })
            .collect();
        PriorMap { buildings }
    }
}

/// The buildings' footprints known before the flight.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PriorMap {
    /// One entry per building (or per part of one).
    pub buildings: Vec<Building>,
}

/// One building's outline.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Building {
    /// Corners in order, `[north, east]` m from the local origin.
    pub footprint: Vec<[f32; 2]>,
    /// Courtyards inside it, open to the sky, each outlined as the footprint.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub holes: Vec<Vec<[f32; 2]>>,
}

impl Building {
    /// A building without courtyards.
    pub fn outline(footprint: Vec<[f32; 2]>) -> Self {
        Building {
            footprint,
            holes: Vec::new(),
        }
    }

    /// Every outline, the footprint first, then the holes.
    fn rings(&self) -> impl Iterator<Item = &Vec<[f32; 2]>> {
        std::iter::once(&self.footprint).chain(&self.holes)
    }

    /// The corners' bounding box: `[[n_lo, e_lo], [n_hi, e_hi]]`.
    pub fn bounds(&self) -> [[f32; 2]; 2] {
        let mut b = [[f32::INFINITY; 2], [f32::NEG_INFINITY; 2]];
        for p in &self.footprint {
            for k in 0..2 {
                b[0][k] = b[0][k].min(p[k]);
                b[1][k] = b[1][k].max(p[k]);
            }
        }
        b
    }

    /// Whether `p` lies inside the footprint and outside its holes.
    pub fn contains(&self, p: [f32; 2]) -> bool {
        ring_contains(&self.footprint, p) && !self.holes.iter().any(|h| ring_contains(h, p))
    }
}

/// A prior map as a file holds it: in the local frame already, or in
/// longitude and latitude until the vehicle's home is known (GeoJSON, told
/// apart by its `"type"` member).
#[derive(Debug, Clone, PartialEq)]
pub enum PriorFile {
    /// Metres north and east of the local origin.
    Local(PriorMap),
    /// Longitude and latitude; `source` names the file in later errors.
    Global {
        /// The buildings.
        map: geo::GeoPrior,
        /// The file.
        source: String,
    },
}

impl PriorFile {
    /// Reads and checks either kind of file.
    pub fn load(path: &Path) -> Result<Self, InputError> {
        /// Only what tells a GeoJSON document from ours.
        #[derive(Deserialize)]
        struct Probe {
            #[serde(rename = "type")]
            kind: Option<serde::de::IgnoredAny>,
        }
        let text = read(path)?;
        let probe: Probe = serde_json::from_str(&text).map_err(|e| InputError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if probe.kind.is_none() {
            return PriorMap::parse(&text, path).map(PriorFile::Local);
        }
        let source = path.display().to_string();
        Ok(PriorFile::Global {
            map: geo::GeoPrior::parse(&text, &source)?,
            source,
        })
    }

    /// Whether it waits for the vehicle's home.
    pub fn needs_home(&self) -> bool {
        matches!(self, PriorFile::Global { .. })
    }

    /// The map in the local frame of a `flavour` vehicle whose home is
    /// `home` (latitude, longitude degrees, altitude; both used only when
    /// global).
    pub fn in_local_frame(&self, flavour: Flavour, home: [f64; 3]) -> Result<PriorMap, InputError> {
        match self {
            PriorFile::Local(map) => Ok(map.clone()),
            PriorFile::Global { map, source } => map.in_local_frame(flavour, home, source),
        }
    }

    /// What it holds, for the log: "812 buildings" and, when global, how
    /// they are placed and what was left out.
    pub fn describe(&self) -> String {
        match self {
            PriorFile::Local(map) => format!("{} buildings", map.buildings.len()),
            PriorFile::Global { map, .. } => {
                let mut left = Vec::new();
                if map.untagged > 0 {
                    left.push(format!("{} features without a building tag", map.untagged));
                }
                if map.skipped > 0 {
                    left.push(format!("{} geometries that are no polygon", map.skipped));
                }
                format!(
                    "{} buildings in longitude and latitude, placed about the vehicle's home once it is known{}",
                    map.buildings.len(),
                    match left.is_empty() {
                        true => String::new(),
                        false => format!(" ({} left out)", left.join(", ")),
                    }
                )
            }
        }
    }
}

/// A file's text, or an error naming it.
fn read(path: &Path) -> Result<String, InputError> {
    std::fs::read_to_string(path).map_err(|source| InputError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// At least three finite corners that enclose an area; else why not.
fn check_ring(f: &[[f32; 2]]) -> Result<(), String> {
    if f.len() < 3 {
        return Err(format!("{} corners; an outline needs at least 3", f.len()));
    }
    if let Some(k) = f.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(format!("corner {k} is not a finite number"));
    }
    if doubled_area(f).abs() < 1e-3 {
        return Err("the corners enclose no area".into());
    }
    Ok(())
}

/// Whether `p` lies inside the polygon `f` (the even-odd rule: a ray from
/// `p` crosses its edges an odd number of times). Hand-written: ten lines,
/// where a geometry crate would be a dependency for one test.
fn ring_contains(f: &[[f32; 2]], p: [f32; 2]) -> bool {
    let mut inside = false;
    let mut j = f.len() - 1;
    for i in 0..f.len() {
        let (a, b) = (f[i], f[j]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Twice the polygon's signed area (the shoelace sum).
fn doubled_area(f: &[[f32; 2]]) -> f32 {
    (0..f.len())
        .map(|i| {
            let (a, b) = (f[i], f[(i + 1) % f.len()]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

impl PriorMap {
    /// The buildings of `world` ([`crate::world::Obstacle::standing_building`]),
    /// in the frame whose origin is `origin` in world coordinates: the
    /// env's own (`[0, 0]`) in `eval`, the SITL's local frame in `sitl`.
    pub fn of_world(world: &World, origin: [f32; 2]) -> Self {
        let buildings = world
            .obstacles()
            .iter()
            .filter_map(|o| {
                let h = o.standing_building()?;
                let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
                let footprint = corners
                    .iter()
                    .map(|&(sx, sy)| {
                        let p = o.pose * nalgebra::Point3::new(sx * h.x, sy * h.y, 0.0);
                        [p.x - origin[0], p.y - origin[1]]
                    })
                    .collect();
                Some(Building::outline(footprint))
            })
            .collect();
        PriorMap { buildings }
    }

    /// How far the nearest footprint corner is from the local origin, m
    /// (infinite for an empty map).
    pub fn nearest_m(&self) -> f32 {
        self.buildings
            .iter()
            .flat_map(|b| &b.footprint)
            .map(|p| p[0].hypot(p[1]))
            .fold(f32::INFINITY, f32::min)
    }

    /// Reads and checks a prior map file in the local frame.
    pub fn load(path: &Path) -> Result<Self, InputError> {
        Self::parse(&read(path)?, path)
    }

    /// A prior map in the local frame from its JSON text, checked.
    fn parse(text: &str, path: &Path) -> Result<Self, InputError> {
        let map: PriorMap = serde_json::from_str(text).map_err(|e| InputError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        map.check(&path.display().to_string())?;
        Ok(map)
    }

    /// Writes it as JSON.
    pub fn save(&self, path: &Path) -> Result<(), InputError> {
        let text = serde_json::to_string(self).expect("a prior map serialises");
        crate::fsutil::write_atomic(path, text.as_bytes())
    }

    /// Every footprint a polygon of three or more finite corners with an
    /// area; the error names the file (`source`) and the building.
    pub fn check(&self, source: &str) -> Result<(), InputError> {
        for (i, b) in self.buildings.iter().enumerate() {
            for (k, ring) in b.rings().enumerate() {
                let what = match k {
                    0 => format!("{source}: buildings[{i}].footprint"),
                    _ => format!("{source}: buildings[{i}].holes[{}]", k - 1),
                };
                check_ring(ring).map_err(|why| InputError::invalid(what, why))?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::world::{FamilyKind, Obstacle};

    /// A courtyard round the origin, its inside 40 m across, walls 10 m
    /// deep, one 6 m gate in the south wall (north is +x).
    pub(crate) fn courtyard() -> PriorMap {
        let rect = |n0: f32, n1: f32, e0: f32, e1: f32| {
            Building::outline(vec![[n0, e0], [n1, e0], [n1, e1], [n0, e1]])
        };
        PriorMap {
            buildings: vec![
                rect(20.0, 30.0, -30.0, 30.0),
                rect(-30.0, -20.0, -30.0, -3.0),
                rect(-30.0, -20.0, 3.0, 30.0),
                rect(-20.0, 20.0, -30.0, -20.0),
                rect(-20.0, 20.0, 20.0, 30.0),
            ],
        }
    }

    fn square(lo: f32, hi: f32) -> Building {
        Building::outline(vec![[lo, lo], [hi, lo], [hi, hi], [lo, hi]])
    }

    #[test]
    fn a_footprint_holds_the_points_inside_it_only() {
        let b = square(0.0, 10.0);
        assert!(b.contains([5.0, 5.0]) && b.contains([0.5, 9.5]));
        assert!(!b.contains([-0.5, 5.0]) && !b.contains([5.0, 10.5]));
        // A concave L: the notch is outside.
        let l = Building::outline(vec![
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 4.0],
            [4.0, 4.0],
            [4.0, 10.0],
            [0.0, 10.0],
        ]);
        assert!(l.contains([2.0, 8.0]) && l.contains([8.0, 2.0]));
        assert!(!l.contains([8.0, 8.0]));
        assert_eq!(l.bounds(), [[0.0, 0.0], [10.0, 10.0]]);
        // A perimeter block: its courtyard is open.
        let mut block = square(0.0, 30.0);
        block.holes.push(square(10.0, 20.0).footprint);
        assert!(block.contains([5.0, 15.0]) && !block.contains([15.0, 15.0]));
    }

    #[test]
    fn the_world_buildings_come_in_the_frame_asked_for() {
        let tower =
            Obstacle::cuboid_on_ground(20.0, -10.0, 0.0, [5.0, 3.0, 40.0], FamilyKind::Cuboid, 0);
        let trunk = Obstacle::vertical_cylinder(0.0, 0.0, 0.0, 0.3, 10.0, FamilyKind::Cylinder, 1);
        let world = World::new("two", [100.0, 100.0], 60.0, vec![tower, trunk]);
        let prior = PriorMap::of_world(&world, [15.0, 5.0]);
        assert_eq!(prior.buildings.len(), 1, "the trunk is no building");
        assert_eq!(prior.buildings[0].bounds(), [[0.0, -18.0], [10.0, -12.0]]);
    }

    #[test]
    fn a_wrong_map_is_offset_and_thinned_the_same_way_for_the_same_seed() {
        // Squares 20 m apart: a kept one's index is its corner / 20.
        let exact = PriorMap {
            buildings: (0..400)
                .map(|i| square(i as f32 * 20.0, i as f32 * 20.0 + 5.0))
                .collect(),
        };
        let error = PriorError {
            offset_m: 3.0,
            missing: 0.25,
        };
        let wrong = error.apply(exact.clone(), 11);
        assert_eq!(wrong, error.apply(exact.clone(), 11), "seeded");
        assert_ne!(wrong, error.apply(exact.clone(), 12), "per episode");
        let kept = wrong.buildings.len() as f32 / 400.0;
        assert!((0.68..0.82).contains(&kept), "{kept} of the buildings kept");
        let shifts: Vec<[f32; 2]> = wrong
            .buildings
            .iter()
            .flat_map(|b| {
                let e = &exact.buildings[(b.footprint[0][0] / 20.0).round() as usize];
                b.footprint
                    .iter()
                    .zip(&e.footprint)
                    .map(|(p, q)| [p[0] - q[0], p[1] - q[1]])
            })
            .collect();
        let d = shifts[0];
        assert!((d[0].hypot(d[1]) - 3.0).abs() < 1e-3, "{d:?}");
        assert!(shifts
            .iter()
            .all(|s| (s[0] - d[0]).abs() < 1e-2 && (s[1] - d[1]).abs() < 1e-2));
        assert_eq!(PriorError::default().apply(exact.clone(), 11), exact);
    }

    #[test]
    fn a_wrong_map_out_of_range_is_refused_by_its_flag() {
        let check = |offset_m, missing| PriorError { offset_m, missing }.check("--off", "--miss");
        assert!(check(0.0, 0.0).is_ok() && check(MAX_OFFSET_M, 1.0).is_ok());
        for (offset, missing, needle) in [
            (-1.0, 0.0, "--off: -1 m is outside"),
            (f32::NAN, 0.0, "--off"),
            (51.0, 0.0, "--off"),
            (0.0, 1.5, "--miss: 1.5 is outside [0, 1]"),
            (0.0, -0.1, "--miss"),
        ] {
            let e = check(offset, missing).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }

    #[test]
    fn a_file_round_trips_and_bad_footprints_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("prior.json");
        let prior = PriorMap {
            buildings: vec![square(0.0, 10.0), square(20.0, 25.0)],
        };
        prior.save(&p).unwrap();
        assert_eq!(PriorMap::load(&p).unwrap(), prior);
        for (text, needle) in [
            (
                r#"{"buildings": [{"footprint": [[0, 0], [1, 1]]}]}"#,
                "buildings[0].footprint: 2 corners",
            ),
            (
                r#"{"buildings": [{"footprint": [[0, 0], [9, 0], [9, 9]], "holes": [[[1, 1], [2, 1]]]}]}"#,
                "buildings[0].holes[0]: 2 corners",
            ),
            (
                r#"{"buildings": [{"footprint": [[0, 0], [1, 0], [2, 0]]}]}"#,
                "no area",
            ),
            (
                r#"{"buildings": [{"footprint": [[0, 0], [1, 0], [1, 1]]}, {"footprint": [[0, 0], [1e39, 0], [1, 1]]}]}"#,
                "buildings[1].footprint: corner 1",
            ),
            (
                r#"{"buildings": [{"outline": []}]}"#,
                "unknown field `outline`",
            ),
            (r#"{"buildings": "#, "EOF"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = PriorMap::load(&p).unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains("prior.json"), "{e}");
        }
    }
}
