//! The Gauss–Newton loop shared by the three methods.

use nalgebra::{Isometry3, Matrix3, Matrix3x6, Matrix6, Point3, Translation3, Vector3, Vector6};
use priormap_formats::PointCloud;
use rayon::prelude::*;

use super::shade::{gradients, shades, ShadeMap, ShadeMoments};
use super::{Method, RegistrationConfig, RegistrationResult, Symmetry};
use crate::geometry::skew;
use crate::neighbors::{local_shapes, local_shapes_map, KeptNearest, Neighbors};
use crate::preprocess::{voxel_downsample, voxel_downsample_weighted};

/// A cloud made ready for registration: one [`Level`] per coarse level and the fine one.
/// Prepare a target once to register many sources against it.
pub struct Prepared {
    /// Coarse levels first, the fine level last.
    pub levels: Vec<Level>,
}

/// One resolution of a prepared cloud: downsampled, indexed, with local shapes.
pub struct Level {
    /// The frame origin the points are relative to, metres.
    pub origin: [f64; 3],
    /// Downsampled points relative to `origin`.
    pub points: Vec<Vector3<f64>>,
    /// The k-d tree over them.
    pub neighbors: Neighbors,
    /// Unit normals (a point-to-plane or coloured target's; empty otherwise).
    pub normals: Vec<Vector3<f64>>,
    /// Plane-regularized covariances (GICP's, both clouds; empty otherwise).
    pub covariances: Vec<Matrix3<f64>>,
    /// Normalized shades (coloured ICP's fine level; empty otherwise or without colour).
    pub shades: Vec<f64>,
    /// The shades' gradients along the surface, per metre (as `shades`).
    pub shade_gradients: Vec<Vector3<f64>>,
}

/// Downsamples `cloud` for every level and computes normals and covariances.
pub fn prepare(cloud: &PointCloud, cfg: &RegistrationConfig) -> Prepared {
    prepare_as(cloud, cfg, false)
}

/// [`prepare`] for a cloud that will only be registered as the source: the local shapes a
/// level's method reads only on the target (normals, shade gradients, and all of them but for
/// GICP, which weighs the source's covariances too) are left empty. Such a cloud must not be
/// used as a target.
pub fn prepare_source(cloud: &PointCloud, cfg: &RegistrationConfig) -> Prepared {
    prepare_as(cloud, cfg, true)
}

fn prepare_as(cloud: &PointCloud, cfg: &RegistrationConfig, source_only: bool) -> Prepared {
    let mut voxels: Vec<f64> = cfg.coarse_levels.iter().map(|l| l.0).collect();
    voxels.push(cfg.voxel_size_m);
    let fine = voxels.len() - 1;
    // The fine level first: a coarse level whose voxels nest in its voxels is downsampled
    // from it (its points weighted by the points they stand for), not from the whole cloud.
    let fine_down = voxel_downsample_weighted(cloud, None, cfg.voxel_size_m);
    // The levels side by side: each one's tree building and local shapes run on one thread.
    Prepared {
        levels: voxels
            .into_par_iter()
            .enumerate()
            .map(|(k, v)| {
                let method = if k == fine {
                    cfg.method
                } else {
                    cfg.coarse_method
                };
                let down = if k == fine {
                    fine_down.cloud.clone()
                } else if nests(v, cfg.voxel_size_m) {
                    voxel_downsample_weighted(&fine_down.cloud, Some(&fine_down.counts), v).cloud
                } else {
                    voxel_downsample(cloud, v)
                };
                let shaded = k == fine && cfg.method == Method::Colored;
                prepare_level(down, cfg.neighbors, method, shaded, source_only)
            })
            .collect(),
    }
}

/// Whether voxels of `coarse_m` are each a whole number of voxels of `fine_m` (on the same
/// grid, anchored at zero).
fn nests(coarse_m: f64, fine_m: f64) -> bool {
    let ratio = coarse_m / fine_m;
    ratio >= 1.0 && (ratio - ratio.round()).abs() < 1e-9
}

