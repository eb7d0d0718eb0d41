//! The depth fit on the synthetic street: a depth image ray-traced from a known pose (with a
//! car in front of the camera that the map does not hold) aligned to the map from starts off
//! the truth in every direction, and a view of a blank wall that must not be trusted.

use nalgebra::{Isometry3, Vector3};
use priormap_formats::{ClassId, PointCloud};
use priormap_localizer::depth_fit::{fit_depth, DepthFitConfig};
use priormap_localizer::estimate::{map_from_camera, yaw_pitch_roll, Status};
use priormap_localizer::ground::GroundGrid;
use priormap_localizer::particles::{localize, refine_on_depth, ParticleConfig};
use priormap_localizer::score::Segmentation;
use priormap_localizer::scorer::CpuScorer;
use priormap_localizer::scoring_view::{ScoringView, ViewConfig};
use rand::{RngExt, SeedableRng};

use super::particles::{camera, prior_off, street, trace_hit};

/// A kiosk on the sidewalk ahead of the camera (the street's own faces all face along y, so
/// nothing else pins a position along x): its box, metres.
const KIOSK: ([f64; 3], [f64; 3]) = ([8.0, 5.0, 0.15], [9.0, 6.0, 2.5]);

/// The street with the kiosk's faces sampled every 10 cm.
fn street_with_kiosk() -> PointCloud {
    let mut cloud = street();
    let (lo, hi) = KIOSK;
    let steps = |a: f64, b: f64| {
        let n = ((b - a) / 0.1).round() as usize;
        (0..=n).map(move |k| a + (b - a) * k as f64 / n as f64)
    };
    let mut put = |p: [f64; 3]| {
        cloud.xyz.push(p.map(|v| v as f32));
        if let Some(labels) = cloud.labels.as_mut() {
            labels.ids.push(ClassId::STREET_FURNITURE.0 as u32);
        }
    };
    for z in steps(lo[2], hi[2]) {
        for x in steps(lo[0], hi[0]) {
            put([x, lo[1], z]);
            put([x, hi[1], z]);
        }
        for y in steps(lo[1], hi[1]) {
            put([lo[0], y, z]);
            put([hi[0], y, z]);
        }
    }
    cloud
}

/// Where a ray from `o` along `d` enters the kiosk's box, if it does, metres.
fn kiosk_hit(o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let (lo, hi) = KIOSK;
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// The segmentation and depth (metres along the optical axis) the camera at `pose` sees:
/// the street and the kiosk ray-traced per pixel, a car's box (2 m ahead) in the lower
/// middle.
fn frame(pose: &Isometry3<f64>) -> (Segmentation, Vec<f32>) {
    let cam = camera();
    let o = pose.translation.vector;
    let (mut class, mut depth) = (Vec::new(), Vec::new());
    for k in 0..cam.width * cam.height {
        let (u, v) = (k % cam.width, k / cam.width);
        let ray = cam.unproject(u as f64, v as f64);
        if (300..500).contains(&u) && (330..480).contains(&v) {
            class.push(ClassId::CAR.0);
            depth.push(2.0);
            continue;
        }
        let d = pose.rotation * ray;
        let (mut t, mut c) = trace_hit(&o, &d);
        if let Some(k) = kiosk_hit(&o, &d).filter(|&k| k < t) {
            (t, c) = (k, ClassId::STREET_FURNITURE);
        }
        class.push(c.0);
        depth.push((t * ray.z) as f32);
    }
    (
        Segmentation::new(cam.width, cam.height, class).unwrap(),
        depth,
    )
}

/// `pose` moved `ahead_m` along its level viewing direction and `left_m` across it, turned
/// by `dyaw_deg` and tilted by `dpitch_deg`.
fn off(
    pose: &Isometry3<f64>,
    ahead_m: f64,
    left_m: f64,
    dyaw_deg: f64,
    dpitch_deg: f64,
) -> Isometry3<f64> {
    let (yaw, pitch, roll) = yaw_pitch_roll(pose);
    let (c, s) = (yaw.cos(), yaw.sin());
    let p = pose.translation.vector
        + Vector3::new(c * ahead_m - s * left_m, s * ahead_m + c * left_m, 0.0);
    map_from_camera(
        &p,
        yaw + dyaw_deg.to_radians(),
        pitch + dpitch_deg.to_radians(),
        roll,
    )
}

fn error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle().to_degrees())
}

#[test]
fn the_fit_pins_the_pose_from_starts_off_in_every_direction() {
    let cloud = street_with_kiosk();
    let view = ScoringView::new(&cloud, &ViewConfig::default());
    // On the sidewalk, looking along the street at the kiosk, the crossing and a pole.
    let truth = map_from_camera(&Vector3::new(2.5, 5.8, 1.4), 0.4, 0.12, 0.02);
    let (seg, depth) = frame(&truth);
    let cfg = DepthFitConfig::default();
    // Half a metre ahead or behind (what the labels measure worst), 30 cm aside, 2° of yaw
    // and 1° of pitch, either way.
    for (ahead, left, dyaw, dpitch) in [
        (0.5, 0.0, 0.0, 0.0),
        (-0.5, 0.0, 0.0, 0.0),
        (0.3, 0.3, 2.0, 1.0),
        (-0.3, -0.3, -2.0, -1.0),
        (0.0, 0.3, -2.0, 1.0),
    ] {
        let start = off(&truth, ahead, left, dyaw, dpitch);
        let fit = fit_depth(&view, &camera(), &seg, &depth, &start, &cfg);
        let (m, deg) = error(&fit.map_from_camera, &truth);
        println!(
            "from {ahead:+} m ahead, {left:+} m left, {dyaw:+}°, {dpitch:+}°: {:.1} mm, {deg:.3}°, {} iterations, {} of {} paired, constraint {:.4}",
            m * 1e3, fit.iterations, fit.inliers, fit.points, fit.constraint
        );
        assert!(fit.converged && fit.well_posed, "{fit:?}");
        assert!(m < 0.02 && deg < 0.2, "{m} m, {deg}°");
        // The car's pixels are left out: the segmentation marks them as not in the map.
        assert!(fit.points > 1000 && fit.inliers as f64 > 0.8 * fit.points as f64);
    }
}

