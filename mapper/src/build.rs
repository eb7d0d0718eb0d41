//! A map from a hand-held LiDAR walk, in passes over the scans (read again each time, so
//! memory grows with the map's area, not with the number of scans):
//!
//! 1. odometry: each scan, motion-compensated, registered to the local map
//!    ([`crate::odometry`]); keyframes kept where no keyframe is near yet; each new keyframe
//!    that revisits a place seen long before is registered to that place's keyframe (GICP),
//!    a loop closure;
//! 2. the pose graph of odometry and loop-closure edges is optimized ([`crate::pose_graph`]);
//! 3. refinement rounds (up to two by default): every other scan registered point-to-plane
//!    to the map all scans make, the scans between corrected as their neighbours were
//!    (interpolated); a further round only where the last one still moved the scans;
//! 4. merge: every scan deskewed with the final motion, moved by its pose and averaged into a
//!    voxel grid (centroid, mean intensity, majority class), ready to be written as map
//!    format v1 tiles ([`crate::tiling::write_map`], or band by band with
//!    [`crate::spill::TileSpill`]).
//!
//! [`build_poses`] makes steps 1 to 3 and [`merge_map`] step 4, handing the map on a band at a
//! time; [`build_map`] makes both and puts the bands together.
//!
//! Each map of steps 3 and 4 is merged in bands along x when the map before it (first a coarse
//! survey of the odometry's thinned frames) predicts it larger than
//! [`BuildConfig::merge_band_voxels`].

use std::collections::VecDeque;

use nalgebra::{Isometry3, Point3, Vector3};
use priormap_formats::trajectory::StampedPose;
use priormap_formats::{ClassId, FormatError, PointCloud};
use rayon::prelude::*;

use crate::geometry::{floor_i32, to_f64};
use crate::odometry::{deskew, Odometry, OdometryConfig, SweepInput};
use crate::pose_graph::{isotropic_information, optimize, Edge};
use crate::preprocess::voxel_downsample;
use crate::registration::{
    prepare, prepare_source, register_prepared, Method, Prepared, RegistrationConfig, Symmetry,
};
use crate::voxel_grid::{ShardedPoints, VoxelGrid};

/// How a map is built. Lengths in metres.
#[derive(Debug, Clone)]
pub struct BuildConfig {
    /// The odometry.
    pub odometry: OdometryConfig,
    /// Run odometry twice, the second time deskewing each sweep with the motion the first
    /// measured towards the next scan (better than the constant-velocity guess when the
    /// sensor sways).
    pub two_pass_deskew: bool,
    /// Voxel size of the merged map, metres.
    pub map_voxel_size_m: f64,
    /// The merge holds about this many voxels at most (some 70 bytes each with the table's
    /// slack): a map predicted larger (from the map merged before it, or first from the
    /// odometry's thinned frames at 50 cm voxels) is merged a band of it at a time, each band
    /// one more read of the scans. So the merge's memory does not grow with the walk.
    pub merge_band_voxels: usize,
    /// A scan becomes a keyframe when no keyframe lies within this distance, metres.
    pub keyframe_spacing_m: f64,
    /// A keyframe keeps the points of the recent scans within this distance of it, metres.
    pub keyframe_radius_m: f64,
    /// Recent scans a keyframe is made of, at most …
    pub keyframe_scans: usize,
    /// … each at least this far from the one before, metres.
    pub keyframe_scan_spacing_m: f64,
    /// Revisits are searched among keyframes within this distance, metres.
    pub loop_radius_m: f64,
    /// … that were left at least this far back along the walk, metres.
    pub loop_min_travel_m: f64,
    /// A loop closure is accepted with at most this RMSE, metres …
    pub loop_max_rmse_m: f64,
    /// … and at least this share of the scan's points matched.
    pub loop_min_overlap: f64,
    /// The registration of loop closures.
    pub loop_registration: RegistrationConfig,
    /// Rounds of refinement at most: each scan registered to the map the current poses make.
    pub refine_rounds: usize,
    /// A further round runs only when the last one shifted the median registered scan by
    /// more than this, metres: the translation of its correction plus its rotation times
    /// [`SHIFT_LEVER_M`] (the move of a return 10 m away, at most). A round that barely
    /// moved the scans leaves a map barely changed, which moves them less again. 0: every
    /// round runs.
    pub refine_again_shift_m: f64,
    /// Voxel size of that map, metres; the registration takes it as it is (merged at 10 cm
    /// and downsampled to 20 cm, the map took 1.3-1.4 times as long and the first-corner
    /// walk's ATE was 2.6 cm; merged at 20 cm, 2.4).
    pub refine_map_voxel_m: f64,
    /// Refinement registers every this many-th scan (and the last); each scan between takes
    /// the correction of the registered ones either side (new pose ∘ old pose⁻¹), interpolated
    /// by time. At 2, on the simulated 10 Hz walks, a build takes about a quarter less CPU
    /// and the ATE fell (130 scans 1.21 → 1.19 cm, first corner 2.39 → 2.18 cm); at 3, 1.24
    /// and 2.35 cm. 1: every scan registered.
    pub refine_stride: usize,
    /// … where the registered scans either side lie at most this far apart, seconds (a walk
    /// kept at 2 Hz registers every scan).
    pub refine_max_gap_s: f64,
    /// The registration of each scan to it; its `voxel_size_m` is the scans' (at 30 cm
    /// instead of 20, a build takes 8-15% less CPU and the simulated walks' ATE moves by
    /// 0.3 mm or less).
    pub refine_registration: RegistrationConfig,
    /// Odometry edge uncertainty per axis: translation m, rotation rad.
    pub odometry_sigma: (f64, f64),
    /// Loop-closure edge uncertainty per axis: translation m, rotation rad.
    pub loop_sigma: (f64, f64),
}

