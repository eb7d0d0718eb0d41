//! The simulator's truth is checkable: independent methods agree, noise is as stated, and
//! the same seed gives the same bytes.

use nalgebra::{Point3, Vector3};
use priormap_formats::ClassId;

use super::camera::D435I_848X480;
use super::lidar::{mapping_walk, record_walk, sweep, LidarConfig};
use super::params::{SceneParams, PRESETS};
use super::raycast::Caster;
use super::scene::Scene;
use super::session::{pedestrian_walk, record_session, true_labels, SessionConfig};
use super::walk::{Leg, Walk};

#[test]
fn every_preset_builds_a_consistent_scene() {
    for name in PRESETS {
        let scene = Scene::new(SceneParams::preset(name).unwrap());
        let n_cw = if name == "t-junction" { 3 } else { 4 };
        assert_eq!(scene.plan.crosswalks.len(), n_cw, "{name}");
        assert_eq!(scene.mesh.class.len(), scene.mesh.len());
        // Every crosswalk has a tactile warning plate on the ground at both ends.
        for cw in &scene.plan.crosswalks {
            for plate in &cw.plates {
                let [x, y] = plate.center();
                assert_eq!(
                    scene.plan.surface_at(x, y).class,
                    ClassId::TACTILE_WARNING,
                    "{name} {}",
                    cw.id
                );
            }
        }
    }
}

#[test]
fn rasterized_labels_match_ray_cast_labels() {
    let scene = Scene::new(SceneParams::preset("plain").unwrap());
    let caster = Caster::new(&scene.mesh);
    let cfg = SessionConfig {
        pedestrians: 0,
        cars: 0,
        ..Default::default()
    };
    let walk = pedestrian_walk(&scene, 20.0);
    let k = D435I_848X480;
    let (mut agree, mut total) = (0usize, 0usize);
    let mut depth_errors = Vec::new();
    for t in [2.0, 7.0, 12.0, 18.0] {
        let (map_from_camera, r) = true_labels(&scene, &cfg, &walk, t);
        for v in (3..k.height).step_by(7) {
            for u in (5..k.width).step_by(11) {
                // The ray through the pixel as the localizer's camera model has it.
                let ray = k.unproject(u as f64, v as f64).normalize();
                let d = map_from_camera.rotation * ray;
                let o = map_from_camera * Point3::origin();
                let hit = caster.cast(
                    [o.x as f32, o.y as f32, o.z as f32],
                    [d.x as f32, d.y as f32, d.z as f32],
                    60.0,
                );
                let cast_class = hit.map_or(0, |h| scene.mesh.class[h.triangle].0);
                let i = (v * k.width + u) as usize;
                total += 1;
                agree += (cast_class == r.class[i]) as usize;
                // Depth along the optical axis, where both saw the same class.
                if let Some(h) = hit.filter(|_| cast_class == r.class[i]) {
                    let cast_depth_m = h.range_m as f64 * ray.z;
                    depth_errors.push((r.depth_m[i] as f64 - cast_depth_m).abs() / cast_depth_m);
                }
            }
        }
    }
    // Half a pixel's shift between the rasterizer and the camera model (0.05° of pitch)
    // puts the ground's depth off by about 0.2%.
    depth_errors.sort_by(f64::total_cmp);
    let median = depth_errors[depth_errors.len() / 2];
    assert!(
        median < 2e-4,
        "the rasterized depth is off the ray-cast one by {:.3}% (median)",
        100.0 * median
    );
    let share = agree as f64 / total as f64;
    println!(
        "rasterizer and ray caster agree on {:.3}% of {total} pixels",
        100.0 * share
    );
    assert!(
        share > 0.99,
        "rasterizer and ray caster agree on {:.2}% of {total} pixels",
        100.0 * share
    );
}

