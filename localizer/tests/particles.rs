//! The particle search on a synthetic labelled street: a segmentation rendered at full
//! resolution from a known pose, with 10% of its pixels relabelled and a car in front of
//! the camera, localized from priors 5 m and 30° off.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

use nalgebra::Vector3;
use priormap_formats::cloud::Labels;
use priormap_formats::{ClassId, LabelScheme, PointCloud};
use priormap_localizer::camera::Camera;
use priormap_localizer::estimate::{map_from_camera, yaw_pitch_roll, Status};
use priormap_localizer::ground::GroundGrid;
use priormap_localizer::particles::{localize, ParticleConfig, Prior};
use priormap_localizer::render::{render, RenderBuffers, RenderConfig};
use priormap_localizer::score::Segmentation;
use priormap_localizer::scoring_view::{ScoringView, ViewConfig};
use rand::{RngExt, SeedableRng};

/// A street corner sampled every 10 cm: a road along x crossed by one along y, raised
/// sidewalks with kerbs, zebra stripes, tactile plates, building fronts with gaps, poles.
fn street() -> PointCloud {
    let mut xyz = Vec::new();
    let mut ids = Vec::new();
    let mut put = |x: f64, y: f64, z: f64, c: ClassId| {
        xyz.push([x as f32, y as f32, z as f32]);
        ids.push(c.0 as u32);
    };
    let step = 0.1;
    let n = |a: f64, b: f64| ((b - a) / step).round() as i64;
    let along = |a: f64, b: f64| (0..n(a, b)).map(move |k| a + (k as f64 + 0.5) * step);
    for x in along(-40.0, 40.0) {
        for y in along(-30.0, 30.0) {
            let road_x = y.abs() < 4.0;
            let road_y = x.abs() < 4.0;
            if road_x || road_y {
                let zebra = road_x && (6.0..9.0).contains(&x) && (y + 4.0).rem_euclid(1.0) < 0.5;
                put(
                    x,
                    y,
                    0.0,
                    if zebra {
                        ClassId::CROSSWALK
                    } else {
                        ClassId::ROAD
                    },
                );
            } else if y.abs() < 9.0 && x.abs() < 30.0 || x.abs() < 9.0 {
                let plate = (6.0..9.0).contains(&x) && (4.0..4.6).contains(&y.abs());
                let c = if plate {
                    ClassId::TACTILE_WARNING
                } else {
                    ClassId::SIDEWALK
                };
                put(x, y, 0.15, c);
            }
        }
    }
    // Kerbs along the x road, and building fronts with gaps (not symmetric).
    for x in along(-40.0, 40.0) {
        if x.abs() >= 4.0 {
            for z in along(0.0, 0.15) {
                put(x, 4.0, z, ClassId::CURB);
                put(x, -4.0, z, ClassId::CURB);
            }
        }
        for z in along(0.0, 8.0) {
            if x.abs() > 9.0 && !(14.0..17.0).contains(&x) {
                put(x, 9.0, z, ClassId::BUILDING);
            }
            if x.abs() > 9.0 && !(-25.0..-20.0).contains(&x) && x < 28.0 {
                put(x, -9.0, z, ClassId::BUILDING);
            }
        }
    }
    for (px, py) in [
        (5.0, 5.0),
        (12.0, -5.0),
        (-7.0, 6.0),
        (21.0, 5.5),
        (-15.0, -5.2),
    ] {
        for z in along(0.15, 4.0) {
            for (dx, dy) in [(0.0, 0.0), (0.1, 0.0), (0.0, 0.1), (0.1, 0.1)] {
                put(px + dx, py + dy, z, ClassId::POLE);
            }
        }
    }
    PointCloud {
        xyz,
        labels: Some(Labels {
            scheme: LabelScheme::Priormap,
            ids,
        }),
        ..Default::default()
    }
}

fn camera() -> Camera {
    Camera::pinhole(848, 480, 606.0, 605.8, 423.7, 241.2)
}

/// The segmentation the wearable would make at `pose`: a full-resolution rendering with 10%
/// of its pixels given a random class and a car's box in the lower middle.
fn segmentation(view: &ScoringView, pose: &nalgebra::Isometry3<f64>, seed: u64) -> Segmentation {
    let cam = camera();
    let mut buffers = RenderBuffers::default();
    let cfg = RenderConfig {
        lod_pixels: 1.0,
        max_splat_px: 12,
        ..RenderConfig::default()
    };
    render(view, &cam, pose, &cfg, &mut buffers);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut class = buffers.class;
    for (k, c) in class.iter_mut().enumerate() {
        let (u, v) = (k as u32 % cam.width, k as u32 / cam.width);
        if (300..500).contains(&u) && (330..480).contains(&v) {
            *c = ClassId::CAR.0;
        } else if rng.random_bool(0.1) {
            *c = rng.random_range(1..=17u8);
        }
    }
    Segmentation::new(cam.width, cam.height, class).unwrap()
}

