//! Small shared pieces of geometry: the cross-product matrix, f32 ↔ f64 points, the
//! eigen-decomposition of a 3×3 covariance, voxel keys (a fast floor and their hash).

use nalgebra::{Matrix3, Vector3};

/// The matrix `[v]×` with `[v]× w = v × w`.
pub(crate) fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// A stored point (metres, `f32`) as `f64`.
pub(crate) fn to_f64(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// The eigen-decomposition of a symmetric 3×3 matrix in closed form: eigenvalues smallest
/// first, and unit eigenvectors as the columns in that order (a right-handed frame).
///
/// The eigenvalues come from the trigonometric solution of the characteristic cubic. The
/// eigenvector of the eigenvalue farthest from the other two is the cross product of two rows
/// of `m − λI`; the other two solve the 2×2 problem in the plane normal to it. No iterations, and as
/// exact as nalgebra's iterative solver for the covariances of point neighbourhoods.
pub(crate) fn symmetric_eigen3(m: &Matrix3<f64>) -> ([f64; 3], Matrix3<f64>) {
    let mean = m.trace() / 3.0;
    let off = m[(0, 1)].powi(2) + m[(0, 2)].powi(2) + m[(1, 2)].powi(2);
    let spread = ((0..3).map(|k| (m[(k, k)] - mean).powi(2)).sum::<f64>() + 2.0 * off) / 6.0;
    if spread <= f64::MIN_POSITIVE || spread.sqrt() <= 1e-15 * mean.abs() {
        return ([mean; 3], Matrix3::identity());
    }
    let p = spread.sqrt();
    let b = (m - Matrix3::identity() * mean) / p;
    let phi = (b.determinant() / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let largest = mean + 2.0 * p * phi.cos();
    let smallest = mean + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let middle = 3.0 * mean - largest - smallest;
    // The eigenvector of the best separated eigenvalue first.
    let (lone, lone_is_smallest) = if middle - smallest >= largest - middle {
        (null_vector(&(m - Matrix3::identity() * smallest)), true)
    } else {
        (null_vector(&(m - Matrix3::identity() * largest)), false)
    };
    // An orthonormal basis of the plane normal to it, and the 2×2 problem there.
    let helper = if lone.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = lone.cross(&helper).normalize();
    let e2 = lone.cross(&e1);
    let (a, c, d) = (e1.dot(&(m * e1)), e1.dot(&(m * e2)), e2.dot(&(m * e2)));
    let theta = 0.5 * (2.0 * c).atan2(a - d);
    let (s, co) = theta.sin_cos();
    // u has the larger eigenvalue of the 2×2, w the smaller.
    let u = e1 * co + e2 * s;
    let w = e2 * co - e1 * s;
    let (lu, lw) = (u.dot(&(m * u)), w.dot(&(m * w)));
    let (values, columns) = if lone_is_smallest {
        ([smallest, lw, lu], [lone, w, u])
    } else {
        ([lw, lu, largest], [w, u, lone])
    };
    let mut axes = Matrix3::from_columns(&columns);
    if axes.determinant() < 0.0 {
        axes.set_column(2, &(-columns[2]));
    }
    (values, axes)
}

/// A unit vector in the null space of a rank-2 symmetric matrix: the longest cross product of
/// two of its rows.
fn null_vector(m: &Matrix3<f64>) -> Vector3<f64> {
    let rows = [
        m.row(0).transpose(),
        m.row(1).transpose(),
        m.row(2).transpose(),
    ];
    let candidates = [
        rows[0].cross(&rows[1]),
        rows[0].cross(&rows[2]),
        rows[1].cross(&rows[2]),
    ];
    let best = candidates
        .iter()
        .max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))
        .copied()
        .unwrap_or_else(Vector3::z);
    let n = best.norm();
    if n > 0.0 {
        best / n
    } else {
        Vector3::z()
    }
}

/// A voxel's integer coordinates as a hash-map key, hashed as one mixed `u64` (a hasher fed
/// the three coordinates as bytes spends more on them than on the lookup); equality compares
/// all three.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct VoxelKey<T>(pub [T; 3]);

/// The one `u64` a voxel key hashes as.
#[inline]
fn mix(x: i64, y: i64, z: i64) -> u64 {
    (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
}

impl std::hash::Hash for VoxelKey<i64> {
    #[inline]
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        let [x, y, z] = self.0;
        state.write_u64(mix(x, y, z));
    }
}

impl std::hash::Hash for VoxelKey<i32> {
    #[inline]
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        let [x, y, z] = self.0.map(i64::from);
        state.write_u64(mix(x, y, z));
    }
}

/// `v.floor() as i64` (saturating, NaN: 0), without the call to libm's `floor` that baseline
/// x86-64 (no SSE4.1 rounding instruction) makes for it: a truncating cast, one less where
/// that rounded up. The voxel keys of every point go through here.
#[inline]
pub(crate) fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    t.saturating_sub(i64::from((t as f64) > v))
}

/// `v.floor() as i32` (saturating, NaN: 0), as [`floor_i64`]: a wild coordinate lands in an
/// edge voxel, it cannot wrap.
#[inline]
pub(crate) fn floor_i32(v: f64) -> i32 {
    let t = v as i32;
    t.saturating_sub(i32::from(f64::from(t) > v))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, SymmetricEigen};

    #[test]
    fn closed_form_eigen_matches_the_iterative_solver() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        // Planes, lines, blobs and near-ties at the scales of point neighbourhoods.
        for k in 0..2000 {
            let scale = 10f64.powf(-4.0 + 4.0 * next());
            let mut values = [next(), next(), next()].map(|v| v * scale);
            match k % 4 {
                0 => values[0] *= 1e-4,
                1 => values[1] = values[0] * (1.0 + 1e-9),
                2 => values[2] = values[1],
                _ => {}
            }
            let r = Rotation3::new(Vector3::new(next(), next(), next()) * 6.0);
            let m = r.matrix()
                * Matrix3::from_diagonal(&Vector3::from(values))
                * r.matrix().transpose();
            let (got, axes) = symmetric_eigen3(&m);
            let want = SymmetricEigen::new(m);
            let mut sorted: Vec<f64> = want.eigenvalues.iter().copied().collect();
            sorted.sort_by(f64::total_cmp);
            let top = sorted[2].abs().max(1e-300);
            for i in 0..3 {
                assert!(
                    (got[i] - sorted[i]).abs() <= 1e-9 * top,
                    "{k}: {got:?} vs {sorted:?}"
                );
                // Each column is an eigenvector: m v = λ v, to the matrix's precision.
                let v = axes.column(i);
                assert!((m * v - v * got[i]).norm() <= 1e-7 * top, "{k}: column {i}");
            }
            assert!(
                (axes.transpose() * axes - Matrix3::identity()).norm() < 1e-9,
                "{k}"
            );
            assert!(axes.determinant() > 0.0);
        }
    }

    #[test]
    fn the_fast_floors_are_floor() {
        let cases = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            2.7,
            -2.0,
            -2.1,
            1e-300,
            -1e-300,
            4.5e15,
            -4.5e15,
            3e9,
            -3e9,
            1e30,
            -1e30,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        for v in cases {
            assert_eq!(floor_i64(v), v.floor() as i64, "{v}");
            assert_eq!(floor_i32(v), v.floor() as i32, "{v}");
        }
    }
}
