//! `priormap bench particles`: particle scores per second on a simulated intersection.
//!
//! The map is the scene's truth mesh sampled with labels (over a million points); queries are
//! simulated frames along the pedestrian's walk (848 × 480 segmentation with 10% mistakes and
//! occluders) with priors 5 m and 30° off. Each query is localized with the default search;
//! the particles it scored over its wall time give the throughput, and the wall time per
//! query the latency (`search_ms_per_query`). Stage times (cull, project, score) are measured
//! one particle at a time on one thread, at the last rounds' resolution, the early rounds'
//! (`stages_one_thread_coarse`) and the middle rounds' (`stages_one_thread_mid`). The baseline,
//! timed in the same run, is how the source system rendered: every point of the frustum, no
//! level of detail, at the segmentation's full resolution. With `--backend gpu` the searches
//! run on the GPU and again on the CPU in the same run: the ratio, and whether the estimates
//! are the same. Each estimate is also refined on its frame's depth image (`with_depth`: the
//! same tallies, the fit per query and its time; depth with a D435's noise unless
//! `--depth-noise-per-m2 0`); that time is not in `particle_scores_per_s`.

use std::time::Instant;

use anyhow::{bail, Result};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use priormap_localizer::camera::Camera;
use priormap_localizer::depth_fit::DepthFitConfig;
use priormap_localizer::estimate::{angle_diff, yaw_pitch_roll, Status};
use priormap_localizer::ground::GroundGrid;
use priormap_localizer::particles::{refine_on_depth, ParticleConfig, ParticleEstimate};
use priormap_localizer::render::{cull, draw, RenderBuffers, RenderConfig};
use priormap_localizer::score::{confusion, Segmentation};
use priormap_localizer::scoring_view::{ScoringView, ViewConfig};
use serde_json::{json, Value};

use crate::scoring::{Backend, Scoring, ViewScorer};
use crate::sim::map_points::sample_mesh;
use crate::sim::params::SceneParams;
use crate::sim::queries::{queries, Query, QueryConfig};
use crate::sim::scene::Scene;
use priormap_localizer::scorer::ParticleScorer;

/// Spacing of the sampled map, metres.
const MAP_SPACING_M: f64 = 0.07;

