//! Rigid transforms, always named `target_from_source` (`map_from_camera`, `camera_from_imu`).

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};

/// A rigid transform in metres and radians. Name values `target_from_source`.
pub type Isometry = Isometry3<f64>;

/// The transform as a row-major 4×4 matrix (translation in metres in the last column).
pub fn to_rows(target_from_source: &Isometry) -> [[f64; 4]; 4] {
    let m: Matrix4<f64> = target_from_source.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// The transform from a row-major 4×4 matrix; the rotation part is orthonormalized.
/// Returns `None` when the last row is not `0 0 0 1` or the rotation is degenerate.
pub fn from_rows(rows: &[[f64; 4]; 4]) -> Option<Isometry> {
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return None;
    }
    let last = rows[3];
    if last[0].abs() > 1e-6
        || last[1].abs() > 1e-6
        || last[2].abs() > 1e-6
        || (last[3] - 1.0).abs() > 1e-6
    {
        return None;
    }
    let r = Matrix3::from_fn(|i, j| rows[i][j]);
    if r.determinant() < 0.5 {
        return None;
    }
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    let translation = Translation3::new(rows[0][3], rows[1][3], rows[2][3]);
    Some(Isometry3::from_parts(translation, rotation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn rows_round_trip() {
        let t = Isometry3::new(Vector3::new(1.0, -2.0, 3.0), Vector3::new(0.1, -0.2, 0.3));
        let back = from_rows(&to_rows(&t)).unwrap();
        assert!((back.translation.vector - t.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&t.rotation) < 1e-12);
        let mut bad = to_rows(&t);
        bad[3][0] = 1.0;
        assert!(from_rows(&bad).is_none());
    }
}
