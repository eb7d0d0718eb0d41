//! `priormap eval --gt GT --est EST`: trajectory errors against ground truth, as evo computes
//! them (`evo_ape`, `evo_rpe`), with recall at thresholds and the safety table.

use std::path::PathBuf;

use anyhow::{bail, Result};
use nalgebra::Matrix4;
use priormap_formats::trajectory::{read_kitti, read_tum};
use priormap_localizer::eval::{associate, evaluate, EvalConfig, Evaluation, Stats};
use serde_json::{json, Value};

use crate::sim::exports::write_png;

/// Arguments of `priormap eval`.
#[derive(clap::Args)]
pub struct Args {
    /// The ground truth trajectory.
    #[arg(long)]
    pub gt: PathBuf,
    /// The estimated trajectory.
    #[arg(long)]
    pub est: PathBuf,
    /// `tum` (stamped, associated by time) or `kitti` (one pose per frame, same count).
    #[arg(long, default_value = "tum")]
    pub format: String,
    /// Align the estimate onto the truth (SE(3) Umeyama) for the reported ATE.
    #[arg(long)]
    pub align: bool,
    /// Largest time difference of associated poses, seconds.
    #[arg(long, default_value_t = 0.01)]
    pub max_diff_s: f64,
    /// RPE pairs are this many frames apart.
    #[arg(long, default_value_t = 1)]
    pub delta: usize,
    /// Write a plot of the position error per pose, with the safety bands.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

fn stats(s: &Stats) -> Value {
    json!({"rmse_m": s.rmse, "mean_m": s.mean, "median_m": s.median, "std_m": s.std, "min_m": s.min, "max_m": s.max, "sse": s.sse})
}

fn degrees(s: &Stats) -> Value {
    json!({"rmse_deg": s.rmse, "mean_deg": s.mean, "median_deg": s.median, "max_deg": s.max})
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let (main, report) = evaluate_files(&args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    print_text(&main);
    Ok(())
}

/// Evaluates the trajectories `args` names (and writes the plot it asks for): the
/// evaluation, and the report `--json` prints.
pub fn evaluate_files(args: &Args) -> Result<(Evaluation, Value)> {
    let (gt, est): (Vec<Matrix4<f64>>, Vec<Matrix4<f64>>) = match args.format.as_str() {
        "tum" => {
            let (g, e) = (read_tum(&args.gt)?, read_tum(&args.est)?);
            let secs = |v: &[priormap_formats::trajectory::StampedPose]| -> Vec<f64> {
                v.iter().map(|p| p.stamp_ns as f64 * 1e-9).collect()
            };
            let pairs = associate(&secs(&g), &secs(&e), args.max_diff_s);
            if pairs.is_empty() {
                bail!(
                    "no poses of {} and {} are within {} s of each other",
                    args.gt.display(),
                    args.est.display(),
                    args.max_diff_s
                );
            }
            pairs
                .iter()
                .map(|&(i, j)| {
                    (
                        g[i].map_from_body.to_homogeneous(),
                        e[j].map_from_body.to_homogeneous(),
                    )
                })
                .unzip()
        }
        "kitti" => {
            let (g, e) = (read_kitti(&args.gt)?, read_kitti(&args.est)?);
            if g.len() != e.len() {
                bail!(
                    "{} has {} poses but {} has {}; KITTI trajectories pair by frame",
                    args.gt.display(),
                    g.len(),
                    args.est.display(),
                    e.len()
                );
            }
            (g, e)
        }
        other => bail!("unknown --format {other:?}; expected tum or kitti"),
    };
    let cfg = EvalConfig {
        align: args.align,
        delta_frames: args.delta,
        ..EvalConfig::default()
    };
    let Some(main) = evaluate(&gt, &est, &cfg) else {
        bail!("need at least 2 associated poses, found {}", gt.len());
    };
    let other = evaluate(
        &gt,
        &est,
        &EvalConfig {
            align: !args.align,
            ..cfg.clone()
        },
    );
    let (aligned, unaligned) = if args.align {
        (Some(&main), other.as_ref())
    } else {
        (other.as_ref(), Some(&main))
    };
    if let Some(path) = &args.plot {
        write_png(path, &image::DynamicImage::ImageRgb8(plot(&main)))?;
    }
    let report = json!({
        "poses": main.poses,
        "aligned": main.aligned,
        "ate": stats(&main.ape),
        "ate_aligned": aligned.map(|e| stats(&e.ape)),
        "ate_unaligned": unaligned.map(|e| stats(&e.ape)),
        "ate_rotation": degrees(&main.ape_rotation_deg),
        "rpe": stats(&main.rpe),
        "rpe_rotation": degrees(&main.rpe_rotation_deg),
        "recall_m": main.recall_m.iter().map(|(t, s)| json!({"within_m": t, "share": s})).collect::<Vec<_>>(),
        "recall_deg": main.recall_deg.iter().map(|(t, s)| json!({"within_deg": t, "share": s})).collect::<Vec<_>>(),
        "safety": {"safe_under_0_65_m": main.safety.safe, "minor_risk_0_65_to_1_m": main.safety.minor_risk, "major_risk_over_1_m": main.safety.major_risk},
    });
    Ok((main, report))
}

fn print_text(main: &Evaluation) {
    let s = &main.ape;
    println!(
        "{} poses{}: ATE rmse {:.4} m, mean {:.4}, median {:.4}, max {:.4}; RPE rmse {:.4} m",
        main.poses,
        if main.aligned { " (SE(3) aligned)" } else { "" },
        s.rmse,
        s.mean,
        s.median,
        s.max,
        main.rpe.rmse
    );
    let recall: Vec<String> = main
        .recall_m
        .iter()
        .map(|(t, r)| format!("{:.0}% ≤ {t} m", r * 100.0))
        .collect();
    println!("recall: {}", recall.join(", "));
    println!(
        "safe (< 0.65 m) {:.1}%, minor risk (0.65–1 m) {:.1}%, major risk (> 1 m) {:.1}%",
        main.safety.safe * 100.0,
        main.safety.minor_risk * 100.0,
        main.safety.major_risk * 100.0
    );
}

/// The position error per pose as a line over the safety bands (green under 0.65 m, amber to
/// 1 m, red beyond), 900 × 300 pixels, the vertical axis to the larger of 1.5 m and the
/// largest error.
fn plot(e: &Evaluation) -> image::RgbImage {
    let (w, h, margin) = (900u32, 300u32, 30u32);
    let top = e.ape.max.max(1.5);
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let y_of = |v: f64| (h - margin) as f64 - v / top * (h - 2 * margin) as f64;
    for y in margin..h - margin {
        let v = (h - margin - y) as f64 / (h - 2 * margin) as f64 * top;
        let band = if v < 0.65 {
            [225, 245, 225]
        } else if v <= 1.0 {
            [250, 235, 205]
        } else {
            [250, 215, 215]
        };
        for x in margin..w - margin {
            img.put_pixel(x, y, image::Rgb(band));
        }
    }
    let n = e.errors_m.len().max(2);
    let x_of = |k: usize| margin as f64 + k as f64 / (n - 1) as f64 * (w - 2 * margin) as f64;
    for k in 1..e.errors_m.len() {
        let (x0, y0, x1, y1) = (
            x_of(k - 1),
            y_of(e.errors_m[k - 1]),
            x_of(k),
            y_of(e.errors_m[k]),
        );
        let steps = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for s in 0..=steps {
            let t = s as f64 / steps as f64;
            let (x, y) = (x0 + t * (x1 - x0), y0 + t * (y1 - y0));
            if x >= 0.0 && y >= 0.0 && (x as u32) < w && (y as u32) < h {
                img.put_pixel(x as u32, y as u32, image::Rgb([20, 60, 160]));
            }
        }
    }
    crate::sim::exports::draw_text(&mut img, margin, 8, &format!("position error per pose, 0 to {top:.2} m; bands: safe < 0.65 m, minor risk to 1 m, major risk"), 1, [0, 0, 0]);
    img
}
