//! Scan-to-local-map LiDAR odometry in the manner of KISS-ICP (Vizzo et al. 2023): each scan
//! is motion-compensated with a constant-velocity model, registered point-to-plane against a
//! voxel hash map of recent scans with a robust kernel whose width adapts to how far the
//! motion model has been off, and then added to the map. Nearest neighbours come from a k-d
//! tree over the local map, rebuilt per scan, so the search is exact at any threshold; the
//! map's normals are kept from scan to scan while their neighbours stay the same.

mod continuous;
mod deskew;
mod recovery;
mod voxel_map;

pub use deskew::{deskew, scale_motion};
pub use voxel_map::{FittedNormal, VoxelMap};

use std::sync::OnceLock;

use nalgebra::{Isometry3, Matrix3, Matrix3x6, Matrix6, Point3, Vector3, Vector6};
use priormap_formats::PointCloud;
use rayon::prelude::*;

use crate::geometry::{skew, to_f64};
use crate::neighbors::{KeptNearest, Neighbors};
use crate::preprocess::voxel_downsample;
use continuous::{register_sweep, sweep_fit, SweepPoses, TimedPoint};

/// How odometry runs. Lengths in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryConfig {
    /// Voxel size of the local map, metres; scans join it on half this size and register on
    /// one and a half times it.
    pub voxel_size_m: f64,
    /// Points a map voxel holds at most.
    pub max_points_per_voxel: usize,
    /// Returns nearer than this are dropped (the operator, the rig), metres.
    pub min_range_m: f64,
    /// Returns farther than this are dropped, and map voxels farther from the sensor, metres.
    pub max_range_m: f64,
    /// Kernel width before the motion model has been measured, and its largest value after
    /// (turns on the spot make the model errors of a walk large), metres.
    pub initial_threshold_m: f64,
    /// Motion-model errors below this do not tighten the threshold, metres.
    pub min_motion_m: f64,
    /// Gauss–Newton iterations per scan at most.
    pub max_iterations: usize,
    /// Iterations stop when an update moves less than this, metres (and as many radians).
    pub tolerance: f64,
    /// A registration fitting fewer of the scan's points than this share within one voxel
    /// is retried from other starts (standing still, turning on the spot).
    pub min_fit: f64,
    /// Compensate motion within each sweep from per-point stamps, when the scans have them.
    pub deskew: bool,
}

impl Default for OdometryConfig {
    /// 1 m local-map voxels of 6 points (KISS-ICP's size for a 100 m range: on the simulated
    /// 10 Hz walk 4.5 times the scans per second of 30 cm voxels at the same ATE; the build's
    /// loop closures register the scans' own returns, not this thinned frame); ranges 0.8 to
    /// 100 m; kernel 1 m until measured and never wider, motion below 10 cm ignored; 50
    /// iterations to 0.1 mm; restarts below a 70% fit; deskewing on.
    fn default() -> Self {
        OdometryConfig {
            voxel_size_m: 1.0,
            max_points_per_voxel: 6,
            min_range_m: 0.8,
            max_range_m: 100.0,
            initial_threshold_m: 1.0,
            min_motion_m: 0.1,
            max_iterations: 50,
            tolerance: 1e-4,
            min_fit: 0.7,
            deskew: true,
        }
    }
}

/// What odometry made of one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct OdometryStep {
    /// The sensor's pose at the scan's reference time (its first stamp).
    pub map_from_sensor: Isometry3<f64>,
    /// The sensor's pose at the scan's last stamp.
    pub map_from_sensor_end: Isometry3<f64>,
    /// The scan's last stamp, nanoseconds.
    pub end_stamp_ns: i64,
    /// The correspondence threshold used, metres (three times the kernel width).
    pub threshold_m: f64,
    /// Gauss–Newton iterations taken.
    pub iterations: usize,
    /// Source points with a correspondence in the last iteration.
    pub inliers: usize,
    /// The scan as the local map took it: one point per half voxel, each moved by the pose
    /// at its own time (map frame, metres).
    pub frame_in_map_m: Vec<Vector3<f64>>,
}

