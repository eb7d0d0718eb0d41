//! Refining a camera pose on its depth image: the points the depth image sees on static map
//! classes are aligned to the map view's points by point-to-plane ICP, from a particle
//! estimate. The label image pins what the camera sees, but only weakly how far away it is: a
//! step forward with a little more pitch draws the ground almost alike, so the mIoU peak is
//! flat along the viewing direction. Depth measures that distance directly.
//!
//! Each iteration: transform the depth points by the current pose; pair each with its nearest
//! map point within the correspondence distance; weigh the point-to-plane residuals with a
//! Geman–McClure kernel; take one Gauss–Newton step on SE(3); shrink the correspondence
//! distance. The fit is trusted only where it is well posed: where the points' normals pin
//! every direction (a blank wall does not pin the position along it) and most points have a
//! partner.
//!
//! Measured on 100 simulated frames per preset (`priormap bench particles`, the fits applied
//! by [`crate::particles::refine_on_depth`]): with perfect depth, the median error fell from 9
//! to 1–1.5 cm, and 93% (t-junction) and 100% (plain) of the frames came within 30 cm and 3°
//! (92% and 96% without depth; before the simulator's pixels were sampled at their centres);
//! with a D435's noise (0.004 m per m² of depth), to 6.4 and 6.1 cm, 92% and 99% (91% and
//! 99% without depth): the noisy fits end biased by several centimetres.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{
    Isometry3, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};

use crate::camera::Camera;
use crate::estimate::yaw_pitch_roll;
use crate::score::{Segmentation, IGNORED};
use crate::scoring_view::{is_flat, ScoringView};
use priormap_formats::ClassId;

/// How the fit runs. Lengths in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFitConfig {
    /// About this many depth pixels are used, evenly spread over the image.
    pub points: usize,
    /// Depths beyond this are left out (a stereo camera's error grows with the square of the
    /// depth), metres.
    pub max_depth_m: f32,
    /// Correspondence distance of the first iteration, metres; each later one multiplies it
    /// by `shrink`, down to `min_correspondence_m`.
    pub max_correspondence_m: f64,
    /// The smallest correspondence distance, metres.
    pub min_correspondence_m: f64,
    /// Factor of the correspondence distance from one iteration to the next.
    pub shrink: f64,
    /// Most iterations.
    pub iterations: usize,
    /// A step smaller than this (metres, and radians) at the smallest correspondence
    /// distance ends the fit (or ten times this, [`SETTLE`] iterations there).
    pub converged_step: f64,
    /// Map neighbours a normal is fitted to.
    pub normal_neighbors: usize,
    /// A fit with fewer paired points than this share of the depth points is not trusted.
    pub min_inlier_share: f64,
    /// A fit whose weakest direction is pinned by less than this (the smallest eigenvalue of
    /// the Gauss–Newton information per paired point, rotations scaled by `lever_m`) is not
    /// trusted.
    pub min_constraint: f64,
    /// Rotations count as translations of points this far away in the constraint test,
    /// metres.
    pub lever_m: f64,
    /// The largest step of one iteration: metres, radians.
    pub max_step: (f64, f64),
    /// A fit that moved farther than this from its start (metres, radians) is not applied
    /// ([`crate::particles::refine_on_depth`]): depth corrects the particles' estimate, it
    /// does not find another.
    pub max_shift: (f64, f64),
    /// A fit whose pose scores lower than the best particle by more than this is not applied
    /// (the labels disagree with it). The true pose itself often scores 0.03–0.07 below the
    /// best particle, whose mIoU is the most flattered by the segmentation's mistakes.
    pub max_score_drop: f64,
    /// A fit whose position is less sure than this (the larger 1σ of x and y, from
    /// [`DepthFit::covariance_yaw_pitch_roll`]) is not applied, metres. With a stereo
    /// camera's noise, a fit at 6 cm moved a right answer 24 cm off and made it `ok`; the
    /// fits that helped were at 1.5–2.5 cm.
    pub max_applied_sigma_m: f64,
    /// A fit is run again from where it ended; one that the second run moves farther than
    /// this (metres, radians) is not applied ([`crate::particles::refine_on_depth`]): it
    /// stopped between surfaces rather than on them.
    pub max_refit_shift: (f64, f64),
}

