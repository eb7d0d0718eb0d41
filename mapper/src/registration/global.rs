//! Global alignment with no initial guess: FPFH features on coarse voxels, mutual nearest
//! neighbours in feature space, and RANSAC over three-point samples with an edge-length
//! pre-check (Rusu et al. 2009; the pipeline Open3D and PCL use). Seeded and deterministic.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use priormap_formats::PointCloud;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::geometry::to_f64;
use crate::neighbors::{local_shapes, Neighbors};
use crate::preprocess::voxel_downsample;

/// How global alignment runs. Lengths in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalConfig {
    /// Voxel size the features are computed on, metres.
    pub voxel_size_m: f64,
    /// Neighbours for the normals the features need.
    pub normal_neighbors: usize,
    /// Radius of each point's feature neighbourhood, metres.
    pub feature_radius_m: f64,
    /// Most neighbours a feature takes within that radius.
    pub feature_max_neighbors: usize,
    /// A correspondence is an inlier of a hypothesis within this distance, metres.
    pub inlier_distance_m: f64,
    /// Three sampled edges must agree in length to this ratio (0 to 1).
    pub edge_similarity: f64,
    /// Hypotheses drawn at most.
    pub max_hypotheses: usize,
    /// Seed of the sampler: the same inputs and seed give the same answer.
    pub seed: u64,
    /// When both clouds are level (z up, as gravity-aligned rigs record them), hypotheses
    /// tilting z by more than this are discarded, radians; `None` allows any rotation.
    pub max_tilt_rad: Option<f64>,
}

impl Default for GlobalConfig {
    /// 50 cm voxels, normals from 20 neighbours, features over 2.5 m (at most 100 points),
    /// inliers within 75 cm, edges within 10%, 200,000 hypotheses, any rotation.
    fn default() -> Self {
        GlobalConfig {
            voxel_size_m: 0.5,
            normal_neighbors: 20,
            feature_radius_m: 2.5,
            feature_max_neighbors: 100,
            inlier_distance_m: 0.75,
            edge_similarity: 0.9,
            max_hypotheses: 200_000,
            max_tilt_rad: None,
            seed: 0x5eed,
        }
    }
}

/// What global alignment found: a coarse transform, to be refined by [`super::register`].
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalResult {
    /// The transform taking source coordinates to target coordinates.
    pub target_from_source: Isometry3<f64>,
    /// Feature correspondences that agree with it.
    pub inliers: usize,
    /// Feature correspondences tried (mutual nearest neighbours).
    pub correspondences: usize,
    /// Hypotheses that passed the edge check and were scored.
    pub hypotheses_scored: usize,
}

/// Bins per angle of the histogram.
const BINS: usize = 11;
/// Length of an FPFH descriptor: three angle histograms.
pub const FPFH_DIM: usize = 3 * BINS;

/// Points of a cloud at the feature voxel size with their FPFH descriptors, in the cloud's
/// frame (absolute coordinates, metres).
pub struct Features {
    /// Downsampled points, absolute metres.
    pub points: Vec<Vector3<f64>>,
    /// One descriptor per point.
    pub descriptors: Vec<[f32; FPFH_DIM]>,
}

