//! Trajectory evaluation against ground truth, defined as evo defines it (so the figures equal
//! `evo_ape` / `evo_rpe`): poses associated by nearest time stamp within `max_diff_s`, starting
//! from the shorter trajectory; optional SE(3) Umeyama alignment of the estimate onto the truth;
//! the absolute pose error (APE/ATE) of the translations; the relative pose error (RPE) of
//! consecutive pairs `delta` frames apart, E = (gt_i⁻¹ gt_j)⁻¹ (est_i⁻¹ est_j), translation
//! part. Statistics are RMSE, mean, median, standard deviation (population), min, max and the
//! sum of squares. On top: rotation errors, recall at distance and angle thresholds, and the
//! safety table of the second source system (safe under 65 cm, minor risk to 1 m, major beyond).
//!
//! ```
//! use nalgebra::Matrix4;
//! use priormap_localizer::eval::{evaluate, EvalConfig};
//! let gt: Vec<Matrix4<f64>> = (0..5).map(|k| Matrix4::new_translation(&[k as f64, 0.0, 0.0].into())).collect();
//! let est: Vec<Matrix4<f64>> = gt.iter().map(|m| Matrix4::new_translation(&[0.0, 0.1, 0.0].into()) * m).collect();
//! let e = evaluate(&gt, &est, &EvalConfig { align: false, ..EvalConfig::default() }).unwrap();
//! assert!((e.ape.rmse - 0.1).abs() < 1e-12 && e.rpe.max < 1e-12);
//! let aligned = evaluate(&gt, &est, &EvalConfig::default()).unwrap();
//! assert!(aligned.ape.rmse < 1e-9);
//! ```

use nalgebra::{Matrix3, Matrix4, Vector3};

/// Summary statistics of a list of errors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Stats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median (the mean of the two middle values for an even count).
    pub median: f64,
    /// Standard deviation (population).
    pub std: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// Sum of squares.
    pub sse: f64,
}

impl Stats {
    /// The statistics of `values` (all zero when empty).
    pub fn of(values: &[f64]) -> Stats {
        if values.is_empty() {
            return Stats::default();
        }
        let n = values.len() as f64;
        let sse: f64 = values.iter().map(|v| v * v).sum();
        let mean = values.iter().sum::<f64>() / n;
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let mut sorted = values.to_vec();
        sorted.sort_by(f64::total_cmp);
        let m = sorted.len() / 2;
        let median = if sorted.len().is_multiple_of(2) {
            0.5 * (sorted[m - 1] + sorted[m])
        } else {
            sorted[m]
        };
        Stats {
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std: var.sqrt(),
            min: sorted[0],
            max: sorted[sorted.len() - 1],
            sse,
        }
    }
}

/// How to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// Align the estimate onto the truth by SE(3) Umeyama before the APE.
    pub align: bool,
    /// RPE pairs are this many frames apart.
    pub delta_frames: usize,
    /// Recall thresholds, metres.
    pub recall_m: Vec<f64>,
    /// Recall thresholds, degrees.
    pub recall_deg: Vec<f64>,
}

impl Default for EvalConfig {
    /// Aligned; RPE over consecutive frames; recall at 0.25, 0.5, 0.8, 1 and 3 m and 5, 10
    /// and 15°.
    fn default() -> Self {
        EvalConfig {
            align: true,
            delta_frames: 1,
            recall_m: vec![0.25, 0.5, 0.8, 1.0, 3.0],
            recall_deg: vec![5.0, 10.0, 15.0],
        }
    }
}

/// The safety table: shares of poses by position error.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Safety {
    /// Under 0.65 m (a white cane's reach).
    pub safe: f64,
    /// 0.65 m to 1 m.
    pub minor_risk: f64,
    /// Over 1 m.
    pub major_risk: f64,
}

/// What [`evaluate`] finds.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Poses compared.
    pub poses: usize,
    /// Whether the estimate was aligned.
    pub aligned: bool,
    /// `gt_from_est` applied to the estimate (identity when not aligned).
    pub gt_from_est: Matrix4<f64>,
    /// APE of the translations, metres.
    pub ape: Stats,
    /// APE of the rotations (angle of gt⁻¹ est), degrees.
    pub ape_rotation_deg: Stats,
    /// RPE of the translations, metres.
    pub rpe: Stats,
    /// RPE of the rotations, degrees.
    pub rpe_rotation_deg: Stats,
    /// Share of poses within each distance threshold (metres, share).
    pub recall_m: Vec<(f64, f64)>,
    /// Share of poses within each angle threshold (degrees, share).
    pub recall_deg: Vec<(f64, f64)>,
    /// The safety table.
    pub safety: Safety,
    /// The per-pose translation errors, metres (the APE's values).
    pub errors_m: Vec<f64>,
}