impl Default for DepthFitConfig {
    /// 4000 points up to 15 m; correspondences from 1 m shrinking ×0.7 down to 15 cm; steps of
    /// at most 30 cm and 3°; at most 30 iterations, done at steps under 1 mm (and 1 mrad);
    /// normals from 10 neighbours; trusted with a third of the points paired and every
    /// direction pinned by at least 0.001 per point (rotations at a 5 m lever); applied when
    /// it moved at most 1 m and 5°, scores at most 0.1 below the best particle, is sure of
    /// its position to 4 cm and a second fit from its end moves it at most 3 cm and 0.5°.
    fn default() -> Self {
        DepthFitConfig {
            points: 4000,
            max_depth_m: 15.0,
            max_correspondence_m: 1.0,
            min_correspondence_m: 0.15,
            shrink: 0.7,
            iterations: 30,
            converged_step: 1e-3,
            normal_neighbors: 10,
            min_inlier_share: 0.33,
            min_constraint: 0.001,
            lever_m: 5.0,
            max_step: (0.3, 3f64.to_radians()),
            max_shift: (1.0, 5f64.to_radians()),
            max_score_drop: 0.1,
            max_applied_sigma_m: 0.04,
            max_refit_shift: (0.03, 0.5f64.to_radians()),
        }
    }
}

/// What [`fit_depth`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthFit {
    /// The refined pose (optical frame to map).
    pub map_from_camera: Isometry3<f64>,
    /// Whether the steps shrank below `converged_step` at the smallest correspondence
    /// distance (or stayed under ten times that for [`SETTLE`] iterations there).
    pub converged: bool,
    /// Whether the fit can be trusted: converged, enough points paired, every direction
    /// pinned.
    pub well_posed: bool,
    /// Iterations run.
    pub iterations: usize,
    /// Depth points used.
    pub points: usize,
    /// Points paired with a map point in the last iteration.
    pub inliers: usize,
    /// Root mean square of the paired points' point-to-plane residuals, metres.
    pub rmse_m: f64,
    /// The weakest direction's constraint per paired point (see
    /// [`DepthFitConfig::min_constraint`]).
    pub constraint: f64,
    /// Covariance of the pose (x, y, z in metres, then the rotation vector in radians, both
    /// in the map frame about the camera), from the residuals and the Gauss–Newton
    /// information.
    pub covariance: Matrix6<f64>,
}