/// Computes FPFH features of `cloud` on `cfg.voxel_size_m` voxels.
pub fn features(cloud: &PointCloud, cfg: &GlobalConfig) -> Features {
    let down = voxel_downsample(cloud, cfg.voxel_size_m);
    let nn = Neighbors::new(down.xyz.clone());
    let normals: Vec<Vector3<f64>> = local_shapes(&nn, cfg.normal_neighbors)
        .iter()
        .map(|s| s.normal)
        .collect();
    let pts: Vec<Vector3<f64>> = down.xyz.iter().map(to_f64).collect();
    let r2 = (cfg.feature_radius_m * cfg.feature_radius_m) as f32;
    let neighborhoods: Vec<Vec<(usize, f32)>> = down
        .xyz
        .par_iter()
        .enumerate()
        .map(|(i, &p)| {
            nn.k_nearest(p, cfg.feature_max_neighbors + 1)
                .into_iter()
                .filter(|&(j, d2)| j != i && d2 <= r2 && d2 > 0.0)
                .collect()
        })
        .collect();
    // Simplified point feature histograms, then each point's FPFH: its own SPFH plus the
    // distance-weighted SPFH of its neighbours, each angle's histogram scaled to 100.
    let spfh: Vec<[f32; FPFH_DIM]> = (0..pts.len())
        .into_par_iter()
        .map(|i| {
            let mut h = [0.0f32; FPFH_DIM];
            let near = &neighborhoods[i];
            let inc = 100.0 / near.len().max(1) as f32;
            for &(j, _) in near {
                if let Some(f) = pair_feature(&pts[i], &normals[i], &pts[j], &normals[j]) {
                    let bin = |v: f64, lo: f64, hi: f64| {
                        (((v - lo) / (hi - lo) * BINS as f64) as usize).min(BINS - 1)
                    };
                    h[bin(f[0], -std::f64::consts::PI, std::f64::consts::PI)] += inc;
                    h[BINS + bin(f[1], -1.0, 1.0)] += inc;
                    h[2 * BINS + bin(f[2], -1.0, 1.0)] += inc;
                }
            }
            h
        })
        .collect();
    let descriptors = (0..pts.len())
        .into_par_iter()
        .map(|i| {
            let mut f = [0.0f32; FPFH_DIM];
            for &(j, d2) in &neighborhoods[i] {
                for (a, b) in f.iter_mut().zip(&spfh[j]) {
                    *a += b / d2;
                }
            }
            for part in f.chunks_mut(BINS) {
                let sum: f32 = part.iter().sum();
                if sum > 0.0 {
                    part.iter_mut().for_each(|v| *v *= 100.0 / sum);
                }
            }
            for (a, b) in f.iter_mut().zip(&spfh[i]) {
                *a += b;
            }
            f
        })
        .collect();
    let origin = Vector3::from(down.origin);
    Features {
        points: pts.into_iter().map(|p| p + origin).collect(),
        descriptors,
    }
}

/// The Darboux-frame angles (φ, α, θ cosines and the angle) between two oriented points.
fn pair_feature(
    p1: &Vector3<f64>,
    n1: &Vector3<f64>,
    p2: &Vector3<f64>,
    n2: &Vector3<f64>,
) -> Option<[f64; 3]> {
    let mut d = p2 - p1;
    let len = d.norm();
    if len == 0.0 {
        return None;
    }
    let (a1, a2) = (n1.dot(&d) / len, n2.dot(&d) / len);
    // The point whose normal makes the smaller angle with the line is the frame's source.
    let (u, other, phi) = if a1.abs().acos() > a2.abs().acos() {
        d = -d;
        (n2, n1, -a2)
    } else {
        (n1, n2, a1)
    };
    let v = d.cross(u);
    let v_norm = v.norm();
    if v_norm == 0.0 {
        return None;
    }
    let v = v / v_norm;
    let w = u.cross(&v);
    Some([w.dot(other).atan2(u.dot(other)), v.dot(other), phi])
}

/// Aligns `source` to `target` with no guess. Returns `None` when fewer than three feature
/// correspondences exist.
pub fn align_global(
    source: &PointCloud,
    target: &PointCloud,
    cfg: &GlobalConfig,
) -> Option<GlobalResult> {
    align_features(&features(source, cfg), &features(target, cfg), cfg)
}

/// [`align_global`] on precomputed features.
pub fn align_features(
    source: &Features,
    target: &Features,
    cfg: &GlobalConfig,
) -> Option<GlobalResult> {
    let pairs = mutual_matches(source, target);
    if pairs.len() < 3 {
        return None;
    }
    // Work relative to the target's first point so the sums stay small at UTM scale.
    let origin = target.points[0];
    let src: Vec<Vector3<f64>> = pairs
        .iter()
        .map(|&(i, _)| source.points[i] - origin)
        .collect();
    let dst: Vec<Vector3<f64>> = pairs
        .iter()
        .map(|&(_, j)| target.points[j] - origin)
        .collect();
    // RANSAC in fixed blocks of hypotheses, each block with its own seeded generator, so the
    // answer does not depend on the number of threads.
    const BLOCK: usize = 4096;
    let blocks = cfg.max_hypotheses.div_ceil(BLOCK);
    let inlier_d2 = cfg.inlier_distance_m * cfg.inlier_distance_m;
    // Hypotheses are scored on at most about 2,000 correspondences (an even stride).
    let stride = pairs.len().div_ceil(2000).max(1);
    let best = (0..blocks)
        .into_par_iter()
        .map(|b| {
            let mut rng = ChaCha8Rng::seed_from_u64(
                cfg.seed ^ (b as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15),
            );
            let mut best: (usize, usize, Option<Isometry3<f64>>) = (0, 0, None);
            for _ in 0..BLOCK {
                let k = [0; 3].map(|_| rng.random_range(0..pairs.len()));
                if k[0] == k[1] || k[1] == k[2] || k[0] == k[2] || !edges_agree(&src, &dst, k, cfg)
                {
                    continue;
                }
                best.1 += 1;
                let Some(t) = kabsch(k.iter().map(|&i| (src[i], dst[i]))) else {
                    continue;
                };
                // Both clouds level (gravity-aligned rigs): a hypothesis that tilts is wrong.
                if cfg
                    .max_tilt_rad
                    .is_some_and(|max| (t.rotation * Vector3::z()).z < max.cos())
                {
                    continue;
                }
                let n = count_inliers(&src, &dst, &t, inlier_d2, stride);
                if n > best.0 {
                    best = (n, best.1, Some(t));
                }
            }
            best
        })
        .collect::<Vec<_>>();
    let scored = best.iter().map(|b| b.1).sum();
    let (inliers, _, t) = best
        .into_iter()
        .fold((0, 0, None), |a, b| if b.0 > a.0 { b } else { a });
    let t = t?;
    // Refit on all inliers of the winner.
    let refit = kabsch(
        src.iter()
            .zip(&dst)
            .filter(|(s, d)| (t * Point3::from(**s)).coords.metric_distance(d).powi(2) <= inlier_d2)
            .map(|(s, d)| (*s, *d)),
    )
    .unwrap_or(t);
    let shift = Translation3::from(origin);
    Some(GlobalResult {
        target_from_source: shift * refit * shift.inverse(),
        inliers,
        correspondences: pairs.len(),
        hypotheses_scored: scored,
    })
}