#[test]
fn particles_find_the_camera_from_a_prior_5_m_and_30_degrees_off() {
    let cloud = street();
    let view = ScoringView::new(&cloud, &ViewConfig::default());
    let ground = GroundGrid::new(&cloud, 1.0);
    let (yaw, pitch, roll) = (0.4f64, 0.12f64, 0.02f64);
    let truth = map_from_camera(&Vector3::new(2.5, 5.8, 1.4), yaw, pitch, roll);
    let seg = segmentation(&view, &truth, 7);
    let mut found = 0;
    for (k, (dx, dy, dyaw_deg)) in [(5.0, 0.0, 30.0), (0.0, -5.0, -30.0), (-3.5, 3.5, 30.0)]
        .into_iter()
        .enumerate()
    {
        let prior = Prior {
            xy_m: [truth.translation.x + dx, truth.translation.y + dy],
            sigma_xy_m: 5.0,
            yaw_rad: yaw + f64::to_radians(dyaw_deg),
            sigma_yaw_rad: 30f64.to_radians(),
            pitch_rad: pitch,
            roll_rad: roll,
            sigma_tilt_rad: 2f64.to_radians(),
            camera_height_m: 1.4,
            sigma_height_m: 0.1,
        };
        let cfg = ParticleConfig {
            seed: k as u64,
            ..ParticleConfig::default()
        };
        let est = localize(&view, &ground, &camera(), &seg, &prior, &cfg);
        let e = truth.inverse() * est.map_from_camera;
        let (e_m, e_deg) = (
            (est.map_from_camera.translation.vector - truth.translation.vector).norm(),
            (yaw_pitch_roll(&est.map_from_camera).0 - yaw).to_degrees(),
        );
        println!(
            "prior {dx:+} m {dy:+} m {dyaw_deg:+}°: {e_m:.3} m, yaw {e_deg:+.2}°, rotation {:.2}°, score {:.3} (runner-up {:.3}), {:?}, {} particles",
            e.rotation.angle().to_degrees(),
            est.score,
            est.runner_up_score,
            est.status,
            est.particles_scored
        );
        let right = e_m < 0.3 && e_deg.abs() < 3.0;
        // A wrong answer must not be reported as sure.
        assert!(
            right || est.status != Status::Ok,
            "off by {e_m:.3} m, {e_deg:.2}°, and {:?}",
            est.status
        );
        found += usize::from(right && est.status == Status::Ok);
    }
    assert!(found >= 2, "only {found} of 3 priors found the camera");
}

#[test]
fn a_segmentation_with_no_map_classes_is_no_signal() {
    let cloud = street();
    let view = ScoringView::new(&cloud, &ViewConfig::default());
    let ground = GroundGrid::new(&cloud, 1.0);
    // The camera sees only sky and a passing bus.
    let cam = camera();
    let class: Vec<u8> = (0..cam.width * cam.height)
        .map(|k| if k % 3 == 0 { ClassId::TRUCK_BUS.0 } else { 0 })
        .collect();
    let seg = Segmentation::new(cam.width, cam.height, class).unwrap();
    let prior = Prior {
        xy_m: [0.0, 6.0],
        sigma_xy_m: 5.0,
        yaw_rad: 0.0,
        sigma_yaw_rad: 0.5,
        pitch_rad: 0.1,
        roll_rad: 0.0,
        sigma_tilt_rad: 0.03,
        camera_height_m: 1.4,
        sigma_height_m: 0.1,
    };
    let est = localize(
        &view,
        &ground,
        &cam,
        &seg,
        &prior,
        &ParticleConfig::default(),
    );
    assert_eq!(est.status, Status::NoSignal);
}

/// The GPU backend against the CPU one, on a software adapter in CI.
#[cfg(feature = "gpu")]
mod gpu {
    use super::*;
    use nalgebra::Isometry3;
    use priormap_localizer::gpu::{GpuContext, GpuError, GpuScorer};
    use priormap_localizer::particles::localize_with;
    use priormap_localizer::scorer::{CpuScorer, ParticleScorer};

    /// The GPU, or `None` (with the reason printed) where there is no adapter and
    /// `PRIORMAP_REQUIRE_GPU` is not `1`. Any other GPU error fails.
    fn context() -> Option<GpuContext> {
        match GpuContext::new() {
            Ok(c) => {
                println!("adapter: {}", c.adapter_name());
                Some(c)
            }
            Err(e @ GpuError::NoAdapter(_))
                if std::env::var("PRIORMAP_REQUIRE_GPU").as_deref() != Ok("1") =>
            {
                println!("skipped: {e} (PRIORMAP_REQUIRE_GPU=1 makes this a failure)");
                None
            }
            Err(e) => panic!("PRIORMAP_REQUIRE_GPU=1 but {e}"),
        }
    }

