//! Bird's-eye tracking along the pedestrian's walk (two crossings and the waits before them) on
//! two presets: 4 frames a second with 10% segmentation mistakes, pedestrians and cars, the
//! simulated gyro between frames and the 1 Hz GPS with its wandering bias and jumps.

use nalgebra::Vector3;
use priormap_localizer::bev::grid::LabelGrid;
use priormap_localizer::bev::patch::{BevPatch, PatchConfig};
use priormap_localizer::bev::search::Searcher;
use priormap_localizer::bev::track::{FrameInput, TrackConfig, Tracker};
use priormap_localizer::bev::BevConfig;
use priormap_localizer::estimate::{yaw_pitch_roll, Status};
use priormap_localizer::ground::GroundGrid;
use priormap_localizer::walking::WalkingDetector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::camera::D435I_848X480;
use super::map_points::sample_mesh;
use super::params::SceneParams;
use super::scene::Scene;
use super::session::{
    gps_stream, imu_stream, pedestrian_walk, segmented_frame, SessionConfig, CAMERA_HEIGHT_M,
    IMU_HZ,
};

/// Errors of one run: tracked and GPS alone, metres; heading, degrees; `ok` frames over 1 m.
struct Run {
    errors_m: Vec<f64>,
    gps_errors_m: Vec<f64>,
    yaw_errors_deg: Vec<f64>,
    ok_over_1m: usize,
}

/// A GPS outlier: from `from_s` to `to_s` every fix is `offset_m` (map frame) further off,
/// as when multipath throws a phone's fix across the street.
struct GpsOutlier {
    from_s: f64,
    to_s: f64,
    offset_m: [f64; 2],
}

