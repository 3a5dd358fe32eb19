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
//! and east of the local origin (the frame of `fly --goal`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::InputError;
use crate::world::World;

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
}

impl Building {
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

    /// Whether `p` lies inside the outline (the even-odd rule: a ray from
    /// `p` crosses its edges an odd number of times). Hand-written: ten
    /// lines, where a geometry crate would be a dependency for one test.
    pub fn contains(&self, p: [f32; 2]) -> bool {
        let f = &self.footprint;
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

    /// Twice the signed area (the shoelace sum).
    fn doubled_area(&self) -> f32 {
        let f = &self.footprint;
        (0..f.len())
            .map(|i| {
                let (a, b) = (f[i], f[(i + 1) % f.len()]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum()
    }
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
                Some(Building { footprint })
            })
            .collect();
        PriorMap { buildings }
    }

    /// Reads and checks a prior map file.
    pub fn load(path: &Path) -> Result<Self, InputError> {
        let text = std::fs::read_to_string(path).map_err(|source| InputError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let map: PriorMap = serde_json::from_str(&text).map_err(|e| InputError::Parse {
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
            let what = || format!("{source}: buildings[{i}].footprint");
            if b.footprint.len() < 3 {
                return Err(InputError::invalid(
                    what(),
                    format!(
                        "{} corners; a footprint needs at least 3",
                        b.footprint.len()
                    ),
                ));
            }
            if let Some(k) = b
                .footprint
                .iter()
                .position(|p| !p.iter().all(|v| v.is_finite()))
            {
                return Err(InputError::invalid(
                    what(),
                    format!("corner {k} is not a finite number"),
                ));
            }
            if b.doubled_area().abs() < 1e-3 {
                return Err(InputError::invalid(what(), "the corners enclose no area"));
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
        let rect = |n0: f32, n1: f32, e0: f32, e1: f32| Building {
            footprint: vec![[n0, e0], [n1, e0], [n1, e1], [n0, e1]],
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
        Building {
            footprint: vec![[lo, lo], [hi, lo], [hi, hi], [lo, hi]],
        }
    }

    #[test]
    fn a_footprint_holds_the_points_inside_it_only() {
        let b = square(0.0, 10.0);
        assert!(b.contains([5.0, 5.0]) && b.contains([0.5, 9.5]));
        assert!(!b.contains([-0.5, 5.0]) && !b.contains([5.0, 10.5]));
        // A concave L: the notch is outside.
        let l = Building {
            footprint: vec![
                [0.0, 0.0],
                [10.0, 0.0],
                [10.0, 4.0],
                [4.0, 4.0],
                [4.0, 10.0],
                [0.0, 10.0],
            ],
        };
        assert!(l.contains([2.0, 8.0]) && l.contains([8.0, 2.0]));
        assert!(!l.contains([8.0, 8.0]));
        assert_eq!(l.bounds(), [[0.0, 0.0], [10.0, 10.0]]);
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