/// Aligns the depth image `depth_m` (metres along the optical axis per pixel of `camera`,
/// infinite or 0 where none) to `view` from `start`. Only pixels whose `segmentation` class is
/// scored count (people, cars and the sky are not in the map). `segmentation` must have the
/// camera's size; a mismatched `depth_m` gives a fit with no points, not trusted.
pub fn fit_depth(
    view: &ScoringView,
    camera: &Camera,
    segmentation: &Segmentation,
    depth_m: &[f32],
    start: &Isometry3<f64>,
    cfg: &DepthFitConfig,
) -> DepthFit {
    let origin = Vector3::from(view.origin);
    let to_view = Translation3::from(-origin);
    // 1. The depth points, in the optical frame.
    let (w, h) = (camera.width as usize, camera.height as usize);
    let sized = depth_m.len() == w * h && segmentation.class.len() == w * h;
    let stride = (((w * h) as f64 / cfg.points.max(1) as f64).sqrt().floor() as usize).max(1);
    let mut source: Vec<(Vector3<f64>, usize)> = Vec::new();
    for v in (stride / 2..h).step_by(stride) {
        for u in (stride / 2..w).step_by(stride) {
            let i = v * w + u;
            if !sized || segmentation.class[i] == IGNORED {
                continue;
            }
            let d = depth_m[i];
            if !(d.is_finite() && d > 0.0 && d <= cfg.max_depth_m) {
                continue;
            }
            let ray = camera.unproject(u as f64, v as f64);
            let flat = usize::from(is_flat(ClassId(segmentation.class[i])));
            source.push((ray / ray.z * d as f64, flat));
        }
    }
    // 2. The map points within reach of the start, the ground's and the others' apart (a
    //    pixel of a ground class pairs with the ground, others with what stands on it), and a
    //    k-d tree over each.
    let reach = cfg.max_depth_m as f64 + cfg.max_correspondence_m + 2.0;
    let centre = (to_view * start).translation.vector;
    let targets = points_near(view, &centre, reach).map(Target::new);
    // 3. Gauss–Newton on SE(3), in the view frame, rotations about the camera.
    let mut view_from_camera = to_view * start;
    let mut max_corr = cfg.max_correspondence_m;
    let (mut converged, mut iterations, mut settled) = (false, 0, 0);
    let (mut inliers, mut information, mut sse, mut weight_sum) = (0, Matrix6::zeros(), 0.0, 0.0);
    for _ in 0..cfg.iterations {
        iterations += 1;
        let c = view_from_camera.translation.vector;
        let kappa = max_corr / 3.0;
        let (mut hessian, mut gradient) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros());
        (inliers, sse, weight_sum) = (0, 0.0, 0.0);
        for (p, kind) in &source {
            let q = view_from_camera * nalgebra::Point3::from(*p);
            let Some((t, n)) = targets[*kind].pair(&q.coords, max_corr, cfg) else {
                continue;
            };
            let r = n.dot(&(q.coords - t));
            let weight = kappa * kappa / (kappa * kappa + r * r).powi(2);
            let arm = q.coords - c;
            let a = arm.cross(&n);
            let j = Vector6::new(n.x, n.y, n.z, a.x, a.y, a.z);
            hessian += weight * j * j.transpose();
            gradient += weight * j * r;
            inliers += 1;
            sse += weight * r * r;
            weight_sum += weight;
        }
        information = hessian;
        if inliers < 6 {
            break;
        }
        // A little damping (Levenberg–Marquardt) keeps a barely pinned direction from
        // taking a wild step; the step is capped at `max_step`.
        let damped = hessian + Matrix6::from_diagonal(&hessian.diagonal()) * 1e-6;
        let Some(step) = damped.cholesky().map(|ch| -ch.solve(&gradient)) else {
            break;
        };
        // The step: a translation, and a rotation about the camera's position.
        let (mut v, mut omega) = (
            step.fixed_rows::<3>(0).into_owned(),
            step.fixed_rows::<3>(3).into_owned(),
        );
        let (step_m, step_rad) = cfg.max_step;
        v *= (step_m / v.norm().max(f64::MIN_POSITIVE)).min(1.0);
        omega *= (step_rad / omega.norm().max(f64::MIN_POSITIVE)).min(1.0);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::new(omega));
        let about = Translation3::from(c);
        view_from_camera =
            Translation3::from(v) * about * rotation * about.inverse() * view_from_camera;
        // Done when the steps vanish at the smallest correspondence distance, or, with noisy
        // depth shifting the pairs from one iteration to the next, when they stay within ten
        // times that for `SETTLE` iterations there.
        let step = v.norm().max(omega.norm());
        if max_corr <= cfg.min_correspondence_m * (1.0 + 1e-9) {
            settled += 1;
            if step < cfg.converged_step || (settled >= SETTLE && step < 10.0 * cfg.converged_step)
            {
                converged = true;
                break;
            }
        }
        max_corr = (max_corr * cfg.shrink).max(cfg.min_correspondence_m);
    }
    // 4. How far to trust it.
    // The information per paired point, as if unweighted (the kernel's weights are 1/κ² at
    // a zero residual).
    let per_point = information / weight_sum.max(f64::MIN_POSITIVE);
    let lever = Matrix6::from_diagonal(&Vector6::new(
        1.0,
        1.0,
        1.0,
        1.0 / cfg.lever_m,
        1.0 / cfg.lever_m,
        1.0 / cfg.lever_m,
    ));
    let constraint = (lever * per_point * lever)
        .symmetric_eigenvalues()
        .min()
        .max(0.0);
    let sigma2 = if weight_sum > 0.0 {
        sse / weight_sum
    } else {
        f64::INFINITY
    };
    let covariance = information
        .try_inverse()
        .map_or(Matrix6::identity() * f64::INFINITY, |inv| {
            inv * sigma2 * weight_sum / inliers.max(1) as f64
        });
    let well_posed = converged
        && inliers as f64 >= cfg.min_inlier_share * source.len() as f64
        && constraint >= cfg.min_constraint;
    if !converged {
        return DepthFit {
            iterations,
            inliers,
            ..unfit(start, source.len())
        };
    }
    DepthFit {
        map_from_camera: Translation3::from(origin) * view_from_camera,
        converged,
        well_posed,
        iterations,
        points: source.len(),
        inliers,
        rmse_m: sigma2.sqrt(),
        constraint,
        covariance,
    }
}

