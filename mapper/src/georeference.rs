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

/// How a trajectory was anchored to GPS fixes ([`anchor_to_fixes`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GpsAnchor {
    /// The map (ENU) frame from the trajectory's own frame.
    pub map_from_odometry: nalgebra::Isometry3<f64>,
    /// Fixes within the trajectory's time span, used for the fit.
    pub fixes_used: usize,
    /// RMS distance between the anchored trajectory and the fixes, metres.
    pub rmse_m: f64,
    /// The largest such distance, metres.
    pub max_residual_m: f64,
}

/// Anchors a trajectory (`map_from_body` in its own frame, sorted by stamp) to GPS fixes of
/// the body's origin: each fix inside the trajectory's time span is paired with the position
/// interpolated at its stamp, and the rigid transform that best takes the positions onto the
/// fixes' ENU positions in `georef` is fitted (Kabsch, least squares).
///
/// The fit needs at least three fixes not on one line (at least 2 m from it, one sigma of the
/// spread): a straight walk leaves the roll about it undetermined. Survey-grade (RTK) fixes
/// give centimetres; metre-level fixes give a map tilted by about their error over the
/// walk's extent, which the residuals show.
pub fn anchor_to_fixes(
    trajectory: &[priormap_formats::trajectory::StampedPose],
    fixes: &[priormap_formats::gps::GpsFix],
    georef: &Georef,
) -> Result<GpsAnchor, String> {
    use nalgebra::Vector3;
    let position_at = |stamp_ns: i64| -> Option<Vector3<f64>> {
        let k = trajectory.partition_point(|p| p.stamp_ns < stamp_ns);
        let b = trajectory.get(k)?;
        if b.stamp_ns == stamp_ns {
            return Some(b.map_from_body.translation.vector);
        }
        let a = trajectory.get(k.checked_sub(1)?)?;
        let f = (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
        let (pa, pb) = (
            a.map_from_body.translation.vector,
            b.map_from_body.translation.vector,
        );
        Some(pa + (pb - pa) * f)
    };
    let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = fixes
        .iter()
        .filter_map(|f| {
            Some((
                position_at(f.stamp_ns)?,
                Vector3::from(georef.to_enu(f.position)),
            ))
        })
        .collect();
    if pairs.len() < 3 {
        return Err(format!(
            "{} of {} GPS fixes fall within the scans' time span; at least 3 are needed",
            pairs.len(),
            fixes.len()
        ));
    }
    // The spread across the walk's main direction: too little leaves the roll free.
    let n = pairs.len() as f64;
    let mean = pairs.iter().map(|p| p.1).sum::<Vector3<f64>>() / n;
    let cov: nalgebra::Matrix3<f64> = pairs
        .iter()
        .map(|p| (p.1 - mean) * (p.1 - mean).transpose())
        .sum::<nalgebra::Matrix3<f64>>()
        / n;
    let mut spread = cov.symmetric_eigenvalues().map(|v| v.max(0.0).sqrt());
    spread.as_mut_slice().sort_by(|a, b| b.total_cmp(a));
    if spread[1] < 2.0 {
        return Err(format!(
            "the GPS fixes lie along a line ({:.2} m across it; at least 2 m is needed to fix the map's roll)",
            spread[1]
        ));
    }
    let map_from_odometry = crate::registration::kabsch(pairs.iter().copied())
        .ok_or("the fit of the trajectory to the GPS fixes failed")?;
    let residuals: Vec<f64> = pairs
        .iter()
        .map(|(o, m)| {
            (map_from_odometry * nalgebra::Point3::from(*o))
                .coords
                .metric_distance(m)
        })
        .collect();
    Ok(GpsAnchor {
        map_from_odometry,
        fixes_used: pairs.len(),
        rmse_m: (residuals.iter().map(|r| r * r).sum::<f64>() / n).sqrt(),
        max_residual_m: residuals.iter().copied().fold(0.0, f64::max),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trajectory_is_anchored_where_its_fixes_say() {
        use nalgebra::{Isometry3, Vector3};
        use priormap_formats::gps::GpsFix;
        use priormap_formats::trajectory::StampedPose;
        let georef = Georef {
            origin: Wgs84 {
                lat_deg: 40.4433,
                lon_deg: -79.9436,
                height_m: 270.0,
            },
        };
        // An L-shaped walk in the odometry frame; the map frame is it turned and moved.
        let truth = Isometry3::new(
            Vector3::new(12.0, -4.0, 1.5),
            Vector3::new(0.01, -0.02, 0.7),
        );
        let at = |t: f64| {
            if t < 20.0 {
                Vector3::new(t, 0.0, 0.0)
            } else {
                Vector3::new(20.0, t - 20.0, 0.0)
            }
        };
        let trajectory: Vec<StampedPose> = (0..=400)
            .map(|k| StampedPose {
                stamp_ns: k * 100_000_000,
                map_from_body: Isometry3::translation(
                    at(k as f64 * 0.1).x,
                    at(k as f64 * 0.1).y,
                    0.0,
                ),
            })
            .collect();
        // Fixes at 1 Hz between the scans' stamps, and two outside the span (not used).
        let fixes: Vec<GpsFix> = (-1..=41)
            .map(|k| {
                let t = k as f64 + 0.55;
                let p = truth * nalgebra::Point3::from(at(t.clamp(0.0, 40.0)));
                GpsFix {
                    stamp_ns: (t * 1e9) as i64,
                    position: georef.to_wgs84([p.x, p.y, p.z]),
                    sigma_horizontal_m: 0.02,
                    sigma_vertical_m: 0.03,
                }
            })
            .collect();
        let anchor = anchor_to_fixes(&trajectory, &fixes, &georef).unwrap();
        assert_eq!(anchor.fixes_used, 40);
        let d = truth.inverse() * anchor.map_from_odometry;
        assert!(
            d.translation.vector.norm() < 1e-3 && d.rotation.angle() < 1e-5,
            "{d:?}"
        );
        assert!(anchor.rmse_m < 1e-3, "{}", anchor.rmse_m);
        // A straight walk cannot fix the roll about it.
        let straight: Vec<GpsFix> = fixes.iter().take(15).copied().collect();
        let e = anchor_to_fixes(&trajectory, &straight, &georef).unwrap_err();
        assert!(e.contains("along a line"), "{e}");
        assert!(anchor_to_fixes(&trajectory, &fixes[..2], &georef).is_err());
    }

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