/// A scan made ready for [`Odometry::register_input`]: what does not depend on the
/// odometry's state (so it can be made while the scan before registers).
pub struct SweepInput {
    /// The returns in the sensor frame, metres.
    raw: Vec<Vector3<f64>>,
    /// Their stamps, when the scan has them and deskewing is on, nanoseconds.
    stamps: Option<Vec<i64>>,
    /// The first stamp (or the scan's stamp), nanoseconds.
    reference_ns: i64,
    /// The last stamp, nanoseconds.
    end_ns: i64,
    /// The returns within range, one per half voxel, with their time as a fraction of the
    /// sweep: the frame that joins the map.
    frame: Vec<TimedPoint>,
    /// The frame thinned again to one per one and a half voxels: the points registered.
    source: Vec<TimedPoint>,
}

impl SweepInput {
    /// `scan` (its per-point `stamp_ns` when it has them, else `stamp_ns` for all) made ready
    /// for an odometry of `cfg`.
    pub fn new(cfg: &OdometryConfig, scan: &PointCloud, stamp_ns: i64) -> SweepInput {
        let origin = Vector3::from(scan.origin);
        let raw: Vec<Vector3<f64>> = scan
            .xyz
            .iter()
            .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + origin)
            .collect();
        let stamps = scan
            .stamp_ns
            .as_ref()
            .filter(|s| cfg.deskew && s.len() == raw.len() && !s.is_empty());
        let reference_ns = stamps.map_or(stamp_ns, |s| s[0]);
        let end_ns = stamps.map_or(reference_ns, |s| s.iter().copied().max().unwrap_or(s[0]));
        let span_ns = end_ns - reference_ns;
        // Each point with its time as a fraction of the sweep.
        let fraction = |t: i64| {
            if span_ns > 0 {
                (t - reference_ns) as f64 / span_ns as f64
            } else {
                0.0
            }
        };
        let timed: Vec<TimedPoint> = match stamps {
            Some(stamps) => raw
                .iter()
                .zip(stamps)
                .map(|(p, &t)| (*p, fraction(t)))
                .collect(),
            None => raw.iter().map(|p| (*p, 0.0)).collect(),
        };
        let frame = crop_and_thin(cfg, &timed, 0.5 * cfg.voxel_size_m);
        let source = crop_and_thin(cfg, &frame, 1.5 * cfg.voxel_size_m);
        SweepInput {
            stamps: stamps.cloned(),
            raw,
            reference_ns,
            end_ns,
            frame,
            source,
        }
    }
}

/// Points within the range limits, one per voxel of `voxel_m` (the centroid, at the time
/// of the voxel's first point), in the sensor frame.
fn crop_and_thin(cfg: &OdometryConfig, points: &[TimedPoint], voxel_m: f64) -> Vec<TimedPoint> {
    let range = cfg.min_range_m..=cfg.max_range_m;
    let kept = points.iter().filter(|p| range.contains(&p.0.norm()));
    let cloud = PointCloud {
        xyz: kept
            .clone()
            .map(|(p, _)| [p.x as f32, p.y as f32, p.z as f32])
            .collect(),
        // The time travels as a stamp in billionths of the sweep.
        stamp_ns: Some(kept.map(|(_, s)| (s * 1e9).round() as i64).collect()),
        ..Default::default()
    };
    let thinned = voxel_downsample(&cloud, voxel_m);
    let fractions = thinned.stamp_ns.unwrap_or_default();
    thinned
        .xyz
        .iter()
        .zip(fractions)
        .map(|(p, s)| (to_f64(p), s as f64 * 1e-9))
        .collect()
}

