//! Localization queries with truth: frames along the pedestrian's walk, segmented with the
//! network's mistakes and occluded by pedestrians and cars, each with a prior a given distance
//! and angle off the true pose (as a GPS fix and a compass would give).

use nalgebra::Isometry3;
use priormap_localizer::camera::Camera;
use priormap_localizer::estimate::yaw_pitch_roll;
use priormap_localizer::particles::Prior;
use priormap_localizer::score::Segmentation;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::camera::D435I_848X480;
use super::gauss;
use super::scene::Scene;
use super::session::{
    pedestrian_lap_s, pedestrian_walk, segmented_frame, SessionConfig, CAMERA_HEIGHT_M,
};
use super::walk::Walk;

/// One query: what the camera saw and where it truly was.
pub struct Query {
    /// When on the walk, seconds.
    pub t_s: f64,
    /// The camera.
    pub camera: Camera,
    /// The network's labels per pixel (priormap ids, mistakes included; sky, people and cars
    /// too).
    pub labels: Vec<u8>,
    /// The same as the localizer scores it (classes not in the map ignored).
    pub segmentation: Segmentation,
    /// Depth along the optical axis per pixel, metres (infinity where none).
    pub depth_m: Vec<f32>,
    /// The true pose (optical frame).
    pub map_from_camera: Isometry3<f64>,
    /// The prior: `offset_m` away in a random direction, yaw `offset_rad` off either way.
    pub prior: Prior,
}

/// How queries are drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryConfig {
    /// Distance of the prior from the truth, metres.
    pub offset_m: f64,
    /// Yaw error of the prior, radians (the sign drawn at random).
    pub offset_rad: f64,
    /// Share of pixels the network gets wrong.
    pub seg_error_rate: f64,
    /// Depth noise: a Gaussian error of this many metres per square metre of depth (1σ),
    /// independent per pixel. A D435's is about 0.004 (stereo: 8% of a pixel of disparity at
    /// 425 px and a 5 cm baseline): 1.6 cm at 2 m, 10 cm at 5 m, 40 cm at 10 m.
    pub depth_noise_per_m2: f64,
    /// Seed of every random choice.
    pub seed: u64,
}

impl Default for QueryConfig {
    /// 5 m and 30° off, 10% segmentation errors, perfect depth.
    fn default() -> Self {
        QueryConfig {
            offset_m: 5.0,
            offset_rad: 30f64.to_radians(),
            seg_error_rate: 0.1,
            depth_noise_per_m2: 0.0,
            seed: 1,
        }
    }
}

/// `count` queries at evenly spread times over one lap of the pedestrian's walk of `scene`,
/// so that each is at a place of its own (times spread over several laps would fall on the
/// same few places again and again).
pub fn queries(scene: &Scene, count: usize, cfg: &QueryConfig) -> Vec<Query> {
    let lap_s = pedestrian_lap_s(scene);
    let walk = pedestrian_walk(scene, lap_s);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    (0..count)
        .map(|i| {
            let t_s = lap_s * (i as f64 + 0.5) / count.max(1) as f64;
            query_at(scene, &walk, t_s, cfg, &mut rng)
        })
        .collect()
}

/// The longest walk queries are drawn from, seconds (the loop is shorter).
const WALK_S: f64 = 600.0;

/// The query at `t_s` seconds along the pedestrian's walk of `scene` (clamped to the walk).
pub fn query_at_time(scene: &Scene, t_s: f64, cfg: &QueryConfig) -> Query {
    let walk = pedestrian_walk(scene, WALK_S);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    query_at(
        scene,
        &walk,
        t_s.clamp(0.0, walk.duration_s()),
        cfg,
        &mut rng,
    )
}