#[test]
fn lidar_ranges_match_the_mesh_within_the_stated_noise() {
    let scene = Scene::new(SceneParams::preset("plain").unwrap());
    let caster = Caster::new(&scene.mesh);
    // A scanner held still on the sidewalk: every road return's true range follows from the
    // road plane z = 0, independently of the mesh.
    let walk = Walk::new(
        [9.0, 8.5, 0.3],
        &[Leg::Wait {
            face_yaw_rad: 0.3,
            duration_s: 1.0,
        }],
        1.0,
        1.3,
        0.0,
    );
    let cfg = LidarConfig::default();
    let cloud = sweep(&scene, &caster, &walk, &cfg, 0.2, 5);
    let pose = walk.pose_at(0.2, scene.params.curb_height_m);
    let classes = cloud.classes().unwrap();
    let mut errors = Vec::new();
    for (i, class) in classes.iter().enumerate() {
        if *class != ClassId::ROAD {
            continue;
        }
        let p = cloud.point(i);
        let v = Vector3::new(p[0], p[1], p[2]);
        let d = pose.rotation * v.normalize();
        let o = pose.translation.vector;
        if d.z > -0.05 {
            continue;
        }
        errors.push(v.norm() - (-o.z / d.z));
    }
    assert!(errors.len() > 5000, "{} road returns", errors.len());
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let sd = (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errors.len() as f64).sqrt();
    assert!(mean.abs() < 0.003, "mean range error {mean} m");
    assert!(
        (sd - cfg.range_noise_m).abs() < 0.004,
        "range noise sd {sd} m, stated {} m",
        cfg.range_noise_m
    );
    assert!(
        cloud.len() > 20_000 && cloud.len() <= 60_000,
        "{} points a sweep",
        cloud.len()
    );
}

#[test]
fn paint_is_brighter_than_asphalt_for_the_lidar() {
    let scene = Scene::new(SceneParams::preset("plain").unwrap());
    let caster = Caster::new(&scene.mesh);
    let walk = mapping_walk(&scene, 1.2, 1);
    let cloud = sweep(&scene, &caster, &walk, &LidarConfig::default(), 3.0, 9);
    let classes = cloud.classes().unwrap();
    let intensity = cloud.intensity.as_ref().unwrap();
    let mean = |c: ClassId| {
        let v: Vec<f32> = (0..cloud.len())
            .filter(|&i| classes[i] == c)
            .map(|i| intensity[i])
            .collect();
        v.iter().sum::<f32>() / v.len().max(1) as f32
    };
    assert!(
        mean(ClassId::CROSSWALK) > 2.0 * mean(ClassId::ROAD),
        "crosswalk {} vs road {}",
        mean(ClassId::CROSSWALK),
        mean(ClassId::ROAD)
    );
    assert!(mean(ClassId::TACTILE_WARNING) > 2.0 * mean(ClassId::ROAD));
}

#[test]
fn the_same_seed_gives_byte_identical_files() {
    let dirs = [tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap()];
    let scene = Scene::new(SceneParams::preset("dense").unwrap());
    for d in &dirs {
        let again = Scene::new(SceneParams::preset("dense").unwrap());
        let files = again.write(d.path()).unwrap();
        assert!(files.len() >= 7);
        let cfg = SessionConfig {
            duration_s: 1.0,
            fps: 4.0,
            ..Default::default()
        };
        record_session(&scene, &cfg, &d.path().join("s.mcap"), &mut |_, _| {}).unwrap();
        let lidar = LidarConfig {
            max_scans: 2,
            ..Default::default()
        };
        record_walk(&scene, &lidar, &d.path().join("walk"), &mut |_, _| {}).unwrap();
    }
    for name in [
        "scene.toml",
        "mesh.ply",
        "scene.glb",
        "annotations.geojson",
        "truth_labels.png",
        "truth_labels.json",
        "bev.png",
        "s.mcap",
        "walk/scans/000000.pcd",
        "walk/scans/000001.pcd",
        "walk/poses.tum",
        "walk/stereo.ply",
        "walk/map_from_stereo.txt",
    ] {
        let a = std::fs::read(dirs[0].path().join(name)).unwrap();
        let b = std::fs::read(dirs[1].path().join(name)).unwrap();
        assert!(a == b, "{name} differs between two runs with the same seed");
    }
}

