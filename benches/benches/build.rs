//! Map building from a simulated hand-held LiDAR walk (the first 130 sweeps at 10 Hz, 47 k
//! points each), scans read from disk on every pass as `priormap build` reads them: the
//! whole build (odometry, loop closures, pose graph, refinement, the 5 cm merge; tiles not
//! written) and the odometry alone (no refinement, the same merge).
//!
//! The walk: the folder `PRIORMAP_WALK` names (as `priormap simulate lidar-walk` writes it),
//! else one simulated once into the system's temporary folder with the workspace's release
//! binary (`cargo build --release` at the repository root first). Run:
//! `cd benches && cargo bench --bench build`. `python3 benches/compare_kiss.py WALK` times
//! the same build against KISS-ICP in the same minute.

use std::path::{Path, PathBuf};
use std::process::Command;

use criterion::{criterion_group, criterion_main, Criterion};
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_mapper::build::{build_map, BuildConfig};

/// Sweeps of the simulated walk.
const SCANS: usize = 130;

/// The walk's scan files in walking order, or why there are none.
fn walk_scans() -> Result<Vec<PathBuf>, String> {
    let walk = match std::env::var_os("PRIORMAP_WALK") {
        Some(dir) => PathBuf::from(dir),
        None => simulated_walk()?,
    };
    let scans = walk.join("scans");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&scans)
        .map_err(|e| format!("{}: {e}", scans.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "pcd"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(format!("{} holds no .pcd scans", scans.display()));
    }
    Ok(files)
}

/// The walk simulated into the temporary folder (once: a finished walk is kept).
fn simulated_walk() -> Result<PathBuf, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let priormap = root.join("target/release/priormap");
    if !priormap.exists() {
        return Err(format!(
            "{} is absent (run `cargo build --release` at the repository root, or set \
             PRIORMAP_WALK)",
            priormap.display()
        ));
    }
    let dir = std::env::temp_dir().join(format!("priormap-bench-walk-{SCANS}"));
    let walk = dir.join("walk");
    if walk.join("poses.tum").exists() {
        return Ok(walk);
    }
    let run = |args: &[&str]| -> Result<(), String> {
        let status = Command::new(&priormap)
            .args(args)
            .status()
            .map_err(|e| format!("{}: {e}", priormap.display()))?;
        status
            .success()
            .then_some(())
            .ok_or(format!("priormap {} failed: {status}", args.join(" ")))
    };
    let (scene, walk_arg) = (dir.join("scene"), walk.to_string_lossy().into_owned());
    let scene_arg = scene.to_string_lossy().into_owned();
    run(&["simulate", "scene", "--out", &scene_arg])?;
    let scans = SCANS.to_string();
    run(&[
        "simulate",
        "lidar-walk",
        "--scene",
        &scene_arg,
        "--out",
        &walk_arg,
        "--keep-every",
        "1",
        "--max-scans",
        &scans,
    ])?;
    Ok(walk)
}

fn build(c: &mut Criterion) {
    let files = match walk_scans() {
        Ok(files) => files,
        Err(why) => {
            eprintln!("skipped: {why}");
            return;
        }
    };
    let read = |i: usize| read_cloud(&files[i], &ReadOptions::default());
    let mut group = c.benchmark_group(format!("build {} scans", files.len()));
    group.sample_size(10);
    for (name, cfg) in [
        ("whole build (defaults)", BuildConfig::default()),
        (
            "odometry and merge (no refinement)",
            BuildConfig {
                refine_rounds: 0,
                ..BuildConfig::default()
            },
        ),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| build_map(files.len(), &read, &cfg, &mut |_, _, _| {}).expect("build"))
        });
    }
    group.finish();
}

criterion_group!(benches, build);
criterion_main!(benches);
