//! Moving clouds that carry a CRS into a map's ENU frame.

use priormap_formats::crs::Crs;
use priormap_formats::georef::{Georef, Wgs84};
use priormap_formats::PointCloud;

/// The WGS84 position of the centre of `cloud`'s bounds, read in `crs`.
pub fn center_wgs84(cloud: &PointCloud, crs: Crs) -> Option<Wgs84> {
    let b = cloud.bounds();
    if b.is_empty() {
        return None;
    }
    let center: [f64; 3] = std::array::from_fn(|k| 0.5 * (b.min[k] + b.max[k]));
    Some(crs.to_wgs84(center))
}

/// Rewrites `cloud`'s positions from `crs` into the ENU frame of `georef` (metres), point by
/// point (so grid convergence and scale factor are handled exactly). Normals are rotated by
/// the frame's rotation at the cloud's centre.
pub fn to_map_frame(cloud: &mut PointCloud, crs: Crs, georef: &Georef) {
    let enu: Vec<[f64; 3]> = (0..cloud.len())
        .map(|i| georef.to_enu(crs.to_wgs84(cloud.point(i))))
        .collect();
    // Grid north differs from true north by the convergence angle; turn normals by it,
    // taken at the middle point.
    if cloud.normal.is_some() && !enu.is_empty() {
        let c = cloud.len() / 2;
        let p = cloud.point(c);
        let east = georef.to_enu(crs.to_wgs84([p[0] + 1.0, p[1], p[2]]));
        let angle = (east[1] - enu[c][1]).atan2(east[0] - enu[c][0]);
        let (s, co) = angle.sin_cos();
        for n in cloud.normal.iter_mut().flatten() {
            let (x, y) = (n[0] as f64, n[1] as f64);
            *n = [(co * x - s * y) as f32, (s * x + co * y) as f32, n[2]];
        }
    }
    let mut origin = [0.0; 3];
    if let Some(first) = enu.first() {
        origin = first.map(f64::round);
    }
    cloud.origin = origin;
    for (o, p) in cloud.xyz.iter_mut().zip(&enu) {
        *o = [
            (p[0] - origin[0]) as f32,
            (p[1] - origin[1]) as f32,
            (p[2] - origin[2]) as f32,
        ];
    }
    cloud.crs = None;
}

/// An initial `map_from_sensor` from a GPS fix and a compass heading (degrees clockwise from
/// north, the sensor's +x axis): the fix's ENU position in the map frame, yaw from the
/// heading, level. A guess for [`crate::registration::register`] when no better one exists.
///
/// ```
/// use priormap_formats::georef::{Georef, Wgs84};
/// use priormap_mapper::georeference::guess_from_gps;
/// let origin = Wgs84 { lat_deg: 48.0, lon_deg: 11.0, height_m: 500.0 };
/// let georef = Georef { origin };
/// let east = guess_from_gps(&georef, &origin, 90.0);
/// // Heading east is yaw 0 (the map's +x axis is east).
/// assert!(east.rotation.angle() < 1e-9 && east.translation.vector.norm() < 1e-6);
/// ```
pub fn guess_from_gps(georef: &Georef, fix: &Wgs84, heading_deg: f64) -> nalgebra::Isometry3<f64> {
    let enu = georef.to_enu(*fix);
    let yaw_rad = (90.0 - heading_deg).to_radians();
    nalgebra::Isometry3::new(
        nalgebra::Vector3::from(enu),
        nalgebra::Vector3::z() * yaw_rad,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utm_points_land_at_their_enu_offsets() {
        let utm = Crs::Utm {
            zone: 17,
            north: true,
        };
        let origin = Wgs84 {
            lat_deg: 40.4433,
            lon_deg: -79.9436,
            height_m: 270.0,
        };
        let georef = Georef { origin };
        let o = utm.from_wgs84(origin);
        // A point 100 m east and 50 m north of the origin, in true ENU terms.
        let target = georef.to_wgs84([100.0, 50.0, 2.0]);
        let p = utm.from_wgs84(target);
        let mut cloud = PointCloud::from_points([o[0].round(), o[1].round(), 0.0], [o, p]);
        cloud.crs = Some("EPSG:32617".into());
        to_map_frame(&mut cloud, utm, &georef);
        let (a, b) = (cloud.point(0), cloud.point(1));
        assert!(a.iter().all(|v| v.abs() < 2e-3), "{a:?}");
        assert!(
            (b[0] - 100.0).abs() < 2e-3 && (b[1] - 50.0).abs() < 2e-3 && (b[2] - 2.0).abs() < 2e-3,
            "{b:?}"
        );
    }
}
