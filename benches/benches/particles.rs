//! Particle scoring benchmarks on a real labelled scan (SemanticKITTI 00/000000, in
//! `../shared/data`): one particle's cull, projection and mIoU at the three scoring
//! resolutions of the search (an eighth, a quarter and half of KITTI's 1241 × 376 camera,
//! with the search's renderer), and the source
//! system's way (every point, full resolution) as the baseline. Run: `cd benches && cargo bench`.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_localizer::camera::Camera;
use priormap_localizer::estimate::map_from_camera;
use priormap_localizer::particles::ParticleConfig;
use priormap_localizer::render::{render, RenderBuffers, RenderConfig};
use priormap_localizer::score::{confusion, Segmentation};
use priormap_localizer::scoring_view::{ScoringView, ViewConfig};

fn particles(c: &mut Criterion) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/semantickitti_seq00/sequences/00/velodyne/000000.bin");
    let Ok(scan) = read_cloud(&path, &ReadOptions::default()) else {
        eprintln!("skipped: {} is absent", path.display());
        return;
    };
    let view = ScoringView::new(
        &scan,
        &ViewConfig {
            base_spacing_m: 0.2,
            ..ViewConfig::default()
        },
    );
    let camera = Camera::pinhole(1241, 376, 718.856, 718.856, 607.19, 185.22);
    // The LiDAR frame has x forward and z up; the camera sits 1.7 m above the ground it sees.
    let pose = map_from_camera(&Vector3::new(0.3, 0.0, -0.1), 0.0, 0.05, 0.0);
    let mut buffers = RenderBuffers::default();
    let exact = RenderConfig {
        lod_pixels: 0.0,
        ..RenderConfig::default()
    };
    render(&view, &camera, &pose, &exact, &mut buffers);
    let seg = Segmentation::new(camera.width, camera.height, buffers.class.clone())
        .unwrap_or_else(|| unreachable!());
    let search = ParticleConfig::default().render;
    for (name, scale, cfg) in [
        ("particle 1/8 resolution, level of detail", 0.125, search),
        ("particle 1/4 resolution, level of detail", 0.25, search),
        ("particle 1/2 resolution, level of detail", 0.5, search),
        (
            "particle full resolution, every point (baseline)",
            1.0,
            exact,
        ),
    ] {
        let small = camera.scaled(scale);
        let small_seg = seg.downsampled(small.width, small.height);
        c.bench_function(name, |b| {
            b.iter(|| {
                render(&view, &small, &pose, &cfg, &mut buffers);
                confusion(&small_seg.class, &buffers.class).miou(None, 0.005)
            })
        });
    }
}

criterion_group!(benches, particles);
criterion_main!(benches);
