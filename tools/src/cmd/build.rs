//! `priormap build SCANS... --out MAP`: a map from a hand-held LiDAR walk.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use nalgebra::Isometry3;
use priormap_formats::georef::{Georef, Wgs84};
use priormap_formats::gps::read_fixes;
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_formats::trajectory::write_tum;
use priormap_mapper::build::{build_poses, merge_map, merge_whole, BuildConfig};
use priormap_mapper::colorize::{colorize, coregister};
use priormap_mapper::georeference::anchor_to_fixes;
use priormap_mapper::registration::{Method, RegistrationConfig};
use priormap_mapper::spill::TileSpill;
use priormap_mapper::tiling::write_map;
use serde_json::json;

use crate::progress::bar;

/// Arguments of `priormap build`.
#[derive(clap::Args)]
pub struct Args {
    /// Scans in walking order (files, or folders whose clouds are taken in name order), each
    /// in the sensor frame; per-point stamps are used for motion compensation.
    #[arg(required = true)]
    pub scans: Vec<PathBuf>,
    /// The map folder to write (an existing map there is replaced atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Write the optimized sensor poses here (TUM: stamp tx ty tz qx qy qz qw).
    #[arg(long)]
    pub poses_out: Option<PathBuf>,
    /// Write the odometry's poses here (TUM), before loop closure and refinement.
    #[arg(long)]
    pub odometry_poses_out: Option<PathBuf>,
    /// Write the pose graph's poses here (TUM): odometry and loop closures, before
    /// refinement.
    #[arg(long)]
    pub graph_poses_out: Option<PathBuf>,
    /// A stereo (or RGB-D) cloud of the same place, in its own frame: co-registered to the
    /// LiDAR map, whose points then take its colours.
    #[arg(long)]
    pub stereo: Option<PathBuf>,
    /// Write the recovered `map_from_stereo` (row-major 4×4) here.
    #[arg(long, requires = "stereo")]
    pub stereo_transform_out: Option<PathBuf>,
    /// WGS84 position of the map frame's origin as LAT,LON,H: the map frame is ENU about it.
    /// Without `--gps` the first scan's frame is taken as that ENU frame (without either,
    /// the map is not georeferenced).
    #[arg(long, value_parser = Wgs84::parse, allow_hyphen_values = true)]
    pub origin: Option<Wgs84>,
    /// GPS fixes of the LiDAR's origin (CSV: stamp_ns,lat_deg,lon_deg,height_m,
    /// sigma_horizontal_m,sigma_vertical_m, on the scans' clock): the built trajectory is
    /// fitted onto them, which places the map in the ENU frame of `--origin` (default: the
    /// first fix). Survey-grade (RTK) fixes give a centimetre-accurate georeference.
    #[arg(long)]
    pub gps: Option<PathBuf>,
    /// Voxel size of the merged map, metres.
    #[arg(long, default_value_t = 0.05)]
    pub voxel_size_m: f64,
    /// Rounds of refinement at most: each scan registered point-to-plane to the map all scans
    /// make (on the simulated walk two rounds take the ATE from 4.8 to 2.8 cm and the map's
    /// median distance to the true surfaces from 3.6 to 2.0 cm; 0 skips it).
    #[arg(long, default_value_t = 2)]
    pub refine_rounds: usize,
    /// A further refinement round runs only after one that shifted the median scan by more
    /// than this, metres (translation plus rotation times 10 m; 0: every round runs).
    #[arg(long, default_value_t = 0.025)]
    pub refine_again_shift_m: f64,
    /// Tile edge in metres.
    #[arg(long, default_value_t = priormap_formats::map::DEFAULT_TILE_SIZE_M)]
    pub tile_size_m: f64,
    /// Map name stored in the manifest (default: the folder's name).
    #[arg(long)]
    pub name: Option<String>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

fn scan_paths(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(input)
                .with_context(|| format!("listing {}", input.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(input.clone());
        }
    }
    if out.is_empty() {
        bail!("no scans found in the given paths");
    }
    Ok(out)
}

/// The refinement rounds run and their median shifts, for the summary line ("1 refinement
/// round (median shift 1.8 cm)").
fn refinement_text(shifts_m: &[f64]) -> String {
    let each: Vec<String> = shifts_m
        .iter()
        .map(|m| format!("{:.1} cm", m * 100.0))
        .collect();
    match shifts_m.len() {
        0 => "no refinement".to_string(),
        1 => format!("1 refinement round (median shift {})", each[0]),
        n => format!("{n} refinement rounds (median shifts {})", each.join(", ")),
    }
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    if !(args.voxel_size_m.is_finite() && args.voxel_size_m > 0.0) {
        bail!("--voxel-size-m must be positive");
    }
    if !(args.refine_again_shift_m.is_finite() && args.refine_again_shift_m >= 0.0) {
        bail!("--refine-again-shift-m must be zero or positive");
    }
    let paths = scan_paths(&args.scans)?;
    let cfg = BuildConfig {
        map_voxel_size_m: args.voxel_size_m,
        refine_rounds: args.refine_rounds,
        refine_again_shift_m: args.refine_again_shift_m,
        ..Default::default()
    };
    let read = |i: usize| read_cloud(&paths[i], &ReadOptions::default());
    let progress_bar = bar(paths.len() as u64, "odometry");
    let mut stage = String::new();
    // Each stage's seconds and memory: which stage sets the build's time and peak.
    let mut stages: Vec<StageReport> = Vec::new();
    let mut stage_started = Instant::now();
    let peak_mb = || crate::memory::peak_rss_bytes() as f64 / 1e6;
    let mut on_progress = |what: &str, done: usize, total: usize| {
        if stage != what {
            if !stage.is_empty() {
                stages.push(StageReport::ended(&stage, stage_started));
            }
            stage_started = Instant::now();
            stage = what.to_string();
            progress_bar.set_message(stage.clone());
            progress_bar.set_length(total as u64);
        }
        progress_bar.set_position(done as u64);
    };
    let walk = build_poses(paths.len(), &read, &cfg, &mut on_progress)?;
    // GPS fixes anchor the walk's frame to WGS84 (from the poses, before the map is merged).
    let mut origin = args.origin;
    let mut anchor_report = None;
    if let Some(path) = &args.gps {
        let fixes = read_fixes(path)?;
        let Some(first) = fixes.first() else {
            bail!("{}: no GPS fixes", path.display());
        };
        let georef = Georef {
            origin: *origin.get_or_insert(first.position),
        };
        let anchor = anchor_to_fixes(&walk.summary.poses, &fixes, &georef)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        anchor_report = Some(anchor);
    }
    let map_from_odometry = anchor_report
        .as_ref()
        .map_or_else(Isometry3::identity, |a| a.map_from_odometry);
    let name = args.name.clone().unwrap_or_else(|| {
        args.out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "map".into())
    });
    let georef = origin.map(|origin| Georef { origin });
    let mut stereo_report = None;
    let (mut summary, points, tiles) = if let Some(path) = &args.stereo {
        // Colouring needs the whole map at once.
        let (mut cloud, summary) = merge_whole(&read, walk, &cfg, &mut on_progress)?;
        progress_bar.finish_and_clear();
        stages.push(StageReport::ended(&stage, stage_started));
        let finishing_started = Instant::now();
        cloud.transform(&map_from_odometry);
        let stereo = read_cloud(path, &ReadOptions::default())?;
        let reg = RegistrationConfig::for_method(Method::Colored);
        // The rigs started together: the stereo frame lies about where the first scan's does.
        let start = summary
            .poses
            .first()
            .map_or_else(Isometry3::identity, |p| map_from_odometry * p.map_from_body);
        let Some(r) = coregister(&stereo, &cloud, &start, &reg) else {
            bail!(
                "{}: could not align the stereo cloud to the LiDAR map (neither from where the \
                 LiDAR started nor from global alignment did most of it match within 10 cm)",
                path.display()
            );
        };
        let coloured = colorize(&mut cloud, &stereo, &r.target_from_source, 0.1);
        if let Some(out) = &args.stereo_transform_out {
            let text: String = priormap_formats::transform::to_rows(&r.target_from_source)
                .iter()
                .map(|row| format!("{:.9} {:.9} {:.9} {:.9}\n", row[0], row[1], row[2], row[3]))
                .collect();
            priormap_formats::fsutil::atomic_write(out, |w| {
                std::io::Write::write_all(w, text.as_bytes())
            })
            .with_context(|| format!("writing {}", out.display()))?;
        }
        stereo_report = Some((r, coloured));
        let (_, tiles) = write_map(
            &args.out,
            &cloud,
            &name,
            georef,
            args.tile_size_m,
            &mut tile_progress(),
        )
        .with_context(|| format!("writing the map {}", args.out.display()))?;
        stages.push(StageReport::ended(
            "georeference, colour, write",
            finishing_started,
        ));
        (summary, cloud.len(), tiles)
    } else {
        // Each band of the merge goes to its tiles' files as it is made: the whole map is
        // never in memory.
        let mut spill = TileSpill::new(&args.out, args.tile_size_m)
            .with_context(|| format!("writing the map {}", args.out.display()))?;
        let summary = merge_map(&read, walk, &cfg, &mut on_progress, &mut |mut band, _| {
            band.transform(&map_from_odometry);
            spill.add(&band)
        })?;
        progress_bar.finish_and_clear();
        stages.push(StageReport::ended(&stage, stage_started));
        let finishing_started = Instant::now();
        let points = spill.points();
        let (_, tiles) = spill
            .write_map(&args.out, &name, georef, &mut tile_progress())
            .with_context(|| format!("writing the map {}", args.out.display()))?;
        stages.push(StageReport::ended("write", finishing_started));
        (summary, points, tiles)
    };
    for p in summary.poses.iter_mut() {
        p.map_from_body = map_from_odometry * p.map_from_body;
    }
    for (path, poses) in [
        (&args.poses_out, &summary.poses),
        (&args.odometry_poses_out, &summary.odometry_poses),
        (&args.graph_poses_out, &summary.graph_poses),
    ] {
        if let Some(path) = path {
            write_tum(path, poses)?;
        }
    }
    let [odometry_s, optimize_s, merge_s] = summary.seconds;
    if args.json {
        let mut v = json!({
            "scans": paths.len(),
            "points": points,
            "tiles": tiles,
            "keyframes": summary.keyframes,
            "loop_closures": summary.loop_closures,
            "refine_shifts_m": summary.refine_shifts_m,
            "odometry_s": odometry_s,
            "optimize_s": optimize_s,
            "merge_s": merge_s,
            "scans_per_s": paths.len() as f64 / odometry_s.max(1e-9),
            "peak_rss_mb": peak_mb(),
            "stages": stages
                .iter()
                .map(|s| {
                    json!({
                        "stage": s.name,
                        "seconds": s.seconds,
                        "peak_rss_mb": s.peak_rss_mb,
                        "rss_mb": s.rss_mb,
                    })
                })
                .collect::<Vec<_>>(),
        });
        if let Some(a) = &anchor_report {
            v["gps"] = json!({
                "fixes_used": a.fixes_used,
                "rmse_m": a.rmse_m,
                "max_residual_m": a.max_residual_m,
                "map_from_odometry": priormap_formats::transform::to_rows(&a.map_from_odometry),
            });
        }
        if let Some((r, coloured)) = &stereo_report {
            v["map_from_stereo"] =
                json!(priormap_formats::transform::to_rows(&r.target_from_source));
            v["stereo_rmse_m"] = json!(r.rmse_m);
            v["points_coloured"] = json!(coloured);
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        eprintln!(
            "built {} from {} scans: {} points in {} tiles; {} keyframes, {} loop closures; \
             {}; odometry {:.1} s ({:.1} scans/s), pose graph {:.2} s, \
             refinement and merge {:.1} s; peak memory {:.0} MB",
            args.out.display(),
            paths.len(),
            points,
            tiles,
            summary.keyframes,
            summary.loop_closures,
            refinement_text(&summary.refine_shifts_m),
            odometry_s,
            paths.len() as f64 / odometry_s.max(1e-9),
            optimize_s,
            merge_s,
            peak_mb()
        );
        if let Some(a) = &anchor_report {
            eprintln!(
                "anchored to {} GPS fixes: residual rmse {:.3} m, max {:.3} m",
                a.fixes_used, a.rmse_m, a.max_residual_m
            );
        }
        if let Some((r, coloured)) = &stereo_report {
            let t = r.target_from_source.translation.vector;
            eprintln!(
                "stereo cloud aligned (rmse {:.3} m, map_from_stereo translation {:.3}, {:.3}, {:.3} m); {coloured} map points coloured",
                r.rmse_m, t.x, t.y, t.z
            );
        }
    }
    Ok(())
}

/// A bar of the tiles written, cleared once the last is.
fn tile_progress() -> impl FnMut(usize, usize) {
    let tile_bar = bar(0, "tiles");
    move |done, total| {
        tile_bar.set_length(total as u64);
        tile_bar.set_position(done as u64);
        if done == total {
            tile_bar.finish_and_clear();
        }
    }
}

/// One stage of a build as the report gives it.
struct StageReport {
    name: String,
    seconds: f64,
    /// The process's peak memory by the stage's end, MB.
    peak_rss_mb: f64,
    /// Its resident memory at the stage's end, MB: what the stage leaves to the next.
    rss_mb: f64,
}

impl StageReport {
    fn ended(name: &str, started: Instant) -> StageReport {
        StageReport {
            name: name.to_string(),
            seconds: started.elapsed().as_secs_f64(),
            peak_rss_mb: crate::memory::peak_rss_bytes() as f64 / 1e6,
            rss_mb: crate::memory::rss_bytes() as f64 / 1e6,
        }
    }
}
