//! The coordinate reference systems priormap can turn into WGS84 itself: WGS84 geographic
//! (EPSG:4326) and WGS84 / UTM (EPSG:326zz north, 327zz south). Anything else is named in an
//! error so the user can reproject first.
//!
//! UTM uses Krüger's series to third order in the third flattening (Karney 2011), whose error
//! is far below a millimetre within the zone. Heights pass through unchanged (taken as
//! ellipsoidal).

use crate::georef::Wgs84;

/// A CRS priormap understands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Crs {
    /// Longitude, latitude in degrees (x, y), height in metres.
    Wgs84Geographic,
    /// WGS84 / UTM zone `zone` (1–60), northern or southern hemisphere; metres.
    Utm {
        /// Zone number, 1 to 60.
        zone: u8,
        /// True for the northern hemisphere (false northing 0 m).
        north: bool,
    },
}

const A_M: f64 = 6_378_137.0;
const F: f64 = 1.0 / 298.257_223_563;
const K0: f64 = 0.9996;
const FALSE_EASTING_M: f64 = 500_000.0;
const FALSE_NORTHING_SOUTH_M: f64 = 10_000_000.0;

struct Series {
    n: f64,
    big_a: f64,
    alpha: [f64; 3],
    beta: [f64; 3],
    delta: [f64; 3],
}

fn series() -> Series {
    let n = F / (2.0 - F);
    let (n2, n3) = (n * n, n * n * n);
    Series {
        n,
        big_a: A_M / (1.0 + n) * (1.0 + n2 / 4.0 + n2 * n2 / 64.0),
        alpha: [
            n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0,
            13.0 * n2 / 48.0 - 3.0 * n3 / 5.0,
            61.0 * n3 / 240.0,
        ],
        beta: [
            n / 2.0 - 2.0 * n2 / 3.0 + 37.0 * n3 / 96.0,
            n2 / 48.0 + n3 / 15.0,
            17.0 * n3 / 480.0,
        ],
        delta: [
            2.0 * n - 2.0 * n2 / 3.0 - 2.0 * n3,
            7.0 * n2 / 3.0 - 8.0 * n3 / 5.0,
            56.0 * n3 / 15.0,
        ],
    }
}

fn central_meridian_rad(zone: u8) -> f64 {
    ((zone as f64 - 1.0) * 6.0 - 180.0 + 3.0).to_radians()
}

impl Crs {
    /// Recognizes `EPSG:n`, or WKT naming a WGS 84 UTM zone or WGS 84 geographic coordinates.
    pub fn parse(text: &str) -> Option<Crs> {
        let code = if let Some(n) = text.strip_prefix("EPSG:") {
            n.trim().parse::<u32>().ok()
        } else {
            // The last AUTHORITY["EPSG","n"] (or ID["EPSG",n]) of a WKT names the whole CRS.
            let upper = text.to_ascii_uppercase();
            let at = upper.rfind("\"EPSG\"")?;
            let digits: String = upper[at + 6..]
                .chars()
                .skip_while(|c| !c.is_ascii_digit())
                .take_while(|c| c.is_ascii_digit())
                .collect();
            digits.parse().ok()
        }?;
        match code {
            4326 => Some(Crs::Wgs84Geographic),
            32601..=32660 => Some(Crs::Utm {
                zone: (code - 32600) as u8,
                north: true,
            }),
            32701..=32760 => Some(Crs::Utm {
                zone: (code - 32700) as u8,
                north: false,
            }),
            _ => None,
        }
    }

    /// The WGS84 position of a coordinate in this CRS.
    pub fn to_wgs84(self, p: [f64; 3]) -> Wgs84 {
        match self {
            Crs::Wgs84Geographic => Wgs84 {
                lat_deg: p[1],
                lon_deg: p[0],
                height_m: p[2],
            },
            Crs::Utm { zone, north } => {
                let s = series();
                let northing = if north {
                    p[1]
                } else {
                    p[1] - FALSE_NORTHING_SOUTH_M
                };
                let xi = northing / (K0 * s.big_a);
                let eta = (p[0] - FALSE_EASTING_M) / (K0 * s.big_a);
                let (mut xi_p, mut eta_p) = (xi, eta);
                for (j, b) in s.beta.iter().enumerate() {
                    let k = 2.0 * (j + 1) as f64;
                    xi_p -= b * (k * xi).sin() * (k * eta).cosh();
                    eta_p -= b * (k * xi).cos() * (k * eta).sinh();
                }
                let chi = (xi_p.sin() / eta_p.cosh()).asin();
                let mut lat = chi;
                for (j, d) in s.delta.iter().enumerate() {
                    lat += d * (2.0 * (j + 1) as f64 * chi).sin();
                }
                let lon = central_meridian_rad(zone) + eta_p.sinh().atan2(xi_p.cos());
                Wgs84 {
                    lat_deg: lat.to_degrees(),
                    lon_deg: lon.to_degrees(),
                    height_m: p[2],
                }
            }
        }
    }