/// One level of the downsampled cloud `down`, with the local shapes `method` reads: normals
/// on a point-to-plane or coloured target, covariances for GICP (both clouds), shade
/// gradients on a `shaded` target; the others are left empty.
fn prepare_level(
    down: PointCloud,
    neighbors: usize,
    method: Method,
    shaded: bool,
    source_only: bool,
) -> Level {
    let nn = Neighbors::new(down.xyz.clone());
    let planar = !source_only && matches!(method, Method::PointToPlane | Method::Colored);
    let shades = shaded.then(|| shades(&down)).flatten().unwrap_or_default();
    let (normals, shade_gradients) = if planar && !shades.is_empty() {
        let shapes = local_shapes(&nn, neighbors);
        let gradients = gradients(&nn, &shapes, &shades, neighbors);
        (shapes.iter().map(|s| s.normal).collect(), gradients)
    } else if planar {
        (local_shapes_map(&nn, neighbors, |s| s.normal), Vec::new())
    } else {
        (Vec::new(), Vec::new())
    };
    let covariances = if method == Method::Gicp {
        // GICP's plane regularization: the normal direction gets a small variance, the two
        // in-plane directions unit variance.
        let regularized = Matrix3::from_diagonal(&Vector3::new(1e-3, 1.0, 1.0));
        local_shapes_map(&nn, neighbors, |s| {
            s.axes * regularized * s.axes.transpose()
        })
    } else {
        Vec::new()
    };
    Level {
        origin: down.origin,
        points: down
            .xyz
            .iter()
            .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect(),
        normals,
        covariances,
        neighbors: nn,
        shades,
        shade_gradients,
    }
}

