//! Continuous-time registration of one sweep (after CT-ICP, Dellenbach et al. 2022): the
//! sensor's poses at the sweep's first and last point are estimated together, each point seen
//! from the pose interpolated at its own time. A walker who stops or starts to turn changes
//! velocity within a sweep; deskewing with the last sweeps' velocity then bends the scan by
//! degrees, while the two-pose model follows the change. Both poses are left to the points; a
//! faint constant-velocity prior, on where the sweep begins and on how it moves, only keeps a
//! sweep that sees little structure well posed.

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, SMatrix, SVector, Vector3, Vector6};
use rayon::prelude::*;

use super::deskew::{scale_motion, ScaledMotion};
use super::LocalTarget;
use crate::geometry::skew;
use crate::neighbors::KeptNearest;

type Matrix12 = SMatrix<f64, 12, 12>;
type Vector12 = SVector<f64, 12>;

/// A sweep's point: position in the sensor frame (metres) and its time as a fraction of the
/// sweep, 0 at the first point and 1 at the last.
pub(super) type TimedPoint = (Vector3<f64>, f64);

/// The sensor's poses at a sweep's first and last point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct SweepPoses {
    pub begin: Isometry3<f64>,
    pub end: Isometry3<f64>,
}

impl SweepPoses {
    /// A sweep taken standing still at `pose`.
    pub fn still(pose: Isometry3<f64>) -> SweepPoses {
        SweepPoses {
            begin: pose,
            end: pose,
        }
    }

    /// The pose at fraction `s` of the sweep (constant twist between begin and end).
    pub fn at(&self, s: f64) -> Isometry3<f64> {
        self.begin * scale_motion(&(self.begin.inverse() * self.end), s)
    }
}

/// Weight of the constant-velocity prior on the sweep's translation, per matched point, per m²
/// (about 1.3 per m², a σ of 0.9 m, for a frame of 1300 points): a regularizer for sweeps that
/// see too little structure. On the end it holds the sweep's motion (tested on the simulated
/// walk: anything stronger holds the end back when the walker stops); on the begin, the
/// position along a street whose walls leave it nearly free. Without it there, a walk kept at
/// 2 Hz slid 1.6 to 2.8 m along the street at corners from its sixth lap on, and every slip
/// left its points in the local map for the next to lock onto.
const TRANSLATION_WEIGHT: f64 = 1e-3;
/// Weight of the constant-velocity prior on the sweep's rotation, per matched point, per rad².
const ROTATION_WEIGHT: f64 = 1e-3;

/// Point-to-plane Gauss–Newton over both poses with a Geman–McClure kernel of `kernel_m`,
/// from `guess`, held faintly to `predicted` (the constant-velocity model's poses).
/// Returns the poses, iterations and the matched points of the last iteration.
#[allow(clippy::too_many_arguments)]
pub(super) fn register_sweep(
    target: &LocalTarget,
    source: &[TimedPoint],
    guess: SweepPoses,
    predicted: &SweepPoses,
    max_d_m: f64,
    kernel_m: f64,
    max_iterations: usize,
    tolerance: f64,
) -> (SweepPoses, usize, usize) {
    let mut poses = guess;
    let max_d2 = max_d_m * max_d_m;
    let mut inliers = 0;
    let mut nearest = vec![KeptNearest::default(); source.len()];
    let motion_prior = predicted.begin.inverse() * predicted.end;
    for iteration in 1..=max_iterations {
        let rel = ScaledMotion::new(&(poses.begin.inverse() * poses.end));
        let sums: Vec<(Matrix12, Vector12, usize)> = source
            .par_chunks(512)
            .zip(nearest.par_chunks_mut(512))
            .map(|(chunk, nearest)| {
                let mut h = Matrix12::zeros();
                let mut g = Vector12::zeros();
                let mut n = 0;
                for ((p, s), last) in chunk.iter().zip(nearest) {
                    let q = (poses.begin * rel.at(*s) * Point3::from(*p)).coords;
                    let Some((j, m, d2)) = target.nearest_from(&q, last) else {
                        continue;
                    };
                    if d2 > max_d2 {
                        continue;
                    }
                    let normal = target.normal(j);
                    let r = normal.dot(&(q - m));
                    // d r / d(twist on the left), shared between the two poses by time.
                    let rot = q.cross(&normal);
                    let jn = Vector6::new(normal.x, normal.y, normal.z, rot.x, rot.y, rot.z);
                    let mut j12 = Vector12::zeros();
                    j12.fixed_rows_mut::<6>(0).copy_from(&(jn * (1.0 - s)));
                    j12.fixed_rows_mut::<6>(6).copy_from(&(jn * *s));
                    let w = kernel_m * kernel_m / (kernel_m + r * r).powi(2);
                    h += j12 * j12.transpose() * w;
                    g += j12 * (r * w);
                    n += 1;
                }
                (h, g, n)
            })
            .collect();
        let (mut h, mut g) = (Matrix12::zeros(), Vector12::zeros());
        inliers = 0;
        for (sh, sg, n) in sums {
            h += sh;
            g += sg;
            inliers += n;
        }
        if inliers < 12 {
            return (poses, iteration, inliers);
        }
        // The constant-velocity prior: on the begin, and on the end given the begin.
        let scale = inliers as f64;
        let weights = (TRANSLATION_WEIGHT * scale, ROTATION_WEIGHT * scale);
        add_prior(&mut h, &mut g, 0, &poses.begin, &predicted.begin, weights);
        let predicted_end = poses.begin * motion_prior;
        add_prior(&mut h, &mut g, 6, &poses.end, &predicted_end, weights);
        let Some(delta) = h.cholesky().map(|c| -c.solve(&g)) else {
            return (poses, iteration, inliers);
        };
        let step = |k: usize| {
            Isometry3::new(
                delta.fixed_rows::<3>(k).into(),
                delta.fixed_rows::<3>(k + 3).into(),
            )
        };
        poses = SweepPoses {
            begin: step(0) * poses.begin,
            end: step(6) * poses.end,
        };
        if delta.norm() < tolerance {
            return (poses, iteration, inliers);
        }
    }
    (poses, max_iterations, inliers)
}

