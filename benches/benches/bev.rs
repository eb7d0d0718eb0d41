//! Bird's-eye matching benchmarks on real labels (SemanticKITTI 00, in `../shared/data`): the
//! map's label grid from scan 000000, the patch from scan 000001's labelled points seen by a
//! virtual camera (KITTI's P0) at its true pose, as in the real-data test. Timed: the fast
//! search (branch and bound) over ±10 m × 360° at 10 cm / 1°; the source system's exhaustive
//! search at 50 cm / 15° over the same window (the baseline); a tracking window (±1.5 m ×
//! ±4°); and the whole estimate (both passes and the kernel density). Run: `cd benches &&
//! cargo bench --bench bev`.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use priormap_localizer::bev::grid::LabelGrid;
use priormap_localizer::bev::patch::{BevPatch, PatchConfig};
use priormap_localizer::bev::search::{SearchWindow, Searcher};
use priormap_localizer::bev::{localize_bev, BevConfig};
use priormap_localizer::camera::Camera;
use priormap_localizer::estimate::yaw_pitch_roll;
use priormap_localizer::ground::GroundGrid;
use priormap_localizer::render::{render, RenderBuffers, RenderConfig};
use priormap_localizer::scoring_view::{ScoringView, ViewConfig};
use priormap_tests::{kitti_pair, KittiPair};

fn bev(c: &mut Criterion) {
    let root =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/semantickitti_seq00");
    let KittiPair {
        map,
        seen,
        world_from_camera: truth,
        fx_fy_cx_cy: [fx, fy, cx, cy],
    } = match kitti_pair(&root) {
        Ok(pair) => pair,
        Err(e) => {
            eprintln!("skipped: {e}");
            return;
        }
    };
    let camera = Camera::pinhole(1241, 376, fx, fy, cx, cy);
    let view_cfg = ViewConfig {
        base_spacing_m: 0.2,
        ..ViewConfig::default()
    };
    let dense = RenderConfig {
        lod_pixels: 0.0,
        max_splat_px: 12,
        ..RenderConfig::default()
    };
    let mut image = RenderBuffers::default();
    render(
        &ScoringView::new(&seen, &view_cfg),
        &camera,
        &truth,
        &dense,
        &mut image,
    );
    let ground = GroundGrid::new(&map, 1.0);
    let (yaw, pitch, roll) = yaw_pitch_roll(&truth);
    let p = truth.translation.vector;
    let height = p.z - ground.height_at([p.x, p.y]).unwrap_or(p.z - 1.7);
    let lo = [p.x - 35.0, p.y - 35.0];
    let grid = LabelGrid::from_points(&map, &ground, lo, [p.x + 35.0, p.y + 35.0], 0.1, 2.0);
    let searcher = Searcher::new(grid, 8);
    let patch = BevPatch::from_frame(
        &image.class,
        &image.depth_m(&dense),
        &camera,
        pitch,
        roll,
        height,
        &PatchConfig::default(),
    );
    // The prior 5 m and 30° off, as in the real-data test.
    let wide = SearchWindow {
        center_xy_m: [p.x + 3.0, p.y - 4.0],
        half_extent_m: 10.0,
        yaw_center_rad: yaw + 30f64.to_radians(),
        yaw_half_range_rad: std::f64::consts::PI,
        yaw_step_rad: 1f64.to_radians(),
    };
    let coarse = SearchWindow {
        yaw_step_rad: 15f64.to_radians(),
        ..wide
    };
    let tracking = SearchWindow {
        center_xy_m: [p.x + 0.4, p.y - 0.3],
        half_extent_m: 1.5,
        yaw_center_rad: yaw + 2f64.to_radians(),
        yaw_half_range_rad: 4f64.to_radians(),
        yaw_step_rad: 1f64.to_radians(),
    };
    let mut group = c.benchmark_group("bev");
    group.sample_size(10);
    group.bench_function("fast search ±10 m × 360° at 10 cm / 1°", |b| {
        b.iter(|| searcher.fast(&patch, &wide, None))
    });
    group.bench_function(
        "exhaustive ±10 m × 360° at 50 cm / 15° (baseline)",
        |b| b.iter(|| searcher.exhaustive(&patch, &coarse, 5)),
    );
    group.bench_function(
        "estimate ±10 m × 360° (both passes, kernel density)",
        |b| b.iter(|| localize_bev(&searcher, &patch, &wide, &BevConfig::default())),
    );
    group.bench_function("tracking window ±1.5 m × ±4° at 10 cm / 1°", |b| {
        b.iter(|| searcher.fast(&patch, &tracking, None))
    });
    group.finish();
}

criterion_group!(benches, bev);
criterion_main!(benches);
