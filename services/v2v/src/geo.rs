//! WGS84 positions to the local map frame (x east, y north, metres) through a configured
//! origin: a local tangent plane with the ellipsoid's radii of curvature at the origin,
//! accurate to millimetres over the few hundred metres of a junction.

use stack::config::MapOrigin;

const WGS84_A_M: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct GeoError(String);

/// The conversion between WGS84 and the map frame.
#[derive(Clone, Copy, Debug)]
pub struct LocalFrame {
    origin: MapOrigin,
    /// Metres per radian of latitude (meridional radius).
    north_m_per_rad: f64,
    /// Metres per radian of longitude at the origin's latitude.
    east_m_per_rad: f64,
}

impl LocalFrame {
    pub fn new(origin: MapOrigin) -> Result<Self, GeoError> {
        origin.check().map_err(GeoError)?;
        let e2 = WGS84_F * (2.0 - WGS84_F);
        let phi = origin.latitude_deg.to_radians();
        let w = (1.0 - e2 * phi.sin().powi(2)).sqrt();
        let meridional = WGS84_A_M * (1.0 - e2) / w.powi(3);
        let prime_vertical = WGS84_A_M / w;
        Ok(Self {
            origin,
            north_m_per_rad: meridional,
            east_m_per_rad: prime_vertical * phi.cos(),
        })
    }

    /// (x east, y north) in metres of a WGS84 position.
    pub fn to_map(&self, latitude_deg: f64, longitude_deg: f64) -> (f64, f64) {
        let mut d_lon = longitude_deg - self.origin.longitude_deg;
        if d_lon > 180.0 {
            d_lon -= 360.0;
        } else if d_lon < -180.0 {
            d_lon += 360.0;
        }
        (
            d_lon.to_radians() * self.east_m_per_rad,
            (latitude_deg - self.origin.latitude_deg).to_radians() * self.north_m_per_rad,
        )
    }

    /// The WGS84 (latitude, longitude) in degrees of a map position.
    pub fn to_wgs84(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        (
            self.origin.latitude_deg + (y_m / self.north_m_per_rad).to_degrees(),
            self.origin.longitude_deg + (x_m / self.east_m_per_rad).to_degrees(),
        )
    }
}

/// ETSI heading (degrees clockwise from north) of a map heading (radians counter-clockwise
/// from east).
pub fn etsi_heading_deg(map_heading_rad: f64) -> f64 {
    (90.0 - map_heading_rad.to_degrees()).rem_euclid(360.0)
}

/// Map heading (radians counter-clockwise from east, in (-pi, pi]) of an ETSI heading.
pub fn map_heading_rad(etsi_heading_deg: f64) -> f64 {
    world_model::geometry::wrap_angle((90.0 - etsi_heading_deg).to_radians())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact_to_a_millimetre() {
        let frame = LocalFrame::new(MapOrigin::default()).expect("origin");
        for (x, y) in [(0.0, 0.0), (120.0, -80.0), (-300.0, 250.0)] {
            let (lat, lon) = frame.to_wgs84(x, y);
            let (x2, y2) = frame.to_map(lat, lon);
            assert!(
                (x - x2).abs() < 1e-3 && (y - y2).abs() < 1e-3,
                "{x},{y} -> {x2},{y2}"
            );
        }
    }

    #[test]
    fn one_arc_second_of_latitude_is_about_thirty_metres() {
        let frame = LocalFrame::new(MapOrigin::default()).expect("origin");
        let o = MapOrigin::default();
        let (_, y) = frame.to_map(o.latitude_deg + 1.0 / 3600.0, o.longitude_deg);
        assert!((y - 30.8).abs() < 0.2, "{y}");
    }

    #[test]
    fn headings_convert_both_ways() {
        assert!((etsi_heading_deg(0.0) - 90.0).abs() < 1e-9, "east");
        assert!(
            (etsi_heading_deg(std::f64::consts::FRAC_PI_2)).abs() < 1e-9,
            "north"
        );
        for etsi in [0.0, 45.0, 181.0, 359.9] {
            let back = etsi_heading_deg(map_heading_rad(etsi));
            assert!((back - etsi).abs() < 1e-9, "{etsi} -> {back}");
        }
    }

    #[test]
    fn a_polar_origin_is_refused() {
        let bad = MapOrigin {
            latitude_deg: 90.0,
            longitude_deg: 0.0,
        };
        assert!(LocalFrame::new(bad).is_err());
    }
}
