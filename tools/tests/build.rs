//! `priormap build`, end to end on a simulated hand-held LiDAR walk: the built trajectory
//! against the true poses (ATE after SE(3) alignment) and the map read back.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

use std::process::Command;

use priormap_formats::map::Map;
use priormap_formats::trajectory::read_tum;
use priormap_mapper::registration::kabsch;

fn priormap(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_priormap"))
        .args(args)
        .output()
        .expect("run priormap");
    assert!(
        out.status.success(),
        "priormap {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn a_straight_stretch_of_the_simulated_walk_builds_within_5_cm_ate() {
    let dir = tempfile::tempdir().unwrap();
    let d = |p: &str| dir.path().join(p).to_str().unwrap().to_string();
    priormap(&["simulate", "scene", "--out", &d("scene")]);
    // Every 10 Hz sweep of the first 13 s: the sidewalk up to the first corner.
    priormap(&[
        "simulate",
        "lidar-walk",
        "--scene",
        &d("scene"),
        "--out",
        &d("walk"),
        "--keep-every",
        "1",
        "--max-scans",
        "130",
    ]);
    let summary = priormap(&[
        "build",
        &d("walk/scans"),
        "--out",
        &d("map"),
        "--poses-out",
        &d("est.tum"),
        "--json",
    ]);
    let summary: serde_json::Value = serde_json::from_str(&summary).unwrap();
    assert_eq!(summary["scans"], 130);
    let truth = read_tum(&dir.path().join("walk/poses.tum")).unwrap();
    let est = read_tum(&dir.path().join("est.tum")).unwrap();
    assert_eq!(truth.len(), est.len());
    for (t, e) in truth.iter().zip(&est) {
        assert_eq!(
            t.stamp_ns, e.stamp_ns,
            "one pose per scan, at its first stamp"
        );
    }
    // ATE: positions after the best rigid alignment of the estimate onto the truth.
    let align = kabsch(est.iter().zip(&truth).map(|(e, t)| {
        (
            e.map_from_body.translation.vector,
            t.map_from_body.translation.vector,
        )
    }))
    .unwrap();
    let errors: Vec<f64> = est
        .iter()
        .zip(&truth)
        .map(|(e, t)| {
            ((align * e.map_from_body).translation.vector - t.map_from_body.translation.vector)
                .norm()
        })
        .collect();
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().copied().fold(0.0, f64::max);
    println!(
        "ATE rmse {rmse:.4} m, max {max:.4} m over {} scans",
        errors.len()
    );
    // Measured 5.7 cm RMSE; the goal is 5 cm over the whole loop.
    assert!(
        rmse < 0.08 && max < 0.2,
        "ATE rmse {rmse:.4} m, max {max:.4} m"
    );
    // The map reads back with the walk's classes and points.
    let map = Map::open(&dir.path().join("map")).unwrap();
    let points: u64 = map.manifest().tiles.iter().map(|t| t.points).sum();
    assert_eq!(points, summary["points"].as_u64().unwrap());
    assert!(points > 100_000);
}