    /// Particles scattered around the truth: up to 3 m, 30° of yaw, 3° of tilt.
    fn particles(truth: &Isometry3<f64>, n: usize, seed: u64) -> Vec<Isometry3<f64>> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let (yaw, pitch, roll) = yaw_pitch_roll(truth);
        let mut out = vec![*truth];
        for _ in 1..n {
            let mut r = |s: f64| rng.random_range(-s..s);
            let at = truth.translation.vector + Vector3::new(r(3.0), r(3.0), r(0.1));
            let (dy, dp, dr) = (r(0.5), r(0.05), r(0.05));
            out.push(map_from_camera(&at, yaw + dy, pitch + dp, roll + dr));
        }
        out
    }

    #[test]
    fn gpu_scores_equal_cpu_scores_on_every_particle() {
        let Some(context) = context() else { return };
        let cloud = street();
        let view = ScoringView::new(&cloud, &ViewConfig::default());
        let truth = map_from_camera(&Vector3::new(2.5, 5.8, 1.4), 0.4, 0.12, 0.02);
        let seg = segmentation(&view, &truth, 7);
        let gpu = GpuScorer::new(&context, &view).unwrap();
        let cpu = CpuScorer { view: &view };
        let poses = particles(&truth, 600, 3);
        let mut distorted = camera();
        distorted.distortion = [-0.05, 0.03, 0.001, -0.0005, -0.01];
        for (name, cam, scale) in [
            ("quarter", camera(), 0.25),
            ("eighth", camera(), 0.125),
            ("distorted quarter", distorted, 0.25),
        ] {
            let cam = cam.scaled(scale);
            let seg = seg.downsampled(cam.width, cam.height);
            let cfg = RenderConfig::default();
            let on_cpu = cpu.confusions(&cam, &seg, &poses, &cfg).unwrap();
            let on_gpu = gpu.confusions(&cam, &seg, &poses, &cfg).unwrap();
            assert_eq!(on_gpu.len(), poses.len());
            let score = |c: &priormap_localizer::score::Confusion| c.miou(None, 0.005);
            let (mut worst, mut identical) = (0f64, 0);
            for (a, b) in on_cpu.iter().zip(&on_gpu) {
                worst = worst.max((score(a) - score(b)).abs());
                identical += usize::from(a == b);
            }
            let best = |all: &[priormap_localizer::score::Confusion]| {
                (0..all.len())
                    .max_by(|&i, &j| score(&all[i]).total_cmp(&score(&all[j])))
                    .unwrap()
            };
            println!(
                "{name}: {identical} of {} particles' counts identical; largest score difference {worst:.2e}",
                poses.len()
            );
            assert!(worst <= 1e-3, "{name}: scores differ by {worst}");
            assert_eq!(
                best(&on_cpu),
                best(&on_gpu),
                "{name}: another best particle"
            );
        }
    }

    #[test]
    fn gpu_and_cpu_searches_give_the_same_estimate() {
        let Some(context) = context() else { return };
        let cloud = street();
        let view = ScoringView::new(&cloud, &ViewConfig::default());
        let ground = GroundGrid::new(&cloud, 1.0);
        let (yaw, pitch, roll) = (0.4f64, 0.12f64, 0.02f64);
        let truth = map_from_camera(&Vector3::new(2.5, 5.8, 1.4), yaw, pitch, roll);
        let seg = segmentation(&view, &truth, 7);
        let prior = Prior {
            xy_m: [truth.translation.x + 5.0, truth.translation.y],
            sigma_xy_m: 5.0,
            yaw_rad: yaw + 30f64.to_radians(),
            sigma_yaw_rad: 30f64.to_radians(),
            pitch_rad: pitch,
            roll_rad: roll,
            sigma_tilt_rad: 2f64.to_radians(),
            camera_height_m: 1.4,
            sigma_height_m: 0.1,
        };
        let cfg = ParticleConfig::default();
        let gpu = GpuScorer::new(&context, &view).unwrap();
        let on_cpu = localize(&view, &ground, &camera(), &seg, &prior, &cfg);
        let on_gpu = localize_with(&gpu, &ground, &camera(), &seg, &prior, &cfg).unwrap();
        let d = on_cpu.map_from_camera.inverse() * on_gpu.map_from_camera;
        println!(
            "cpu score {:.5}, gpu score {:.5}; estimates {:.2e} m, {:.2e}° apart; {:?} / {:?}",
            on_cpu.score,
            on_gpu.score,
            d.translation.vector.norm(),
            d.rotation.angle().to_degrees(),
            on_cpu.status,
            on_gpu.status
        );
        assert_eq!(on_cpu.particles_scored, on_gpu.particles_scored);
        assert_eq!(on_cpu.status, on_gpu.status);
        assert_eq!(on_cpu.best, on_gpu.best, "another best particle");
        assert!((on_cpu.score - on_gpu.score).abs() <= 1e-3);
        assert!(d.translation.vector.norm() <= 0.01 && d.rotation.angle().to_degrees() <= 0.1);
        let e = truth.inverse() * on_gpu.map_from_camera;
        assert!(
            e.translation.vector.norm() < 0.3,
            "{}",
            e.translation.vector.norm()
        );
    }
}
