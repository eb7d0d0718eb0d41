//! `priormap build`, end to end on a simulated hand-held LiDAR walk: the built trajectory
//! against the true poses (ATE after SE(3) alignment), the map against the true mesh, and the
//! stereo cloud's recovered offset against the one it was recorded with.

use crate::support;

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};
use priormap_formats::Aabb;

use priormap_formats::map::Map;
use priormap_formats::trajectory::{read_tum, StampedPose};
use priormap_mapper::registration::kabsch;

fn priormap(args: &[&str]) -> String {
    String::from_utf8_lossy(&support::priormap(args).stdout).into_owned()
}

/// Simulates the scene into `dir/scene` and a LiDAR walk through it into `dir/walk`, with
/// `args` for `simulate lidar-walk`.
fn simulate_walk(dir: &std::path::Path, args: &[&str]) {
    let d = |p: &str| dir.join(p).to_str().unwrap().to_string();
    priormap(&["simulate", "scene", "--out", &d("scene")]);
    let (scene, walk) = (d("scene"), d("walk"));
    let mut all = vec!["simulate", "lidar-walk", "--scene", &scene, "--out", &walk];
    all.extend_from_slice(args);
    priormap(&all);
}

/// `priormap build` of the walk in `dir/walk` into `dir/map`, its poses into `dir/est.tum`,
/// with `args` added; the command's standard output.
fn build_walk(dir: &std::path::Path, args: &[&str]) -> String {
    let d = |p: &str| dir.join(p).to_str().unwrap().to_string();
    let (scans, map, est) = (d("walk/scans"), d("map"), d("est.tum"));
    let mut all = vec!["build", &scans, "--out", &map, "--poses-out", &est];
    all.extend_from_slice(args);
    priormap(&all)
}