/// Painting the scene's unlabelled sampled points from its GeoJSON truth gives nearly every
/// ground point its true class (the truth mesh's), and the ground segmentation finds the
/// ground without labels.
#[test]
fn painted_points_take_their_true_ground_class() {
    use priormap_formats::taxonomy::ClassKind;
    use priormap_mapper::annotation::from_geojson;
    use priormap_mapper::ground::{segment, GroundConfig};
    use priormap_mapper::paint::{paint, PaintConfig};

    let scene = Scene::new(SceneParams::preset("plain").unwrap());
    let truth_cloud = super::map_points::sample_mesh(&scene.mesh, 0.1, 3);
    let truth = truth_cloud.classes().unwrap();
    let mut cloud = truth_cloud.clone();
    cloud.labels = None;
    let fc = super::exports::annotations(&scene.plan, &scene.georef);
    let areas = from_geojson(&fc, &scene.georef, None).unwrap().areas;
    let seg = segment(&cloud, &GroundConfig::default());
    paint(&mut cloud, &seg.surface, &areas, &PaintConfig::default());
    let painted = cloud.classes().unwrap();
    let is_ground_class = |c: ClassId| c.info().is_some_and(|i| i.kind == ClassKind::Ground);
    let (mut right, mut total, mut seg_right) = (0usize, 0usize, 0usize);
    for (i, t) in truth.iter().enumerate() {
        // Curb faces are vertical: whether a face point counts as ground is moot.
        if is_ground_class(*t) && *t != ClassId::CURB {
            total += 1;
            right += usize::from(painted[i] == *t);
            seg_right += usize::from(seg.is_ground[i]);
        }
    }
    let share = right as f64 / total as f64;
    let seg_share = seg_right as f64 / total as f64;
    println!("{right} of {total} ground points painted their true class ({share:.4}); {seg_share:.4} found as ground");
    assert!(share > 0.99, "{share}");
    assert!(seg_share > 0.99, "{seg_share}");
    // Points of objects and buildings above the ground band stay off the ground.
    let (mut raised, mut raised_ground) = (0usize, 0usize);
    for (i, t) in truth.iter().enumerate() {
        let p = cloud.point(i);
        let g = seg.surface.height_at([p[0], p[1]], 1.0);
        if !is_ground_class(*t) && g.is_some_and(|g| p[2] - g > 0.3) {
            raised += 1;
            raised_ground += usize::from(seg.is_ground[i]);
        }
    }
    println!("{raised_ground} of {raised} raised points called ground");
    assert!((raised_ground as f64) < 0.01 * raised as f64);
}

/// Label transfer from 100 frames along the walk with 10% segmentation mistakes (and people
/// and cars in view): nearly every map point the camera saw takes its true class.
#[test]
fn labels_transferred_from_segmented_frames_are_true() {
    use priormap_mapper::transfer::{LabelTransfer, TransferConfig};

    use super::queries::{queries, QueryConfig};

    let scene = Scene::new(SceneParams::preset("plain").unwrap());
    let truth_cloud = super::map_points::sample_mesh(&scene.mesh, 0.1, 5);
    let truth = truth_cloud.classes().unwrap();
    let mut cloud = truth_cloud.clone();
    cloud.labels = None;
    let frames = queries(&scene, 100, &QueryConfig::default());
    let cfg = TransferConfig {
        point_spacing_m: 0.1,
        ..Default::default()
    };
    let mut transfer = LabelTransfer::new(cloud.len(), cfg);
    for f in &frames {
        transfer.add_frame(&cloud, &f.camera, &f.map_from_camera, &f.labels);
    }
    let winners = transfer.winners();
    let (mut seen, mut right) = (0usize, 0usize);
    for (w, t) in winners.iter().zip(&truth) {
        if let Some(w) = w {
            seen += 1;
            right += usize::from(w == t);
        }
    }
    let share = right as f64 / seen as f64;
    println!(
        "{seen} of {} points seen; {right} took their true class ({share:.4})",
        truth.len()
    );
    assert!(seen > truth.len() / 10, "too few points seen: {seen}");
    assert!(share >= 0.95, "{share}");
    assert_eq!(transfer.apply(&mut cloud), seen);
}
