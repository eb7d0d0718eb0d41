//! Motion compensation: a spinning LiDAR's points are taken over a sweep while the sensor
//! moves. Given the sensor's motion over a known interval, each point is moved to where it
//! would be seen from the pose at a reference time.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// The pose change `sensor_at(t0) ← sensor_at(t0 + s · dt)` for a constant-velocity motion
/// whose change over `dt` is `delta`, at the fraction `s` (rotation and translation scaled
/// alike: exact for constant twists that turn little, as a sweep does).
pub fn scale_motion(delta: &Isometry3<f64>, s: f64) -> Isometry3<f64> {
    ScaledMotion::new(delta).at(s)
}

/// A constant-velocity motion to be scaled many times ([`scale_motion`] at each fraction),
/// its rotation's axis and angle taken once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaledMotion {
    /// The whole rotation as axis × angle, radians.
    axis_rad: Vector3<f64>,
    /// The whole translation, metres.
    translation_m: Vector3<f64>,
}

impl ScaledMotion {
    /// The motion whose change over the whole interval is `delta`.
    pub fn new(delta: &Isometry3<f64>) -> ScaledMotion {
        ScaledMotion {
            axis_rad: delta.rotation.scaled_axis(),
            translation_m: delta.translation.vector,
        }
    }

    /// Its pose change at fraction `s` of the interval.
    pub fn at(&self, s: f64) -> Isometry3<f64> {
        let rotation = UnitQuaternion::from_scaled_axis(self.axis_rad * s);
        Isometry3::from_parts(Translation3::from(self.translation_m * s), rotation)
    }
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
    let motion = ScaledMotion::new(delta);
    // A spinning sensor stamps its points in runs (a column of lasers fires at once): the
    // pose change is made once per stamp.
    let mut last: Option<(i64, Isometry3<f64>)> = None;
    points
        .iter()
        .zip(stamps_ns)
        .map(|(p, &t)| {
            let change = match last {
                Some((stamp, change)) if stamp == t => change,
                _ => {
                    let change = motion.at((t - reference_ns) as f64 / delta_ns as f64);
                    last = Some((t, change));
                    change
                }
            };
            (change * Point3::from(*p)).coords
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

    #[test]
    fn points_sharing_a_stamp_move_as_each_would_alone() {
        // A turning, moving sensor; stamps in runs (columns of lasers) and one out of order.
        let delta = Isometry3::new(
            Vector3::new(0.15, -0.02, 0.01),
            Vector3::new(0.0, 0.01, 0.2),
        );
        let points: Vec<Vector3<f64>> = (0..40)
            .map(|i| {
                Vector3::new(
                    5.0 + i as f64 * 0.1,
                    (i % 7) as f64 - 3.0,
                    0.3 * (i % 3) as f64,
                )
            })
            .collect();
        let mut stamps: Vec<i64> = (0..40).map(|i| 1_000 + (i / 4) * 2_500_000).collect();
        stamps[17] = 3_000;
        let out = deskew(&points, &stamps, 1_000, &delta, 100_000_000);
        for ((p, &t), q) in points.iter().zip(&stamps).zip(&out) {
            let alone = scale_motion(&delta, (t - 1_000) as f64 / 1e8) * Point3::from(*p);
            assert_eq!(alone.coords, *q);
        }
    }
}