#[test]
fn the_fit_holds_with_a_stereo_cameras_depth_noise() {
    let cloud = street_with_kiosk();
    let view = ScoringView::new(&cloud, &ViewConfig::default());
    let truth = map_from_camera(&Vector3::new(2.5, 5.8, 1.4), 0.4, 0.12, 0.02);
    let (seg, mut depth) = frame(&truth);
    // A D435's noise: 0.004 m per m² of depth (1σ), independent per pixel.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for d in depth.iter_mut().filter(|d| d.is_finite()) {
        let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
        let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        *d += (0.004 * (*d as f64).powi(2) * g) as f32;
    }
    for (ahead, left, dyaw) in [(0.5, 0.0, 0.0), (-0.3, 0.3, -2.0)] {
        let start = off(&truth, ahead, left, dyaw, 0.0);
        let fit = fit_depth(
            &view,
            &camera(),
            &seg,
            &depth,
            &start,
            &DepthFitConfig::default(),
        );
        let (m, deg) = error(&fit.map_from_camera, &truth);
        println!(
            "noisy, from {ahead:+} m ahead, {left:+} m left, {dyaw:+}°: {:.1} mm, {deg:.3}°, {} iterations, rmse {:.1} mm",
            m * 1e3,
            fit.iterations,
            fit.rmse_m * 1e3
        );
        // Stereo noise leaves the fit centimetres off, not millimetres (the kiosk that pins
        // the position along the street is 6 m away, where the noise is 14 cm), but it still
        // takes most of the start's error away.
        let start_m = error(&start, &truth).0;
        assert!(fit.converged, "{fit:?}");
        assert!(m < 0.15 && m < 0.4 * start_m && deg < 1.5, "{m} m, {deg}°");
    }
}

#[test]
fn a_blank_wall_is_not_trusted() {
    let cloud = street();
    let view = ScoringView::new(&cloud, &ViewConfig::default());
    // 2 m from the building front at y = 9, looking at it: wall and sidewalk only, nothing
    // to pin the position along the wall.
    let truth = map_from_camera(
        &Vector3::new(-30.0, 7.0, 1.4),
        std::f64::consts::FRAC_PI_2,
        0.1,
        0.0,
    );
    let (seg, depth) = frame(&truth);
    let start = off(&truth, 0.0, 0.4, 0.0, 0.0);
    let fit = fit_depth(
        &view,
        &camera(),
        &seg,
        &depth,
        &start,
        &DepthFitConfig::default(),
    );
    println!(
        "blank wall: constraint {:.5}, {} of {} paired",
        fit.constraint, fit.inliers, fit.points
    );
    assert!(!fit.well_posed, "{fit:?}");
}

#[test]
fn depth_refines_the_particle_estimate() {
    let cloud = street_with_kiosk();
    let view = ScoringView::new(&cloud, &ViewConfig::default());
    let ground = GroundGrid::new(&cloud, 1.0);
    let truth = map_from_camera(&Vector3::new(2.5, 5.8, 1.4), 0.4, 0.12, 0.02);
    let (seg, depth) = frame(&truth);
    let prior = prior_off(&truth, 4.0, -3.0, 30.0);
    let cfg = ParticleConfig::default();
    let cam = camera();
    let estimate = localize(&view, &ground, &cam, &seg, &prior, &cfg);
    let before = error(&estimate.map_from_camera, &truth);
    let scorer = CpuScorer { view: &view };
    let refined = refine_on_depth(
        &scorer,
        &view,
        &cam,
        &seg,
        &depth,
        estimate,
        &cfg,
        &DepthFitConfig::default(),
    )
    .unwrap();
    let after = error(&refined.estimate.map_from_camera, &truth);
    println!(
        "particles {:.3} m {:.2}°, {} → with depth {:.4} m {:.3}°, {}",
        before.0,
        before.1,
        refined.fit.iterations,
        after.0,
        after.1,
        refined.estimate.status.name()
    );
    assert!(
        refined.applied && after.0 < 0.02 && after.1 < 0.2,
        "{refined:?}"
    );
    assert_eq!(refined.estimate.status, Status::Ok);
    // The covariance is that of a real camera's centimetres, not of the simulator's perfect
    // depth: at least 2 mm, at most 10 cm along x and y.
    for k in 0..2 {
        let sigma = refined.estimate.covariance[(k, k)].sqrt();
        assert!((0.002..0.1).contains(&sigma), "σ {sigma} m");
    }
}