/// Pairs (source index, target index) that are each other's nearest descriptor.
fn mutual_matches(source: &Features, target: &Features) -> Vec<(usize, usize)> {
    let nearest = |from: &Features, to: &Features| -> Vec<usize> {
        let Ok(tree) = ImmutableKdTree::<f32, FPFH_DIM>::new_from_slice(&to.descriptors) else {
            return Vec::new();
        };
        from.descriptors
            .par_iter()
            .map(|d| {
                tree.query(d)
                    .nearest_one::<SquaredEuclidean<f32>>()
                    .execute()
                    .item as usize
            })
            .collect()
    };
    if source.descriptors.is_empty() || target.descriptors.is_empty() {
        return Vec::new();
    }
    let forward = nearest(source, target);
    let backward = nearest(target, source);
    forward
        .iter()
        .enumerate()
        .filter(|&(i, &j)| backward.get(j) == Some(&i))
        .map(|(i, &j)| (i, j))
        .collect()
}

/// Whether the three sampled pairs span triangles of similar edge lengths in both clouds.
fn edges_agree(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    k: [usize; 3],
    cfg: &GlobalConfig,
) -> bool {
    [(0, 1), (1, 2), (0, 2)].iter().all(|&(a, b)| {
        let ls = src[k[a]].metric_distance(&src[k[b]]);
        let ld = dst[k[a]].metric_distance(&dst[k[b]]);
        ls.min(ld) >= cfg.edge_similarity * ls.max(ld) && ls.min(ld) > 2.0 * cfg.inlier_distance_m
    })
}

fn count_inliers(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    t: &Isometry3<f64>,
    d2: f64,
    stride: usize,
) -> usize {
    src.iter()
        .zip(dst)
        .step_by(stride)
        .filter(|(s, d)| (t * Point3::from(**s)).coords.metric_distance(d).powi(2) <= d2)
        .count()
}

/// The least-squares rigid transform taking each pair's first point to its second (Kabsch).
pub fn kabsch(pairs: impl Iterator<Item = (Vector3<f64>, Vector3<f64>)>) -> Option<Isometry3<f64>> {
    let pairs: Vec<_> = pairs.collect();
    if pairs.len() < 3 {
        return None;
    }
    let n = pairs.len() as f64;
    let ms = pairs.iter().map(|p| p.0).sum::<Vector3<f64>>() / n;
    let md = pairs.iter().map(|p| p.1).sum::<Vector3<f64>>() / n;
    let h: Matrix3<f64> = pairs
        .iter()
        .map(|(s, d)| (s - ms) * (d - md).transpose())
        .sum();
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut v = v_t.transpose();
    if (v * u.transpose()).determinant() < 0.0 {
        v.column_mut(2).neg_mut();
    }
    let r = Rotation3::from_matrix_unchecked(v * u.transpose());
    let q = UnitQuaternion::from_rotation_matrix(&r);
    Some(Isometry3::from_parts(Translation3::from(md - q * ms), q))
}