/// The running odometry: local map, last poses and the adaptive threshold.
pub struct Odometry {
    cfg: OdometryConfig,
    map: VoxelMap,
    /// (reference stamp, map_from_sensor) of every scan so far.
    poses: Vec<(i64, Isometry3<f64>)>,
    model_error_sse: f64,
    model_error_count: usize,
    last_sweep: Option<LastSweep>,
}

/// The last sweep: its first and last stamp, its span and its poses.
struct LastSweep {
    begin_ns: i64,
    end_ns: i64,
    span_ns: i64,
    poses: SweepPoses,
}

impl Odometry {
    /// Starts with an empty map at the identity.
    pub fn new(cfg: OdometryConfig) -> Odometry {
        Odometry {
            map: VoxelMap::new(cfg.voxel_size_m, cfg.max_points_per_voxel),
            cfg,
            poses: Vec::new(),
            model_error_sse: 0.0,
            model_error_count: 0,
            last_sweep: None,
        }
    }

    /// The local map.
    pub fn local_map(&self) -> &VoxelMap {
        &self.map
    }

    /// The motion to deskew with: the pose change over the last `DESKEW_SPAN` intervals
    /// (one interval's estimate is too noisy at 10 Hz to scale up to a whole sweep).
    fn deskew_motion(&self) -> (Isometry3<f64>, i64) {
        let n = self.poses.len();
        if n < 2 {
            return (Isometry3::identity(), 0);
        }
        let (ta, a) = self.poses[n.saturating_sub(1 + DESKEW_SPAN)];
        let (tb, b) = self.poses[n - 1];
        (a.inverse() * b, tb - ta)
    }

    /// Whether a registration that fits `fit` of the scan after `iterations` lost the motion
    /// model: a poor fit, or no convergence without a fit that settles it.
    fn lost(&self, fit: f64, iterations: usize) -> bool {
        fit < self.cfg.min_fit || (iterations >= self.cfg.max_iterations && fit < UNSETTLED_FIT)
    }

    fn threshold_m(&self) -> f64 {
        if self.model_error_count == 0 {
            self.cfg.initial_threshold_m
        } else {
            (self.model_error_sse / self.model_error_count as f64)
                .sqrt()
                .min(self.cfg.initial_threshold_m)
        }
    }

    /// Registers one scan (sensor frame; per-point stamps used when present; the reference
    /// time is its first stamp, or `stamp_ns`) and adds it to the map.
    pub fn register_scan(&mut self, scan: &PointCloud, stamp_ns: i64) -> OdometryStep {
        self.register_scan_with_motion(scan, stamp_ns, None)
    }

    /// [`Odometry::register_scan`], deskewing with a known motion over the sweep (the pose
    /// change `sensor_then ← sensor_later` over its nanoseconds) instead of the last one: a
    /// second pass over a walk knows each scan's motion from the first.
    pub fn register_scan_with_motion(
        &mut self,
        scan: &PointCloud,
        stamp_ns: i64,
        sweep_motion: Option<(Isometry3<f64>, i64)>,
    ) -> OdometryStep {
        let sweep = SweepInput::new(&self.cfg, scan, stamp_ns);
        self.register_input(&sweep, sweep_motion)
    }

