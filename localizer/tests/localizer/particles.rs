//! The particle search on a synthetic labelled street: a segmentation ray-traced at full
//! resolution from a known pose, with 10% of its pixels relabelled and a car in front of
//! the camera, localized from priors 5 m and 30° off.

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

/// The street's ground at (x, y), metres: its height and class (roads at 0 with a zebra
/// crossing, raised sidewalks at 15 cm with tactile plates), or none beyond the sidewalks.
fn ground_at(x: f64, y: f64) -> Option<(f64, ClassId)> {
    let (road_x, road_y) = (y.abs() < 4.0, x.abs() < 4.0);
    let crossing = (6.0..9.0).contains(&x);
    if road_x || road_y {
        let zebra = road_x && crossing && (y + 4.0).rem_euclid(1.0) < 0.5;
        Some((
            0.0,
            if zebra {
                ClassId::CROSSWALK
            } else {
                ClassId::ROAD
            },
        ))
    } else if y.abs() < 9.0 && x.abs() < 30.0 || x.abs() < 9.0 {
        let plate = crossing && (4.0..4.6).contains(&y.abs());
        let c = if plate {
            ClassId::TACTILE_WARNING
        } else {
            ClassId::SIDEWALK
        };
        Some((0.15, c))
    } else {
        None
    }
}

