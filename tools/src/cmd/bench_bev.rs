//! `priormap bench bev`: bird's-eye matching on a simulated intersection.
//!
//! The map's label grid comes from the scene's truth mesh sampled with labels; each query is a
//! simulated frame (segmentation with 10% mistakes, true depth, pedestrians and cars) with a
//! prior 5 m and 30° off. Timed per query: the fast search (branch and bound) over ±10 m × 360°
//! at 10 cm / 1° with a 23 m patch (of which `fast_search_prepare_ms` turns the patch to every
//! yaw); the whole estimate (the search, the plausible poses, the
//! kernel density); and, as the baseline of the same run, the source system's exhaustive
//! search at 50 cm / 15° over the same window. `agrees_with_exhaustive` checks the fast search
//! against exhaustive search at the fine grid (10 cm, 1°, the whole patch); that search is too
//! slow for the full window, so both run over ±1 m × 360° around the true position.
//! `tracking_update_ms` is the median time of one tracking update over 10 s of the walk.

use std::time::Instant;

use anyhow::{bail, Result};
use priormap_localizer::bev::grid::LabelGrid;
use priormap_localizer::bev::patch::{BevPatch, PatchConfig};
use priormap_localizer::bev::search::{SearchWindow, Searcher};
use priormap_localizer::bev::{localize_bev, BevConfig};
use priormap_localizer::estimate::yaw_pitch_roll;
use priormap_localizer::ground::GroundGrid;
use serde_json::{json, Value};

use crate::sim::map_points::sample_mesh;
use crate::sim::params::SceneParams;
use crate::sim::queries::{queries, QueryConfig};
use crate::sim::scene::Scene;
use crate::sim::session::CAMERA_HEIGHT_M;

