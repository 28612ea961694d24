//! Where the local frame sits on the Earth: `[scenario] origin` pins the local frame's (0, 0, 0)
//! to a WGS84 latitude, longitude and ellipsoidal height, so that a run can be put on a map.
//! The local frame is East-North-Up at the origin (x east, y north, z up), the tangent plane
//! that map tools and MAVLink's local NED frames share; the conversion is map_3d's exact
//! ENU ↔ ECEF ↔ geodetic chain on the WGS84 ellipsoid (no flat-Earth approximation, so tracks
//! tens of kilometres long stay on the map to the millimetre).
use crate::core::config::{Problem, Problems};
use serde::{Deserialize, Serialize};

/// `[scenario] origin = { lat_deg, lon_deg, alt_m }`: the WGS84 position of the local frame's
/// origin.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GeodeticOrigin {
    /// Latitude, degrees north, −90 to 90.
    pub lat_deg: f64,
    /// Longitude, degrees east, −180 to 180.
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid of the local frame's z = 0, m.
    #[serde(default)]
    pub alt_m: f64,
}

/// A WGS84 position: what a GPS fix, GeoJSON or Foxglove's LocationFix carry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geodetic {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid, m.
    pub alt_m: f64,
}

/// A point of the local frame, m: x east, y north, z up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalPoint {
    pub east_m: f64,
    pub north_m: f64,
    pub up_m: f64,
}

/// Highest ellipsoidal height an origin may have: above it the "local tangent plane" of a
/// fixed-wing fleet is no longer a meaningful idea (and ECEF loses precision quickly).
const MAX_ORIGIN_ALT_M: f64 = 100_000.0;

impl GeodeticOrigin {
    /// The WGS84 position of a local point.
    pub fn to_geodetic(&self, p: LocalPoint) -> Geodetic {
        let (lat, lon, alt) = map_3d::enu2geodetic(
            p.east_m,
            p.north_m,
            p.up_m,
            self.lat_deg.to_radians(),
            self.lon_deg.to_radians(),
            self.alt_m,
            map_3d::Ellipsoid::WGS84,
        );
        Geodetic {
            lat_deg: lat.to_degrees(),
            lon_deg: wrap_longitude_deg(lon.to_degrees()),
            alt_m: alt,
        }
    }

    /// The local point of a WGS84 position.
    pub fn to_local(&self, g: Geodetic) -> LocalPoint {
        let (east_m, north_m, up_m) = map_3d::geodetic2enu(
            g.lat_deg.to_radians(),
            g.lon_deg.to_radians(),
            g.alt_m,
            self.lat_deg.to_radians(),
            self.lon_deg.to_radians(),
            self.alt_m,
            map_3d::Ellipsoid::WGS84,
        );
        LocalPoint {
            east_m,
            north_m,
            up_m,
        }
    }

    /// The origin's range checks, each problem under `key` (`scenario.origin`).
    pub fn check(&self, key: &str, problems: &mut Problems) {
        problems.within(&format!("{key}.lat_deg"), self.lat_deg, -90.0, 90.0);
        problems.within(&format!("{key}.lon_deg"), self.lon_deg, -180.0, 180.0);
        if !(self.alt_m.is_finite() && self.alt_m.abs() <= MAX_ORIGIN_ALT_M) {
            problems.push(Problem::error(
                format!("{key}.alt_m"),
                self.alt_m,
                format!(
                    "must be between {} and {MAX_ORIGIN_ALT_M} m above the WGS84 ellipsoid: give \
                     the height of the local frame's z = 0 (ground level at the origin)",
                    -MAX_ORIGIN_ALT_M
                ),
            ));
        }
    }
}

