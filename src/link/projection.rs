//! How each autopilot turns latitude and longitude into its local north
//! and east about an origin, so that the bridge's goals, missions and maps
//! of buildings, and the SITL's GLOBAL_POSITION_INT, land where the
//! autopilot's own frame puts them. They differ by 1.1 m a kilometre: PX4
//! projects azimuthally equidistantly on a sphere of 6 371 km (its
//! `lib/geo` `MapProjection`); ArduPilot equirectangularly, 0.011131884502145034
//! m per 1e-7 degree, the longitude scaled at the two points' mean latitude
//! (`Location::get_distance_NE`, `offset_latlng`). Hand-written: a dozen
//! lines each, where a projection crate (proj) would bring a C library and
//! still not know ArduPilot's constant.

use super::Flavour;

/// PX4's earth radius (`CONSTANTS_RADIUS_OF_EARTH`), m.
const PX4_EARTH_RADIUS_M: f64 = 6_371_000.0;

/// ArduPilot's metres per degree (`LATLON_TO_M` × 1e7).
const ARDUPILOT_M_PER_DEG: f64 = 0.011_131_884_502_145_034 * 1e7;

impl Flavour {
    /// Latitude and longitude (deg) to north and east (m) of `home`
    /// (latitude, longitude deg, altitude), as this autopilot computes them.
    pub fn global_to_local(self, home: [f64; 3], lat: f64, lon: f64) -> (f64, f64) {
        match self {
            Flavour::Px4 => px4_project(home, lat, lon),
            Flavour::ArduPilot => {
                let scale = longitude_scale((home[0] + lat) / 2.0);
                (
                    (lat - home[0]) * ARDUPILOT_M_PER_DEG,
                    wrap_degrees(lon - home[1]) * ARDUPILOT_M_PER_DEG * scale,
                )
            }
        }
    }

    /// North and east (m) of `home` to latitude and longitude (deg): the
    /// inverse of [`Flavour::global_to_local`].
    pub fn local_to_global(self, home: [f64; 3], north: f64, east: f64) -> (f64, f64) {
        match self {
            Flavour::Px4 => px4_reproject(home, north, east),
            Flavour::ArduPilot => {
                let dlat = north / ARDUPILOT_M_PER_DEG;
                let scale = longitude_scale(home[0] + dlat / 2.0);
                let lon = home[1] + east / (ARDUPILOT_M_PER_DEG * scale);
                (home[0] + dlat, wrap_degrees(lon))
            }
        }
    }
}

/// ArduPilot's `longitude_scale`: the cosine of the latitude, kept from 0.
fn longitude_scale(lat: f64) -> f64 {
    lat.to_radians().cos().max(0.01)
}

/// A longitude difference in [-180, 180).
fn wrap_degrees(d: f64) -> f64 {
    (d + 180.0).rem_euclid(360.0) - 180.0
}

/// PX4's `MapProjection::project`.
fn px4_project(home: [f64; 3], lat: f64, lon: f64) -> (f64, f64) {
    let (ref_sin, ref_cos) = home[0].to_radians().sin_cos();
    let (sin_lat, cos_lat) = lat.to_radians().sin_cos();
    let d_lon = (lon - home[1]).to_radians();
    let cos_d_lon = d_lon.cos();
    let arg = (ref_sin * sin_lat + ref_cos * cos_lat * cos_d_lon).clamp(-1.0, 1.0);
    let c = arg.acos();
    let k = if c.abs() > 0.0 { c / c.sin() } else { 1.0 };
    (
        k * (ref_cos * sin_lat - ref_sin * cos_lat * cos_d_lon) * PX4_EARTH_RADIUS_M,
        k * cos_lat * d_lon.sin() * PX4_EARTH_RADIUS_M,
    )
}

/// PX4's `MapProjection::reproject`.
fn px4_reproject(home: [f64; 3], north: f64, east: f64) -> (f64, f64) {
    let (x, y) = (north / PX4_EARTH_RADIUS_M, east / PX4_EARTH_RADIUS_M);
    let c = x.hypot(y);
    if c == 0.0 {
        return (home[0], home[1]);
    }
    let (ref_sin, ref_cos) = home[0].to_radians().sin_cos();
    let (sin_c, cos_c) = c.sin_cos();
    let lat = (cos_c * ref_sin + x * sin_c * ref_cos / c).asin();
    let lon = home[1].to_radians() + (y * sin_c).atan2(c * ref_cos * cos_c - x * ref_sin * sin_c);
    (lat.to_degrees(), wrap_degrees(lon.to_degrees()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const HOME: [f64; 3] = [47.397_742, 8.545_594, 488.0];

    #[test]
    fn each_projection_round_trips_to_the_millimetre() {
        for f in [Flavour::Px4, Flavour::ArduPilot] {
            for (n, e) in [
                (0.0, 0.0),
                (120.0, -75.0),
                (-2500.0, 4000.0),
                (9000.0, 9000.0),
            ] {
                let (lat, lon) = f.local_to_global(HOME, n, e);
                let (n2, e2) = f.global_to_local(HOME, lat, lon);
                assert!(
                    (n2 - n).abs() < 1e-3 && (e2 - e).abs() < 1e-3,
                    "{f:?} {n},{e}: {n2},{e2}"
                );
            }
        }
    }

    #[test]
    fn the_autopilots_differ_by_their_earth() {
        // 0.01° of latitude: PX4's sphere of 6371 km gives 1111.95 m,
        // ArduPilot's constant 1113.19 m; a kilometre north, 1.1 m apart.
        let (px4, _) = Flavour::Px4.global_to_local(HOME, HOME[0] + 0.01, HOME[1]);
        let (ap, _) = Flavour::ArduPilot.global_to_local(HOME, HOME[0] + 0.01, HOME[1]);
        assert!((px4 - 1111.949).abs() < 0.01, "{px4}");
        assert!((ap - 1113.188).abs() < 0.01, "{ap}");
        // East, both scale by the cosine of the latitude.
        let (_, px4) = Flavour::Px4.global_to_local(HOME, HOME[0], HOME[1] + 0.01);
        let (_, ap) = Flavour::ArduPilot.global_to_local(HOME, HOME[0], HOME[1] + 0.01);
        let cos = HOME[0].to_radians().cos();
        assert!((px4 / cos - 1111.949).abs() < 0.05 && (ap / cos - 1113.188).abs() < 0.01);
        // Across the antimeridian the difference wraps.
        let (_, e) = Flavour::ArduPilot.global_to_local([0.0, 179.999, 0.0], 0.0, -179.999);
        assert!((e - 222.6).abs() < 0.1, "{e}");
    }
}
