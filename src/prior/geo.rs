//! Footprints in longitude and latitude, as OpenStreetMap exports give
//! them (GeoJSON, RFC 7946: Overpass turbo's export, osmtogeojson, QGIS).
//! Every Polygon or MultiPolygon is a building, its first ring the
//! footprint and the others courtyards; points and lines are counted and
//! left out. Where any feature carries OpenStreetMap's `building` (or
//! `building:part`) tag, only the features tagged so (and not `no`) are
//! buildings: an export of a whole district keeps its parks and car parks
//! off the map. They become metres in the vehicle's local frame once its home
//! is known, by the autopilot's own projection, as `--goal-global` does
//! ([`Flavour::global_to_local`]).

use std::path::Path;

use ::geojson::{Feature, FeatureCollection, GeoJson, Geometry, GeometryValue, PolygonType};

use super::{Building, PriorMap};
use crate::error::InputError;
use crate::link::Flavour;

/// The farthest the nearest building may be from home, m: farther, the
/// map is of another place (or its longitude and latitude are swapped).
pub const MAX_DISTANCE_M: f32 = 20_000.0;

/// Buildings in longitude and latitude.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GeoPrior {
    /// Each building's outlines, `[longitude, latitude]` degrees, the
    /// footprint first, open (the closing corner dropped).
    pub buildings: Vec<Vec<Vec<[f64; 2]>>>,
    /// Geometries that are no polygon (points, lines), left out.
    pub skipped: usize,
    /// Features without a building tag where others have one, left out.
    pub untagged: usize,
}

impl GeoPrior {
    /// Reads a GeoJSON document (a FeatureCollection, a Feature or a bare
    /// geometry); `source` names it in errors.
    pub fn parse(text: &str, source: &str) -> Result<Self, InputError> {
        let doc: GeoJson = text
            .parse()
            .map_err(|e: ::geojson::Error| InputError::Parse {
                path: source.into(),
                message: e.to_string(),
            })?;
        let features = match doc {
            GeoJson::FeatureCollection(fc) => fc.features,
            GeoJson::Feature(f) => vec![f],
            GeoJson::Geometry(g) => {
                let mut prior = GeoPrior::default();
                prior.add(&format!("{source}: the geometry"), Some(g.value))?;
                return prior.checked(source);
            }
        };
        let tagged = features.iter().any(|f| building_tag(f).is_some());
        let mut prior = GeoPrior::default();
        let mut geometries = Vec::new();
        for (i, f) in features.into_iter().enumerate() {
            if tagged && building_tag(&f) != Some(true) {
                prior.untagged += 1;
            } else {
                geometries.push((format!("features[{i}].geometry"), f.geometry));
            }
        }
        for (at, g) in geometries {
            prior.add(&format!("{source}: {at}"), g.map(|g| g.value))?;
        }
        prior.checked(source)
    }

    /// Itself, if it holds a building.
    fn checked(self, source: &str) -> Result<Self, InputError> {
        if self.buildings.is_empty() {
            return Err(InputError::invalid(
                source,
                format!(
                    "no building's Polygon or MultiPolygon in it ({} geometries that are no polygon, {} features without a building tag): a map of the buildings needs their outlines",
                    self.skipped, self.untagged
                ),
            ));
        }
        Ok(self)
    }

    /// One geometry at `at` (its path in the document).
    fn add(&mut self, at: &str, value: Option<GeometryValue>) -> Result<(), InputError> {
        match value {
            Some(GeometryValue::Polygon { coordinates }) => {
                self.add_polygon(&format!("{at}.coordinates"), &coordinates)
            }
            Some(GeometryValue::MultiPolygon { coordinates }) => {
                for (k, p) in coordinates.iter().enumerate() {
                    self.add_polygon(&format!("{at}.coordinates[{k}]"), p)?;
                }
                Ok(())
            }
            Some(GeometryValue::GeometryCollection { geometries }) => {
                for (k, g) in geometries.into_iter().enumerate() {
                    self.add(&format!("{at}.geometries[{k}]"), Some(g.value))?;
                }
                Ok(())
            }
            _ => {
                self.skipped += 1;
                Ok(())
            }
        }
    }