impl Default for BuildConfig {
    /// Odometry defaults, one pass; up to two rounds of refinement, the second only after a
    /// first that shifted the median scan by over 2.5 cm (every other scan where scans
    /// lie within 0.35 s, at 30 cm voxels, point-to-plane, windows 50 then 20 cm) against
    /// 20 cm maps; 5 cm map voxels, merged at
    /// most two million at a time (about 140 MB); keyframes every 3 m, each holding the
    /// points within 30 m of the last 10 scans 50 cm apart; loops within 8 m after 20 m of
    /// walking, a scan registered to the keyframe (GICP on 20 cm voxels, last window 30 cm)
    /// accepted at RMSE ≤ 15 cm and ≥ 50% of its points within 30 m matched; odometry edges
    /// 2 cm / 0.1°, loop edges 1 cm / 0.05°.
    fn default() -> Self {
        let mut loop_registration = RegistrationConfig::for_method(Method::Gicp);
        loop_registration.voxel_size_m = 0.2;
        loop_registration.symmetry = Symmetry::None;
        // The last stage's 30 cm window makes the overlap and RMSE speak of true matches.
        loop_registration.correspondence_schedule_m = vec![2.0, 1.0, 0.3];
        BuildConfig {
            odometry: OdometryConfig::default(),
            two_pass_deskew: false,
            map_voxel_size_m: 0.05,
            merge_band_voxels: 2_000_000,
            keyframe_spacing_m: 3.0,
            keyframe_radius_m: 30.0,
            keyframe_scans: 10,
            keyframe_scan_spacing_m: 0.5,
            loop_radius_m: 8.0,
            loop_min_travel_m: 20.0,
            loop_max_rmse_m: 0.15,
            loop_min_overlap: 0.5,
            loop_registration,
            refine_rounds: 2,
            refine_again_shift_m: 0.025,
            refine_stride: 2,
            refine_max_gap_s: 0.35,
            refine_map_voxel_m: 0.2,
            refine_registration: RegistrationConfig {
                voxel_size_m: 0.3,
                correspondence_schedule_m: vec![0.5, 0.2],
                coarse_levels: Vec::new(),
                symmetry: Symmetry::None,
                ..RegistrationConfig::for_method(Method::PointToPlane)
            },
            odometry_sigma: (0.02, 0.1f64.to_radians()),
            loop_sigma: (0.01, 0.05f64.to_radians()),
        }
    }
}

/// What a build did.
#[derive(Debug, Clone)]
pub struct BuildSummary {
    /// The optimized `map_from_sensor` of every scan, at its reference stamp.
    pub poses: Vec<StampedPose>,
    /// The same before optimization (odometry alone).
    pub odometry_poses: Vec<StampedPose>,
    /// The same after the pose graph (odometry and loop closures), before refinement.
    pub graph_poses: Vec<StampedPose>,
    /// Keyframes kept.
    pub keyframes: usize,
    /// Loop closures accepted.
    pub loop_closures: usize,
    /// Refinement rounds run, and the median shift of the registered scans in each, metres
    /// ([`BuildConfig::refine_again_shift_m`]).
    pub refine_shifts_m: Vec<f64>,
    /// Seconds spent on odometry and loop closure, optimization, and merging.
    pub seconds: [f64; 3],
}

/// Progress of a build: stage name, done, total.
pub type Progress<'a> = &'a mut dyn FnMut(&str, usize, usize);

/// Reads scan `i` of `count`.
pub type ReadScan<'a> = &'a (dyn Fn(usize) -> Result<PointCloud, FormatError> + Sync);

/// A scan's surroundings that later scans look for loop closures against.
struct Keyframe {
    node: usize,
    travelled_m: f64,
    /// The points around the scan in its sensor frame, until a revisit first needs them.
    points: PointCloud,
    /// The points made ready as a registration target (a walk that never comes back
    /// prepares none: about 65 ms a keyframe on the simulated street).
    target: Option<Prepared>,
}

impl Keyframe {
    /// The keyframe as a registration target, prepared on first use.
    fn target(&mut self, registration: &RegistrationConfig) -> &Prepared {
        self.target
            .get_or_insert_with(|| prepare(&std::mem::take(&mut self.points), registration))
    }
}

/// Builds the merged map cloud (map frame) from `count` scans read by `read` (each in its
/// sensor frame, with per-point `stamp_ns` when it has them). Write it with
/// [`crate::tiling::write_map`].
pub fn build_map(
    count: usize,
    read: ReadScan,
    cfg: &BuildConfig,
    progress: Progress,
) -> Result<(PointCloud, BuildSummary), FormatError> {
    let walk = build_poses(count, read, cfg, progress)?;
    merge_whole(read, walk, cfg, progress)
}

/// [`merge_map`] with the bands put together into one cloud.
pub fn merge_whole(
    read: ReadScan,
    walk: WalkPoses,
    cfg: &BuildConfig,
    progress: Progress,
) -> Result<(PointCloud, BuildSummary), FormatError> {
    let mut cloud = PointCloud::default();
    let summary = merge_map(read, walk, cfg, progress, &mut |part, predicted| {
        gather(&mut cloud, part, predicted);
        Ok(())
    })?;
    Ok((cloud, summary))
}

/// A walk's poses, ready for the merge: what [`build_poses`] gives [`merge_map`].
pub struct WalkPoses {
    /// The build so far: the final poses; the merge's seconds not yet counted.
    pub summary: BuildSummary,
    /// Stamp and pose of every scan.
    track: Vec<(i64, Isometry3<f64>)>,
    /// The odometry's motion over each sweep.
    sweeps: Vec<Option<SweepMotion>>,
    /// The last map merged and its voxel size, which predicts the final map's size.
    guide: (PointCloud, f64),
    started: std::time::Instant,
}