/// Runs the benchmark on `preset` with `count` queries drawn as `query_cfg` says, scoring on
/// `backend`, ground and walls drawn as patches where `patches`; returns the JSON report. On a GPU the same searches also run on the CPU, for
/// the ratio.
pub fn run(
    preset: &str,
    count: usize,
    backend: Backend,
    query_cfg: &QueryConfig,
    patches: bool,
) -> Result<Value> {
    let Some(params) = SceneParams::preset(preset) else {
        bail!("unknown preset {preset:?}");
    };
    let scene = Scene::new(params);
    let cloud = sample_mesh(&scene.mesh, MAP_SPACING_M, 1);
    let t = Instant::now();
    let view = ScoringView::new(&cloud, &ViewConfig::default());
    let view_build_s = t.elapsed().as_secs_f64();
    let ground = GroundGrid::new(&cloud, 1.0);
    let mut cfg = ParticleConfig::default();
    cfg.render.patches = patches;
    let queries = queries(&scene, count.max(1), query_cfg);
    // 1. Whole searches, all cores (or the GPU).
    let scoring = backend.open()?;
    let scorer = scoring.scorer(&view)?;
    let searched = searches(&scorer, &ground, &queries, &cfg)?;
    let on_cpu = if matches!(scoring, Scoring::Cpu) {
        None
    } else {
        let cpu = Scoring::Cpu;
        Some(searches(&cpu.scorer(&view)?, &ground, &queries, &cfg)?)
    };
    // 2. The same estimates refined on each frame's depth image.
    let fit_cfg = DepthFitConfig::default();
    let t = Instant::now();
    let mut refined = Vec::new();
    for (q, e) in queries.iter().zip(&searched.estimates) {
        refined.push(refine_on_depth(
            &scorer,
            &view,
            &q.camera,
            &q.segmentation,
            &q.depth_m,
            e.clone(),
            &cfg,
            &fit_cfg,
        )?);
    }
    let depth_fit_ms = t.elapsed().as_secs_f64() * 1e3 / queries.len() as f64;
    let depth_estimates: Vec<ParticleEstimate> =
        refined.iter().map(|r| r.estimate.clone()).collect();
    let with_depth = tally(&queries, &depth_estimates);
    let mut depth_results = Vec::new();
    for ((q, r), e) in queries.iter().zip(&refined).zip(&depth_estimates) {
        let (error_m, error_deg) = errors(q, e);
        depth_results.push(json!({
            "t_s": q.t_s,
            "status": e.status.name(),
            "error_m": error_m,
            "error_deg": error_deg,
            "applied": r.applied,
            "fit_converged": r.fit.converged,
            "fit_well_posed": r.fit.well_posed,
            "fit_inliers": r.fit.inliers,
            "fit_points": r.fit.points,
            "fit_constraint": r.fit.constraint,
            "fit_score": r.fit_score,
        }));
    }
    let particles_only = tally(&queries, &searched.estimates);
    let mut results = Vec::new();
    for (q, e) in queries.iter().zip(&searched.estimates) {
        let (error_m, error_deg) = errors(q, e);
        // The position error along the true viewing direction (level) and across it.
        let offset = e.map_from_camera.translation.vector - q.map_from_camera.translation.vector;
        let ahead = (q.map_from_camera.rotation * Vector3::z()).xy().normalize();
        let along_m = offset.xy().dot(&ahead);
        let across_m = offset.x * -ahead.y + offset.y * ahead.x;
        let (yaw, pitch, roll) = yaw_pitch_roll(&e.map_from_camera);
        let (true_yaw, true_pitch, true_roll) = yaw_pitch_roll(&q.map_from_camera);
        let angle_errors_deg = [
            angle_diff(yaw, true_yaw),
            angle_diff(pitch, true_pitch),
            angle_diff(roll, true_roll),
        ]
        .map(f64::to_degrees);
        let score_at = |pose: &nalgebra::Isometry3<f64>| {
            let cam = q.camera.scaled(cfg.scoring_scale);
            let seg = q.segmentation.downsampled(cam.width, cam.height);
            let mut b = RenderBuffers::default();
            priormap_localizer::render::render(&view, &cam, pose, &cfg.render, &mut b);
            confusion(&seg.class, &b.class).miou(None, cfg.min_class_share)
        };
        results.push(json!({
            "truth_score": score_at(&q.map_from_camera),
            "sigma_xy_m": e.covariance.fixed_view::<2, 2>(0, 0).symmetric_eigenvalues().max().max(0.0).sqrt(),
            "sigma_yaw_deg": e.covariance[(3, 3)].max(0.0).sqrt().to_degrees(),
            "runner_up": e.runner_up_score,
            "neighbour_score": e.neighbour_score,
            "best_score": score_at(&e.best.map_from_camera()),
            "t_s": q.t_s,
            "status": e.status.name(),
            "error_m": error_m,
            "error_deg": error_deg,
            "error_ahead_m": along_m,
            "error_left_m": across_m,
            "error_yaw_pitch_roll_deg": angle_errors_deg,
            "score": e.score,
        }));
    }
    let (scored, search_s) = (searched.particles, searched.seconds);
    // 2. Stage times, and the baseline, one thread.
    let stages = stage_times(&view, &queries, &cfg.render, cfg.scoring_scale, 200);
    let coarse_render = RenderConfig {
        lod_pixels: cfg.coarse_lod_pixels as f32,
        ..cfg.render
    };
    let coarse_stages = stage_times(&view, &queries, &coarse_render, cfg.coarse_scale, 200);
    let mid_stages = stage_times(&view, &queries, &coarse_render, cfg.mid_scale, 200);
    let full = RenderConfig {
        lod_pixels: 0.0,
        ..cfg.render
    };
    let baseline = stage_times(&view, &queries, &full, 1.0, 10);
    let per_s = scored as f64 / search_s.max(1e-9);
    let versus_cpu = on_cpu.map(|cpu| {
        let same = cpu
            .estimates
            .iter()
            .zip(&searched.estimates)
            .filter(|(a, b)| a.best == b.best && a.map_from_camera == b.map_from_camera)
            .count();
        let cpu_per_s = cpu.particles as f64 / cpu.seconds.max(1e-9);
        json!({
            "cpu_particle_scores_per_s": cpu_per_s,
            "speedup_vs_cpu": per_s / cpu_per_s.max(1e-9),
            "same_estimates_as_cpu": same,
        })
    });
    Ok(json!({
        "benchmark": "particles",
        "preset": preset,
        "patches": patches,
        "seg_error_rate": query_cfg.seg_error_rate,
        "depth_noise_per_m2": query_cfg.depth_noise_per_m2,
        "backend": scorer.name(),
        "versus_cpu_same_run": versus_cpu,
        "map_points": cloud.len(),
        "view_points": view.len(),
        "view_patches": view.patches.len(),
        "view_points_in_patches": view.patched_points(),
        "view_bytes": view.bytes(),
        "view_build_s": view_build_s,
        "threads": rayon::current_num_threads(),
        "particles_scored": scored,
        "search_s": search_s,
        "search_ms_per_query": search_s * 1e3 / queries.len() as f64,
        "particle_scores_per_s": per_s,
        "stages_one_thread": stages,
        "stages_one_thread_coarse": coarse_stages,
        "stages_one_thread_mid": mid_stages,
        "baseline_full_resolution_no_lod_one_thread": baseline,
        "speedup_vs_baseline_one_thread": baseline["particle_us"].as_f64().unwrap_or(0.0)
            / stages["particle_us"].as_f64().unwrap_or(f64::INFINITY),
        "peak_rss_bytes": crate::memory::peak_rss_bytes(),
        "within_30cm_3deg": particles_only.within,
        "ok_over_1m": particles_only.ok_over_1m,
        "ok_share": particles_only.ok,
        "ok_and_within_30cm_3deg": particles_only.ok_within,
        "ok_off_over_30cm_3deg": particles_only.ok_off,
        "with_depth": {
            "within_30cm_3deg": with_depth.within,
            "ok_over_1m": with_depth.ok_over_1m,
            "ok_share": with_depth.ok,
            "ok_and_within_30cm_3deg": with_depth.ok_within,
            "ok_off_over_30cm_3deg": with_depth.ok_off,
            "median_error_m": with_depth.median_error_m,
            "depth_fit_ms": depth_fit_ms,
            "queries": depth_results,
        },
        "median_error_m": particles_only.median_error_m,
        "queries": results,
    }))
}