    /// [`Odometry::register_scan_with_motion`] of a scan made ready by [`SweepInput::new`]
    /// (with this odometry's config).
    pub fn register_input(
        &mut self,
        input: &SweepInput,
        sweep_motion: Option<(Isometry3<f64>, i64)>,
    ) -> OdometryStep {
        let SweepInput {
            stamps,
            reference_ns,
            end_ns,
            frame,
            source,
            ..
        } = input;
        let (stamps, reference_ns, end_ns) = (stamps.as_ref(), *reference_ns, *end_ns);
        let span_ns = end_ns - reference_ns;
        // A sweep after the last one (directly or after a gap): estimate its first and last
        // pose together.
        let follows = self.last_sweep.as_ref().is_some_and(|last| {
            sweep_motion.is_none() && span_ns > 0 && reference_ns >= last.end_ns
        });
        // A k-d tree over the local map for exact nearest neighbours at any threshold, with
        // the normals the last scans fitted that still hold.
        let target = LocalTarget::new(&self.map);
        let (sweep, iterations, inliers, model_error) = match (stamps, follows) {
            (Some(_), true) => self.register_continuous(&target, source, reference_ns, span_ns),
            _ => self.register_deskewed(&target, input, span_ns, sweep_motion),
        };
        self.map.keep_normals(target.fitted_normals());
        // Learn how far the motion model was off.
        if model_error > self.cfg.min_motion_m {
            self.model_error_sse += model_error * model_error;
            self.model_error_count += 1;
        }
        // Grow the map with every point seen from its own time's pose.
        let joined: Vec<Vector3<f64>> = frame
            .iter()
            .map(|(p, s)| (sweep.at(*s) * Point3::from(*p)).coords)
            .collect();
        self.map.add(&joined);
        self.map
            .remove_far(&sweep.begin.translation.vector, self.cfg.max_range_m);
        self.poses.push((reference_ns, sweep.begin));
        self.last_sweep = Some(LastSweep {
            begin_ns: reference_ns,
            end_ns,
            span_ns,
            poses: sweep,
        });
        OdometryStep {
            map_from_sensor: sweep.begin,
            map_from_sensor_end: sweep.end,
            end_stamp_ns: end_ns,
            threshold_m: 3.0 * self.threshold_m(),
            iterations,
            inliers,
            frame_in_map_m: joined,
        }
    }

    /// Registers a sweep after the last one: both its poses, each point at its time.
    /// Returns the poses, iterations, inliers and how far the motion model was off, metres.
    fn register_continuous(
        &self,
        target: &LocalTarget,
        source: &[TimedPoint],
        reference_ns: i64,
        span_ns: i64,
    ) -> (SweepPoses, usize, usize, f64) {
        let Some(last) = self.last_sweep.as_ref() else {
            return (SweepPoses::still(Isometry3::identity()), 0, 0, 0.0);
        };
        // 1. Prediction: the constant-velocity model of the sweeps' first poses, and the
        // last sweep's own turn.
        let (motion, motion_ns) = self.deskew_motion();
        let begin =
            last.poses.begin * motion_over(&motion, motion_ns, reference_ns - last.begin_ns);
        let velocity = motion_over(&motion, motion_ns, span_ns);
        let turn = motion_over(
            &(last.poses.begin.inverse() * last.poses.end),
            last.span_ns,
            span_ns,
        );
        let motion_prior = Isometry3::from_parts(velocity.translation, turn.rotation);
        let predicted = SweepPoses {
            begin,
            end: begin * motion_prior,
        };
        // 2. The points to register: the frame thinned again (`source`).
        // 3. Register both poses against the local map with the adaptive threshold.
        let sigma = self.threshold_m();
        let run = |guess: SweepPoses, max_d_m: f64, kernel_m: f64| {
            register_sweep(
                target,
                source,
                guess,
                &predicted,
                max_d_m,
                kernel_m,
                self.cfg.max_iterations,
                self.cfg.tolerance,
            )
        };
        let fit_m = self.cfg.voxel_size_m;
        let first = run(predicted, 3.0 * sigma, sigma / 3.0);
        let mut best = (sweep_fit(target, source, &first.0, fit_m), first);
        // A poor fit, or none reached: the walker stopped or turned harder than the model
        // says. Guesses turn the last sweep's end heading at a constant rate, standing still
        // or moving as predicted; the best-fitting few are registered.
        if self.lost(best.0, best.1 .1) {
            let wide = (3.0 * sigma).max(2.0);
            let since_s = |ns: i64| (ns - last.end_ns) as f64 * 1e-9;
            let (begin_s, end_s) = (since_s(reference_ns), since_s(reference_ns + span_ns));
            let heading = last.poses.end;
            let mut guesses = Vec::new();
            for yaw in recovery::end_yaws_rad(end_s) {
                let begin_yaw = yaw * begin_s / end_s.max(f64::EPSILON);
                guesses.push(SweepPoses {
                    begin: recovery::turned(&heading, begin_yaw),
                    end: recovery::turned(&heading, yaw),
                });
                guesses.push(SweepPoses {
                    begin: recovery::turned(
                        &recovery::moved_to(&heading, &predicted.begin),
                        begin_yaw,
                    ),
                    end: recovery::turned(&recovery::moved_to(&heading, &predicted.end), yaw),
                });
            }
            let sample = recovery::sample(source);
            for guess in recovery::best(guesses, |g| sweep_fit(target, &sample, g, fit_m)) {
                let r = run(guess, wide, wide / 9.0);
                let f = sweep_fit(target, source, &r.0, fit_m);
                if f > best.0 + 0.1 {
                    best = (f, r);
                    if f >= self.cfg.min_fit {
                        break;
                    }
                }
            }
        }
        let (sweep, iterations, inliers) = best.1;
        (
            sweep,
            iterations,
            inliers,
            model_error(&predicted.end, &sweep.end, self.cfg.max_range_m),
        )
    }