/// Evaluates `est` against `gt`, pose by pose (both as `world_from_body` 4 × 4 matrices, the
/// same length: associate first). `None` when there are fewer than 2 poses or the lengths
/// differ.
pub fn evaluate(gt: &[Matrix4<f64>], est: &[Matrix4<f64>], cfg: &EvalConfig) -> Option<Evaluation> {
    if gt.len() != est.len() || gt.len() < 2 {
        return None;
    }
    let gt_from_est = if cfg.align {
        umeyama(&positions(est), &positions(gt))
    } else {
        Matrix4::identity()
    };
    let est: Vec<Matrix4<f64>> = est.iter().map(|m| gt_from_est * m).collect();
    let errors_m: Vec<f64> = gt
        .iter()
        .zip(&est)
        .map(|(g, e)| (translation(g) - translation(e)).norm())
        .collect();
    let rotation_deg: Vec<f64> = gt
        .iter()
        .zip(&est)
        .map(|(g, e)| angle_deg(&(rotation(g).transpose() * rotation(e))))
        .collect();
    // RPE over consecutive pairs `delta` apart (evo's default, not all pairs).
    let d = cfg.delta_frames.max(1);
    let ids: Vec<usize> = (0..gt.len()).step_by(d).collect();
    let (mut rpe, mut rpe_rot) = (Vec::new(), Vec::new());
    for w in ids.windows(2) {
        let (i, j) = (w[0], w[1]);
        let e = se3_inverse(&(se3_inverse(&gt[i]) * gt[j])) * (se3_inverse(&est[i]) * est[j]);
        rpe.push(translation(&e).norm());
        rpe_rot.push(angle_deg(&rotation(&e)));
    }
    let share = |pred: &dyn Fn(usize) -> bool| {
        (0..errors_m.len()).filter(|&k| pred(k)).count() as f64 / errors_m.len() as f64
    };
    Some(Evaluation {
        poses: gt.len(),
        aligned: cfg.align,
        gt_from_est,
        ape: Stats::of(&errors_m),
        ape_rotation_deg: Stats::of(&rotation_deg),
        rpe: Stats::of(&rpe),
        rpe_rotation_deg: Stats::of(&rpe_rot),
        recall_m: cfg
            .recall_m
            .iter()
            .map(|&t| (t, share(&|k| errors_m[k] <= t)))
            .collect(),
        recall_deg: cfg
            .recall_deg
            .iter()
            .map(|&t| (t, share(&|k| rotation_deg[k] <= t)))
            .collect(),
        safety: Safety {
            safe: share(&|k| errors_m[k] < 0.65),
            minor_risk: share(&|k| (0.65..=1.0).contains(&errors_m[k])),
            major_risk: share(&|k| errors_m[k] > 1.0),
        },
        errors_m,
    })
}

/// Pairs of indices (into `gt_stamps_s`, `est_stamps_s`) of poses at the same time: each
/// stamp of the shorter list takes the nearest of the longer within `max_diff_s` (ties to the
/// earlier), as evo associates. Stamps must be sorted.
pub fn associate(
    gt_stamps_s: &[f64],
    est_stamps_s: &[f64],
    max_diff_s: f64,
) -> Vec<(usize, usize)> {
    let est_longer = est_stamps_s.len() > gt_stamps_s.len();
    let (short, long) = if est_longer {
        (gt_stamps_s, est_stamps_s)
    } else {
        (est_stamps_s, gt_stamps_s)
    };
    let mut pairs = Vec::new();
    let (Some(&first), Some(&last)) = (long.first(), long.last()) else {
        return pairs;
    };
    for (i, &s) in short.iter().enumerate() {
        if s < first - max_diff_s || s > last + max_diff_s {
            continue;
        }
        // The first stamp after `s` and the one before it.
        let upper = long.partition_point(|&t| t <= s).min(long.len() - 1);
        let diff_up = long[upper] - s;
        let diff_low = if upper > 0 {
            s - long[upper - 1]
        } else {
            f64::INFINITY
        };
        let j = if diff_up <= max_diff_s && diff_up < diff_low {
            upper
        } else if diff_low <= max_diff_s && diff_low <= diff_up {
            upper - 1
        } else {
            continue;
        };
        pairs.push(if est_longer { (i, j) } else { (j, i) });
    }
    pairs
}

fn positions(poses: &[Matrix4<f64>]) -> Vec<Vector3<f64>> {
    poses.iter().map(translation).collect()
}

fn translation(m: &Matrix4<f64>) -> Vector3<f64> {
    Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)])
}

fn rotation(m: &Matrix4<f64>) -> Matrix3<f64> {
    m.fixed_view::<3, 3>(0, 0).into()
}

/// The inverse of a rigid transform: Rᵀ and −Rᵀt.
fn se3_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let rt = rotation(m).transpose();
    let t = -(rt * translation(m));
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    out
}

/// The rotation angle of a (near-)rotation matrix, degrees (from its trace, clamped).
fn angle_deg(r: &Matrix3<f64>) -> f64 {
    ((r.trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// The rigid transform `to_from_from` minimizing Σ |to_i − T from_i|² (Umeyama, no scale).
fn umeyama(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Matrix4<f64> {
    let n = from.len() as f64;
    let mean_from: Vector3<f64> = from.iter().sum::<Vector3<f64>>() / n;
    let mean_to: Vector3<f64> = to.iter().sum::<Vector3<f64>>() / n;
    let mut sigma = Matrix3::zeros();
    for (f, t) in from.iter().zip(to) {
        sigma += (t - mean_to) * (f - mean_from).transpose();
    }
    sigma /= n;
    let svd = sigma.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Matrix4::identity();
    };
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let t = mean_to - r * mean_from;
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    out
}
