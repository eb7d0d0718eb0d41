//! What a localizer answers, whichever method produced it.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// How far an estimate can be trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Status {
    /// One clear answer.
    Ok,
    /// Two separated poses score alike: the answer may be the wrong one.
    Ambiguous,
    /// Too few labelled pixels (or map points) in view to say anything.
    NoSignal,
    /// Tracking lost and not yet found again.
    Lost,
}

impl Status {
    /// The lower-case name used in JSON and logs.
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Ambiguous => "ambiguous",
            Status::NoSignal => "no_signal",
            Status::Lost => "lost",
        }
    }
}

/// A camera pose from position, heading and tilt: `yaw_rad` turns the viewing direction
/// counter-clockwise from the map's +x axis, `pitch_rad` tilts it down (positive: looking at
/// the ground), `roll_rad` turns the image clockwise about it. The camera frame is the
/// optical one (z forward, x right, y down).
pub fn map_from_camera(
    position_m: &Vector3<f64>,
    yaw_rad: f64,
    pitch_rad: f64,
    roll_rad: f64,
) -> Isometry3<f64> {
    // A level body frame (x forward, y left, z up) turned by yaw, pitch (about y) and roll
    // (about x), then the optical axes within it.
    let body = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad)
        * Rotation3::from_axis_angle(&Vector3::y_axis(), pitch_rad)
        * Rotation3::from_axis_angle(&Vector3::x_axis(), roll_rad);
    let body_from_optical = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    Isometry3::from_parts(
        Translation3::from(*position_m),
        UnitQuaternion::from_rotation_matrix(&(body * body_from_optical)),
    )
}

/// Heading, tilt and roll of a camera pose (the inverse of [`map_from_camera`]), radians.
pub fn yaw_pitch_roll(pose: &Isometry3<f64>) -> (f64, f64, f64) {
    let forward = pose.rotation * Vector3::z();
    let down = pose.rotation * Vector3::y();
    let yaw = forward.y.atan2(forward.x);
    let pitch = (-forward.z).clamp(-1.0, 1.0).asin();
    // Roll: the image's down axis against the vertical plane through the viewing direction.
    let level = map_from_camera(&Vector3::zeros(), yaw, pitch, 0.0);
    let level_down = level.rotation * Vector3::y();
    let level_right = level.rotation * Vector3::x();
    let roll = down.dot(&(-level_right)).atan2(down.dot(&level_down));
    (yaw, pitch, roll)
}

/// `a − b` wrapped to (−π, π], radians.
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(std::f64::consts::TAU);
    if d > std::f64::consts::PI {
        d - std::f64::consts::TAU
    } else {
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_pitch_roll_round_trip() {
        for (yaw, pitch, roll) in [(0.3, 0.2, 0.05), (-2.5, -0.1, -0.2), (3.0, 0.4, 0.0)] {
            let pose = map_from_camera(&Vector3::new(1.0, 2.0, 1.5), yaw, pitch, roll);
            let (y, p, r) = yaw_pitch_roll(&pose);
            assert!(
                (y - yaw).abs() < 1e-9 && (p - pitch).abs() < 1e-9,
                "{y} {p}"
            );
            assert!((r - roll).abs() < 1e-9, "roll {r} vs {roll}");
        }
        // Yaw 0, no tilt: the camera looks along +x with its right side towards −y.
        let pose = map_from_camera(&Vector3::zeros(), 0.0, 0.0, 0.0);
        assert!((pose.rotation * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((pose.rotation * Vector3::x() + Vector3::y()).norm() < 1e-12);
        // Positive pitch looks down.
        let down = map_from_camera(&Vector3::zeros(), 0.0, 0.3, 0.0);
        assert!((down.rotation * Vector3::z()).z < 0.0);
    }
}