    /// Registers a sweep deskewed with a known or the constant-velocity motion.
    /// Returns the poses, iterations, inliers and how far the motion model was off, metres.
    fn register_deskewed(
        &self,
        target: &LocalTarget,
        input: &SweepInput,
        span_ns: i64,
        sweep_motion: Option<(Isometry3<f64>, i64)>,
    ) -> (SweepPoses, usize, usize, f64) {
        let (stamps, reference_ns) = (input.stamps.as_ref(), input.reference_ns);
        // 1. Motion compensation with the constant-velocity model, then 2. the range crop
        //    and the voxel grid to register on.
        let (motion, motion_ns) = sweep_motion.unwrap_or_else(|| self.deskew_motion());
        let source: Vec<Vector3<f64>> = match stamps {
            // Scale the last motion to the time since the previous scan so the velocity,
            // not the step, is what stays constant.
            Some(stamps) => {
                let points = deskew(&input.raw, stamps, reference_ns, &motion, motion_ns);
                let timed: Vec<TimedPoint> = points.iter().map(|p| (*p, 0.0)).collect();
                let frame = crop_and_thin(&self.cfg, &timed, 0.5 * self.cfg.voxel_size_m);
                crop_and_thin(&self.cfg, &frame, 1.5 * self.cfg.voxel_size_m)
                    .into_iter()
                    .map(|p| p.0)
                    .collect()
            }
            // Nothing to deskew: the points the input thinned already.
            None => input.source.iter().map(|p| p.0).collect(),
        };
        // 3. Prediction from the constant-velocity model.
        let last = self
            .poses
            .last()
            .map(|p| p.1)
            .unwrap_or_else(Isometry3::identity);
        let elapsed_ns = self.poses.last().map_or(0, |p| reference_ns - p.0);
        let scaled = |ns: i64| motion_over(&motion, motion_ns, ns);
        let prediction = last * scaled(elapsed_ns);
        // 4. Register against the local map with the adaptive threshold.
        let sigma = self.threshold_m();
        let (estimate, iterations, inliers) = if self.map.is_empty() {
            (prediction, 0, 0)
        } else {
            let fit_m = self.cfg.voxel_size_m;
            let first = self.icp(target, &source, &prediction, 3.0 * sigma, sigma / 3.0);
            let mut best = (fit(target, &source, &first.0, fit_m), first);
            // A poor fit, or none reached, means the motion model broke (a stop, a turn on
            // the spot): guesses turn the last heading, standing still or moving as
            // predicted; the best-fitting few are registered.
            if self.lost(best.0, best.1 .1) {
                let wide = (3.0 * sigma).max(2.0);
                let mut guesses = Vec::new();
                for yaw in recovery::end_yaws_rad(elapsed_ns as f64 * 1e-9) {
                    guesses.push(recovery::turned(&last, yaw));
                    guesses.push(recovery::turned(
                        &recovery::moved_to(&last, &prediction),
                        yaw,
                    ));
                }
                let sample = recovery::sample(&source);
                for guess in recovery::best(guesses, |g| fit(target, &sample, g, fit_m)) {
                    let r = self.icp(target, &source, &guess, wide, wide / 9.0);
                    let f = fit(target, &source, &r.0, fit_m);
                    // Only a clearly better fit replaces the model's answer.
                    if f > best.0 + 0.1 {
                        best = (f, r);
                        if f >= self.cfg.min_fit {
                            break;
                        }
                    }
                }
            }
            best.1
        };
        // The points were deskewed to the first stamp: the sweep's poses follow the motion.
        let sweep = match stamps {
            Some(_) => SweepPoses {
                begin: estimate,
                end: estimate * scaled(span_ns),
            },
            None => SweepPoses::still(estimate),
        };
        let error = model_error(&prediction, &estimate, self.cfg.max_range_m);
        (sweep, iterations, inliers, error)
    }