/// How a list of estimates fared against the queries' truth.
struct Tally {
    /// Share within 30 cm and 3°.
    within: f64,
    /// Share `ok`.
    ok: f64,
    /// Share `ok` and within 30 cm and 3°.
    ok_within: f64,
    /// `ok` answers off by more than 30 cm or 3°.
    ok_off: usize,
    /// `ok` answers off by more than 1 m.
    ok_over_1m: usize,
    /// Median position error, metres.
    median_error_m: f64,
}

/// The position and rotation errors of `e` against `q`'s truth: metres, degrees.
fn errors(q: &Query, e: &ParticleEstimate) -> (f64, f64) {
    let d = e.map_from_camera.inverse() * q.map_from_camera;
    (d.translation.vector.norm(), d.rotation.angle().to_degrees())
}

fn tally(queries: &[Query], estimates: &[ParticleEstimate]) -> Tally {
    let n = queries.len().max(1) as f64;
    let (mut within, mut ok, mut ok_within, mut ok_over_1m) = (0, 0, 0, 0);
    let mut errors_m = Vec::new();
    for (q, e) in queries.iter().zip(estimates) {
        let (m, deg) = errors(q, e);
        let right = m <= 0.3 && deg <= 3.0;
        let is_ok = e.status == Status::Ok;
        within += usize::from(right);
        ok += usize::from(is_ok);
        ok_within += usize::from(right && is_ok);
        ok_over_1m += usize::from(m > 1.0 && is_ok);
        errors_m.push(m);
    }
    errors_m.sort_by(f64::total_cmp);
    Tally {
        within: within as f64 / n,
        ok: ok as f64 / n,
        ok_within: ok_within as f64 / n,
        ok_off: ok - ok_within,
        ok_over_1m,
        median_error_m: errors_m.get(errors_m.len() / 2).copied().unwrap_or(0.0),
    }
}