/// Runs the benchmark on `preset` with `count` queries drawn as `query_cfg` says; returns the
/// JSON report.
pub fn run(preset: &str, count: usize, query_cfg: &QueryConfig) -> Result<Value> {
    let Some(params) = SceneParams::preset(preset) else {
        bail!("unknown preset {preset:?}");
    };
    let scene = Scene::new(params);
    let cloud = sample_mesh(&scene.mesh, 0.07, 1);
    let ground = GroundGrid::new(&cloud, 1.0);
    let e = scene.params.extent_m;
    let patch_cfg = PatchConfig::default();
    let t = Instant::now();
    let grid = LabelGrid::from_points(
        &cloud,
        &ground,
        [-e, -e],
        [e, e],
        patch_cfg.cell_m,
        patch_cfg.max_height_m,
    );
    let searcher = Searcher::new(grid, 8);
    let grid_build_s = t.elapsed().as_secs_f64();
    let bev = BevConfig::default();
    let mut rows = Vec::new();
    let (mut fast_ms, mut estimate_ms, mut coarse_ms, mut agree) =
        (Vec::new(), Vec::new(), Vec::new(), true);
    let mut prepare_all_ms = Vec::new();
    for q in queries(&scene, count.max(1), query_cfg) {
        let patch = BevPatch::from_frame(
            &q.labels,
            &q.depth_m,
            &q.camera,
            q.prior.pitch_rad,
            q.prior.roll_rad,
            CAMERA_HEIGHT_M,
            &patch_cfg,
        );
        let window = SearchWindow {
            center_xy_m: q.prior.xy_m,
            half_extent_m: 10.0,
            yaw_center_rad: q.prior.yaw_rad,
            yaw_half_range_rad: std::f64::consts::PI,
            yaw_step_rad: 1f64.to_radians(),
        };
        if patch.cells.len() < bev.min_cells {
            rows.push(
                json!({"t_s": q.t_s, "patch_cells": patch.cells.len(), "status": "no_signal"}),
            );
            continue;
        }
        let t = Instant::now();
        let prepared = searcher.prepare(&patch, &window);
        let prepare_ms = t.elapsed().as_secs_f64() * 1e3;
        let fast = searcher.fast_prepared(&prepared, None);
        fast_ms.push(t.elapsed().as_secs_f64() * 1e3);
        prepare_all_ms.push(prepare_ms);
        let t = Instant::now();
        let est = localize_bev(&searcher, &patch, &window, &bev);
        estimate_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let coarse = SearchWindow {
            yaw_step_rad: 15f64.to_radians(),
            ..window
        };
        let t = Instant::now();
        let baseline = searcher.exhaustive(&patch, &coarse, 5);
        coarse_ms.push(t.elapsed().as_secs_f64() * 1e3);
        // The agreement check at the fine grid (10 cm, 1°) with the whole patch, over the
        // ±1 m around the true position that exhaustive search can afford.
        let truth_xy = q.map_from_camera.translation.vector;
        let small = SearchWindow {
            center_xy_m: [truth_xy.x, truth_xy.y],
            half_extent_m: 1.0,
            ..window
        };
        let (e_best, f_best) = (
            searcher.exhaustive(&patch, &small, 1).first().copied(),
            searcher.fast(&patch, &small, None).matches.first().copied(),
        );
        let same = match (e_best, f_best) {
            (Some(a), Some(b)) => a == b || (a.score - b.score).abs() < 1e-12,
            (None, None) => true,
            _ => false,
        };
        agree &= same;
        let truth = q.map_from_camera.translation.vector;
        let (yaw, _, _) = yaw_pitch_roll(&q.map_from_camera);
        let err = |xy: [f64; 2]| ((xy[0] - truth.x).powi(2) + (xy[1] - truth.y).powi(2)).sqrt();
        let yaw_err = |y: f64| {
            ((y - yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI)
                .to_degrees()
        };
        rows.push(json!({
            "t_s": q.t_s,
            "patch_cells": patch.cells.len(),
            "status": est.status.name(),
            "error_m": err(est.xy_m),
            "yaw_error_deg": yaw_err(est.yaw_rad),
            "score": est.score,
            "nodes": fast.nodes,
            "fast_search_ms": fast_ms.last(),
            "prepare_ms": prepare_ms,
            "baseline_error_m": baseline.first().map(|b| err(b.xy_m)),
            "baseline_yaw_error_deg": baseline.first().map(|b| yaw_err(b.yaw_rad)),
            "agrees_with_exhaustive": same,
        }));
    }
    let track_ms = tracking_update_ms(&scene, &searcher, &patch_cfg, &bev);
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let prepare_ms = median(&mut prepare_all_ms);
    let (f, es, c) = (
        median(&mut fast_ms),
        median(&mut estimate_ms),
        median(&mut coarse_ms),
    );
    Ok(json!({
        "benchmark": "bev",
        "preset": preset,
        "grid_cells": searcher.grid().width * searcher.grid().height,
        "grid_build_s": grid_build_s,
        "threads": rayon::current_num_threads(),
        "window": "±10 m × 360° at 10 cm / 1°, 23 m patch",
        "fast_search_ms": f,
        "fast_search_prepare_ms": prepare_ms,
        "estimate_ms": es,
        "exhaustive_coarse_ms": c,
        "speedup_vs_exhaustive_coarse": c / f.max(1e-9),
        "agrees_with_exhaustive": agree,
        "tracking_update_ms": track_ms,
        "peak_rss_bytes": crate::memory::peak_rss_bytes(),
        "queries": rows,
    }))
}

/// The median time of one tracking update (narrow search, fusion) over 10 s of the walk at
/// 4 frames a second, the frames rendered beforehand; the first frame's relocalization not
/// counted.
fn tracking_update_ms(
    scene: &Scene,
    searcher: &Searcher,
    patch_cfg: &PatchConfig,
    bev: &BevConfig,
) -> f64 {
    use priormap_localizer::bev::track::{FrameInput, TrackConfig, Tracker};
    use rand::SeedableRng;
    let walk = crate::sim::session::pedestrian_walk(scene, 20.0);
    let session = crate::sim::session::SessionConfig::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let camera = crate::sim::camera::D435I_848X480;
    let mut tracker = Tracker::new();
    let mut times = Vec::new();
    let mut last_yaw = None;
    for f in 0..40 {
        let t = f as f64 / 4.0;
        let frame =
            crate::sim::session::segmented_frame(scene, &session, &walk, &camera, t, &mut rng);
        let (yaw, pitch, roll) = yaw_pitch_roll(&frame.map_from_camera);
        let patch = BevPatch::from_frame(
            &frame.labels,
            &frame.rendering.depth_m,
            &camera,
            pitch,
            roll,
            CAMERA_HEIGHT_M,
            patch_cfg,
        );
        let p = frame.map_from_camera.translation.vector;
        // The gyro's yaw change from the truth (its noise does not change the time).
        let input = FrameInput {
            stamp_s: t,
            gyro_yaw_delta_rad: last_yaw.map_or(0.0, |l: f64| yaw - l),
            gps: Some(([p.x + 2.0, p.y - 1.5], 2.5)),
            compass_yaw_rad: Some(yaw + 0.3),
            walking: Some(true),
        };
        last_yaw = Some(yaw);
        let start = Instant::now();
        tracker.update(searcher, &patch, &input, &TrackConfig::default(), bev);
        if f > 0 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}