    /// ICP against the map, point-to-plane, with a Geman–McClure kernel of width `kernel_m`.
    fn icp(
        &self,
        target: &LocalTarget,
        source: &[Vector3<f64>],
        guess: &Isometry3<f64>,
        max_d_m: f64,
        kernel_m: f64,
    ) -> (Isometry3<f64>, usize, usize) {
        let mut t = *guess;
        let max_d2 = max_d_m * max_d_m;
        let mut inliers = 0;
        let mut nearest = vec![KeptNearest::default(); source.len()];
        for iteration in 1..=self.cfg.max_iterations {
            let sums: Vec<(Matrix6<f64>, Vector6<f64>, usize)> = source
                .par_chunks(512)
                .zip(nearest.par_chunks_mut(512))
                .map(|(chunk, nearest)| {
                    let mut h = Matrix6::zeros();
                    let mut b = Vector6::zeros();
                    let mut n = 0;
                    for (p, last) in chunk.iter().zip(nearest) {
                        let q = (t * Point3::from(*p)).coords;
                        let Some((j, m, d2)) = target.nearest_from(&q, last) else {
                            continue;
                        };
                        if d2 > max_d2 {
                            continue;
                        }
                        let mut jac = Matrix3x6::zeros();
                        jac.fixed_view_mut::<3, 3>(0, 0)
                            .copy_from(&Matrix3::identity());
                        jac.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-skew(&q)));
                        // Along the map's local normal: a scan's rings slide along the ground
                        // they lie on, so point-to-point distances would pin the sensor to
                        // the last scan's height, tilt and forward position.
                        let normal = target.normal(j);
                        let r = normal.dot(&(q - m));
                        let jn = normal.transpose() * jac;
                        let w = kernel_m * kernel_m / (kernel_m + r * r).powi(2);
                        h += jn.transpose() * jn * w;
                        b += jn.transpose() * r * w;
                        n += 1;
                    }
                    (h, b, n)
                })
                .collect();
            let (mut h, mut b) = (Matrix6::zeros(), Vector6::zeros());
            inliers = 0;
            for (sh, sb, n) in sums {
                h += sh;
                b += sb;
                inliers += n;
            }
            if inliers < 6 {
                return (t, iteration, inliers);
            }
            let Some(delta) = h.cholesky().map(|c| -c.solve(&b)) else {
                return (t, iteration, inliers);
            };
            t = Isometry3::new(
                delta.fixed_rows::<3>(0).into(),
                delta.fixed_rows::<3>(3).into(),
            ) * t;
            if delta.norm() < self.cfg.tolerance {
                return (t, iteration, inliers);
            }
        }
        (t, self.cfg.max_iterations, inliers)
    }
}

