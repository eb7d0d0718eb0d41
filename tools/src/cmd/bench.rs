//! `priormap bench formats`: read speed of every cloud format, in points per second.
//!
//! A synthetic cloud (positions, intensity, colour, labels) is written in each format, then
//! each file is read `--repeats` times; the best time counts. The baseline, measured in the
//! same run, is reading the same bytes from disk without decoding (`std::fs::read`), so each
//! format's figure also comes as a ratio against pure I/O.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Result};
use priormap_formats::cloud::Labels;
use priormap_formats::io::pcd::{self, PcdEncoding};
use priormap_formats::io::{read_cloud, write_cloud, ReadOptions};
use priormap_formats::{LabelScheme, PointCloud};
use serde_json::json;

/// Arguments of `priormap bench`.
#[derive(clap::Args)]
pub struct Args {
    /// What to measure: `formats` (reading each cloud format), `particles` (particle
    /// scoring) or `bev` (bird's-eye matching), the last two on a simulated intersection.
    pub what: String,
    /// `particles`, `bev`: the scene preset.
    #[arg(long, default_value = "plain")]
    pub preset: String,
    /// `particles`, `bev`: simulated queries to localize.
    #[arg(long, default_value_t = 5)]
    pub queries: usize,
    /// `particles`, `bev`: share of pixels the simulated segmentation network gets wrong.
    #[arg(long, default_value_t = 0.1)]
    pub seg_error_rate: f64,
    /// `particles`, `bev`: the simulated depth camera's noise, metres per square metre of
    /// depth (1σ; a D435's is about 0.004; 0: perfect depth).
    #[arg(long, default_value_t = 0.004)]
    pub depth_noise_per_m2: f64,
    /// Points in the synthetic cloud.
    #[arg(long, default_value_t = 1_000_000)]
    pub points: usize,
    /// Reads per file; the fastest counts.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Also time these existing files.
    #[arg(long)]
    pub file: Vec<PathBuf>,
    /// `particles`: where particles are scored (`cpu`, `gpu`, `auto`); on a GPU the same
    /// searches also run on the CPU in the same run, for the ratio.
    #[arg(long, value_enum, default_value = "cpu")]
    pub backend: crate::scoring::Backend,
    /// `particles`: draw the patches of ground and walls as their points (the renderer before
    /// patches, for comparison).
    #[arg(long)]
    pub points_only: bool,
    /// Print a JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

fn synthetic(n: usize) -> PointCloud {
    let mut c = PointCloud::from_points(
        [0.0; 3],
        (0..n).map(|i| {
            let t = i as f64;
            [
                (t * 0.7311).sin() * 40.0,
                (t * 0.3779).cos() * 40.0,
                (t * 0.0113).sin() * 3.0,
            ]
        }),
    );
    c.intensity = Some((0..n).map(|i| (i % 255) as f32).collect());
    c.rgb = Some(
        (0..n)
            .map(|i| [(i % 256) as u8, (i / 7 % 256) as u8, 90])
            .collect(),
    );
    c.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: (0..n).map(|i| (i % 17) as u32).collect(),
    });
    c
}

fn best_of<T>(repeats: usize, mut f: impl FnMut() -> Result<T>) -> Result<(f64, T)> {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let v = f()?;
        best = best.min(t.elapsed().as_secs_f64());
        last = Some(v);
    }
    match last {
        Some(v) => Ok((best, v)),
        None => bail!("no run"),
    }
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    match args.what.as_str() {
        "formats" => formats(args),
        "particles" => {
            let report = super::bench_particles::run(
                &args.preset,
                args.queries,
                args.backend,
                &query_config(&args),
                !args.points_only,
            )?;
            print_report(&report, args.json)
        }
        "bev" => {
            let report = super::bench_bev::run(&args.preset, args.queries, &query_config(&args))?;
            print_report(&report, args.json)
        }
        other => bail!("unknown benchmark {other:?}; expected: formats, particles, bev"),
    }
}

