//! Particle localization on real geometry and real labels (SemanticKITTI sequence 00): the
//! map is scan 000000 with its true pose; the segmentation is scan 000001's own labelled points
//! seen through a virtual camera (KITTI's P0 intrinsics) at scan 000001's true camera pose;
//! the camera is localized from a prior 3 m and 20° off by particles, and 5 m and 30° off by
//! bird's-eye matching. Two different scans, so the map and the image share no points.

use priormap_localizer::bev::grid::LabelGrid;
use priormap_localizer::bev::patch::{BevPatch, PatchConfig};
use priormap_localizer::bev::search::{SearchWindow, Searcher};
use priormap_localizer::bev::{localize_bev, BevConfig};
use priormap_localizer::camera::Camera;
use priormap_localizer::estimate::{yaw_pitch_roll, Status};
use priormap_localizer::ground::GroundGrid;
use priormap_localizer::particles::{localize, ParticleConfig, Prior};
use priormap_localizer::render::{render, RenderBuffers, RenderConfig};
use priormap_localizer::score::Segmentation;
use priormap_localizer::scoring_view::{ScoringView, ViewConfig};
use priormap_tests::{kitti_pair, shared_data, KittiPair};

#[test]
fn a_camera_at_semantickitti_scan_1_is_found_in_the_map_of_scan_0() {
    let Some(root) = shared_data("semantickitti_seq00") else {
        return;
    };
    let KittiPair {
        map,
        seen,
        world_from_camera: truth,
        fx_fy_cx_cy: [fx, fy, cx, cy],
    } = kitti_pair(&root).expect("SemanticKITTI 00 readable");
    // LiDAR rings are sparse: points stand for 20 cm and more of surface.
    let view_cfg = ViewConfig {
        base_spacing_m: 0.2,
        ..ViewConfig::default()
    };
    let view = ScoringView::new(&map, &view_cfg);
    let ground = GroundGrid::new(&map, 1.0);
    // The virtual camera: KITTI's P0 at full size, 1241 × 376.
    let camera = Camera::pinhole(1241, 376, fx, fy, cx, cy);
    let mut image = RenderBuffers::default();
    let seen_view = ScoringView::new(&seen, &view_cfg);
    let dense = RenderConfig {
        lod_pixels: 0.0,
        max_splat_px: 12,
        ..RenderConfig::default()
    };
    render(&seen_view, &camera, &truth, &dense, &mut image);
    let seg = Segmentation::new(camera.width, camera.height, image.class.clone()).unwrap();
    let (yaw, pitch, roll) = yaw_pitch_roll(&truth);
    let p = truth.translation.vector;
    let height = p.z - ground.height_at([p.x, p.y]).unwrap();
    let mut sure = 0;
    for (k, (bearing_deg, dyaw_deg)) in [(0.0, 20.0), (120.0, -20.0), (240.0, 20.0)]
        .into_iter()
        .enumerate()
    {
        let b = f64::to_radians(bearing_deg);
        let prior = Prior {
            xy_m: [p.x + 3.0 * b.cos(), p.y + 3.0 * b.sin()],
            sigma_xy_m: 3.0,
            yaw_rad: yaw + f64::to_radians(dyaw_deg),
            sigma_yaw_rad: 20f64.to_radians(),
            pitch_rad: pitch,
            roll_rad: roll,
            sigma_tilt_rad: 1f64.to_radians(),
            camera_height_m: height,
            sigma_height_m: 0.05,
        };
        let cfg = ParticleConfig {
            seed: k as u64,
            ..ParticleConfig::default()
        };
        let est = localize(&view, &ground, &camera, &seg, &prior, &cfg);
        let d = est.map_from_camera.inverse() * truth;
        let (m, deg) = (d.translation.vector.norm(), d.rotation.angle().to_degrees());
        println!(
            "prior at {bearing_deg}°, yaw {dyaw_deg:+}°: {m:.3} m, {deg:.2}°, {} (score {:.3}, runner-up {:.3})",
            est.status.name(),
            est.score,
            est.runner_up_score
        );
        assert!(m < 0.3 && deg < 2.0, "{m:.3} m, {deg:.2}°");
        // Each answer found (never `no_signal`), and most of them sure. (With the last
        // rounds at half resolution, the prior at 240° lands 22 cm off, closer than the 26 cm
        // of the last rounds at a quarter, but a pose 30 cm from it scores within 0.026 of
        // the best, so the neighbourhood check calls it `ambiguous`.)
        assert_ne!(est.status, Status::NoSignal);
        sure += usize::from(est.status == Status::Ok);
    }
    assert!(sure >= 2, "{sure} of 3 ok");
    // Bird's-eye matching of the same view (its depth from the same rendering): the map's
    // label grid from scan 0, the patch from scan 1's view, a prior 5 m and 30° off.
    let grid = LabelGrid::from_points(
        &map,
        &ground,
        [p.x - 35.0, p.y - 35.0],
        [p.x + 35.0, p.y + 35.0],
        0.1,
        2.0,
    );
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
    let window = SearchWindow {
        center_xy_m: [p.x + 5.0 * 0.6, p.y - 5.0 * 0.8],
        half_extent_m: 10.0,
        yaw_center_rad: yaw + 30f64.to_radians(),
        yaw_half_range_rad: std::f64::consts::PI,
        yaw_step_rad: 1f64.to_radians(),
    };
    let est = localize_bev(&searcher, &patch, &window, &BevConfig::default());
    let m = ((est.xy_m[0] - p.x).powi(2) + (est.xy_m[1] - p.y).powi(2)).sqrt();
    let deg = ((est.yaw_rad - yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI)
        .to_degrees();
    println!(
        "bird's-eye: {m:.3} m, {deg:.2}°, {} ({} cells, score {:.3})",
        est.status.name(),
        patch.cells.len(),
        est.score
    );
    assert!(
        m < 0.3 && deg.abs() < 2.0,
        "bird's-eye: {m:.3} m, {deg:.2}°"
    );
    assert_eq!(est.status, Status::Ok);
}