/// The part of `motion` (taken over `motion_ns`) that a constant velocity makes over `ns`.
fn motion_over(motion: &Isometry3<f64>, motion_ns: i64, ns: i64) -> Isometry3<f64> {
    if motion_ns > 0 {
        scale_motion(motion, ns as f64 / motion_ns as f64)
    } else {
        Isometry3::identity()
    }
}

/// How far an estimate is from the model's prediction, metres: its translation plus its
/// rotation's chord at the far end of the scan (capped at 30 m).
fn model_error(prediction: &Isometry3<f64>, estimate: &Isometry3<f64>, max_range_m: f64) -> f64 {
    let deviation = prediction.inverse() * estimate;
    let lever_m = max_range_m.min(30.0);
    2.0 * lever_m * (deviation.rotation.angle() / 2.0).sin() + deviation.translation.vector.norm()
}

/// The share of `source` points (moved by `t`) within `d_m` of the map.
fn fit(target: &LocalTarget, source: &[Vector3<f64>], t: &Isometry3<f64>, d_m: f64) -> f64 {
    let near = source
        .par_iter()
        .filter(|p| {
            target
                .nearest(&(t * Point3::from(**p)).coords)
                .is_some_and(|(_, _, d2)| d2 <= d_m * d_m)
        })
        .count();
    near as f64 / source.len().max(1) as f64
}

/// The local map's points relative to their centroid, in a k-d tree, with normals: those the
/// map kept, and others fitted on first use (only the points a scan is matched to need one).
pub(super) struct LocalTarget {
    center: Vector3<f64>,
    tree: Neighbors,
    normals: Vec<OnceLock<FittedNormal>>,
}

/// A registration that did not converge is recovered unless it fits at least this share of
/// the scan (a 2 Hz walk that slid 1.2 m along a street still fitted 75%; settled ones at
/// 10 Hz fit 93% and more).
const UNSETTLED_FIT: f64 = 0.9;

/// Intervals the deskewing motion is measured over.
const DESKEW_SPAN: usize = 3;

/// Map points a normal is fitted to.
const NORMAL_NEIGHBORS: usize = 30;

impl LocalTarget {
    fn new(map: &VoxelMap) -> LocalTarget {
        let n = map.len().max(1) as f64;
        let center = map.points().sum::<Vector3<f64>>() / n;
        let (points, normals): (Vec<[f32; 3]>, Vec<OnceLock<FittedNormal>>) = map
            .points_and_normals()
            .map(|(p, normal)| {
                let d = p - center;
                let kept = normal.map_or_else(OnceLock::new, |n| OnceLock::from(*n));
                ([d.x as f32, d.y as f32, d.z as f32], kept)
            })
            .unzip();
        LocalTarget {
            center,
            tree: Neighbors::new(points),
            normals,
        }
    }

    /// The nearest map point to `q` (map frame): its index, position and squared distance, m².
    pub(super) fn nearest(&self, q: &Vector3<f64>) -> Option<(usize, Vector3<f64>, f64)> {
        self.nearest_from(q, &mut KeptNearest::default())
    }

    /// [`LocalTarget::nearest`], where `kept` holds the answer found last time for the same
    /// scan point, updated: it is kept without a search where that settles it (the same
    /// answer; [`Neighbors::nearest_kept`]).
    pub(super) fn nearest_from(
        &self,
        q: &Vector3<f64>,
        kept: &mut KeptNearest,
    ) -> Option<(usize, Vector3<f64>, f64)> {
        let d = q - self.center;
        let (j, _) = self
            .tree
            .nearest_kept([d.x as f32, d.y as f32, d.z as f32], kept)?;
        let m = to_f64(&self.tree.points[j]) + self.center;
        Some((j, m, (m - q).norm_squared()))
    }