/// A street corner sampled every 10 cm: a road along x crossed by one along y, raised
/// sidewalks with kerbs, zebra stripes, tactile plates, building fronts with gaps, poles.
pub(crate) fn street() -> PointCloud {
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
            if let Some((z, c)) = ground_at(x, y) {
                put(x, y, z, c);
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
    for (px, py) in POLES {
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

/// Where the street's poles stand (their first column of points), metres.
const POLES: [(f64, f64); 5] = [
    (5.0, 5.0),
    (12.0, -5.0),
    (-7.0, 6.0),
    (21.0, 5.5),
    (-15.0, -5.2),
];

pub(crate) fn camera() -> Camera {
    Camera::pinhole(848, 480, 606.0, 605.8, 423.7, 241.2)
}

/// The segmentation the wearable would make at `pose`: a full-resolution rendering with 10%
/// of its pixels given a random class and a car's box in the lower middle (for the GPU
/// backend's tests).
#[cfg_attr(not(feature = "gpu"), allow(dead_code))]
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

/// The class a ray from `o` along `d` first meets on the street that [`street`] samples (its
/// surfaces as planes and boxes), or unlabeled (sky, or the unsampled step at a side road).
fn trace(o: &Vector3<f64>, d: &Vector3<f64>) -> ClassId {
    trace_hit(o, d).1
}

/// The distance along the ray from `o` along the unit `d` to what it first meets on the
/// street (infinity for none), metres, and that surface's class (see [`trace`]).
pub(crate) fn trace_hit(o: &Vector3<f64>, d: &Vector3<f64>) -> (f64, ClassId) {
    let in_range = |x: f64, y: f64| x.abs() < 40.0 && y.abs() < 30.0;
    let mut nearest = (f64::INFINITY, ClassId::UNLABELED);
    let mut hit = |t: f64, c: ClassId| {
        if t > 1e-6 && t < nearest.0 {
            nearest = (t, c);
        }
    };
    // Ground: the sidewalks' top at 15 cm, the roads at 0 (met under a sidewalk, the ray
    // passed through the unsampled step at a side road's edge).
    for plane_z in [0.15, 0.0] {
        let t = (plane_z - o.z) / d.z;
        let (x, y) = (o.x + t * d.x, o.y + t * d.y);
        match ground_at(x, y) {
            Some((z, c)) if in_range(x, y) && z == plane_z => hit(t, c),
            Some(_) if in_range(x, y) && plane_z == 0.0 => hit(t, ClassId::UNLABELED),
            _ => {}
        }
    }
    // Vertical faces: kerbs at y = ±4, building fronts at y = ±9 (with their gaps).
    for face_y in [4.0, -4.0, 9.0, -9.0f64] {
        let t = (face_y - o.y) / d.y;
        let (x, z) = (o.x + t * d.x, o.z + t * d.z);
        if x.abs() >= 40.0 || z < 0.0 {
            continue;
        }
        if face_y.abs() < 5.0 {
            if x.abs() >= 4.0 && z < 0.15 {
                hit(t, ClassId::CURB);
            }
        } else {
            let front = if face_y > 0.0 {
                !(14.0..17.0).contains(&x)
            } else {
                !(-25.0..-20.0).contains(&x) && x < 28.0
            };
            if x.abs() > 9.0 && front && z < 8.0 {
                hit(t, ClassId::BUILDING);
            }
        }
    }
    // Poles: 20 cm boxes around their four columns of points, from the sidewalk up to 4 m.
    for (px, py) in POLES {
        let (lo, hi) = (
            Vector3::new(px - 0.05, py - 0.05, 0.15),
            Vector3::new(px + 0.15, py + 0.15, 4.0),
        );
        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
        for k in 0..3 {
            let (a, b) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        if t0 <= t1 {
            hit(t0, ClassId::POLE);
        }
    }
    nearest
}

/// The segmentation the wearable would make at `pose`: the street ray-traced at full
/// resolution, independently of the renderer, with 10% of its pixels given a random class and
/// a car's box in the lower middle.
fn traced_segmentation(pose: &nalgebra::Isometry3<f64>, seed: u64) -> Segmentation {
    let cam = camera();
    let o = pose.translation.vector;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let class: Vec<u8> = (0..cam.width * cam.height)
        .map(|k| {
            let (u, v) = (k % cam.width, k / cam.width);
            if (300..500).contains(&u) && (330..480).contains(&v) {
                ClassId::CAR.0
            } else if rng.random_bool(0.1) {
                rng.random_range(1..=17u8)
            } else {
                trace(&o, &(pose.rotation * cam.unproject(u as f64, v as f64))).0
            }
        })
        .collect();
    Segmentation::new(cam.width, cam.height, class).unwrap()
}

/// One localization's error against the truth.
struct Outcome {
    error_m: f64,
    yaw_error_deg: f64,
    status: Status,
}

/// A prior `dx`, `dy` metres and `dyaw_deg` off the camera at `truth` (1σ: 5 m, 30°, tilt 2°),
/// its height 1.25 m over the sidewalk (10 cm).
pub(crate) fn prior_off(
    truth: &nalgebra::Isometry3<f64>,
    dx: f64,
    dy: f64,
    dyaw_deg: f64,
) -> Prior {
    let (yaw, pitch, roll) = yaw_pitch_roll(truth);
    Prior {
        xy_m: [truth.translation.x + dx, truth.translation.y + dy],
        sigma_xy_m: 5.0,
        yaw_rad: yaw + dyaw_deg.to_radians(),
        sigma_yaw_rad: 30f64.to_radians(),
        pitch_rad: pitch,
        roll_rad: roll,
        sigma_tilt_rad: 2f64.to_radians(),
        camera_height_m: 1.25,
        sigma_height_m: 0.1,
    }
}

/// Localizes the camera at `truth` (on the sidewalk, 1.25 m over it) from its ray-traced
/// segmentation, from three priors 5 m and 30° off.
fn localize_from_three_priors(truth_yaw_rad: f64) -> Vec<Outcome> {
    let cloud = street();
    let view = ScoringView::new(&cloud, &ViewConfig::default());
    let ground = GroundGrid::new(&cloud, 1.0);
    let (yaw, pitch, roll) = (truth_yaw_rad, 0.12f64, 0.02f64);
    let truth = map_from_camera(&Vector3::new(2.5, 5.8, 1.4), yaw, pitch, roll);
    let seg = traced_segmentation(&truth, 7);
    let priors = [(5.0, 0.0, 30.0), (0.0, -5.0, -30.0), (-3.5, 3.5, 30.0)];
    priors
        .into_iter()
        .enumerate()
        .map(|(k, (dx, dy, dyaw_deg))| {
            let prior = prior_off(&truth, dx, dy, dyaw_deg);
            let cfg = ParticleConfig {
                seed: k as u64,
                ..ParticleConfig::default()
            };
            let est = localize(&view, &ground, &camera(), &seg, &prior, &cfg);
            let e = truth.inverse() * est.map_from_camera;
            let outcome = Outcome {
                error_m: (est.map_from_camera.translation.vector - truth.translation.vector)
                    .norm(),
                yaw_error_deg: (yaw_pitch_roll(&est.map_from_camera).0 - yaw).to_degrees(),
                status: est.status,
            };
            println!(
                "prior {dx:+} m {dy:+} m {dyaw_deg:+}°: {:.3} m, yaw {:+.2}°, rotation {:.2}°, score {:.3} (runner-up {:.3}), {:?}, {} particles",
                outcome.error_m,
                outcome.yaw_error_deg,
                e.rotation.angle().to_degrees(),
                est.score,
                est.runner_up_score,
                est.status,
                est.particles_scored
            );
            outcome
        })
        .collect()
}

/// Facing the crossing (zebra, kerb, poles and both building fronts in view), the image pins
/// the pose: the camera is found within 30 cm and 3°, and no answer off by more is `ok`.
#[test]
fn particles_find_the_camera_from_a_prior_5_m_and_30_degrees_off() {
    let outcomes = localize_from_three_priors(-0.4);
    let right = |o: &Outcome| o.error_m < 0.3 && o.yaw_error_deg.abs() < 3.0;
    for o in &outcomes {
        // A wrong answer must not be reported as sure.
        assert!(
            right(o) || o.status != Status::Ok,
            "off by {:.3} m, {:.2}°, and {:?}",
            o.error_m,
            o.yaw_error_deg,
            o.status
        );
    }
    let found = outcomes
        .iter()
        .filter(|o| right(o) && o.status == Status::Ok)
        .count();
    assert!(found >= 2, "only {found} of 3 priors found the camera");
}

/// Looking along the building front, little but sidewalk and wall is in view and the image
/// hardly pins the position along the street: whatever the answer, none that is `ok` lies
/// beyond a white cane's reach (65 cm) of the truth.
#[test]
fn a_view_along_a_blank_front_is_never_confidently_far_off() {
    for o in localize_from_three_priors(0.4) {
        assert!(
            o.error_m < 0.65 || o.status != Status::Ok,
            "off by {:.3} m, {:.2}°, and {:?}",
            o.error_m,
            o.yaw_error_deg,
            o.status
        );
    }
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
        // A wide lens whose model folds rays wider than 56° back into the image.
        let wide = Camera {
            distortion: [-0.15, 0.0, 0.0, 0.0, 0.0],
            ..Camera::pinhole(848, 480, 500.0, 500.0, 423.7, 241.2)
        };
        for (name, cam, scale) in [
            ("quarter", camera(), 0.25),
            ("eighth", camera(), 0.125),
            ("distorted quarter", distorted, 0.25),
            ("wide-angle eighth", wide, 0.125),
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
        let (yaw, pitch, roll) = (-0.4f64, 0.12f64, 0.02f64);
        let truth = map_from_camera(&Vector3::new(2.5, 5.8, 1.4), yaw, pitch, roll);
        let seg = segmentation(&view, &truth, 7);
        let prior = prior_off(&truth, 5.0, 0.0, 30.0);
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