    /// One polygon's rings, every corner a longitude and a latitude.
    fn add_polygon(&mut self, at: &str, rings: &PolygonType) -> Result<(), InputError> {
        if rings.is_empty() {
            return Err(InputError::invalid(at, "a polygon without rings"));
        }
        let mut outlines = Vec::with_capacity(rings.len());
        for (r, ring) in rings.iter().enumerate() {
            let mut corners = Vec::with_capacity(ring.len());
            for (k, p) in ring.iter().enumerate() {
                let c = p.as_slice();
                let &[lon, lat, ..] = c else {
                    return Err(InputError::invalid(
                        format!("{at}[{r}][{k}]"),
                        format!("{c:?} has no longitude and latitude"),
                    ));
                };
                if !(lon.is_finite() && lat.is_finite() && lon.abs() <= 180.0 && lat.abs() <= 90.0)
                {
                    return Err(InputError::invalid(
                        format!("{at}[{r}][{k}]"),
                        format!("{c:?} is not [longitude, latitude] in degrees"),
                    ));
                }
                corners.push([lon, lat]);
            }
            // GeoJSON closes a ring by repeating its first corner.
            if corners.len() > 1 && corners.first() == corners.last() {
                corners.pop();
            }
            outlines.push(corners);
        }
        self.buildings.push(outlines);
        Ok(())
    }

    /// The buildings in the local frame of a `flavour` vehicle whose home
    /// is `home` (latitude, longitude in degrees, altitude), checked as a
    /// file in the local frame is; `source` names the map in errors.
    pub fn in_local_frame(
        &self,
        flavour: Flavour,
        home: [f64; 3],
        source: &str,
    ) -> Result<PriorMap, InputError> {
        let local = |ring: &Vec<[f64; 2]>| -> Vec<[f32; 2]> {
            ring.iter()
                .map(|&[lon, lat]| {
                    let (n, e) = flavour.global_to_local(home, lat, lon);
                    [n as f32, e as f32]
                })
                .collect()
        };
        let map = PriorMap {
            buildings: self
                .buildings
                .iter()
                .map(|rings| Building {
                    footprint: local(&rings[0]),
                    holes: rings[1..].iter().map(local).collect(),
                })
                .collect(),
        };
        let nearest_m = map.nearest_m();
        if nearest_m > MAX_DISTANCE_M {
            return Err(InputError::invalid(
                source,
                format!(
                    "its nearest building is {:.1} km from the vehicle's home ({:.6}, {:.6}): a map of another place, or longitude and latitude swapped? (at most {} km)",
                    nearest_m / 1000.0,
                    home[0],
                    home[1],
                    MAX_DISTANCE_M / 1000.0
                ),
            ));
        }
        map.check(source)?;
        Ok(map)
    }

    /// `map` (local frame) in longitude and latitude about `home`, as a
    /// `flavour` autopilot projects: what `sitl --prior-map FILE.geojson`
    /// writes.
    pub fn of_local(map: &PriorMap, flavour: Flavour, home: [f64; 3]) -> Self {
        let global = |ring: &Vec<[f32; 2]>| -> Vec<[f64; 2]> {
            ring.iter()
                .map(|p| {
                    let (lat, lon) =
                        flavour.local_to_global(home, f64::from(p[0]), f64::from(p[1]));
                    [lon, lat]
                })
                .collect()
        };
        GeoPrior {
            buildings: map
                .buildings
                .iter()
                .map(|b| b.rings().map(global).collect())
                .collect(),
            skipped: 0,
            untagged: 0,
        }
    }

    /// Writes it as a GeoJSON FeatureCollection, one Polygon feature per
    /// building tagged `"building": "yes"` as OpenStreetMap tags them.
    pub fn save(&self, path: &Path) -> Result<(), InputError> {
        let features = self
            .buildings
            .iter()
            .map(|rings| {
                let closed: PolygonType = rings
                    .iter()
                    .map(|ring| ring.iter().chain(ring.first()).map(|&c| c.into()).collect())
                    .collect();
                let mut properties = ::geojson::JsonObject::new();
                properties.insert("building".into(), "yes".into());
                Feature {
                    geometry: Some(Geometry::new(GeometryValue::Polygon {
                        coordinates: closed,
                    })),
                    properties: Some(properties),
                    ..Feature::default()
                }
            })
            .collect();
        let doc = GeoJson::FeatureCollection(FeatureCollection {
            bbox: None,
            features,
            foreign_members: None,
        });
        crate::fsutil::write_atomic(path, doc.to_string().as_bytes())
    }
}

