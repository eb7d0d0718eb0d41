//! Motion compensation: a spinning LiDAR's points are taken over a sweep while the sensor
//! moves. Given the sensor's motion over a known interval, each point is moved to where it
//! would be seen from the pose at a reference time.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// The pose change `sensor_at(t0) ← sensor_at(t0 + s · dt)` for a constant-velocity motion
/// whose change over `dt` is `delta`, at the fraction `s` (rotation and translation scaled
/// alike: exact for constant twists that turn little, as a sweep does).
pub fn scale_motion(delta: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    let rotation = UnitQuaternion::from_scaled_axis(delta.rotation.scaled_axis() * s);
    Isometry3::from_parts(Translation3::from(delta.translation.vector * s), rotation)
}

/// Moves points taken at `stamps_ns` into the sensor frame at `reference_ns`, for a sensor
/// whose pose changed by `delta` (`sensor_then ← sensor_later`) over `delta_ns`.
pub fn deskew(
    points: &[Vector3<f64>],
    stamps_ns: &[i64],
    reference_ns: i64,
    delta: &Isometry3<f64>,
    delta_ns: i64,
) -> Vec<Vector3<f64>> {
    if delta_ns <= 0 {
        return points.to_vec();
    }
    points
        .iter()
        .zip(stamps_ns)
        .map(|(p, &t)| {
            let s = (t - reference_ns) as f64 / delta_ns as f64;
            (scale_motion(delta, s) * Point3::from(*p)).coords
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_seen_late_moves_by_the_motion_since_the_reference() {
        // The sensor moves 1 m along +x per second; a point 5 m ahead seen 0.5 s late is
        // 5.5 m ahead of where the sensor was at the reference.
        let delta = Isometry3::translation(1.0, 0.0, 0.0);
        let out = deskew(
            &[Vector3::new(5.0, 0.0, 0.0)],
            &[500_000_000],
            0,
            &delta,
            1_000_000_000,
        );
        assert!((out[0] - Vector3::new(5.5, 0.0, 0.0)).norm() < 1e-12);
    }
}