fn track(preset: &'static str, duration_s: f64, fps: f64, outlier: Option<GpsOutlier>) -> Run {
    let scene = Scene::new(SceneParams::preset(preset).unwrap_or_default());
    let cloud = sample_mesh(&scene.mesh, 0.07, 1);
    let ground = GroundGrid::new(&cloud, 1.0);
    let e = scene.params.extent_m;
    let patch_cfg = PatchConfig::default();
    let grid = LabelGrid::from_points(&cloud, &ground, [-e, -e], [e, e], 0.1, 2.0);
    let searcher = Searcher::new(grid, 8);
    let session = SessionConfig::default();
    let walk = pedestrian_walk(&scene, duration_s);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let imu = imu_stream(&scene, &walk, (duration_s * IMU_HZ) as usize + 2, &mut rng);
    let gps = gps_stream(&scene, &walk, duration_s, &mut rng);
    let mut tracker = Tracker::new();
    let (cfg, bev) = (TrackConfig::default(), BevConfig::default());
    let mut run = Run {
        errors_m: Vec::new(),
        gps_errors_m: Vec::new(),
        yaw_errors_deg: Vec::new(),
        ok_over_1m: 0,
    };
    let frames = (duration_s * fps) as usize;
    let mut last_t = 0.0;
    let mut walking = WalkingDetector::default();
    for f in 0..frames {
        let t = f as f64 / fps;
        let frame = segmented_frame(&scene, &session, &walk, &D435I_848X480, t, &mut rng);
        let (yaw, pitch, roll) = yaw_pitch_roll(&frame.map_from_camera);
        // The depth camera reports to 20 m.
        let depth: Vec<f32> = frame
            .rendering
            .depth_m
            .iter()
            .map(|&d| if d <= 20.0 { d } else { f32::INFINITY })
            .collect();
        let patch = BevPatch::from_frame(
            &frame.labels,
            &depth,
            &D435I_848X480,
            pitch,
            roll,
            CAMERA_HEIGHT_M,
            &patch_cfg,
        );
        // The gyro's yaw change: body rates turned level, integrated since the last frame.
        let mut gyro_yaw = 0.0;
        for (i, s) in imu.iter().enumerate() {
            let ts = i as f64 / IMU_HZ;
            if ts > last_t && ts <= t {
                let (gx, gy, _, _) = walk.ground_at(ts);
                let body = walk.pose_at(ts, scene.plan.surface_at(gx, gy).z_m);
                gyro_yaw += (body.rotation * Vector3::from(s.angular_velocity)).z / IMU_HZ;
                walking.push(ts, s.linear_acceleration);
            }
        }
        last_t = t;
        let fix = gps.get(t.floor() as usize).map(|g| {
            let enu = scene.georef.to_enu(priormap_formats::georef::Wgs84 {
                lat_deg: g.latitude_deg,
                lon_deg: g.longitude_deg,
                height_m: g.altitude_m,
            });
            let extra = outlier
                .as_ref()
                .filter(|o| (o.from_s..o.to_s).contains(&t))
                .map_or([0.0, 0.0], |o| o.offset_m);
            (
                [enu[0] + extra[0], enu[1] + extra[1]],
                g.position_covariance[0].sqrt(),
            )
        });
        let input = FrameInput {
            stamp_s: t,
            gyro_yaw_delta_rad: gyro_yaw,
            gps: fix,
            // A compass 20° off.
            compass_yaw_rad: Some(yaw + 20f64.to_radians()),
            walking: walking.walking(),
        };
        let est = tracker.update(&searcher, &patch, &input, &cfg, &bev);
        let p = frame.map_from_camera.translation.vector;
        let err = ((est.xy_m[0] - p.x).powi(2) + (est.xy_m[1] - p.y).powi(2)).sqrt();
        let yaw_err = ((est.yaw_rad - yaw + std::f64::consts::PI)
            .rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI)
            .to_degrees();
        run.errors_m.push(err);
        run.yaw_errors_deg.push(yaw_err.abs());
        if let Some((g, _)) = fix {
            run.gps_errors_m
                .push(((g[0] - p.x).powi(2) + (g[1] - p.y).powi(2)).sqrt());
        }
        run.ok_over_1m += usize::from(err > 1.0 && est.status == Status::Ok);
        if err > 0.65 {
            println!(
                "  {preset} t {t:.1} s: {err:.2} m, yaw {yaw_err:.1}°, {} (score {:.3}{}, {} cells)",
                est.status.name(),
                est.score,
                if est.relocalized { ", relocalized" } else { "" },
                patch.cells.len()
            );
        }
    }
    run
}

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn tracking_stays_within_a_canes_reach_along_the_walk_on_two_presets() {
    for preset in ["plain", "t-junction"] {
        let run = track(preset, 40.0, 4.0, None);
        let n = run.errors_m.len() as f64;
        let safe = run.errors_m.iter().filter(|&&e| e < 0.65).count() as f64 / n;
        let heading = run.yaw_errors_deg.iter().filter(|&&e| e < 5.0).count() as f64 / n;
        println!(
            "{preset}: {:.1}% under 65 cm, median {:.3} m, 95th {:.3} m (GPS alone: median {:.2} m, 95th {:.2} m); heading within 5° {:.1}%; {} ok over 1 m",
            safe * 100.0,
            percentile(&run.errors_m, 0.5),
            percentile(&run.errors_m, 0.95),
            percentile(&run.gps_errors_m, 0.5),
            percentile(&run.gps_errors_m, 0.95),
            heading * 100.0,
            run.ok_over_1m
        );
        assert!(safe >= 0.95, "{preset}: {:.1}% under 65 cm", safe * 100.0);
        assert!(
            heading >= 0.95,
            "{preset}: {:.1}% within 5°",
            heading * 100.0
        );
        assert_eq!(run.ok_over_1m, 0, "{preset}");
    }
}

/// A fix thrown 14 m off for six seconds mid-walk (5.5 of its σ, farther than the
/// relocalization window's half side) must not drag a matching track off, nor make a wrong
/// pose `ok`.
#[test]
fn a_gps_outlier_does_not_pull_a_matching_track_away() {
    for (preset, offset_m) in [("plain", [0.0, -14.0]), ("t-junction", [12.0, 8.0])] {
        let outlier = GpsOutlier {
            from_s: 20.0,
            to_s: 26.0,
            offset_m,
        };
        let run = track(preset, 40.0, 4.0, Some(outlier));
        let n = run.errors_m.len() as f64;
        let safe = run.errors_m.iter().filter(|&&e| e < 0.65).count() as f64 / n;
        println!(
            "{preset} with a GPS outlier: {:.1}% under 65 cm, 95th {:.3} m; {} ok over 1 m",
            safe * 100.0,
            percentile(&run.errors_m, 0.95),
            run.ok_over_1m
        );
        assert!(safe >= 0.95, "{preset}: {:.1}% under 65 cm", safe * 100.0);
        assert_eq!(run.ok_over_1m, 0, "{preset}");
    }
}