/// The root mean square of `errors`, metres.
fn rms_m(errors: &[f64]) -> f64 {
    (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt()
}

#[test]
fn the_walk_round_the_first_corner_builds_within_5_cm_ate_on_the_true_mesh_with_its_stereo() {
    let dir = tempfile::tempdir().unwrap();
    let d = |p: &str| dir.path().join(p).to_str().unwrap().to_string();
    // Every 10 Hz sweep of the first 26 s: the sidewalk, the turns on the spot at the first
    // corner (69°/s, starting and stopping within a sweep), the crossing and the far kerb.
    simulate_walk(
        dir.path(),
        &["--keep-every", "1", "--max-scans", &SCANS.to_string()],
    );
    let summary = build_walk(
        dir.path(),
        &[
            "--refine-rounds",
            "2",
            "--gps",
            &d("walk/gps.csv"),
            "--origin",
            "40.4446,-79.9427,270",
            "--stereo",
            &d("walk/stereo.ply"),
            "--stereo-transform-out",
            &d("map_from_stereo.txt"),
            "--json",
        ],
    );
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(summary["scans"], SCANS);
    let truth = read_tum(&dir.path().join("walk/poses.tum")).unwrap();
    let est = read_tum(&dir.path().join("est.tum")).unwrap();
    assert_eq!(truth.len(), est.len());
    for (t, e) in truth.iter().zip(&est) {
        assert_eq!(
            t.stamp_ns, e.stamp_ns,
            "one pose per scan, at its first stamp"
        );
    }
    // Georeferenced by the walk's RTK fixes (2 cm noise) into the scene's ENU frame: the
    // trajectory lies on the truth without any alignment.
    assert!(
        summary["gps"]["rmse_m"].as_f64().unwrap() < 0.1,
        "{summary}"
    );
    let unaligned: Vec<f64> = est
        .iter()
        .zip(&truth)
        .map(|(e, t)| {
            (e.map_from_body.translation.vector - t.map_from_body.translation.vector).norm()
        })
        .collect();
    let unaligned_rmse = rms_m(&unaligned);
    println!("georeferenced ATE rmse {unaligned_rmse:.4} m (no alignment)");
    assert!(
        unaligned_rmse <= 0.06,
        "georeferenced ATE {unaligned_rmse:.4} m"
    );
    // ATE: positions after the best rigid alignment of the estimate onto the truth.
    let (align, errors) = aligned_errors(&est, &truth);
    let rmse = rms_m(&errors);
    let max = errors.iter().copied().fold(0.0, f64::max);
    println!("ATE rmse {rmse:.4} m, max {max:.4} m over {SCANS} scans");
    assert!(
        rmse <= 0.05 && max < 0.25,
        "ATE rmse {rmse:.4} m, max {max:.4} m"
    );

    // The stereo rig's cloud lands where it was recorded: its true place in the scene (the
    // first scan's true pose times the rig offset) in the frame of the map the trajectory's
    // best alignment places.
    let world_from_stereo = truth[0].map_from_body * read_rows(&d("walk/map_from_stereo.txt"));
    let map_from_stereo = read_rows(&d("map_from_stereo.txt"));
    let off = (align * map_from_stereo).inverse() * world_from_stereo;
    let (off_m, off_deg) = (
        off.translation.vector.norm(),
        off.rotation.angle().to_degrees(),
    );
    println!(
        "stereo offset recovered within {:.1} cm and {off_deg:.3}° (rmse {:.3} m, {} points coloured)",
        off_m * 100.0,
        summary["stereo_rmse_m"],
        summary["points_coloured"]
    );
    assert!(
        off_m <= 0.03 && off_deg <= 0.3,
        "stereo offset {off_m:.4} m, {off_deg:.3}°"
    );

    // The map reads back with the walk's points, georeferenced, and lies on the true
    // surfaces where it was placed.
    let map = Map::open(&dir.path().join("map")).unwrap();
    assert!(map.manifest().georef.is_some());
    let points: u64 = map.manifest().tiles.iter().map(|t| t.points).sum();
    assert_eq!(points, summary["points"].as_u64().unwrap());
    assert!(points > 100_000);
    let cloud = map
        .points_in(&Aabb {
            min: [f64::MIN; 3],
            max: [f64::MAX; 3],
        })
        .unwrap();
    let mesh = Mesh::read(&dir.path().join("scene/mesh.ply"));
    let stride = (cloud.len() / 20_000).max(1);
    let median_distance = |world_from_map: &nalgebra::Isometry3<f64>, what: &str| {
        let mut distances: Vec<f64> = (0..cloud.len())
            .step_by(stride)
            .map(|i| {
                let p = Vector3::from(cloud.point(i));
                mesh.distance_m(&(world_from_map * Point3::from(p)).coords)
            })
            .collect();
        distances.sort_by(f64::total_cmp);
        let median = distances[distances.len() / 2];
        let p90 = distances[distances.len() * 9 / 10];
        println!("map to mesh, {what}: median {median:.4} m, 90th percentile {p90:.4} m");
        median
    };
    // The map's own accuracy: placed as the trajectory's best alignment places it.
    let median = median_distance(&align, "aligned");
    assert!(
        median <= 0.03,
        "median distance to the true mesh {median:.4} m"
    );
    // Where the GPS fixes put it: the anchoring's few centimetres come on top.
    let median = median_distance(&nalgebra::Isometry3::identity(), "georeferenced");
    assert!(
        median <= 0.06,
        "median distance to the true mesh, georeferenced {median:.4} m"
    );
}

/// The position errors of `est` against `truth` after the best rigid alignment of the one onto
/// the other (metres), and that alignment.
fn aligned_errors(
    est: &[StampedPose],
    truth: &[StampedPose],
) -> (nalgebra::Isometry3<f64>, Vec<f64>) {
    let align = kabsch(est.iter().zip(truth).map(|(e, t)| {
        (
            e.map_from_body.translation.vector,
            t.map_from_body.translation.vector,
        )
    }))
    .unwrap();
    let errors = est
        .iter()
        .zip(truth)
        .map(|(e, t)| {
            ((align * e.map_from_body).translation.vector - t.map_from_body.translation.vector)
                .norm()
        })
        .collect();
    (align, errors)
}

#[test]
fn a_walk_kept_once_a_second_builds_through_its_turns_on_the_spot() {
    // The simulator's default keeps one sweep a second: the walker moves 1.2 m and turns up
    // to 69° between scans, and the scans stop and turn at the first corner. The motion
    // model alone loses such a walk; the odometry's recovery must find it again each time.
    let dir = tempfile::tempdir().unwrap();
    simulate_walk(dir.path(), &["--max-scans", "40"]);
    build_walk(dir.path(), &["--refine-rounds", "0"]);
    let truth = read_tum(&dir.path().join("walk/poses.tum")).unwrap();
    let est = read_tum(&dir.path().join("est.tum")).unwrap();
    assert_eq!(truth.len(), est.len());
    let (_, errors) = aligned_errors(&est, &truth);
    let rmse = rms_m(&errors);
    let max = errors.iter().copied().fold(0.0, f64::max);
    println!(
        "1 Hz walk: ATE rmse {rmse:.4} m, max {max:.4} m over {} scans",
        est.len()
    );
    assert!(
        rmse <= 0.08 && max < 0.15,
        "ATE rmse {rmse:.4} m, max {max:.4} m"
    );
}

#[test]
fn a_walk_twice_round_the_junction_closes_its_loops_at_the_defaults() {
    // Twice round the loop at one sweep a second: on the second lap every keyframe of the
    // first is passed again. The loop closures register the scan's own returns, so they must
    // be found whatever voxel size the odometry thins its frames to.
    let dir = tempfile::tempdir().unwrap();
    simulate_walk(dir.path(), &["--laps", "2"]);
    let summary = build_walk(dir.path(), &["--refine-rounds", "0", "--json"]);
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    let loops = summary["loop_closures"].as_u64().unwrap();
    let keyframes = summary["keyframes"].as_u64().unwrap();
    let truth = read_tum(&dir.path().join("walk/poses.tum")).unwrap();
    let est = read_tum(&dir.path().join("est.tum")).unwrap();
    let (_, errors) = aligned_errors(&est, &truth);
    let rmse = rms_m(&errors);
    println!(
        "two laps: {loops} loop closures, {keyframes} keyframes, ATE rmse {rmse:.4} m over {} scans",
        est.len()
    );
    // About one closure per keyframe of the first lap (21 of 18 when written).
    assert!(
        loops >= keyframes / 2,
        "{loops} loop closures for {keyframes} keyframes"
    );
    assert!(rmse <= 0.1, "ATE rmse {rmse:.4} m");
}

#[test]
fn a_walk_kept_at_2_hz_twice_round_builds_within_7_cm_ate_at_the_defaults() {
    // Every fifth 10 Hz sweep: 0.6 m and up to a stop and a 90° turn between scans. The
    // refinement deskews each sweep with the motion the odometry measured over it (the chord
    // to a scan 0.5 s later misses the turns within it: 8.0 cm ATE rmse, where the poses
    // before refinement were at 6.1 cm).
    let dir = tempfile::tempdir().unwrap();
    simulate_walk(dir.path(), &["--laps", "2", "--keep-every", "5"]);
    let graph = dir.path().join("graph.tum");
    build_walk(dir.path(), &["--graph-poses-out", graph.to_str().unwrap()]);
    let truth = read_tum(&dir.path().join("walk/poses.tum")).unwrap();
    let rmse = |path: &std::path::Path| {
        let est = read_tum(path).unwrap();
        assert_eq!(truth.len(), est.len());
        rms_m(&aligned_errors(&est, &truth).1)
    };
    let (before, after) = (rmse(&graph), rmse(&dir.path().join("est.tum")));
    println!(
        "2 Hz walk twice round: ATE rmse {before:.4} m before refinement, {after:.4} m after, over {} scans",
        truth.len()
    );
    assert!(after <= 0.07, "ATE rmse {after:.4} m after refinement");
    assert!(
        after <= before + 0.005,
        "refinement worsened ATE rmse from {before:.4} m to {after:.4} m"
    );
}

/// A row-major 4×4 rigid transform, as `priormap build --stereo-transform-out` and the
/// simulator write it.
fn read_rows(path: &str) -> nalgebra::Isometry3<f64> {
    let v: Vec<f64> = std::fs::read_to_string(path)
        .unwrap()
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    let rows: [[f64; 4]; 4] = std::array::from_fn(|r| std::array::from_fn(|c| v[4 * r + c]));
    priormap_formats::transform::from_rows(&rows).unwrap()
}

/// Sweeps of the walk the build test uses.
const SCANS: usize = 260;

/// The simulator's truth mesh (binary PLY: float x y z; uchar-count uint faces, uchar class)
/// with a 1 m grid over the triangles' footprints for distance queries.
struct Mesh {
    vertices: Vec<Vector3<f64>>,
    triangles: Vec<[usize; 3]>,
    cells: HashMap<(i64, i64), Vec<usize>>,
}

impl Mesh {
    fn read(path: &std::path::Path) -> Mesh {
        let data = std::fs::read(path).unwrap();
        let end = data.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        let header = std::str::from_utf8(&data[..end]).unwrap();
        let count = |element: &str| -> usize {
            let line = header.lines().find(|l| l.starts_with(element)).unwrap();
            line.rsplit(' ').next().unwrap().parse().unwrap()
        };
        let (nv, nf) = (count("element vertex"), count("element face"));
        let f32_at = |o: usize| f32::from_le_bytes(data[o..o + 4].try_into().unwrap()) as f64;
        let u32_at = |o: usize| u32::from_le_bytes(data[o..o + 4].try_into().unwrap()) as usize;
        let vertices: Vec<Vector3<f64>> = (0..nv)
            .map(|i| {
                let o = end + 12 * i;
                Vector3::new(f32_at(o), f32_at(o + 4), f32_at(o + 8))
            })
            .collect();
        let faces_at = end + 12 * nv;
        let triangles: Vec<[usize; 3]> = (0..nf)
            .map(|i| {
                let o = faces_at + 14 * i;
                assert_eq!(data[o], 3, "triangles only");
                [u32_at(o + 1), u32_at(o + 5), u32_at(o + 9)]
            })
            .collect();
        let mut cells: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
        for (t, tri) in triangles.iter().enumerate() {
            let (lo, hi) = tri.iter().fold(
                (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)),
                |(lo, hi), &v| (lo.inf(&vertices[v]), hi.sup(&vertices[v])),
            );
            for x in (lo.x - 0.5).floor() as i64..=(hi.x + 0.5).floor() as i64 {
                for y in (lo.y - 0.5).floor() as i64..=(hi.y + 0.5).floor() as i64 {
                    cells.entry((x, y)).or_default().push(t);
                }
            }
        }
        Mesh {
            vertices,
            triangles,
            cells,
        }
    }

    /// Distance from `p` to the nearest triangle whose footprint is within 0.5 m, metres.
    fn distance_m(&self, p: &Vector3<f64>) -> f64 {
        let cell = (p.x.floor() as i64, p.y.floor() as i64);
        self.cells.get(&cell).map_or(f64::INFINITY, |ts| {
            ts.iter()
                .map(|&t| {
                    let [a, b, c] = self.triangles[t].map(|v| self.vertices[v]);
                    (closest_on_triangle(p, &a, &b, &c) - p).norm()
                })
                .fold(f64::INFINITY, f64::min)
        })
    }
}

/// The point of triangle abc closest to p (Ericson, Real-Time Collision Detection, 5.1.5).
fn closest_on_triangle(
    p: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> Vector3<f64> {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}