/// Steps 1 to 3 of the module text: the poses of every scan of a walk.
pub fn build_poses(
    count: usize,
    read: ReadScan,
    cfg: &BuildConfig,
    progress: Progress,
) -> Result<WalkPoses, FormatError> {
    let started = std::time::Instant::now();
    // 1. Odometry, keyframes, loop closures.
    // A first pass measures each sweep's motion for the second to deskew with.
    let mut sweep_motions: Vec<Option<(Isometry3<f64>, i64)>> = vec![None; count];
    if cfg.odometry.deskew && cfg.two_pass_deskew {
        let mut first = Odometry::new(cfg.odometry.clone());
        let mut track: Vec<(i64, Isometry3<f64>)> = Vec::with_capacity(count);
        for i in 0..count {
            let scan = read(i)?;
            let stamp = reference_stamp(&scan, i);
            track.push((stamp, first.register_scan(&scan, stamp).map_from_sensor));
            progress("odometry 1/2", i + 1, count);
        }
        sweep_motions = (0..count).map(|i| forward_motion(&track, i)).collect();
    }
    let mut odometry = Odometry::new(cfg.odometry.clone());
    let mut poses: Vec<(i64, Isometry3<f64>)> = Vec::with_capacity(count);
    let mut keyframes: Vec<Keyframe> = Vec::new();
    let mut edges: Vec<Edge> = Vec::new();
    let mut travelled_m = 0.0;
    let mut last_loop_check_m = 0.0;
    let odometry_info = isotropic_information(cfg.odometry_sigma.0, cfg.odometry_sigma.1);
    let loop_info = isotropic_information(cfg.loop_sigma.0, cfg.loop_sigma.1);
    let mut loops = 0;
    let mut recent: VecDeque<(Isometry3<f64>, Vec<Vector3<f64>>)> = VecDeque::new();
    // The motion over each sweep as the odometry measured it: the map and the refinement
    // deskew with it (a chord to the next scan misses the turns within a sweep when scans
    // are kept far apart).
    let mut sweeps: Vec<Option<SweepMotion>> = Vec::with_capacity(count);
    // A survey of the map (the odometry's thinned frames at 50 cm voxels, a small part of the
    // finer maps' memory), which predicts how large the maps of the later steps will be.
    // (No finer than the frames: coarser odometry voxels thin them more.)
    let survey_voxel_m = SURVEY_VOXEL_M.max(0.5 * cfg.odometry.voxel_size_m);
    let mut survey = VoxelGrid::new(survey_voxel_m);
    // The next scan is read and made ready while one is registered.
    let read_ready = |i: usize| -> Result<(PointCloud, i64, SweepInput), FormatError> {
        let scan = read(i)?;
        let stamp = reference_stamp(&scan, i);
        let input = SweepInput::new(&cfg.odometry, &scan, stamp);
        Ok((scan, stamp, input))
    };
    // The first refinement round's map (the scans moved by the odometry's poses), merged
    // meanwhile on the core the registration leaves idle, a scan once the pose after it is
    // known (its deskewing chord reaches it). The refinement takes it if no loop closure
    // moves the poses; at the first loop closure, or past one band's voxels, it is given up.
    let mut early = EarlyMap {
        grid: (cfg.refine_rounds > 0).then(|| VoxelGrid::new(cfg.refine_map_voxel_m)),
        waiting: VecDeque::new(),
    };
    let mut ahead = if count > 0 {
        Some(read_ready(0)?)
    } else {
        None
    };
    for (i, &sweep_motion) in sweep_motions.iter().enumerate() {
        let Some((scan, stamp, input)) = ahead.take() else {
            break;
        };
        let (next, step) = rayon::join(
            || {
                early.merge_known(&poses, &sweeps, cfg, false);
                (i + 1 < count).then(|| read_ready(i + 1)).transpose()
            },
            || odometry.register_input(&input, sweep_motion),
        );
        drop(input);
        ahead = next?;
        let frame = survey.prepare(step.frame_in_map_m.iter().map(|p| (*p, None, None)));
        survey.add_prepared(std::slice::from_ref(&frame));
        let pose = step.map_from_sensor;
        let sweep = (step.end_stamp_ns > stamp).then(|| {
            (
                pose.inverse() * step.map_from_sensor_end,
                step.end_stamp_ns - stamp,
            )
        });
        sweeps.push(sweep);
        if let Some((_, last)) = poses.last() {
            travelled_m += (pose.translation.vector - last.translation.vector).norm();
            edges.push(Edge {
                from: i - 1,
                to: i,
                from_from_to: last.inverse() * pose,
                information: odometry_info,
            });
        }
        poses.push((stamp, pose));
        let near =
            |k: &Keyframe| (poses[k.node].1.translation.vector - pose.translation.vector).norm();
        // Keyframes cover the ground walked (one per `keyframe_spacing_m`, so their number
        // follows the area, not the walk's length); every as much of walking, the scan looks
        // for a keyframe left long ago nearby: a revisit.
        let new_ground = keyframes.iter().all(|k| near(k) > cfg.keyframe_spacing_m);
        let mut revisit = None;
        if travelled_m - last_loop_check_m >= cfg.keyframe_spacing_m {
            last_loop_check_m = travelled_m;
            revisit = keyframes
                .iter()
                .enumerate()
                .filter(|(_, k)| travelled_m - k.travelled_m >= cfg.loop_min_travel_m)
                .filter(|(_, k)| near(k) <= cfg.loop_radius_m)
                .min_by(|a, b| near(a.1).total_cmp(&near(b.1)))
                .map(|(index, _)| index);
        }
        if let Some(keyframe) = revisit {
            let node = keyframes[keyframe].node;
            let target = keyframes[keyframe].target(&cfg.loop_registration);
            let near_points = near_sensor(&scan, stamp, sweep, cfg);
            let cloud = prepare_source(&sensor_cloud(&near_points), &cfg.loop_registration);
            {
                let guess = poses[node].1.inverse() * pose;
                let r = register_prepared(&cloud, target, &guess, &cfg.loop_registration);
                let points = cloud.levels.last().map_or(0, |l| l.points.len());
                if r.converged
                    && r.rmse_m <= cfg.loop_max_rmse_m
                    && r.inliers as f64 >= cfg.loop_min_overlap * points as f64
                {
                    edges.push(Edge {
                        from: node,
                        to: i,
                        from_from_to: r.target_from_source,
                        information: loop_info,
                    });
                    loops += 1;
                    // The pose graph will move the poses the early map was merged with.
                    early.give_up();
                }
            }
        }
        // Scans a keyframe is made of: the last few, deskewed, at least some way apart.
        let spaced = recent.back().is_none_or(|(last, _): &(Isometry3<f64>, _)| {
            (last.translation.vector - pose.translation.vector).norm()
                >= cfg.keyframe_scan_spacing_m
        });
        if spaced || new_ground {
            let points = near_sensor(&scan, stamp, sweep, cfg);
            let thinned = voxel_downsample(
                &sensor_cloud(&points),
                0.5 * cfg.loop_registration.voxel_size_m,
            );
            if recent.len() == cfg.keyframe_scans.max(1) {
                recent.pop_front();
            }
            recent.push_back((pose, thinned.xyz.iter().map(to_f64).collect()));
        }
        if new_ground {
            // The keyframe holds the recent scans around it (dense where one scan's rings are
            // sparse, and where the odometry's local map is), in its sensor frame.
            let sensor_from_map = pose.inverse();
            let around: Vec<Vector3<f64>> = recent
                .iter()
                .flat_map(|(map_from_scan, points)| {
                    let sensor_from_scan = sensor_from_map * map_from_scan;
                    points
                        .iter()
                        .map(move |p| (sensor_from_scan * Point3::from(*p)).coords)
                })
                .filter(|p| p.norm() <= cfg.keyframe_radius_m)
                .collect();
            keyframes.push(Keyframe {
                node: i,
                travelled_m,
                points: sensor_cloud(&around),
                target: None,
            });
        }
        if early.grid.is_some() {
            early.waiting.push_back((i, scan));
        }
        progress("odometry", i + 1, count);
    }
    early.merge_known(&poses, &sweeps, cfg, true);
    let odometry_s = started.elapsed().as_secs_f64();
    // The keyframes' clouds are not needed past the loop closures.
    let keyframe_count = keyframes.len();
    drop((keyframes, recent));
    // 2. The pose graph.
    let mut nodes: Vec<Isometry3<f64>> = poses.iter().map(|p| p.1).collect();
    if loops > 0 {
        optimize(&mut nodes, &edges, 20);
    }
    let optimize_s = started.elapsed().as_secs_f64() - odometry_s;
    // 3. Refinement: every scan registered point-to-plane to the map the others make.
    let mut track: Vec<(i64, Isometry3<f64>)> =
        poses.iter().zip(&nodes).map(|(p, n)| (p.0, *n)).collect();
    let graph_track = track.clone();
    // The last map made (and its voxel size), which predicts how large the next one will
    // be: first the survey (from the odometry's poses: the loop closures move them too little
    // to matter to a prediction).
    let mut guide = (survey.into_cloud(), survey_voxel_m);
    let mut shifts_m = Vec::new();
    for round in 0..cfg.refine_rounds {
        let bands = plan_bands(
            &guide.0,
            guide.1,
            cfg.refine_map_voxel_m,
            cfg.merge_band_voxels,
        );
        let early_grid = early.grid.take();
        let map = match early_grid {
            // Unmoved by loop closures and within one band: the merge below would make the
            // same map.
            Some(grid) if round == 0 && loops == 0 && bands.cuts.is_empty() => grid.into_cloud(),
            _ => merge(read, &track, &sweeps, cfg, &bands, &mut |d, t| {
                progress(
                    &format!("refine {}/{} map", round + 1, cfg.refine_rounds),
                    d,
                    t,
                )
            })?,
        };
        let target = prepare(
            &map,
            &RegistrationConfig {
                voxel_size_m: cfg.refine_map_voxel_m,
                ..cfg.refine_registration.clone()
            },
        );
        guide = (map, cfg.refine_map_voxel_m);
        // Scans a batch at a time in parallel (each against the same map, from the poses
        // of the round before: the same answer whatever the threads).
        // Every `refine_stride`-th scan is registered; those between take the correction
        // the registered ones either side made, interpolated.
        let before: Vec<Isometry3<f64>> = track.iter().map(|t| t.1).collect();
        let between = refined_neighbours(&track, cfg.refine_stride, cfg.refine_max_gap_s);
        let skipped = |i: usize| between[i].is_some();
        for first in (0..count).step_by(REFINE_BATCH) {
            let refined: Vec<Option<Isometry3<f64>>> = (first..(first + REFINE_BATCH).min(count))
                .into_par_iter()
                .map(|i| {
                    if skipped(i) {
                        return Ok(None);
                    }
                    let motion = sweep_motion(&track, &sweeps, i);
                    let scan = deskewed(&read(i)?, track[i].0, motion, cfg);
                    let source = prepare_source(&sensor_cloud(&scan), &cfg.refine_registration);
                    let r =
                        register_prepared(&source, &target, &track[i].1, &cfg.refine_registration);
                    Ok(r.converged.then_some(r.target_from_source))
                })
                .collect::<Result<_, FormatError>>()?;
            for (k, pose) in refined.into_iter().enumerate() {
                if let Some(pose) = pose {
                    track[first + k].1 = pose;
                }
            }
            progress(
                &format!("refine {}/{}", round + 1, cfg.refine_rounds),
                (first + REFINE_BATCH).min(count),
                count,
            );
        }
        for (i, pair) in between.iter().enumerate() {
            if let Some((lo, hi)) = *pair {
                let correction = |k: usize| track[k].1 * before[k].inverse();
                let t =
                    (track[i].0 - track[lo].0) as f64 / (track[hi].0 - track[lo].0).max(1) as f64;
                track[i].1 = correction(lo).lerp_slerp(&correction(hi), t) * before[i];
            }
        }
        let registered: Vec<usize> = (0..count).filter(|&i| !skipped(i)).collect();
        let shift_m = median_shift_m(&registered, &before, &track);
        shifts_m.push(shift_m);
        if shift_m <= cfg.refine_again_shift_m {
            break;
        }
    }
    let stamped = |p: &(i64, Isometry3<f64>), pose: Isometry3<f64>| StampedPose {
        stamp_ns: p.0,
        map_from_body: pose,
    };
    let summary = BuildSummary {
        poses: track.iter().map(|p| stamped(p, p.1)).collect(),
        odometry_poses: poses.iter().map(|p| stamped(p, p.1)).collect(),
        graph_poses: graph_track.iter().map(|p| stamped(p, p.1)).collect(),
        keyframes: keyframe_count,
        loop_closures: loops,
        refine_shifts_m: shifts_m,
        seconds: [
            odometry_s,
            optimize_s,
            started.elapsed().as_secs_f64() - odometry_s - optimize_s,
        ],
    };
    Ok(WalkPoses {
        summary,
        track,
        sweeps,
        guide,
        started,
    })
}