impl DepthFit {
    /// A fit that did not run: the start, not trusted.
    pub fn not_run(start: &Isometry3<f64>) -> DepthFit {
        unfit(start, 0)
    }

    /// The covariance over (x, y, z in metres; yaw, pitch, roll in radians, as
    /// [`crate::estimate::yaw_pitch_roll`] gives them), made honest for a real camera and map:
    /// the residuals' spread floored at `floor_m` (a stereo camera's depth errs by
    /// centimetres), and the points counted as at most [`INDEPENDENT_POINTS`] independent
    /// ones (neighbouring pixels share their errors: calibration, the map's own error).
    pub fn covariance_yaw_pitch_roll(&self, floor_m: f64) -> Matrix6<f64> {
        let spread = if self.rmse_m > 0.0 && self.rmse_m.is_finite() {
            (floor_m / self.rmse_m).max(1.0).powi(2)
        } else {
            1.0
        };
        let inliers = self.inliers.max(1) as f64;
        let scale = spread * (inliers / inliers.min(INDEPENDENT_POINTS));
        // The angles' derivatives by the rotation vector (map frame), numerically.
        let angles = |m: &Isometry3<f64>| {
            let (y, p, r) = yaw_pitch_roll(m);
            Vector3::new(y, p, r)
        };
        let at = angles(&self.map_from_camera);
        let mut j = Matrix6::identity();
        let eps = 1e-6;
        for k in 0..3 {
            let turn = UnitQuaternion::from_scaled_axis(Vector3::ith(k, eps));
            let mut turned = self.map_from_camera;
            turned.rotation = turn * turned.rotation;
            let d = angles(&turned) - at;
            for (row, value) in d.iter().enumerate() {
                j[(3 + row, 3 + k)] = crate::estimate::angle_diff(*value, 0.0) / eps;
            }
        }
        j * self.covariance * j.transpose() * scale
    }
}

/// Iterations at the smallest correspondence distance after which steps under ten times
/// [`DepthFitConfig::converged_step`] count as converged.
pub const SETTLE: usize = 5;

/// The depth points [`DepthFit::covariance_yaw_pitch_roll`] counts as independent.
pub const INDEPENDENT_POINTS: f64 = 100.0;

/// A fit that found nothing: the start, not trusted.
fn unfit(start: &Isometry3<f64>, points: usize) -> DepthFit {
    DepthFit {
        map_from_camera: *start,
        converged: false,
        well_posed: false,
        iterations: 0,
        points,
        inliers: 0,
        rmse_m: f64::INFINITY,
        constraint: 0.0,
        covariance: Matrix6::identity() * f64::INFINITY,
    }
}

