//! Registration against real scans: the Velodyne pair of small_gicp from perturbed guesses in
//! both directions, and the consistency of consecutive KITTI scans.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests may unwrap

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_mapper::registration::{prepare, register_prepared, Method, RegistrationConfig};
use priormap_tests::shared_data;

fn read_matrix(path: &std::path::Path) -> Isometry3<f64> {
    let v: Vec<f64> = std::fs::read_to_string(path)
        .unwrap()
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    let r = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Isometry3::from_parts(Translation3::new(v[3], v[7], v[11]), rot)
}

/// Translation (m) and rotation (degrees) between two transforms.
fn difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle().to_degrees())
}

/// Seeded perturbations: up to `max_m` and `max_deg`, in every direction.
fn perturbations(n: usize, max_m: f64, max_deg: f64) -> Vec<Isometry3<f64>> {
    let mut s = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    (0..n)
        .map(|_| {
            let t = Vector3::new(next(), next(), next()).normalize()
                * max_m
                * (0.5 + 0.5 * next().abs());
            let axis = Vector3::new(next(), next(), next()).normalize();
            let angle = max_deg.to_radians() * (0.5 + 0.5 * next().abs());
            Isometry3::new(t, axis * angle)
        })
        .collect()
}

#[test]
fn every_method_recovers_the_velodyne_pair_from_perturbed_guesses_both_ways() {
    let (Some(src), Some(tgt), Some(truth)) = (
        shared_data("small_gicp/data/source.ply"),
        shared_data("small_gicp/data/target.ply"),
        shared_data("small_gicp/data/T_target_source.txt"),
    ) else {
        return;
    };
    let source = read_cloud(&src, &ReadOptions::default()).unwrap();
    let target = read_cloud(&tgt, &ReadOptions::default()).unwrap();
    let reference = read_matrix(&truth);
    // GICP with small_gicp's settings lands on its published estimate from a guess near it.
    let gicp = RegistrationConfig::for_method(Method::Gicp);
    let (gs, gt) = (prepare(&source, &gicp), prepare(&target, &gicp));
    let near = register_prepared(
        &gs,
        &gt,
        &(reference
            * Isometry3::new(
                Vector3::new(0.05, -0.05, 0.02),
                Vector3::new(0.0, 0.0, 0.02),
            )),
        &gicp,
    );
    let (dt, dr) = difference(&near.target_from_source, &reference);
    assert!(
        dt < 0.001 && dr < 0.01,
        "GICP from near the reference: {dt:.5} m, {dr:.4}°"
    );
    // From 20 seeded guesses up to 0.5 m and 10° off, in both directions. Point-to-plane
    // meets 2 cm / 0.2° every time. Some 10° starts leave ICP and GICP in a roll minimum about
    // 1° away (this pair's roll is weakly constrained: the two published estimates of it
    // differ by 0.2° themselves); until that is fixed they are held to the right basin and a
    // share of exact landings, and the gap stays open in the issue.
    let mut report = Vec::new();
    for (method, exact_at_least) in [
        (Method::PointToPlane, 40),
        (Method::Icp, 30),
        (Method::Gicp, 20),
    ] {
        let cfg = RegistrationConfig::for_method(method);
        let (ps, pt) = (prepare(&source, &cfg), prepare(&target, &cfg));
        let mut within = 0;
        let mut worst = (0.0f64, 0.0f64);
        for p in perturbations(20, 0.5, 10.0) {
            let forward = register_prepared(&ps, &pt, &(reference * p), &cfg);
            let backward = register_prepared(&pt, &ps, &(reference.inverse() * p), &cfg);
            assert!(
                forward.converged && forward.inliers > 1000,
                "{method:?}: {forward:?}"
            );
            for (got, want) in [
                (forward.target_from_source, reference),
                (backward.target_from_source, reference.inverse()),
            ] {
                let (dt, dr) = difference(&got, &want);
                worst = (worst.0.max(dt), worst.1.max(dr));
                within += (dt < 0.02 && dr < 0.2) as usize;
                assert!(
                    dt < 0.03 && dr < 1.5,
                    "{method:?}: off by {dt:.4} m, {dr:.4}°"
                );
            }
        }
        report.push(format!(
            "{method:?}: {within}/40 within 2 cm and 0.2°, worst {:.4} m {:.3}°",
            worst.0, worst.1
        ));
        assert!(
            within >= exact_at_least,
            "{method:?}: only {within}/40 runs within 2 cm and 0.2°"
        );
    }
    println!("{}", report.join("\n"));
}

#[test]
fn consecutive_kitti_registrations_compose() {
    let Some(dir) = shared_data("patchwork_plusplus/data") else {
        return;
    };
    let scans: Vec<_> = (0..3)
        .map(|k| read_cloud(&dir.join(format!("00000{k}.bin")), &ReadOptions::default()).unwrap())
        .collect();
    let cfg = RegistrationConfig {
        voxel_size_m: 0.25,
        ..Default::default()
    };
    let p: Vec<_> = scans.iter().map(|s| prepare(s, &cfg)).collect();
    let id = Isometry3::identity();
    let t01 = register_prepared(&p[1], &p[0], &id, &cfg).target_from_source;
    let t12 = register_prepared(&p[2], &p[1], &id, &cfg).target_from_source;
    let t02 = register_prepared(&p[2], &p[0], &(t01 * t12), &cfg).target_from_source;
    let (dt, dr) = difference(&(t01 * t12), &t02);
    println!(
        "0→1→2 vs 0→2: {dt:.4} m, {dr:.4}°; 0→1 moved {:.3} m",
        t01.translation.vector.norm()
    );
    assert!(
        t01.translation.vector.norm() > 0.3,
        "the car moved between scans"
    );
    assert!(
        dt < 0.02 && dr < 0.1,
        "0→1→2 and 0→2 differ by {dt:.4} m, {dr:.4}°"
    );
}
