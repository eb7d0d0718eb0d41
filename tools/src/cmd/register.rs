//! `priormap register SOURCE TARGET`: the transform that aligns one cloud to another.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::{Isometry3, Matrix4, Translation3, UnitQuaternion, Vector3};
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_formats::transform::{from_rows, to_rows};
use priormap_mapper::registration::{
    align_global, prepare_pair, register_prepared, GlobalConfig, Method, RegistrationConfig,
};
use serde_json::json;

/// Arguments of `priormap register`.
#[derive(clap::Args)]
pub struct Args {
    /// The cloud to move.
    pub source: PathBuf,
    /// The cloud to align it to.
    pub target: PathBuf,
    /// Initial `target_from_source`: `x,y,z[,roll_deg,pitch_deg,yaw_deg]` (metres, degrees) or
    /// a file holding a row-major 4×4 matrix.
    #[arg(long, allow_hyphen_values = true)]
    pub guess: Option<String>,
    /// Find the initial guess by global alignment (FPFH features and RANSAC) instead.
    #[arg(long, conflicts_with = "guess")]
    pub global: bool,
    /// The error to minimize: icp (point-to-point), plane (point-to-plane), gicp, or colored
    /// (point-to-plane plus colour or intensity: for a stereo cloud against a LiDAR map).
    #[arg(long, default_value = "gicp")]
    pub method: String,
    /// Voxel size of the fine level, metres (default: the method's own).
    #[arg(long)]
    pub voxel_size_m: Option<f64>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_guess(text: &str) -> Result<Isometry3<f64>> {
    if text.contains(',') {
        let v: Vec<f64> = text
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("--guess {text:?}: expected numbers"))?;
        let (t, rpy) = match v.as_slice() {
            [x, y, z] => ([*x, *y, *z], [0.0; 3]),
            [x, y, z, r, p, w] => ([*x, *y, *z], [*r, *p, *w]),
            _ => bail!("--guess {text:?}: expected x,y,z or x,y,z,roll_deg,pitch_deg,yaw_deg"),
        };
        let rot = UnitQuaternion::from_euler_angles(
            rpy[0].to_radians(),
            rpy[1].to_radians(),
            rpy[2].to_radians(),
        );
        return Ok(Isometry3::from_parts(
            Translation3::from(Vector3::from(t)),
            rot,
        ));
    }
    let body =
        std::fs::read_to_string(text).with_context(|| format!("reading the guess {text}"))?;
    let v: Vec<f64> = body
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<_, _>>()
        .with_context(|| format!("{text}: expected 16 numbers"))?;
    if v.len() != 16 {
        bail!(
            "{text}: expected a 4×4 matrix (16 numbers), found {}",
            v.len()
        );
    }
    let m = Matrix4::from_row_slice(&v);
    let rows: [[f64; 4]; 4] = std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]));
    from_rows(&rows).with_context(|| format!("{text}: not a rigid transform"))
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let Some(method) = Method::from_name(&args.method) else {
        bail!(
            "unknown --method {:?}; expected icp, plane, gicp or colored",
            args.method
        )
    };
    let guess = match &args.guess {
        Some(g) => parse_guess(g)?,
        None => Isometry3::identity(),
    };
    let source = read_cloud(&args.source, &ReadOptions::default())?;
    let target = read_cloud(&args.target, &ReadOptions::default())?;
    let mut cfg = RegistrationConfig::for_method(method);
    if let Some(v) = args.voxel_size_m {
        if !(v.is_finite() && v > 0.0) {
            bail!("--voxel-size-m must be positive");
        }
        cfg.voxel_size_m = v;
    }
    let t = Instant::now();
    let guess = if args.global {
        align_global(&source, &target, &GlobalConfig::default())
            .context("global alignment found fewer than three feature correspondences")?
            .target_from_source
    } else {
        guess
    };
    let (ps, pt) = prepare_pair(&source, &target, &cfg);
    let r = register_prepared(&ps, &pt, &guess, &cfg);
    let elapsed_s = t.elapsed().as_secs_f64();
    let rows = to_rows(&r.target_from_source);
    if args.json {
        let info: Vec<Vec<f64>> = (0..6)
            .map(|i| (0..6).map(|j| r.information[(i, j)]).collect())
            .collect();
        let v = json!({
            "target_from_source": rows,
            "converged": r.converged,
            "iterations": r.iterations,
            "inliers": r.inliers,
            "rmse_m": r.rmse_m,
            "information": info,
            "method": args.method,
            "elapsed_s": elapsed_s,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("target_from_source:");
        for row in rows {
            println!(
                "  {:>12.6} {:>12.6} {:>12.6} {:>12.6}",
                row[0], row[1], row[2], row[3]
            );
        }
        println!(
            "converged {} after {} iterations, {} inliers, rmse {:.4} m, {:.3} s",
            r.converged, r.iterations, r.inliers, r.rmse_m, elapsed_s
        );
    }
    Ok(())
}
