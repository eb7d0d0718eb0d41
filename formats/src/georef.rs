//! Georeference: a WGS84 origin and the local east-north-up (ENU) frame of a map.

use map_3d::Ellipsoid;
use serde::{Deserialize, Serialize};

/// A WGS84 position: latitude and longitude in degrees, height above the ellipsoid in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wgs84 {
    /// Latitude, degrees north.
    pub lat_deg: f64,
    /// Longitude, degrees east.
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid, metres.
    pub height_m: f64,
}

impl Wgs84 {
    /// Parses `LAT,LON,H` (degrees, degrees, metres), as the command line takes it.
    pub fn parse(text: &str) -> Result<Wgs84, String> {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        let [lat, lon, h] = parts.as_slice() else {
            return Err(format!("expected LAT,LON,H, got {text:?}"));
        };
        let num = |s: &str, what: &str| {
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{what} {s:?} is not a number"))
        };
        let w = Wgs84 {
            lat_deg: num(lat, "latitude")?,
            lon_deg: num(lon, "longitude")?,
            height_m: num(h, "height")?,
        };
        if !(-90.0..=90.0).contains(&w.lat_deg) || !(-180.0..=180.0).contains(&w.lon_deg) {
            return Err(format!(
                "latitude must lie in [-90, 90] and longitude in [-180, 180], got {text:?}"
            ));
        }
        Ok(w)
    }
}

/// The georeference of a map: every map coordinate is east, north, up in metres from `origin`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Georef {
    /// The WGS84 position of the map frame's origin.
    pub origin: Wgs84,
}

impl Georef {
    /// The ENU position (metres) of a WGS84 position.
    ///
    /// ```
    /// use priormap_formats::georef::{Georef, Wgs84};
    /// let g = Georef { origin: Wgs84 { lat_deg: 40.0, lon_deg: -75.0, height_m: 10.0 } };
    /// let enu = g.to_enu(g.origin);
    /// assert!(enu.iter().all(|v| v.abs() < 1e-9));
    /// ```
    pub fn to_enu(&self, p: Wgs84) -> [f64; 3] {
        let o = self.origin;
        let (e, n, u) = map_3d::geodetic2enu(
            p.lat_deg.to_radians(),
            p.lon_deg.to_radians(),
            p.height_m,
            o.lat_deg.to_radians(),
            o.lon_deg.to_radians(),
            o.height_m,
            Ellipsoid::WGS84,
        );
        [e, n, u]
    }

    /// The WGS84 position of an ENU position (metres).
    pub fn to_wgs84(&self, enu: [f64; 3]) -> Wgs84 {
        let o = self.origin;
        let (lat, lon, h) = map_3d::enu2geodetic(
            enu[0],
            enu[1],
            enu[2],
            o.lat_deg.to_radians(),
            o.lon_deg.to_radians(),
            o.height_m,
            Ellipsoid::WGS84,
        );
        Wgs84 {
            lat_deg: lat.to_degrees(),
            lon_deg: lon.to_degrees(),
            height_m: h,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distance_m(g: &Georef, a: Wgs84, b: Wgs84) -> f64 {
        let (pa, pb) = (g.to_enu(a), g.to_enu(b));
        ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt()
    }

    #[test]
    fn round_trip_is_exact_to_a_millimetre_over_ten_km() {
        for (lat, lon) in [(40.44, -79.94), (-33.9, 151.2), (64.1, -21.9), (0.0, 0.0)] {
            let g = Georef {
                origin: Wgs84 {
                    lat_deg: lat,
                    lon_deg: lon,
                    height_m: 250.0,
                },
            };
            for enu in [
                [10_000.0, 0.0, 0.0],
                [-7071.0, 7071.0, 30.0],
                [0.0, -10_000.0, -5.0],
            ] {
                let back = g.to_enu(g.to_wgs84(enu));
                for k in 0..3 {
                    assert!((back[k] - enu[k]).abs() < 1e-3, "{enu:?} -> {back:?}");
                }
            }
        }
    }

    #[test]
    fn a_degree_of_latitude_is_about_111_km() {
        let o = Wgs84 {
            lat_deg: 45.0,
            lon_deg: 7.0,
            height_m: 0.0,
        };
        let g = Georef { origin: o };
        let north = Wgs84 {
            lat_deg: 45.001,
            ..o
        };
        let enu = g.to_enu(north);
        assert!((enu[1] - 111.13).abs() < 0.05, "{enu:?}");
        assert!(enu[0].abs() < 1e-6);
        assert!((distance_m(&g, o, north) - 111.13).abs() < 0.05);
    }

    #[test]
    fn parse_checks_ranges() {
        assert!(Wgs84::parse("40.1,-79.9,250").is_ok());
        assert!(Wgs84::parse("95,0,0").is_err());
        assert!(Wgs84::parse("1,2").is_err());
        assert!(Wgs84::parse("a,2,3").is_err());
    }
}