/// Step 4 of the module text: the map of `walk` ([`build_poses`]'s), handed to `on_band` a
/// band at a time in order along x (with the voxels the whole map is predicted to hold when
/// it comes in more than one band, else 0), so that a caller may write each and keep none.
/// Returns the build's summary.
pub fn merge_map(
    read: ReadScan,
    walk: WalkPoses,
    cfg: &BuildConfig,
    progress: Progress,
    on_band: &mut dyn FnMut(PointCloud, usize) -> Result<(), FormatError>,
) -> Result<BuildSummary, FormatError> {
    let WalkPoses {
        mut summary,
        track,
        sweeps,
        guide,
        started,
    } = walk;
    let bands = plan_bands(
        &guide.0,
        guide.1,
        cfg.map_voxel_size_m,
        cfg.merge_band_voxels,
    );
    drop(guide);
    merge_bands(
        read,
        &track,
        &sweeps,
        cfg,
        &bands,
        &mut |d, t| progress("merge", d, t),
        on_band,
    )?;
    summary.seconds[2] = started.elapsed().as_secs_f64() - summary.seconds[0] - summary.seconds[1];
    Ok(summary)
}

/// The first refinement map, merged during the odometry ([`build_poses`]).
struct EarlyMap {
    /// The map so far (`None`: not made, or given up).
    grid: Option<VoxelGrid>,
    /// Scans read but not yet merged, in walking order, with their indices.
    waiting: VecDeque<(usize, PointCloud)>,
}