/// The finest-level points of the chunks within `reach_m` of `centre` (view frame): those on
/// the ground, then the others.
fn points_near(view: &ScoringView, centre: &Vector3<f64>, reach_m: f64) -> [Vec<[f32; 3]>; 2] {
    let c = [centre.x as f32, centre.y as f32, centre.z as f32];
    let mut out = [Vec::new(), Vec::new()];
    for chunk in &view.chunks {
        let d2: f32 = (0..3)
            .map(|k| (c[k].clamp(chunk.min[k], chunk.max[k]) - c[k]).powi(2))
            .sum();
        if d2 as f64 > reach_m * reach_m {
            continue;
        }
        for i in chunk.all_points() {
            out[usize::from(view.flat[i] != 0)].push([view.x[i], view.y[i], view.z[i]]);
        }
    }
    out
}

/// Map points a depth point may pair with: a k-d tree, and their normals as fitted.
struct Target {
    points: Vec<[f32; 3]>,
    tree: Option<ImmutableKdTree<f32, 3>>,
    normals: std::cell::RefCell<Vec<Option<[f32; 3]>>>,
}

impl Target {
    fn new(points: Vec<[f32; 3]>) -> Target {
        let tree = (!points.is_empty())
            .then(|| ImmutableKdTree::new_from_slice(&points).ok())
            .flatten();
        Target {
            normals: std::cell::RefCell::new(vec![None; points.len()]),
            points,
            tree,
        }
    }

    /// The nearest point to `q` within `max_m` and its normal, if it has one.
    fn pair(
        &self,
        q: &Vector3<f64>,
        max_m: f64,
        cfg: &DepthFitConfig,
    ) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let tree = self.tree.as_ref()?;
        let nearest = tree
            .query(&[q.x as f32, q.y as f32, q.z as f32])
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        if nearest.distance as f64 > max_m * max_m {
            return None;
        }
        let m = nearest.item as usize;
        let n = *self.normals.borrow_mut()[m]
            .get_or_insert_with(|| normal_at(tree, &self.points, m, cfg));
        if n == [0.0; 3] {
            return None;
        }
        let t = self.points[m];
        Some((
            Vector3::new(t[0] as f64, t[1] as f64, t[2] as f64),
            Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64),
        ))
    }
}

/// The normal of the plane through map point `m` and its nearest neighbours (zero where
/// they do not span a plane).
fn normal_at(
    tree: &ImmutableKdTree<f32, 3>,
    points: &[[f32; 3]],
    m: usize,
    cfg: &DepthFitConfig,
) -> [f32; 3] {
    let Some(k) = NonZero::new(cfg.normal_neighbors.min(points.len())) else {
        return [0.0; 3];
    };
    let near = tree
        .query(&points[m])
        .nearest_n::<SquaredEuclidean<f32>>(k)
        .execute();
    if near.len() < 3 {
        return [0.0; 3];
    }
    let at = |i: usize| {
        let p = points[i];
        Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    };
    let mean: Vector3<f64> = near
        .iter()
        .map(|r| at(r.item as usize))
        .sum::<Vector3<f64>>()
        / near.len() as f64;
    let mut cov = Matrix3::zeros();
    for r in &near {
        let d = at(r.item as usize) - mean;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let (mut smallest, mut largest) = (0, 0);
    for k in 1..3 {
        if eig.eigenvalues[k] < eig.eigenvalues[smallest] {
            smallest = k;
        }
        if eig.eigenvalues[k] > eig.eigenvalues[largest] {
            largest = k;
        }
    }
    // A line or a point is no plane.
    let middle = 3 - smallest - largest;
    if smallest == largest || eig.eigenvalues[middle] < 0.05 * eig.eigenvalues[largest] {
        return [0.0; 3];
    }
    let n = eig.eigenvectors.column(smallest);
    [n.x as f32, n.y as f32, n.z as f32]
}
