//! Registration against real scans: the Velodyne pair of small_gicp from perturbed guesses in
//! both directions, and the consistency of consecutive KITTI scans.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_formats::PointCloud;
use priormap_mapper::registration::{
    align_global, prepare, prepare_source, register, register_prepared, GlobalConfig, Method,
    RegistrationConfig,
};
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

/// The small_gicp Velodyne pair and its reference `target_from_source`, if the data is there.
fn velodyne_pair() -> Option<(PointCloud, PointCloud, Isometry3<f64>)> {
    let src = shared_data("small_gicp/data/source.ply")?;
    let tgt = shared_data("small_gicp/data/target.ply")?;
    let truth = shared_data("small_gicp/data/T_target_source.txt")?;
    Some((
        read_cloud(&src, &ReadOptions::default()).unwrap(),
        read_cloud(&tgt, &ReadOptions::default()).unwrap(),
        read_matrix(&truth),
    ))
}

#[test]
fn every_method_recovers_the_velodyne_pair_from_perturbed_guesses_both_ways() {
    let Some((source, target, reference)) = velodyne_pair() else {
        return;
    };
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
        dt < 0.01 && dr < 0.05,
        "GICP from near the reference: {dt:.5} m, {dr:.4}°"
    );
    // From 20 seeded guesses up to 0.5 m and 10° off, in both directions, every method lands
    // within 2 cm and 0.2° of the reference and of every other method's answer.
    let mut report = Vec::new();
    let mut answers: Vec<(Method, Isometry3<f64>)> = Vec::new();
    for method in [
        Method::PointToPlane,
        Method::Icp,
        Method::Gicp,
        Method::Colored,
    ] {
        let cfg = RegistrationConfig::for_method(method);
        let (ps, pt) = (prepare(&source, &cfg), prepare(&target, &cfg));
        let mut worst = (0.0f64, 0.0f64);
        for p in perturbations(20, 0.5, 10.0) {
            let forward = register_prepared(&ps, &pt, &(reference * p), &cfg);
            let backward = register_prepared(&pt, &ps, &(reference.inverse() * p), &cfg);
            assert!(
                forward.converged && forward.inliers > 1000,
                "{method:?}: {forward:?}"
            );
            for got in [
                forward.target_from_source,
                backward.target_from_source.inverse(),
            ] {
                let (dt, dr) = difference(&got, &reference);
                worst = (worst.0.max(dt), worst.1.max(dr));
                assert!(
                    dt < 0.02 && dr < 0.2,
                    "{method:?}: off by {dt:.4} m, {dr:.4}°"
                );
                answers.push((method, got));
            }
        }
        report.push(format!(
            "{method:?}: 40/40 within 2 cm and 0.2°, worst {:.4} m {:.3}°",
            worst.0, worst.1
        ));
    }
    for (ma, a) in &answers {
        for (mb, b) in &answers {
            let (dt, dr) = difference(a, b);
            assert!(
                dt < 0.02 && dr < 0.2,
                "{ma:?} and {mb:?} disagree by {dt:.4} m, {dr:.4}°"
            );
        }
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

#[test]
fn global_alignment_with_no_guess_lands_on_the_velodyne_pair_both_ways() {
    let Some((source, target, reference)) = velodyne_pair() else {
        return;
    };
    let global = GlobalConfig::default();
    let cfg = RegistrationConfig::for_method(Method::Gicp);
    for (s, t, want) in [
        (&source, &target, reference),
        (&target, &source, reference.inverse()),
    ] {
        let coarse = align_global(s, t, &global).expect("enough features");
        let (ct, cr) = difference(&coarse.target_from_source, &want);
        // The same seed gives the same answer.
        assert_eq!(align_global(s, t, &global).unwrap(), coarse);
        let fine = register(s, t, &coarse.target_from_source, &cfg);
        let (dt, dr) = difference(&fine.target_from_source, &want);
        println!(
            "global: {} of {} correspondences, {ct:.3} m {cr:.2}° → refined {dt:.4} m {dr:.3}°",
            coarse.inliers, coarse.correspondences
        );
        assert!(ct < 0.5 && cr < 5.0, "coarse: {ct:.3} m, {cr:.2}°");
        assert!(dt < 0.02 && dr < 0.2, "refined: {dt:.4} m, {dr:.3}°");
    }
}

#[test]
fn a_source_prepared_without_target_shapes_registers_exactly_as_a_fully_prepared_one() {
    let Some((source, target, truth)) = velodyne_pair() else {
        return;
    };
    let guess = Translation3::new(0.3, -0.2, 0.05)
        * truth
        * UnitQuaternion::from_euler_angles(0.02, -0.01, 0.08);
    for method in [
        Method::Icp,
        Method::PointToPlane,
        Method::Gicp,
        Method::Colored,
    ] {
        let cfg = RegistrationConfig::for_method(method);
        let target = prepare(&target, &cfg);
        let full = register_prepared(&prepare(&source, &cfg), &target, &guess, &cfg);
        let lean = prepare_source(&source, &cfg);
        let fine = lean.levels.last().unwrap();
        if method != Method::Gicp {
            assert!(fine.normals.is_empty() && fine.covariances.is_empty());
        }
        let r = register_prepared(&lean, &target, &guess, &cfg);
        assert_eq!(r, full, "{method:?}");
        let (dt, dr) = difference(&r.target_from_source, &truth);
        assert!(dt < 0.02 && dr < 0.2, "{method:?}: {dt:.4} m, {dr:.4}°");
    }
}