/// The simulated queries' settings from the arguments.
fn query_config(args: &Args) -> crate::sim::queries::QueryConfig {
    crate::sim::queries::QueryConfig {
        seg_error_rate: args.seg_error_rate,
        depth_noise_per_m2: args.depth_noise_per_m2,
        ..Default::default()
    }
}

/// Prints a report as JSON, or as indented `key: value` lines.
fn print_report(report: &serde_json::Value, as_json: bool) -> Result<()> {
    if as_json {
        println!("{}", serde_json::to_string_pretty(report)?);
        return Ok(());
    }
    fn lines(v: &serde_json::Value, indent: usize) {
        if let Some(map) = v.as_object() {
            for (k, v) in map {
                if v.is_object() || v.is_array() {
                    println!("{:indent$}{k}:", "");
                    lines(v, indent + 2);
                } else {
                    println!("{:indent$}{k}: {v}", "");
                }
            }
        } else if let Some(items) = v.as_array() {
            for item in items {
                println!("{:indent$}- {item}", "");
            }
        }
    }
    lines(report, 0);
    Ok(())
}

fn formats(args: Args) -> Result<()> {
    let dir = tempfile_dir()?;
    let cloud = synthetic(args.points);
    let mut files: Vec<(String, PathBuf)> = Vec::new();
    for (label, name) in [
        ("pcd binary", "c.pcd"),
        ("ply binary", "c.ply"),
        ("las", "c.las"),
        ("laz", "c.laz"),
        ("kitti bin", "c.bin"),
    ] {
        let path = dir.join(name);
        if name.ends_with(".bin") {
            // KITTI scans carry no colour, and labels only as SemanticKITTI ids.
            let mut scan = cloud.clone();
            scan.labels = None;
            scan.rgb = None;
            write_cloud(&path, &scan)?;
        } else {
            write_cloud(&path, &cloud)?;
        }
        files.push((label.into(), path));
    }
    for (label, enc, name) in [
        ("pcd ascii", PcdEncoding::Ascii, "a.pcd"),
        ("pcd compressed", PcdEncoding::BinaryCompressed, "z.pcd"),
    ] {
        let path = dir.join(name);
        priormap_formats::fsutil::atomic_write(&path, |w| pcd::write(&cloud, enc, w))?;
        files.push((label.into(), path));
    }
    for f in &args.file {
        files.push((f.display().to_string(), f.clone()));
    }
    let mut rows = Vec::new();
    for (label, path) in &files {
        let (io_s, bytes) = best_of(args.repeats, || Ok(std::fs::read(path)?.len()))?;
        let (read_s, n) = best_of(args.repeats, || {
            Ok(read_cloud(path, &ReadOptions::default())?.len())
        })?;
        rows.push(json!({
            "format": label,
            "points": n,
            "bytes": bytes,
            "read_s": read_s,
            "points_per_s": n as f64 / read_s,
            "fs_read_s": io_s,
            "decode_cost_vs_fs_read": read_s / io_s.max(1e-9),
        }));
    }
    let _ = std::fs::remove_dir_all(&dir);
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({ "benchmark": "formats", "repeats": args.repeats, "results": rows })
            )?
        );
    } else {
        println!(
            "{:<16} {:>10} {:>12} {:>14} {:>12}",
            "format", "points", "read ms", "points/s", "× fs::read"
        );
        for r in &rows {
            println!(
                "{:<16} {:>10} {:>12.1} {:>14.3e} {:>12.1}",
                r["format"].as_str().unwrap_or(""),
                r["points"],
                r["read_s"].as_f64().unwrap_or(0.0) * 1e3,
                r["points_per_s"].as_f64().unwrap_or(0.0),
                r["decode_cost_vs_fs_read"].as_f64().unwrap_or(0.0)
            );
        }
    }
    Ok(())
}

fn tempfile_dir() -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("priormap-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