fn query_at(
    scene: &Scene,
    walk: &Walk,
    t_s: f64,
    cfg: &QueryConfig,
    rng: &mut ChaCha8Rng,
) -> Query {
    let session = SessionConfig {
        seg_error_rate: cfg.seg_error_rate,
        seed: cfg.seed,
        ..SessionConfig::default()
    };
    let k = D435I_848X480;
    let frame = segmented_frame(scene, &session, walk, &k, t_s, rng);
    let truth = frame.map_from_camera;
    let (yaw, pitch, roll) = yaw_pitch_roll(&truth);
    let bearing = rng.random_range(0.0..std::f64::consts::TAU);
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let p = truth.translation.vector;
    let prior = Prior {
        xy_m: [
            p.x + cfg.offset_m * bearing.cos(),
            p.y + cfg.offset_m * bearing.sin(),
        ],
        sigma_xy_m: cfg.offset_m.max(0.5),
        yaw_rad: yaw + sign * cfg.offset_rad,
        sigma_yaw_rad: cfg.offset_rad.max(2f64.to_radians()),
        // Gravity from the IMU gives tilt and roll within about a degree.
        pitch_rad: pitch + 0.5f64.to_radians() * gauss(rng),
        roll_rad: roll + 0.5f64.to_radians() * gauss(rng),
        sigma_tilt_rad: 1f64.to_radians(),
        camera_height_m: CAMERA_HEIGHT_M,
        sigma_height_m: 0.1,
    };
    let segmentation = Segmentation::new(k.width, k.height, frame.labels.clone())
        .unwrap_or_else(|| unreachable!("the rendering has the camera's size"));
    // The depth camera's noise, from a generator of its own (the same priors with or
    // without it).
    let mut depth_m = frame.rendering.depth_m;
    if cfg.depth_noise_per_m2 > 0.0 {
        let mut noise = ChaCha8Rng::seed_from_u64(cfg.seed ^ t_s.to_bits());
        for d in depth_m.iter_mut().filter(|d| d.is_finite()) {
            *d += (cfg.depth_noise_per_m2 * (*d as f64).powi(2) * gauss(&mut noise)) as f32;
        }
    }
    Query {
        t_s,
        camera: k,
        labels: frame.labels,
        segmentation,
        depth_m,
        map_from_camera: truth,
        prior,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::map_points::sample_mesh;
    use crate::sim::params::SceneParams;
    use nalgebra::Vector3;
    use priormap_localizer::depth_fit::DepthFitConfig;
    use priormap_localizer::estimate::map_from_camera;
    use priormap_localizer::estimate::Status;
    use priormap_localizer::ground::GroundGrid;
    use priormap_localizer::particles::{
        localize, refine_on_depth, ParticleConfig, ParticleEstimate,
    };
    use priormap_localizer::render::{render, RenderBuffers};
    use priormap_localizer::score::confusion;
    use priormap_localizer::scorer::CpuScorer;
    use priormap_localizer::scoring_view::{ScoringView, ViewConfig};

    /// The score is unbiased: over frames of two presets, the pose scoring best on a grid
    /// around the truth (±60 cm every 10 cm, ±2° every 0.5°, at the search's final
    /// resolution) is the truth or near it. Splats that widened what they drew, or bled the
    /// ground up over what stands behind it, put that peak 22 cm and 0.3° off on average
    /// (8 of 20 over 25 cm); now 8 cm and 0.07° (2 of 20, both frames with a car across most
    /// of the view or a blank wall, which the search reports `ambiguous`).
    #[test]
    fn the_score_peaks_at_the_true_pose() {
        let cfg = ParticleConfig::default();
        let mut peaks = Vec::new();
        for preset in ["plain", "t-junction"] {
            let scene = Scene::new(SceneParams::preset(preset).unwrap_or_default());
            let cloud = sample_mesh(&scene.mesh, 0.07, 1);
            let view = ScoringView::new(&cloud, &ViewConfig::default());
            let mut buffers = RenderBuffers::default();
            for q in &queries(&scene, 10, &QueryConfig::default()) {
                let cam = q.camera.scaled(cfg.scoring_scale);
                let seg = q.segmentation.downsampled(cam.width, cam.height);
                let (yaw, pitch, roll) = yaw_pitch_roll(&q.map_from_camera);
                let p = q.map_from_camera.translation.vector;
                let mut best = (f64::MIN, 0.0, 0.0);
                for i in -6..=6 {
                    for j in -6..=6 {
                        for k in -4..=4 {
                            let offset = Vector3::new(i as f64 * 0.1, j as f64 * 0.1, 0.0);
                            let dyaw_deg = k as f64 * 0.5;
                            let pose = map_from_camera(
                                &(p + offset),
                                yaw + dyaw_deg.to_radians(),
                                pitch,
                                roll,
                            );
                            render(&view, &cam, &pose, &cfg.render, &mut buffers);
                            let score = confusion(&seg.class, &buffers.class)
                                .miou(None, cfg.min_class_share);
                            if score > best.0 {
                                best = (score, offset.norm(), dyaw_deg);
                            }
                        }
                    }
                }
                println!(
                    "{preset} t {:.0} s: peak {:.3} at {:.2} m, {:+.1}°",
                    q.t_s, best.0, best.1, best.2
                );
                peaks.push((best.1, best.2.abs()));
            }
        }
        let n = peaks.len() as f64;
        let mean_m = peaks.iter().map(|p| p.0).sum::<f64>() / n;
        let mean_deg = peaks.iter().map(|p| p.1).sum::<f64>() / n;
        let far = peaks.iter().filter(|p| p.0 > 0.25).count();
        println!("peaks {mean_m:.3} m and {mean_deg:.2}° off on average, {far} over 25 cm");
        assert!(mean_m < 0.12, "peaks {mean_m:.3} m off on average");
        assert!(mean_deg < 0.2, "peaks {mean_deg:.2}° off on average");
        assert!(far <= 3, "{far} of {} peaks over 25 cm off", peaks.len());
    }

    /// Particle localization on two presets from priors 5 m and 30° off, with 10% segmentation
    /// mistakes, pedestrians and cars, at 10 places around the walk's lap (on crossings and
    /// sidewalks, facing a wall after a crossing too), then refined on each frame's depth
    /// image. The goal (98% within 30 cm and 3°) is not reached by the particles
    /// alone; this holds what is: 8 of 10 within on each preset whatever their status, and
    /// that no `ok` answer lies beyond a white cane's reach (65 cm) of the truth. With depth
    /// (perfect here), as many within, no larger a median, at least 3 fits applied and each
    /// within 3 cm and 0.3° of the truth, no `ok` answer beyond 65 cm either.
    #[test]
    fn particles_localize_simulated_frames_on_two_presets() {
        for preset in ["plain", "t-junction"] {
            let scene = Scene::new(SceneParams::preset(preset).unwrap_or_default());
            let cloud = sample_mesh(&scene.mesh, 0.07, 1);
            let view = ScoringView::new(&cloud, &ViewConfig::default());
            let ground = GroundGrid::new(&cloud, 1.0);
            let queries = queries(&scene, 10, &QueryConfig::default());
            let (mut errors, mut errors_depth) = (Vec::new(), Vec::new());
            let (mut within, mut within_depth, mut applied) = (0, 0, 0);
            for q in &queries {
                let e = localize(
                    &view,
                    &ground,
                    &q.camera,
                    &q.segmentation,
                    &q.prior,
                    &ParticleConfig::default(),
                );
                let error = |e: &ParticleEstimate| {
                    let d = e.map_from_camera.inverse() * q.map_from_camera;
                    (d.translation.vector.norm(), d.rotation.angle().to_degrees())
                };
                let (m, deg) = error(&e);
                let scorer = CpuScorer { view: &view };
                let refined = refine_on_depth(
                    &scorer,
                    &view,
                    &q.camera,
                    &q.segmentation,
                    &q.depth_m,
                    e.clone(),
                    &ParticleConfig::default(),
                    &DepthFitConfig::default(),
                )
                .unwrap_or_else(|never| match never {});
                let with_depth = error(&refined.estimate);
                println!(
                    "{preset} t {:.0} s: {m:.2} m, {deg:.2}°, {} (score {:.3}, runner-up {:.3}); with depth {:.3} m, {:.2}°, {}",
                    q.t_s,
                    e.status.name(),
                    e.score,
                    e.runner_up_score,
                    with_depth.0,
                    with_depth.1,
                    refined.estimate.status.name()
                );
                within_depth += usize::from(with_depth.0 < 0.3 && with_depth.1 < 3.0);
                // Perfect depth: a fit that is applied lands on the truth.
                if refined.applied {
                    applied += 1;
                    assert!(
                        with_depth.0 < 0.03 && with_depth.1 < 0.3,
                        "{preset} t {:.0} s: fit applied {:.3} m, {:.2}° off",
                        q.t_s,
                        with_depth.0,
                        with_depth.1
                    );
                }
                assert!(
                    with_depth.0 < 0.65 || refined.estimate.status != Status::Ok,
                    "{preset} t {:.0} s, with depth",
                    q.t_s
                );
                errors_depth.push(with_depth.0);
                within += usize::from(m < 0.3 && deg < 3.0);
                // A wrong pose is never reported as sure.
                assert!(
                    m < 0.65 || e.status != Status::Ok,
                    "{preset} t {:.0} s",
                    q.t_s
                );
                errors.push(m);
            }
            errors.sort_by(f64::total_cmp);
            let median = errors[errors.len() / 2];
            println!("{preset}: {within}/10 within 30 cm and 3°, median {median:.3} m");
            assert!(within >= 8, "{preset}: only {within} of 10");
            assert!(median < 0.2, "{preset}: median {median:.3} m");
            errors_depth.sort_by(f64::total_cmp);
            let median_depth = errors_depth[errors_depth.len() / 2];
            println!(
                "{preset}: {within_depth}/10 within with depth, median {median_depth:.3} m, {applied} fits applied"
            );
            assert!(
                within_depth >= within,
                "{preset}: {within_depth} of 10 with depth"
            );
            assert!(applied >= 3, "{preset}: {applied} fits applied");
            assert!(
                median_depth <= median,
                "{preset}: median {median_depth:.3} m with depth"
            );
        }
    }
}