/// Registers `source` to `target` from the initial guess `target_from_source`.
pub fn register(
    source: &PointCloud,
    target: &PointCloud,
    guess: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> RegistrationResult {
    let (source, target) = prepare_pair(source, target, cfg);
    register_prepared(&source, &target, guess, cfg)
}

/// [`prepare_source`] of `source` and [`prepare`] of `target`, side by side (the parts of
/// each that run on one thread overlap).
pub fn prepare_pair(
    source: &PointCloud,
    target: &PointCloud,
    cfg: &RegistrationConfig,
) -> (Prepared, Prepared) {
    rayon::join(|| prepare_source(source, cfg), || prepare(target, cfg))
}

#[derive(Default, Clone)]
struct Sums {
    h: Matrix6<f64>,
    b: Vector6<f64>,
    squared_m2: f64,
    inliers: usize,
    /// The (source shade, target shade where it lands) pairs, for the next [`ShadeMap`].
    shade_pairs: ShadeMoments,
}

/// Registers prepared clouds: the coarse levels (plain least squares), then the fine one.
pub fn register_prepared(
    source: &Prepared,
    target: &Prepared,
    guess: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> RegistrationResult {
    let mut t = *guess;
    let mut iterations = 0;
    let levels = source.levels.len().min(target.levels.len());
    for (k, (s, d)) in source
        .levels
        .iter()
        .zip(&target.levels)
        .enumerate()
        .take(levels.saturating_sub(1))
    {
        let schedule = cfg
            .coarse_levels
            .get(k)
            .map_or(&cfg.correspondence_schedule_m, |l| &l.1);
        let coarse = RegistrationConfig {
            method: cfg.coarse_method,
            ..cfg.clone()
        };
        let both_ways = cfg.symmetry != Symmetry::None;
        let r = register_level(s, d, &t, &coarse, schedule, f64::INFINITY, both_ways);
        iterations += r.iterations;
        if r.converged {
            t = r.target_from_source;
        }
    }
    let both_ways = cfg.symmetry == Symmetry::AllLevels;
    let (Some(s), Some(d)) = (source.levels.last(), target.levels.last()) else {
        return register_level(
            &empty_level(),
            &empty_level(),
            guess,
            cfg,
            &cfg.correspondence_schedule_m,
            cfg.huber_m,
            both_ways,
        );
    };
    let schedule = &cfg.correspondence_schedule_m;
    let mut result = register_level(s, d, &t, cfg, schedule, cfg.huber_m, both_ways);
    result.iterations += iterations;
    result
}

fn empty_level() -> Level {
    Level {
        origin: [0.0; 3],
        points: Vec::new(),
        neighbors: Neighbors::new(Vec::new()),
        normals: Vec::new(),
        covariances: Vec::new(),
        shades: Vec::new(),
        shade_gradients: Vec::new(),
    }
}

/// One level's Gauss–Newton stages; `both_ways` adds each target point's nearest source
/// point to the error.
fn register_level(
    source: &Level,
    target: &Level,
    guess: &Isometry3<f64>,
    cfg: &RegistrationConfig,
    schedule: &[f64],
    final_huber_m: f64,
    both_ways: bool,
) -> RegistrationResult {
    // Work between the clouds' own origins so the numbers stay small at UTM scale.
    let to_rel = |t: &Isometry3<f64>| {
        Translation3::from(-Vector3::from(target.origin))
            * t
            * Translation3::from(Vector3::from(source.origin))
    };
    let from_rel = |t: &Isometry3<f64>| {
        Translation3::from(Vector3::from(target.origin))
            * t
            * Translation3::from(-Vector3::from(source.origin))
    };
    let mut t = to_rel(guess);
    let mut iterations = 0;
    let mut converged = false;
    let mut last = Sums::default();
    let stages = schedule.len();
    // Coloured ICP's photometric term waits for a fit of the shade map, made from the
    // correspondences of each iteration for the next.
    let shaded = cfg.method == Method::Colored
        && !source.shades.is_empty()
        && !target.shade_gradients.is_empty();
    let mut shade_map: Option<ShadeMap> = None;
    // Each point's nearest point in the other cloud, kept between iterations.
    let mut nearest = vec![KeptNearest::default(); source.points.len()];
    let mut nearest_source = if both_ways {
        vec![KeptNearest::default(); target.points.len()]
    } else {
        Vec::new()
    };
    for (stage, &max_d) in schedule.iter().enumerate() {
        converged = false;
        // The robust kernel tightens only in the last stage, so the coarse stages can still
        // pull in correspondences that start far apart.
        let huber_m = if stage + 1 == stages {
            final_huber_m
        } else {
            final_huber_m.max(max_d)
        };
        for _ in 0..cfg.max_iterations_per_stage {
            iterations += 1;
            // Correspondences and the linearized error, in fixed-size chunks summed in order
            // so the result does not depend on thread timing. The symmetric objective adds
            // each target point's nearest source point, so both directions share one minimum.
            let pass = Pass {
                t: &t,
                rotation: t.rotation.to_rotation_matrix().into_inner(),
                method: cfg.method,
                max_d2: (max_d * max_d) as f32,
                huber_m,
                shaded,
                shade_map,
                photometric_weight: cfg.photometric_weight,
            };
            let forward = accumulate_forward(source, target, &pass, &mut nearest);
            let total = if both_ways {
                forward.add(&accumulate_backward(
                    source,
                    target,
                    &pass,
                    &mut nearest_source,
                ))
            } else {
                forward
            };
            last = total.clone();
            if shaded {
                shade_map = total.shade_pairs.fit();
            }
            if total.inliers < 6 {
                break;
            }
            let Some(delta) = total.h.cholesky().map(|c| -c.solve(&total.b)) else {
                break;
            };
            let step = Isometry3::new(
                Vector3::new(delta[0], delta[1], delta[2]),
                Vector3::new(delta[3], delta[4], delta[5]),
            );
            t = step * t;
            if delta.fixed_rows::<3>(0).norm() < cfg.translation_tolerance_m
                && delta.fixed_rows::<3>(3).norm() < cfg.rotation_tolerance_rad
            {
                converged = true;
                break;
            }
        }
    }
    RegistrationResult {
        target_from_source: from_rel(&t),
        converged,
        iterations,
        inliers: last.inliers,
        rmse_m: if last.inliers > 0 {
            (last.squared_m2 / last.inliers as f64).sqrt()
        } else {
            f64::INFINITY
        },
        information: last.h,
    }
}

/// The state of one Gauss–Newton iteration.
struct Pass<'a> {
    t: &'a Isometry3<f64>,
    rotation: Matrix3<f64>,
    method: Method,
    max_d2: f32,
    huber_m: f64,
    /// Whether the levels have shades: the pairs' shades are summed for the shade map.
    shaded: bool,
    /// The source-to-target shade map, once fitted: the photometric term is added.
    shade_map: Option<ShadeMap>,
    photometric_weight: f64,
}

impl Sums {
    fn add(mut self, o: &Sums) -> Sums {
        self.h += o.h;
        self.b += o.b;
        self.squared_m2 += o.squared_m2;
        self.inliers += o.inliers;
        self.shade_pairs = self.shade_pairs.merged(&o.shade_pairs);
        self
    }
}

const CHUNK: usize = 1024;

/// Each source point with its nearest target point, kept from the last iteration where that
/// settles it ([`Neighbors::nearest_kept`]: the same answer without a search).
fn accumulate_forward(
    source: &Level,
    target: &Level,
    pass: &Pass,
    nearest: &mut [KeptNearest],
) -> Sums {
    let sums: Vec<Sums> = source
        .points
        .par_chunks(CHUNK)
        .zip(nearest.par_chunks_mut(CHUNK))
        .enumerate()
        .map(|(c, (chunk, nearest))| {
            let mut s = Sums::default();
            for (k, (p, kept)) in chunk.iter().zip(nearest).enumerate() {
                let q = pass.t * Point3::from(*p);
                let Some((j, d2)) = target.neighbors.nearest_kept(to_f32(&q.coords), kept) else {
                    continue;
                };
                if d2 <= pass.max_d2 {
                    linearize(&mut s, pass, source, target, c * CHUNK + k, j, &q.coords);
                }
            }
            s
        })
        .collect();
    sums.iter().fold(Sums::default(), Sums::add)
}

/// Each target point with its nearest (transformed) source point.
fn accumulate_backward(
    source: &Level,
    target: &Level,
    pass: &Pass,
    nearest: &mut [KeptNearest],
) -> Sums {
    let inverse = pass.t.inverse();
    let sums: Vec<Sums> = target
        .points
        .par_chunks(CHUNK)
        .zip(nearest.par_chunks_mut(CHUNK))
        .enumerate()
        .map(|(c, (chunk, nearest))| {
            let mut s = Sums::default();
            for (k, (q, kept)) in chunk.iter().zip(nearest).enumerate() {
                let p = inverse * Point3::from(*q);
                if let Some((i, d2)) = source.neighbors.nearest_kept(to_f32(&p.coords), kept) {
                    if d2 <= pass.max_d2 {
                        let moved = pass.t * Point3::from(source.points[i]);
                        linearize(
                            &mut s,
                            pass,
                            source,
                            target,
                            i,
                            c * CHUNK + k,
                            &moved.coords,
                        );
                    }
                }
            }
            s
        })
        .collect();
    sums.iter().fold(Sums::default(), Sums::add)
}

fn to_f32(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Adds the pair (source point `i`, moved to `q`; target point `j`) to the normal equations.
fn linearize(
    s: &mut Sums,
    pass: &Pass,
    source: &Level,
    target: &Level,
    i: usize,
    j: usize,
    q: &Vector3<f64>,
) {
    let d = q - target.points[j];
    let mut jac = Matrix3x6::zeros();
    jac.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&Matrix3::identity());
    jac.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(q)));
    let (h, b, e) = match pass.method {
        Method::Icp => (jac.transpose() * jac, jac.transpose() * d, d.norm()),
        Method::PointToPlane | Method::Colored => {
            let n = target.normals[j];
            let jn = n.transpose() * jac;
            let r = n.dot(&d);
            (jn.transpose() * jn, jn.transpose() * r, r.abs())
        }
        Method::Gicp => {
            let c = target.covariances[j]
                + pass.rotation * source.covariances[i] * pass.rotation.transpose();
            let Some(omega) = c.try_inverse() else {
                return;
            };
            (
                jac.transpose() * omega * jac,
                jac.transpose() * omega * d,
                d.norm(),
            )
        }
    };
    let w = if e <= pass.huber_m {
        1.0
    } else {
        pass.huber_m / e
    };
    s.h += h * w;
    s.b += b * w;
    s.squared_m2 += d.norm_squared();
    s.inliers += 1;
    if pass.shaded {
        add_photometric(s, pass, source.shades[i], target, j, &d, &jac);
    }
}

/// Coloured ICP's photometric term for the pair: the target surface's shade where the source
/// point lands (its shade plus the gradient along the offset) against the source point's
/// shade under the shade map. Huber-weighted at one standard deviation of shade.
fn add_photometric(
    s: &mut Sums,
    pass: &Pass,
    source_shade: f64,
    target: &Level,
    j: usize,
    d: &Vector3<f64>,
    jac: &Matrix3x6<f64>,
) {
    let gradient = target.shade_gradients[j];
    let landed = target.shades[j] + gradient.dot(d);
    s.shade_pairs.add(source_shade, landed);
    let Some(map) = pass.shade_map else {
        return;
    };
    let r = landed - (map.gain * source_shade + map.offset);
    let jg = gradient.transpose() * jac;
    let w = pass.photometric_weight * if r.abs() <= 1.0 { 1.0 } else { 1.0 / r.abs() };
    s.h += jg.transpose() * jg * w;
    s.b += jg.transpose() * r * w;
}