/// Longitudes in (−180, 180], the range GeoJSON and map tools expect, whichever branch atan2
/// returned.
fn wrap_longitude_deg(lon_deg: f64) -> f64 {
    let wrapped = (lon_deg + 180.0).rem_euclid(360.0) - 180.0;
    if wrapped == -180.0 {
        180.0
    } else {
        wrapped
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const WGS84_A_M: f64 = 6_378_137.0;
    const WGS84_F: f64 = 1.0 / 298.257_223_563;

    fn origin(lat_deg: f64, lon_deg: f64, alt_m: f64) -> GeodeticOrigin {
        GeodeticOrigin {
            lat_deg,
            lon_deg,
            alt_m,
        }
    }

    fn local(east_m: f64, north_m: f64, up_m: f64) -> LocalPoint {
        LocalPoint {
            east_m,
            north_m,
            up_m,
        }
    }

    /// Oracle: on the equator, a small step north moves the latitude by step / M, where M is
    /// the meridional radius of curvature a(1 − e²); a step east moves the longitude by
    /// step / N with N = a (the prime vertical radius there).
    #[test]
    fn small_steps_on_the_equator_follow_the_radii_of_curvature() {
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let meridional_m = WGS84_A_M * (1.0 - e2);
        let o = origin(0.0, 0.0, 0.0);
        let north = o.to_geodetic(local(0.0, 1.0, 0.0));
        let expected_lat = (1.0 / meridional_m).to_degrees();
        assert!((north.lat_deg - expected_lat).abs() < 1e-12, "{north:?}");
        assert!(north.lon_deg.abs() < 1e-15);
        let east = o.to_geodetic(local(1.0, 0.0, 0.0));
        let expected_lon = (1.0 / WGS84_A_M).to_degrees();
        assert!((east.lon_deg - expected_lon).abs() < 1e-12, "{east:?}");
        // A tangent-plane step of 1 m rises above the curved ellipsoid by 1² / 2a.
        assert!((east.alt_m - 0.5 / WGS84_A_M).abs() < 1e-9, "{east:?}");
    }

    /// Oracle: going up from the origin changes only the height; the origin maps to itself.
    #[test]
    fn up_is_height_and_the_origin_is_itself() {
        let o = origin(48.8566, 2.3522, 35.0);
        let at = o.to_geodetic(local(0.0, 0.0, 0.0));
        assert!((at.lat_deg - 48.8566).abs() < 1e-9 && (at.lon_deg - 2.3522).abs() < 1e-9);
        assert!((at.alt_m - 35.0).abs() < 1e-6);
        let up = o.to_geodetic(local(0.0, 0.0, 120.0));
        assert!((up.alt_m - 155.0).abs() < 1e-6, "{up:?}");
        assert!((up.lat_deg - 48.8566).abs() < 1e-9 && (up.lon_deg - 2.3522).abs() < 1e-9);
    }

    /// At 60° N a degree of longitude is half as long as on the equator (N cos φ, N nearly
    /// constant): 1 km east at 60° moves the longitude about twice as far as at 0°.
    #[test]
    fn a_degree_of_longitude_shrinks_with_the_cosine_of_latitude() {
        let at_equator = origin(0.0, 10.0, 0.0).to_geodetic(local(1000.0, 0.0, 0.0));
        let at_sixty = origin(60.0, 10.0, 0.0).to_geodetic(local(1000.0, 0.0, 0.0));
        let ratio = (at_sixty.lon_deg - 10.0) / (at_equator.lon_deg - 10.0);
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let phi = 60f64.to_radians();
        let prime_vertical_ratio = 1.0 / (1.0 - e2 * phi.sin().powi(2)).sqrt();
        let expected = 1.0 / (phi.cos() * prime_vertical_ratio);
        assert!((ratio - expected).abs() < 1e-6, "{ratio} vs {expected}");
    }

    #[test]
    fn longitudes_stay_in_the_map_range_across_the_antimeridian() {
        let o = origin(-17.7, 179.999, 0.0);
        let east = o.to_geodetic(local(5000.0, 0.0, 0.0));
        assert!(east.lon_deg < -179.9 && east.lon_deg > -180.0, "{east:?}");
        assert_eq!(wrap_longitude_deg(-180.0), 180.0);
        assert_eq!(wrap_longitude_deg(540.0), 180.0);
    }

    #[test]
    fn out_of_range_origins_name_the_key() {
        let mut problems = Problems::default();
        origin(91.0, 0.0, 0.0).check("scenario.origin", &mut problems);
        origin(0.0, -181.0, 0.0).check("scenario.origin", &mut problems);
        origin(0.0, 0.0, f64::INFINITY).check("scenario.origin", &mut problems);
        let keys: Vec<&str> = problems.errors().map(|p| p.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "scenario.origin.lat_deg",
                "scenario.origin.lon_deg",
                "scenario.origin.alt_m"
            ]
        );
        let mut fine = Problems::default();
        origin(-90.0, 180.0, -400.0).check("scenario.origin", &mut fine);
        assert!(!fine.has_errors());
    }

    proptest! {
        /// Local → WGS84 → local returns within a millimetre anywhere a fleet can fly (100 km
        /// around any origin off the poles, 0–10 km up).
        #[test]
        fn local_and_geodetic_round_trip_to_the_millimetre(
            lat in -85.0f64..85.0,
            lon in -180.0f64..180.0,
            alt in -100.0f64..3000.0,
            east in -100_000.0f64..100_000.0,
            north in -100_000.0f64..100_000.0,
            up in 0.0f64..10_000.0,
        ) {
            let o = origin(lat, lon, alt);
            let back = o.to_local(o.to_geodetic(local(east, north, up)));
            prop_assert!((back.east_m - east).abs() < 1e-3, "{back:?}");
            prop_assert!((back.north_m - north).abs() < 1e-3, "{back:?}");
            prop_assert!((back.up_m - up).abs() < 1e-3, "{back:?}");
        }
    }
}
