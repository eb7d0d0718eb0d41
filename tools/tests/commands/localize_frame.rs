//! `priormap localize-frame`, end to end on simulated files: a scene, its perfect labelled map,
//! one segmented frame (10% mistakes, pedestrians and cars in view) with its camera_info YAML,
//! localized from a prior 5 m and 30° off by both methods (the particles' also refined on the
//! frame's depth image), checked against the true pose.

use std::path::Path;
use std::process::Command;

use crate::support::priormap;
use nalgebra::{Matrix4, Rotation3};

fn matrix(v: &serde_json::Value) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| v[r][c].as_f64().unwrap())
}

#[test]
fn a_simulated_frame_is_localized_within_30_cm_and_3_degrees_with_its_picture() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    priormap(&["simulate", "scene", "--out", &d("scene")]);
    priormap(&[
        "simulate",
        "map",
        "--scene",
        &d("scene"),
        "--out",
        &d("map"),
    ]);
    priormap(&[
        "simulate",
        "frame",
        "--scene",
        &d("scene"),
        "--out",
        &d("frame"),
        "--t-s",
        "78",
    ]);
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(&d("frame")).join("truth.json")).unwrap(),
    )
    .unwrap();
    // The prior 5 m and 30° off the truth: 1.17 m behind and 4.86 m to the right of the
    // camera, which faces +x (fixed here rather than taken from `truth.json`, whose prior the
    // simulator draws after the segmentation's mistakes, so that it moves whenever the
    // rendering changes).
    let at = |k: usize| truth["position_m"][k].as_f64().unwrap();
    let yaw_deg = truth["yaw_deg"].as_f64().unwrap();
    let prior: Vec<String> = [at(0) - 1.17, at(1) - 4.86, yaw_deg - 30.0]
        .iter()
        .map(|v| format!("{v:.3}"))
        .collect();
    let query = [
        "localize-frame",
        "--map",
        &d("map"),
        "--seg",
        &format!("{}/seg.png", d("frame")),
        "--camera-info",
        &format!("{}/camera_info.yaml", d("frame")),
        &format!("--prior={}", prior.join(",")),
        "--range-m",
        "15",
        "--json",
    ];
    let out = priormap(&[&query[..], &["--png", &d("side_by_side.png")]].concat());
    let est: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // `--backend auto` (the default) scores on a hardware GPU, or says in one line that it
    // scores on the CPU.
    if est["backend"] == "cpu" {
        let notice = String::from_utf8_lossy(&out.stderr);
        assert!(notice.contains("scoring on the CPU"), "{notice}");
    }
    let (e, t) = (
        matrix(&est["map_from_camera"]),
        matrix(&truth["map_from_camera"]),
    );
    let error_m = (e.fixed_view::<3, 1>(0, 3) - t.fixed_view::<3, 1>(0, 3)).norm();
    let rotation = Rotation3::from_matrix_unchecked(
        e.fixed_view::<3, 3>(0, 0).transpose() * t.fixed_view::<3, 3>(0, 0),
    );
    let error_deg = rotation.angle().to_degrees();
    println!("{error_m:.3} m, {error_deg:.2}°, {}", est["status"]);
    assert!(
        error_m < 0.3 && error_deg < 3.0,
        "{error_m:.3} m, {error_deg:.2}°"
    );
    assert_eq!(est["status"], "ok");
    assert!(est["score"].as_f64().unwrap() > 0.3);
    let cov = &est["covariance"];
    assert_eq!(cov.as_array().unwrap().len(), 6);
    assert!(cov[0][0].as_f64().unwrap() >= 0.0);
    // The tiles near the prior only: the simulated map has 4 × 4 of 20 m, and 15 m around
    // any prior reach at most 3 × 3 of them.
    assert!(est["tiles_loaded"].as_u64().unwrap() <= 9);
    let picture = image::open(d("side_by_side.png")).unwrap();
    assert_eq!((picture.width(), picture.height()), (3 * 848, 480));
    // The same search scored on the GPU (a software adapter in CI) gives the same estimate.
    let on_cpu = priormap(&[&query[..], &["--backend", "cpu"]].concat());
    let on_cpu: serde_json::Value = serde_json::from_slice(&on_cpu.stdout).unwrap();
    assert_eq!(on_cpu["map_from_camera"], est["map_from_camera"]);
    assert_eq!(on_cpu["backend"], "cpu");
    let on_gpu = Command::new(env!("CARGO_BIN_EXE_priormap"))
        .args(query)
        .args(["--backend", "gpu"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&on_gpu.stderr);
    if !on_gpu.status.success()
        && stderr.contains("no GPU adapter")
        && std::env::var("PRIORMAP_REQUIRE_GPU").as_deref() != Ok("1")
    {
        println!("skipped: --backend gpu: {stderr}");
    } else {
        assert!(on_gpu.status.success(), "--backend gpu: {stderr}");
        let on_gpu: serde_json::Value = serde_json::from_slice(&on_gpu.stdout).unwrap();
        println!("gpu: {}", on_gpu["backend"]);
        assert_ne!(on_gpu["backend"], "cpu");
        assert_eq!(on_gpu["map_from_camera"], on_cpu["map_from_camera"]);
        assert_eq!(on_gpu["status"], on_cpu["status"]);
    }
    // The same search refined on the frame's depth image (millimetres): within 3 cm.
    let out = priormap(
        &[
            &query[..],
            &[
                "--backend",
                "cpu",
                "--depth",
                &format!("{}/depth.png", d("frame")),
            ],
        ]
        .concat(),
    );
    let refined: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let r = matrix(&refined["map_from_camera"]);
    let refined_m = (r.fixed_view::<3, 1>(0, 3) - t.fixed_view::<3, 1>(0, 3)).norm();
    println!("with depth: {refined_m:.3} m, {}", refined["depth_fit"]);
    assert_eq!(refined["depth_fit"]["applied"], true);
    assert!(refined_m < 0.03, "with depth: {refined_m:.3} m");
    assert_eq!(refined["status"], "ok");
    // The same frame by bird's-eye matching, with its depth image.
    let out = priormap(&[
        "localize-frame",
        "--method",
        "bev",
        "--map",
        &d("map"),
        "--seg",
        &format!("{}/seg.png", d("frame")),
        "--depth",
        &format!("{}/depth.png", d("frame")),
        "--camera-info",
        &format!("{}/camera_info.yaml", d("frame")),
        &format!("--prior={}", prior.join(",")),
        "--json",
    ]);
    let est: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let e = matrix(&est["map_from_camera"]);
    let error_m = (e.fixed_view::<2, 1>(0, 3) - t.fixed_view::<2, 1>(0, 3)).norm();
    let yaw_error_deg =
        (est["yaw_deg"].as_f64().unwrap() - truth["yaw_deg"].as_f64().unwrap()).abs();
    println!(
        "bev: {error_m:.3} m, yaw {yaw_error_deg:.2}°, {}",
        est["status"]
    );
    assert!(
        error_m < 0.3 && yaw_error_deg < 2.0,
        "bev: {error_m:.3} m, {yaw_error_deg:.2}°"
    );
    assert_eq!(est["status"], "ok");
    assert_eq!(est["method"], "bev");
}

#[test]
fn a_frame_of_the_wrong_size_or_a_broken_camera_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    priormap(&["simulate", "scene", "--out", &d("scene")]);
    priormap(&[
        "simulate",
        "map",
        "--scene",
        &d("scene"),
        "--out",
        &d("map"),
        "--spacing-m",
        "0.3",
    ]);
    image::GrayImage::new(10, 10).save(d("small.png")).unwrap();
    std::fs::write(
        d("cam.yaml"),
        "image_width: 848\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [606, 0, 424, 0, 606, 240, 0, 0, 1]}\n",
    )
    .unwrap();
    std::fs::write(d("broken.yaml"), "image_width: 848\n").unwrap();
    let run = |seg: &str, cam: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_priormap"))
            .args([
                "localize-frame",
                "--map",
                &d("map"),
                "--seg",
                seg,
                "--camera-info",
                cam,
            ])
            .arg("--prior=0,0,0")
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = run(&d("small.png"), &d("cam.yaml"));
    assert!(
        e.contains("small.png") && e.contains("10×10") && e.contains("848×480"),
        "{e}"
    );
    let e = run(&d("small.png"), &d("broken.yaml"));
    assert!(
        e.contains("broken.yaml") && e.contains("image_height"),
        "{e}"
    );
}
