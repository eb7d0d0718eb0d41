//! `priormap transfer-labels`, end to end: an unlabelled simulated map labelled from 60
//! segmented frames along the walk (10% of pixels wrong, people and cars in view) and their
//! true poses; the labels against the labelled twin map (same seed, same points).

use std::path::Path;

use crate::support::{priormap, simulate};
use priormap_formats::map::Map;
use priormap_formats::ClassId;

#[test]
fn labels_transferred_from_frames_match_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let scene = simulate(
        dir.path(),
        "plain",
        &[
            ("map", &["--spacing-m", "0.1", "--unlabelled"]),
            ("truth", &["--spacing-m", "0.1"]),
        ],
    );
    priormap(&[
        "simulate",
        "frames",
        "--scene",
        &scene,
        "--out",
        &d("frames"),
        "--count",
        "60",
    ]);
    let frames = Path::new(&d("frames")).to_path_buf();
    priormap(&[
        "transfer-labels",
        &d("map"),
        "--seg-dir",
        frames.join("seg").to_str().unwrap(),
        "--poses",
        frames.join("poses.tum").to_str().unwrap(),
        "--camera-info",
        frames.join("camera_info.yaml").to_str().unwrap(),
        "--point-spacing-m",
        "0.1",
    ]);
    let (est, truth) = (
        Map::open(Path::new(&d("map"))).unwrap(),
        Map::open(Path::new(&d("truth"))).unwrap(),
    );
    let (mut total, mut seen, mut right) = (0usize, 0usize, 0usize);
    for t in &est.manifest().tiles {
        let e = est.load_tile(t.id).unwrap().points.classes().unwrap();
        let r = truth.load_tile(t.id).unwrap().points.classes().unwrap();
        total += e.len();
        for (e, r) in e.iter().zip(&r) {
            if *e != ClassId::UNLABELED {
                seen += 1;
                right += usize::from(e == r);
            }
        }
    }
    let share = right as f64 / seen as f64;
    println!("{seen} of {total} points labelled; {share:.4} with their true class");
    assert!(seen > total / 10);
    assert!(share >= 0.95, "{share}");
    // A pose list that does not match the images is refused.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_priormap"))
        .args([
            "transfer-labels",
            &d("map"),
            "--seg-dir",
            frames.join("seg").to_str().unwrap(),
            "--poses",
            &d("scene/scene.toml"),
            "--camera-info",
            frames.join("camera_info.yaml").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
}