    /// The unit normal of the map around point `j`.
    pub(super) fn normal(&self, j: usize) -> Vector3<f64> {
        self.normals[j].get_or_init(|| self.fit_normal(j)).normal
    }

    /// Every point's normal, if one was kept or fitted, in the map's order.
    fn fitted_normals(&self) -> impl Iterator<Item = Option<FittedNormal>> + '_ {
        self.normals.iter().map(|n| n.get().copied())
    }

    /// The normal of point `j`'s `NORMAL_NEIGHBORS` nearest map points.
    fn fit_normal(&self, j: usize) -> FittedNormal {
        let near = self.tree.k_nearest(self.tree.points[j], NORMAL_NEIGHBORS);
        let reach_m = match near.last() {
            Some(&(_, d2)) if near.len() == NORMAL_NEIGHBORS => f64::from(d2).sqrt(),
            _ => f64::INFINITY,
        };
        let normal = if near.len() < 3 {
            Vector3::z()
        } else {
            let pts: Vec<Vector3<f64>> = near
                .iter()
                .map(|&(i, _)| to_f64(&self.tree.points[i]))
                .collect();
            let mean = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
            let cov: Matrix3<f64> = pts
                .iter()
                .map(|p| (p - mean) * (p - mean).transpose())
                .sum();
            crate::geometry::symmetric_eigen3(&cov)
                .1
                .column(0)
                .into_owned()
        };
        FittedNormal { normal, reach_m }
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};

    use super::*;

    /// Scans of a street (ground, two walls 6 m either side, posts), from a sensor 1.5 m up
    /// and 0.3 m further along x each time.
    fn street_scans(count: usize) -> Vec<PointCloud> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut world = Vec::new();
        for _ in 0..40_000 {
            let x = rng.random_range(-30.0..40.0);
            world.push(match rng.random_range(0..4) {
                0 | 1 => Vector3::new(x, rng.random_range(-6.0..6.0), 0.0),
                2 => {
                    let side = if rng.random_bool(0.5) { 6.0 } else { -6.0 };
                    Vector3::new(x, side, rng.random_range(0.0..5.0))
                }
                _ => {
                    let post = rng.random_range(-6..8) as f64 * 5.0;
                    let a = rng.random_range(0.0..std::f64::consts::TAU);
                    Vector3::new(
                        post + 0.2 * a.cos(),
                        3.0 + 0.2 * a.sin(),
                        rng.random_range(0.0..3.0),
                    )
                }
            });
        }
        (0..count)
            .map(|i| {
                let sensor = Vector3::new(0.3 * i as f64, 0.0, 1.5);
                PointCloud {
                    xyz: world
                        .iter()
                        .map(|p| p - sensor)
                        .filter(|p| p.norm() < 30.0)
                        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
                        .collect(),
                    ..Default::default()
                }
            })
            .collect()
    }

    #[test]
    fn the_normals_the_map_keeps_are_those_a_fresh_fit_gives() {
        let mut odometry = Odometry::new(OdometryConfig::default());
        for (i, scan) in street_scans(12).iter().enumerate() {
            odometry.register_scan(scan, i as i64 * 100_000_000);
        }
        let target = LocalTarget::new(odometry.local_map());
        let kept: Vec<(usize, FittedNormal)> = target
            .fitted_normals()
            .enumerate()
            .filter_map(|(j, n)| n.map(|n| (j, n)))
            .collect();
        // The last scans matched most of the map, and the walk forgot some.
        assert!(kept.len() > target.normals.len() / 4, "{} kept", kept.len());
        for (j, n) in kept {
            let fresh = target.fit_normal(j);
            assert!(n.normal.dot(&fresh.normal).abs() > 1.0 - 1e-9, "point {j}");
            assert!((n.reach_m - fresh.reach_m).abs() < 1e-4, "point {j}");
        }
    }
}