impl EarlyMap {
    /// Stops making the map (the poses it would be merged with will change).
    fn give_up(&mut self) {
        self.grid = None;
        self.waiting.clear();
    }

    /// Merges the waiting scans whose deskewing chord `track` already reaches (all of them
    /// when `complete`: `track` holds every scan), as [`merge`] would with the same poses;
    /// gives the map up once it holds more than one band's voxels.
    fn merge_known(
        &mut self,
        track: &[(i64, Isometry3<f64>)],
        sweeps: &[Option<SweepMotion>],
        cfg: &BuildConfig,
        complete: bool,
    ) {
        while let Some((i, scan)) = self.waiting.front() {
            let Some(grid) = self.grid.as_mut() else {
                self.waiting.clear();
                return;
            };
            if *i + 1 >= track.len() && !complete {
                return;
            }
            let moved = prepared(grid, scan, track, sweeps, *i, cfg, |_| true);
            grid.add_prepared(std::slice::from_ref(&moved));
            if grid.len() > cfg.merge_band_voxels {
                self.grid = None;
            }
            self.waiting.pop_front();
        }
    }
}

/// A rotation's lever in [`BuildConfig::refine_again_shift_m`], metres.
pub const SHIFT_LEVER_M: f64 = 10.0;

/// The median over scans `registered` of how far a round shifted each: the translation of
/// its correction in the scan's own frame (`before`⁻¹ ∘ `after`) plus the correction's angle
/// times [`SHIFT_LEVER_M`], metres (0 for none).
fn median_shift_m(
    registered: &[usize],
    before: &[Isometry3<f64>],
    after: &[(i64, Isometry3<f64>)],
) -> f64 {
    let mut shifts_m: Vec<f64> = registered
        .iter()
        .map(|&i| {
            let correction = before[i].inverse() * after[i].1;
            correction.translation.vector.norm() + SHIFT_LEVER_M * correction.rotation.angle()
        })
        .collect();
    if shifts_m.is_empty() {
        return 0.0;
    }
    let middle = shifts_m.len() / 2;
    *shifts_m.select_nth_unstable_by(middle, f64::total_cmp).1
}

/// For each scan that refinement interpolates, the registered scans either side (every
/// `stride`-th scan and the last are registered, and a scan between them is interpolated only
/// where they lie at most `max_gap_s` apart); `None` for the scans registered.
fn refined_neighbours(
    track: &[(i64, Isometry3<f64>)],
    stride: usize,
    max_gap_s: f64,
) -> Vec<Option<(usize, usize)>> {
    let count = track.len();
    (0..count)
        .map(|i| {
            if stride <= 1 || i % stride == 0 || i + 1 == count {
                return None;
            }
            let lo = i - i % stride;
            let hi = (lo + stride).min(count - 1);
            let gap_s = (track[hi].0 - track[lo].0) as f64 * 1e-9;
            (gap_s <= max_gap_s).then_some((lo, hi))
        })
        .collect()
}

/// A scan's points in its sensor frame at `reference_ns`, deskewed with `motion` (the sweep's
/// `sensor_reference ← sensor_later`, and the nanoseconds it spans) when the scan has stamps.
fn deskewed(
    scan: &PointCloud,
    reference_ns: i64,
    motion: Option<(Isometry3<f64>, i64)>,
    cfg: &BuildConfig,
) -> Vec<Vector3<f64>> {
    let origin = Vector3::from(scan.origin);
    let raw: Vec<Vector3<f64>> = scan.xyz.iter().map(|p| to_f64(p) + origin).collect();
    match (&scan.stamp_ns, cfg.odometry.deskew, motion) {
        (Some(stamps), true, Some((motion, motion_ns))) => {
            deskew(&raw, stamps, reference_ns, &motion, motion_ns)
        }
        _ => raw,
    }
}

/// A scan's points from the odometry's least range out to the keyframe radius, deskewed with
/// the sweep's motion as the odometry measured it, in the sensor frame at `reference_ns`:
/// every return, not the odometry's thinned frame, so loop closures see as much detail
/// whatever the odometry's voxel size.
fn near_sensor(
    scan: &PointCloud,
    reference_ns: i64,
    sweep: Option<SweepMotion>,
    cfg: &BuildConfig,
) -> Vec<Vector3<f64>> {
    let range_m = cfg.odometry.min_range_m..=cfg.keyframe_radius_m;
    let mut points = deskewed(scan, reference_ns, sweep, cfg);
    points.retain(|p| range_m.contains(&p.norm()));
    points
}