/// OpenStreetMap's word on whether `f` is a building: its `building` or
/// `building:part` tag (flat in the properties, as Overpass turbo and
/// osmtogeojson write them, or under `tags`) is there and not `no`;
/// `None` where it has neither.
fn building_tag(f: &Feature) -> Option<bool> {
    let props = f.properties.as_ref()?;
    let tags = props
        .get("tags")
        .and_then(|t| t.as_object())
        .unwrap_or(props);
    let values: Vec<_> = ["building", "building:part"]
        .iter()
        .filter_map(|k| tags.get(*k).or_else(|| props.get(*k)))
        .collect();
    (!values.is_empty()).then(|| values.iter().any(|v| v.as_str() != Some("no")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prior::PriorFile;

    const HOME: [f64; 3] = [47.397_742, 8.545_594, 488.0];

    /// Two buildings of an OpenStreetMap export (osmtogeojson's shape): a
    /// perimeter block about 100 m north of home with its courtyard as an
    /// inner ring, a two-part MultiPolygon; and what is no building: an
    /// entrance node (a Point), a park, a ruin tagged `building=no`.
    const EXPORT: &str = r#"{"type": "FeatureCollection", "features": [
      {"type": "Feature", "id": "way/1", "properties": {"building": "apartments"},
       "geometry": {"type": "Polygon", "coordinates": [
         [[8.5452, 47.3985], [8.5462, 47.3985], [8.5462, 47.3991], [8.5452, 47.3991], [8.5452, 47.3985]],
         [[8.5455, 47.3987], [8.5459, 47.3987], [8.5459, 47.3989], [8.5455, 47.3989], [8.5455, 47.3987]]]}},
      {"type": "Feature", "id": "relation/2", "properties": {"building": "yes"},
       "geometry": {"type": "MultiPolygon", "coordinates": [
         [[[8.5440, 47.3970], [8.5445, 47.3970], [8.5445, 47.3973], [8.5440, 47.3970]]],
         [[[8.5470, 47.3970], [8.5474, 47.3970], [8.5474, 47.3974], [8.5470, 47.3974], [8.5470, 47.3970]]]]}},
      {"type": "Feature", "id": "node/3", "properties": {"entrance": "main"},
       "geometry": {"type": "Point", "coordinates": [8.5457, 47.3985]}},
      {"type": "Feature", "id": "way/4", "properties": {"leisure": "park"},
       "geometry": {"type": "Polygon", "coordinates": [[[8.5450, 47.3980], [8.5451, 47.3980], [8.5451, 47.3981], [8.5450, 47.3980]]]}},
      {"type": "Feature", "id": "way/5", "properties": {"tags": {"building": "no"}},
       "geometry": {"type": "Polygon", "coordinates": [[[8.5460, 47.3980], [8.5461, 47.3980], [8.5461, 47.3981], [8.5460, 47.3980]]]}}]}"#;

    #[test]
    fn an_openstreetmap_export_becomes_buildings_in_the_local_frame() {
        let geo = GeoPrior::parse(EXPORT, "osm.geojson").unwrap();
        assert_eq!((geo.buildings.len(), geo.untagged, geo.skipped), (3, 3, 0));
        // Without a building tag anywhere, every polygon is a building.
        let untagged = EXPORT.replace("\"building\"", "\"roof\"");
        let all = GeoPrior::parse(&untagged, "osm.geojson").unwrap();
        assert_eq!((all.buildings.len(), all.untagged, all.skipped), (5, 0, 1));
        assert_eq!(geo.buildings[0][0].len(), 4, "the closing corner dropped");
        let map = geo
            .in_local_frame(Flavour::Px4, HOME, "osm.geojson")
            .unwrap();
        let block = &map.buildings[0];
        // 47.3985 is 84 m north of home; 8.5452 is 30 m west.
        let [[n_lo, e_lo], [n_hi, e_hi]] = block.bounds();
        assert!(
            (n_lo - 84.7).abs() < 0.5 && (e_lo + 29.5).abs() < 0.5,
            "{n_lo} {e_lo}"
        );
        assert!((n_hi - n_lo - 66.7).abs() < 0.5 && (e_hi - e_lo - 75.3).abs() < 0.5);
        let centre = [(n_lo + n_hi) / 2.0, (e_lo + e_hi) / 2.0];
        assert!(!block.contains(centre), "the courtyard is open");
        assert!(block.contains([n_lo + 3.0, centre[1]]), "the wall is not");
    }

    #[test]
    fn a_map_written_in_longitude_and_latitude_reads_back_where_it_was() {
        let mut block = Building::outline(vec![
            [100.0, -40.0],
            [160.0, -40.0],
            [160.0, 30.0],
            [100.0, 30.0],
        ]);
        block.holes.push(vec![
            [110.0, -30.0],
            [150.0, -30.0],
            [150.0, 20.0],
            [110.0, 20.0],
        ]);
        let tower = Building::outline(vec![[-800.0, 1200.0], [-790.0, 1200.0], [-790.0, 1215.0]]);
        let local = PriorMap {
            buildings: vec![block, tower],
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("city.geojson");
        GeoPrior::of_local(&local, Flavour::Px4, HOME)
            .save(&path)
            .unwrap();
        let file = PriorFile::load(&path).unwrap();
        assert!(file.needs_home());
        let back = file.in_local_frame(Flavour::Px4, HOME).unwrap();
        for (b, a) in back.buildings.iter().zip(&local.buildings) {
            for (p, q) in b.rings().flatten().zip(a.rings().flatten()) {
                assert!(
                    (p[0] - q[0]).abs() < 0.01 && (p[1] - q[1]).abs() < 0.01,
                    "{p:?} {q:?}"
                );
            }
            assert_eq!(b.holes.len(), a.holes.len());
        }
        // Placed about another home, the same file is elsewhere.
        let moved = file
            .in_local_frame(Flavour::Px4, [HOME[0] + 0.001, HOME[1], HOME[2]])
            .unwrap();
        let d = moved.buildings[0].footprint[0][0] - back.buildings[0].footprint[0][0];
        assert!((d + 111.3).abs() < 0.5, "{d}");
    }

    #[test]
    fn bad_geojson_is_named_by_file_feature_and_corner() {
        for (text, needles) in [
            (
                r#"{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [[[8.5, 47.3], [200.0, 47.3], [8.6, 47.4], [8.5, 47.3]]]}}]}"#,
                &[
                    "m.geojson: features[0].geometry.coordinates[0][1]",
                    "not [longitude, latitude]",
                ][..],
            ),
            (
                r#"{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [8.5, 47.3]}}]}"#,
                &[
                    "m.geojson",
                    "no building's Polygon or MultiPolygon",
                    "1 geometries that are no polygon",
                ],
            ),
            (
                r#"{"type": "Polygonal", "coordinates": []}"#,
                &["m.geojson"],
            ),
        ] {
            let e = GeoPrior::parse(text, "m.geojson").unwrap_err().to_string();
            assert!(needles.iter().all(|n| e.contains(n)), "{e}");
        }
        // Latitude and longitude swapped: the map lands in the ocean off Somalia.
        let swapped = r#"{"type": "Polygon", "coordinates": [[[47.3985, 8.5452], [47.3985, 8.5462], [47.3991, 8.5462], [47.3985, 8.5452]]]}"#;
        let geo = GeoPrior::parse(swapped, "m.geojson").unwrap();
        let e = geo
            .in_local_frame(Flavour::Px4, HOME, "m.geojson")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("m.geojson")
                && e.contains("km from the vehicle's home")
                && e.contains("swapped"),
            "{e}"
        );
        // A degenerate ring is refused as in a local file.
        let flat = r#"{"type": "Polygon", "coordinates": [[[8.5452, 47.3985], [8.5453, 47.3985], [8.5454, 47.3985], [8.5452, 47.3985]]]}"#;
        let e = GeoPrior::parse(flat, "m.geojson")
            .unwrap()
            .in_local_frame(Flavour::Px4, HOME, "m.geojson")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("buildings[0].footprint") && e.contains("no area"),
            "{e}"
        );
    }
}
