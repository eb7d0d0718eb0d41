//! Small shared pieces of geometry: the cross-product matrix and f32 ↔ f64 points.

use nalgebra::{Matrix3, Vector3};

/// The matrix `[v]×` with `[v]× w = v × w`.
pub(crate) fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// A stored point (metres, `f32`) as `f64`.
pub(crate) fn to_f64(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}
