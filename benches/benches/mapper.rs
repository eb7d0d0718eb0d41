//! Mapper benchmarks on the real Velodyne pair (`../shared/data/small_gicp/data`): voxel
//! downsampling, normals, and each registration method, preprocessing included (as
//! `priormap register` reports `elapsed_s`). Run: `cd benches && cargo bench`.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Isometry3;
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_formats::PointCloud;
use priormap_mapper::neighbors::{local_shapes, Neighbors};
use priormap_mapper::preprocess::voxel_downsample;
use priormap_mapper::registration::{
    align_global, register, GlobalConfig, Method, RegistrationConfig,
};

fn pair() -> Option<(PointCloud, PointCloud)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/small_gicp/data");
    let read = |name: &str| read_cloud(&dir.join(name), &ReadOptions::default()).ok();
    match (read("source.ply"), read("target.ply")) {
        (Some(s), Some(t)) => Some((s, t)),
        _ => {
            eprintln!("skipped: {} is absent", dir.display());
            None
        }
    }
}

fn mapper(c: &mut Criterion) {
    let Some((source, target)) = pair() else {
        return;
    };
    c.bench_function("voxel_downsample 0.1 m", |b| {
        b.iter(|| voxel_downsample(&source, 0.1))
    });
    let down = voxel_downsample(&source, 0.1);
    c.bench_function("normals k=10 (0.1 m voxels)", |b| {
        b.iter(|| local_shapes(&Neighbors::new(down.xyz.clone()), 10))
    });
    let guess = Isometry3::identity();
    for (name, method) in [
        ("icp", Method::Icp),
        ("plane", Method::PointToPlane),
        ("gicp", Method::Gicp),
    ] {
        let cfg = RegistrationConfig::for_method(method);
        c.bench_function(
            &format!("register {name} (0.1 m, preprocessing included)"),
            |b| b.iter(|| register(&source, &target, &guess, &cfg)),
        );
    }
    let gicp = RegistrationConfig {
        voxel_size_m: 0.25,
        ..RegistrationConfig::for_method(Method::Gicp)
    };
    c.bench_function("register gicp (0.25 m, preprocessing included)", |b| {
        b.iter(|| register(&source, &target, &guess, &gicp))
    });
    c.bench_function("global alignment (FPFH + RANSAC)", |b| {
        b.iter(|| align_global(&source, &target, &GlobalConfig::default()))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = mapper
}
criterion_main!(benches);