/// Adds `w_t · |t − t_prior|² + w_r · |log(R R_priorᵀ)|²` (`weights` = (w_t per m², w_r per
/// rad²)) to the normal equations of the pose at rows `at..at + 6`.
fn add_prior(
    h: &mut Matrix12,
    g: &mut Vector12,
    at: usize,
    pose: &Isometry3<f64>,
    prior: &Isometry3<f64>,
    weights: (f64, f64),
) {
    let t = pose.translation.vector;
    let mut e = Vector6::zeros();
    e.fixed_rows_mut::<3>(0)
        .copy_from(&(t - prior.translation.vector));
    e.fixed_rows_mut::<3>(3)
        .copy_from(&(pose.rotation * prior.rotation.inverse()).scaled_axis());
    // A twist on the left moves the translation by ρ + φ × t and the rotation by φ.
    let mut jac = Matrix6::identity();
    jac.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(&t)));
    let mut info = Matrix6::identity() * weights.0;
    info.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * weights.1));
    let jt_info = jac.transpose() * info;
    let mut h_block = h.fixed_view_mut::<6, 6>(at, at);
    h_block += jt_info * jac;
    let mut g_block = g.fixed_rows_mut::<6>(at);
    g_block += jt_info * e;
}

/// The share of `source` points (seen from `poses`) within `d_m` of the map.
pub(super) fn sweep_fit(
    target: &LocalTarget,
    source: &[TimedPoint],
    poses: &SweepPoses,
    d_m: f64,
) -> f64 {
    let rel = ScaledMotion::new(&(poses.begin.inverse() * poses.end));
    let near = source
        .par_iter()
        .filter(|(p, s)| {
            let q = poses.begin * rel.at(*s) * Point3::from(*p);
            target
                .nearest(&q.coords)
                .is_some_and(|(_, _, d2)| d2 <= d_m * d_m)
        })
        .count();
    near as f64 / source.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_prior_alone_pulls_the_pose_onto_itself() {
        let prior = Isometry3::new(Vector3::new(40.0, -20.0, 1.0), Vector3::new(0.1, 0.2, 1.3));
        let mut pose = Isometry3::new(Vector3::new(40.5, -19.0, 1.2), Vector3::new(0.15, 0.1, 1.2));
        for _ in 0..5 {
            let (mut h, mut g) = (Matrix12::identity() * 1e-9, Vector12::zeros());
            add_prior(&mut h, &mut g, 0, &pose, &prior, (1.0, 1.0));
            let delta = -h.cholesky().map(|c| c.solve(&g)).unwrap_or_default();
            pose = Isometry3::new(
                delta.fixed_rows::<3>(0).into(),
                delta.fixed_rows::<3>(3).into(),
            ) * pose;
        }
        let e = prior.inverse() * pose;
        assert!(e.translation.vector.norm() < 1e-3, "{e}");
    }
}