/// The estimates of whole searches, the particles they scored and their wall time.
struct Searches {
    estimates: Vec<ParticleEstimate>,
    particles: usize,
    seconds: f64,
}

/// Localizes every query with `scorer`.
fn searches(
    scorer: &ViewScorer,
    ground: &GroundGrid,
    queries: &[Query],
    cfg: &ParticleConfig,
) -> Result<Searches> {
    let mut out = Searches {
        estimates: Vec::new(),
        particles: 0,
        seconds: 0.0,
    };
    for q in queries {
        let t = Instant::now();
        let e = scorer.localize(ground, &q.camera, &q.segmentation, &q.prior, cfg)?;
        out.seconds += t.elapsed().as_secs_f64();
        out.particles += e.particles_scored;
        out.estimates.push(e);
    }
    Ok(out)
}

/// Mean microseconds per particle of each stage, over `per_query` particles around each
/// query's truth (the spread of the search's middle rounds).
fn stage_times(
    view: &ScoringView,
    queries: &[Query],
    render: &RenderConfig,
    scale: f64,
    per_query: usize,
) -> Value {
    let (mut cull_s, mut draw_s, mut score_s, mut points, mut n) = (0.0, 0.0, 0.0, 0usize, 0);
    let (mut iterated, mut splat_pixels) = (0usize, 0usize);
    let (mut patches, mut patch_pixels) = (0usize, 0usize);
    let runs_len = |r: &[priormap_localizer::render::Draw]| {
        r.iter().map(|d| (d.end - d.start) as usize).sum::<usize>()
    };
    let mut buffers = RenderBuffers::default();
    let mut pixels = 0;
    for q in queries {
        let camera: Camera = q.camera.scaled(scale);
        pixels = (camera.width * camera.height) as usize;
        let seg: Segmentation = q.segmentation.downsampled(camera.width, camera.height);
        for k in 0..per_query {
            let a = k as f64 * 2.399;
            let offset = Vector3::new(0.3 * a.cos(), 0.3 * a.sin(), 0.0) * (k % 5) as f64;
            let turn = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.01 * (k % 7) as f64);
            let pose = Translation3::from(offset) * q.map_from_camera * turn;
            let t = Instant::now();
            cull(view, &camera, &pose, render, &mut buffers.runs);
            let t1 = Instant::now();
            let runs = std::mem::take(&mut buffers.runs);
            draw(view, &camera, &pose, render, &runs, &mut buffers);
            buffers.runs = runs;
            let t2 = Instant::now();
            let score = confusion(&seg.class, &buffers.class).miou(None, 0.005);
            let t3 = Instant::now();
            std::hint::black_box(score);
            cull_s += (t1 - t).as_secs_f64();
            draw_s += (t2 - t1).as_secs_f64();
            score_s += (t3 - t2).as_secs_f64();
            points += buffers.points_drawn;
            iterated += runs_len(&buffers.runs);
            splat_pixels += buffers.splat_pixels;
            patches += buffers.patches_drawn;
            patch_pixels += buffers.patch_pixels;
            n += 1;
        }
    }
    let us = |s: f64| s * 1e6 / n.max(1) as f64;
    json!({
        "particles": n,
        "iterated_per_particle": iterated as f64 / n.max(1) as f64,
        "cull_us": us(cull_s),
        "project_us": us(draw_s),
        "score_us": us(score_s),
        "particle_us": us(cull_s + draw_s + score_s),
        "points_per_particle": points as f64 / n.max(1) as f64,
        "overdraw": splat_pixels as f64 / (n.max(1) * pixels.max(1)) as f64,
        "patches_per_particle": patches as f64 / n.max(1) as f64,
        "patch_overdraw": patch_pixels as f64 / (n.max(1) * pixels.max(1)) as f64,
    })
}