/// Every scan moved by `track` into voxel grids of `bands.voxel_m`, one band at a time:
/// centroid, mean intensity, majority class; dynamic classes and out-of-range returns left
/// out. The bands put together.
fn merge(
    read: ReadScan,
    track: &[(i64, Isometry3<f64>)],
    sweeps: &[Option<SweepMotion>],
    cfg: &BuildConfig,
    bands: &Bands,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<PointCloud, FormatError> {
    let mut cloud = PointCloud::default();
    merge_bands(
        read,
        track,
        sweeps,
        cfg,
        bands,
        progress,
        &mut |part, predicted| {
            gather(&mut cloud, part, predicted);
            Ok(())
        },
    )?;
    Ok(cloud)
}

/// As [`merge`], each band (but empty ones) handed to `on_band` as it is made, with the
/// voxels the whole map is predicted to hold when it comes in more than one band (else 0).
fn merge_bands(
    read: ReadScan,
    track: &[(i64, Isometry3<f64>)],
    sweeps: &[Option<SweepMotion>],
    cfg: &BuildConfig,
    bands: &Bands,
    progress: &mut dyn FnMut(usize, usize),
    on_band: &mut dyn FnMut(PointCloud, usize) -> Result<(), FormatError>,
) -> Result<(), FormatError> {
    let count = track.len();
    let passes = bands.cuts.len() + 1;
    let predicted = if passes > 1 {
        bands.predicted_voxels
    } else {
        0
    };
    for band in 0..passes {
        let mut grid = VoxelGrid::new(bands.voxel_m);
        // Scans are read, moved and sorted by grid shard a batch at a time in parallel, then
        // added shard by shard in parallel, each shard in walking order (the same grid
        // whatever the thread timing).
        const BATCH: usize = 8;
        for first in (0..count).step_by(BATCH) {
            let moved: Vec<ShardedPoints> = (first..(first + BATCH).min(count))
                .into_par_iter()
                .map(|i| {
                    let in_band = |p: &Vector3<f64>| bands.of(p.x) == band;
                    Ok(prepared(&grid, &read(i)?, track, sweeps, i, cfg, in_band))
                })
                .collect::<Result<_, FormatError>>()?;
            grid.add_prepared(&moved);
            for k in 0..moved.len() {
                progress(band * count + first + k + 1, passes * count);
            }
        }
        let part = grid.into_cloud();
        if !part.is_empty() {
            on_band(part, predicted)?;
        }
    }
    Ok(())
}

/// Puts band `part` into `cloud`: the first band becomes it, with room reserved for the
/// `predicted_voxels` of the whole map (0: none), later ones are appended.
fn gather(cloud: &mut PointCloud, part: PointCloud, predicted_voxels: usize) {
    if !cloud.is_empty() {
        cloud.append(&part);
        return;
    }
    *cloud = part;
    let more = predicted_voxels.saturating_sub(cloud.len());
    cloud.xyz.reserve(more);
    if let Some(v) = cloud.intensity.as_mut() {
        v.reserve(more);
    }
    if let Some(l) = cloud.labels.as_mut() {
        l.ids.reserve(more);
    }
}

/// Bands of the map along x, merged one at a time.
struct Bands {
    voxel_m: f64,
    /// The voxel columns (x index) where each band after the first begins, ascending.
    cuts: Vec<i32>,
    /// Voxels the whole map is predicted to hold.
    predicted_voxels: usize,
}

impl Bands {
    /// The whole map as one band of `voxel_m` voxels.
    #[cfg(test)]
    fn whole(voxel_m: f64) -> Bands {
        Bands {
            voxel_m,
            cuts: Vec::new(),
            predicted_voxels: 0,
        }
    }

    /// The band of a point at `x_m`, by its voxel column (so no voxel is split).
    fn of(&self, x_m: f64) -> usize {
        let column = floor_i32(x_m / self.voxel_m);
        self.cuts.partition_point(|&c| c <= column)
    }
}

/// Bands of about `max_voxels` voxels of `voxel_m`, predicted from `guide` (the map merged
/// before, at `guide_voxel_m`): each of its voxels stands for (guide_voxel_m / voxel_m)^1.75
/// finer ones, between a densely seen surface's square and sparse returns' one to one (the
/// simulated walks' 5 cm maps hold 2.5-2.7 voxels for each of their 10 cm maps' and 9.8-10.9
/// for each of their 20 cm maps', a power of about 1.7; too many is the safe side: at 1.5,
/// the ten-lap walk's 20 cm map predicted too few, and its merge peaked at 563 MB, now 410).
fn plan_bands(guide: &PointCloud, guide_voxel_m: f64, voxel_m: f64, max_voxels: usize) -> Bands {
    let per_guide_voxel = (guide_voxel_m / voxel_m).powf(1.75);
    // The guide's voxels per metre of x, in whole-metre columns of this map's voxels.
    let column_voxels = (1.0 / voxel_m).round().max(1.0) as i32;
    let per_metre: Vec<(i32, f64)> = guide
        .xyz
        .iter()
        .map(|p| floor_i32((guide.origin[0] + p[0] as f64) / voxel_m).div_euclid(column_voxels))
        .fold(std::collections::BTreeMap::new(), |mut m, metre| {
            *m.entry(metre).or_insert(0.0) += per_guide_voxel;
            m
        })
        .into_iter()
        .collect();
    let total: f64 = per_metre.iter().map(|m| m.1).sum();
    let passes = (total / max_voxels.max(1) as f64).ceil().max(1.0) as usize;
    let mut cuts = Vec::new();
    let mut sum = 0.0;
    for &(metre, voxels) in &per_metre {
        if sum >= total * (cuts.len() + 1) as f64 / passes as f64 && cuts.len() + 1 < passes {
            cuts.push(metre * column_voxels);
        }
        sum += voxels;
    }
    Bands {
        voxel_m,
        cuts,
        predicted_voxels: total as usize,
    }
}

/// Voxel size of the survey, metres (at the default 1 m odometry voxels, its frames hold a
/// point per 50 cm voxel).
const SURVEY_VOXEL_M: f64 = 0.5;

/// The map points of scan `i` ([`map_samples`]) that `keep` keeps, made ready for `grid`.
fn prepared(
    grid: &VoxelGrid,
    scan: &PointCloud,
    track: &[(i64, Isometry3<f64>)],
    sweeps: &[Option<SweepMotion>],
    i: usize,
    cfg: &BuildConfig,
    keep: impl Fn(&Vector3<f64>) -> bool,
) -> ShardedPoints {
    grid.prepare(
        map_samples(scan, track, sweeps, i, cfg)
            .filter(|s| keep(&s.point_m))
            .map(|s| (s.point_m, s.intensity, s.class)),
    )
}

/// A map point of one scan.
struct Sample {
    /// Position in the map frame, metres.
    point_m: Vector3<f64>,
    intensity: Option<f32>,
    class: Option<ClassId>,
}

/// Scan `i` deskewed and moved by its pose, without dynamic classes and out-of-range returns.
fn map_samples<'a>(
    scan: &'a PointCloud,
    track: &[(i64, Isometry3<f64>)],
    sweeps: &[Option<SweepMotion>],
    i: usize,
    cfg: &BuildConfig,
) -> impl Iterator<Item = Sample> + 'a {
    let motion = sweep_motion(track, sweeps, i);
    let points = deskewed(scan, track[i].0, motion, cfg);
    let classes = scan.classes();
    let range_m = cfg.odometry.min_range_m..=cfg.odometry.max_range_m;
    let map_from_sensor = track[i].1;
    points.into_iter().enumerate().filter_map(move |(k, p)| {
        let class = classes.as_ref().map(|c| c[k]);
        (range_m.contains(&p.norm()) && !class.is_some_and(|c| c.is_dynamic())).then(|| Sample {
            point_m: (map_from_sensor * Point3::from(p)).coords,
            intensity: scan.intensity.as_ref().map(|v| v[k]),
            class,
        })
    })
}