    /// The coordinate in this CRS of a WGS84 position.
    pub fn from_wgs84(self, w: Wgs84) -> [f64; 3] {
        match self {
            Crs::Wgs84Geographic => [w.lon_deg, w.lat_deg, w.height_m],
            Crs::Utm { zone, north } => {
                let s = series();
                let lat = w.lat_deg.to_radians();
                let dlon = w.lon_deg.to_radians() - central_meridian_rad(zone);
                let c = 2.0 * s.n.sqrt() / (1.0 + s.n);
                let t = (lat.sin().atanh() - c * (c * lat.sin()).atanh()).sinh();
                let xi_p = t.atan2(dlon.cos());
                let eta_p = (dlon.sin() / (1.0 + t * t).sqrt()).atanh();
                let (mut xi, mut eta) = (xi_p, eta_p);
                for (j, a) in s.alpha.iter().enumerate() {
                    let k = 2.0 * (j + 1) as f64;
                    xi += a * (k * xi_p).sin() * (k * eta_p).cosh();
                    eta += a * (k * xi_p).cos() * (k * eta_p).sinh();
                }
                let northing = K0 * s.big_a * xi + if north { 0.0 } else { FALSE_NORTHING_SOUTH_M };
                [FALSE_EASTING_M + K0 * s.big_a * eta, northing, w.height_m]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recognizes_epsg_codes_and_wkt() {
        assert_eq!(
            Crs::parse("EPSG:32617"),
            Some(Crs::Utm {
                zone: 17,
                north: true
            })
        );
        assert_eq!(
            Crs::parse("EPSG:32755"),
            Some(Crs::Utm {
                zone: 55,
                north: false
            })
        );
        assert_eq!(Crs::parse("EPSG:4326"), Some(Crs::Wgs84Geographic));
        assert_eq!(Crs::parse("EPSG:2994"), None);
        let wkt = r#"PROJCS["WGS 84 / UTM zone 10N",GEOGCS["WGS 84",AUTHORITY["EPSG","4326"]],AUTHORITY["EPSG","32610"]]"#;
        assert_eq!(
            Crs::parse(wkt),
            Some(Crs::Utm {
                zone: 10,
                north: true
            })
        );
    }

    #[test]
    fn utm_matches_the_meridian_arc_and_the_equator() {
        let utm = Crs::Utm {
            zone: 17,
            north: true,
        };
        let on_equator = utm.from_wgs84(Wgs84 {
            lat_deg: 0.0,
            lon_deg: -81.0,
            height_m: 0.0,
        });
        assert!((on_equator[0] - 500_000.0).abs() < 1e-6 && on_equator[1].abs() < 1e-6);
        // WGS84 meridian arc from the equator to 45° N is 4 984 944.378 m; UTM scales it by k0.
        let at_45 = utm.from_wgs84(Wgs84 {
            lat_deg: 45.0,
            lon_deg: -81.0,
            height_m: 0.0,
        });
        assert!(
            (at_45[1] - 0.9996 * 4_984_944.378).abs() < 0.01,
            "{at_45:?}"
        );
    }

    #[test]
    fn utm_round_trips_below_a_millimetre() {
        for (zone, north, lat, lon) in [
            (17, true, 40.4433, -79.9436),
            (33, true, 60.2, 16.1),
            (56, false, -33.87, 151.21),
            (31, true, 0.5, 0.1),
        ] {
            let utm = Crs::Utm { zone, north };
            let p = utm.from_wgs84(Wgs84 {
                lat_deg: lat,
                lon_deg: lon,
                height_m: 12.0,
            });
            let back = utm.to_wgs84(p);
            let again = utm.from_wgs84(back);
            assert!(
                (p[0] - again[0]).abs() < 1e-3 && (p[1] - again[1]).abs() < 1e-3,
                "{p:?} vs {again:?}"
            );
            assert!((back.lat_deg - lat).abs() < 1e-8 && (back.lon_deg - lon).abs() < 1e-8);
        }
    }
}