/// Scans refined at a time, in parallel.
const REFINE_BATCH: usize = 16;

/// The motion over a sweep: `sensor_first ← sensor_last`, and the nanoseconds between.
type SweepMotion = (Isometry3<f64>, i64);

/// The motion over scan `i`'s sweep: the chord to the next scan ([`forward_motion`]) where
/// the next scan follows the sweep closely, and else the odometry's measure of the sweep (a
/// chord over several sweeps' time misses the turns within one: on a walk kept at 2 Hz of
/// 10 Hz sweeps, the refinement moved the scans 3.1 cm rms off their true poses with the
/// chord, 2.2 cm with the measure; at 10 Hz the chord, of refined poses, is the better).
fn sweep_motion(
    track: &[(i64, Isometry3<f64>)],
    sweeps: &[Option<SweepMotion>],
    i: usize,
) -> Option<SweepMotion> {
    let chord = forward_motion(track, i);
    match (sweeps.get(i).copied().flatten(), chord) {
        (Some(measured), Some(c)) if c.1 > 3 * measured.1 / 2 => Some(measured),
        (measured, None) => measured,
        _ => chord,
    }
}

/// The motion over scan `i`'s sweep: towards the next scan (back from the previous one for
/// the last), as (`sensor_i ← sensor_next`, nanoseconds between them).
fn forward_motion(track: &[(i64, Isometry3<f64>)], i: usize) -> Option<SweepMotion> {
    let (a, b) = if i + 1 < track.len() {
        (i, i + 1)
    } else if i > 0 {
        (i - 1, i)
    } else {
        return None;
    };
    Some((track[a].1.inverse() * track[b].1, track[b].0 - track[a].0))
}

/// The scan's reference time: its first point's stamp, or 100 ms per scan index.
fn reference_stamp(scan: &PointCloud, index: usize) -> i64 {
    scan.stamp_ns
        .as_ref()
        .and_then(|s| s.first().copied())
        .unwrap_or(index as i64 * 100_000_000)
}

fn sensor_cloud(points: &[Vector3<f64>]) -> PointCloud {
    PointCloud {
        xyz: points
            .iter()
            .map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect(),
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};

    use super::*;

    /// Scans of a street's ground and two walls, each seen from a sensor 2 m further along x.
    fn street_scans() -> (Vec<PointCloud>, Vec<(i64, Isometry3<f64>)>) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut scans = Vec::new();
        let mut track = Vec::new();
        for i in 0..12 {
            let x0 = 2.0 * i as f64;
            let points: Vec<[f64; 3]> = (0..4000)
                .map(|k| {
                    let (x, y) = (rng.random_range(-15.0..15.0), rng.random_range(-8.0..8.0));
                    match k % 3 {
                        0 => [x, y, -1.5],
                        1 => [x, 8.0, y / 4.0],
                        _ => [x, -8.0, y / 4.0],
                    }
                })
                .collect();
            let mut scan = PointCloud::from_points([0.0; 3], points);
            scan.intensity = Some((0..scan.len()).map(|k| k as f32).collect());
            scans.push(scan);
            track.push((i as i64 * 100_000_000, Isometry3::translation(x0, 0.0, 0.0)));
        }
        (scans, track)
    }

    /// The cloud's points by the voxel of `voxel_m` each lies in: position, intensity.
    fn by_voxel(cloud: &PointCloud, voxel_m: f64) -> Vec<([i32; 3], [f64; 4])> {
        let mut v: Vec<([i32; 3], [f64; 4])> = (0..cloud.len())
            .map(|i| {
                let p = cloud.point(i);
                let intensity = cloud.intensity.as_ref().unwrap()[i] as f64;
                (
                    p.map(|c| floor_i32(c / voxel_m)),
                    [p[0], p[1], p[2], intensity],
                )
            })
            .collect();
        v.sort_unstable_by_key(|e| e.0);
        v
    }

    #[test]
    fn a_rounds_shift_is_measured_in_each_scans_own_frame() {
        // Three scans 100 m from the map's origin, each turned in place by 0.1° and moved
        // 1, 2 and 3 cm along its own x axis: shifts of 2.75, 3.75 and 4.75 cm, median 3.75
        // (in the map frame the turn alone would move each by 17 cm).
        let before: Vec<Isometry3<f64>> = (0..3)
            .map(|k| Isometry3::new(Vector3::new(100.0, 0.0, 0.0), Vector3::z() * k as f64))
            .collect();
        let turn = Isometry3::rotation(Vector3::z() * 0.1f64.to_radians());
        let after: Vec<(i64, Isometry3<f64>)> = before
            .iter()
            .enumerate()
            .map(|(k, b)| {
                let step = Isometry3::translation(0.01 * (k + 1) as f64, 0.0, 0.0);
                (0, b * step * turn)
            })
            .collect();
        let lever_m = SHIFT_LEVER_M * 0.1f64.to_radians();
        let median_m = median_shift_m(&[0, 1, 2], &before, &after);
        assert!((median_m - (0.02 + lever_m)).abs() < 1e-9, "{median_m}");
        assert_eq!(median_shift_m(&[], &before, &after), 0.0);
    }

    #[test]
    fn refinement_interpolates_between_registered_scans_only_where_they_lie_close() {
        // Ten scans at 10 Hz, then a second's gap, then three more.
        let stamps_ms = [
            0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1900, 2000, 2100,
        ];
        let track: Vec<(i64, Isometry3<f64>)> = stamps_ms
            .iter()
            .map(|&ms| (ms * 1_000_000, Isometry3::identity()))
            .collect();
        let between = refined_neighbours(&track, 2, 0.35);
        let expected = [
            None,
            Some((0, 2)),
            None,
            Some((2, 4)),
            None,
            Some((4, 6)),
            None,
            Some((6, 8)),
            None,
            // 8 and 10 lie a second apart: 9 is registered itself.
            None,
            None,
            Some((10, 12)),
            // The last is always registered.
            None,
        ];
        assert_eq!(between, expected);
        assert!(refined_neighbours(&track, 1, 0.35)
            .iter()
            .all(Option::is_none));
    }

    /// The scans `read` reads moved by `track` and merged at `voxel_m` in one band.
    fn merged_at_once(
        read: ReadScan,
        track: &[(i64, Isometry3<f64>)],
        cfg: &BuildConfig,
        voxel_m: f64,
    ) -> PointCloud {
        merge(
            read,
            track,
            &[],
            cfg,
            &Bands::whole(voxel_m),
            &mut |_, _| {},
        )
        .unwrap()
    }

    #[test]
    fn the_map_merged_during_the_odometry_is_the_map_merged_after_it() {
        // Scans handed over one at a time, each merged once the pose after it is known, make
        // the same cloud as the batched merge of all of them: the same voxels, in the same
        // order, with the same contents.
        let (scans, track) = street_scans();
        let read = |i: usize| Ok(scans[i].clone());
        let cfg = BuildConfig::default();
        let voxel_m = cfg.refine_map_voxel_m;
        let after = merged_at_once(&read, &track, &cfg, voxel_m);
        let mut early = EarlyMap {
            grid: Some(VoxelGrid::new(voxel_m)),
            waiting: VecDeque::new(),
        };
        for (i, scan) in scans.iter().enumerate() {
            early.merge_known(&track[..i], &[], &cfg, false);
            early.waiting.push_back((i, scan.clone()));
        }
        assert!(!early.waiting.is_empty(), "the last scans wait for the end");
        early.merge_known(&track, &[], &cfg, true);
        assert!(early.waiting.is_empty());
        let during = early.grid.unwrap().into_cloud();
        assert_eq!(during.xyz, after.xyz);
        assert_eq!(during.intensity, after.intensity);
        assert_eq!(during.origin, after.origin);
        // Past one band's voxels the map is given up.
        let small = BuildConfig {
            merge_band_voxels: after.len() / 2,
            ..BuildConfig::default()
        };
        let mut early = EarlyMap {
            grid: Some(VoxelGrid::new(voxel_m)),
            waiting: scans.iter().cloned().enumerate().collect(),
        };
        early.merge_known(&track, &[], &small, true);
        assert!(early.grid.is_none() && early.waiting.is_empty());
    }

    #[test]
    fn a_map_merged_in_bands_is_the_map_merged_at_once() {
        let (scans, track) = street_scans();
        let read = |i: usize| Ok(scans[i].clone());
        let cfg = BuildConfig::default();
        let voxel_m = 0.1;
        let whole = merged_at_once(&read, &track, &cfg, voxel_m);
        // A coarser map of the same scans predicts the finer one's size along x.
        let guide = merge(&read, &track, &[], &cfg, &Bands::whole(0.2), &mut |_, _| {}).unwrap();
        let bands = plan_bands(&guide, 0.2, voxel_m, whole.len() / 4);
        assert!(bands.cuts.len() >= 3, "{} bands", bands.cuts.len() + 1);
        assert!(bands.cuts.windows(2).all(|w| w[0] < w[1]));
        // Sparse random returns: about one voxel for each of the guide's, predicted 3.4.
        let predicted = bands.predicted_voxels as f64 / whole.len() as f64;
        assert!((1.0..4.0).contains(&predicted), "predicted ×{predicted:.2}");
        let mut sizes = vec![0usize; bands.cuts.len() + 1];
        for i in 0..whole.len() {
            sizes[bands.of(whole.point(i)[0])] += 1;
        }
        assert!(
            sizes.iter().all(|&n| n < whole.len() / 2),
            "band sizes {sizes:?} of {}",
            whole.len()
        );
        let banded = merge(&read, &track, &[], &cfg, &bands, &mut |_, _| {}).unwrap();
        assert_eq!(banded.len(), whole.len());
        // The same voxels with the same contents (each band's cloud is moved onto the first's
        // origin, which rounds the f32 offsets differently).
        let differing = by_voxel(&banded, voxel_m)
            .iter()
            .zip(by_voxel(&whole, voxel_m))
            .filter(|(a, b)| a.0 != b.0 || (0..4).any(|k| (a.1[k] - b.1[k]).abs() > 1e-5))
            .count();
        assert_eq!(differing, 0, "voxels that differ, of {}", whole.len());
    }
}
