//! `priormap demo`: the whole toolkit on a simulated intersection, no input files needed.
//!
//! 1. scene: the default intersection (truth mesh, GeoJSON annotations);
//! 2. mapping walk: a hand-held LiDAR carried round the first corner and over a crosswalk
//!    (every 10 Hz sweep, RTK fixes at 1 Hz);
//! 3. build: odometry, pose graph and merge into a map, georeferenced by the fixes;
//! 4. annotate: the GeoJSON layer painted onto the map, bird's-eye rasters made;
//! 5. session: a pedestrian with a head-mounted RGB-D camera, IMU and consumer GPS walks the
//!    same crossing (rosbag2 MCAP);
//! 6. localize the session against the map, evaluate against the truth and GPS alone, and
//!    write the pictures and a report.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::Value;

use super::simulate::{self, LidarArgs, SceneArgs, SessionArgs};
use super::{annotate, build, eval, localize};
use crate::sim::scene::Scene;

/// Arguments of `priormap demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder for the demo's outputs (default: priormap-demo in the system's temp folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The scene preset: plain, dense, wide-avenue, t-junction.
    #[arg(long, default_value = "plain")]
    pub preset: String,
    /// Length of the pedestrian's session, seconds.
    #[arg(long, default_value_t = 20.0)]
    pub session_s: f64,
    /// Camera frames per second of the session (the localizer matches about 5 a second and
    /// carries the rest by the IMU).
    #[arg(long, default_value_t = 15.0)]
    pub fps: f64,
}

/// Sweeps of the mapping walk: its first 26 s (round the first corner, over the crossing).
const MAPPING_SCANS: usize = 260;

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join("priormap-demo"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let p = |name: &str| out.join(name);
    let started = Instant::now();
    let mut seconds: Vec<(&str, f64)> = Vec::new();
    let mut stage = |name: &'static str, f: &mut dyn FnMut() -> Result<()>| -> Result<()> {
        eprintln!("── {name}");
        let t = Instant::now();
        f()?;
        seconds.push((name, t.elapsed().as_secs_f64()));
        Ok(())
    };

    stage("1/6 scene", &mut || {
        simulate::run(simulate::Command::Scene(SceneArgs {
            preset: args.preset.clone(),
            params: None,
            seed: None,
            out: p("scene"),
        }))
    })?;
    let origin = Scene::load(&p("scene"))?.georef.origin;
    stage("2/6 mapping walk", &mut || {
        simulate::run(simulate::Command::LidarWalk(LidarArgs {
            scene: p("scene"),
            out: p("walk"),
            keep_every: 1,
            max_scans: MAPPING_SCANS,
            laps: 1,
            seed: 1,
        }))
    })?;
    stage("3/6 build", &mut || {
        build::run(build::Args {
            scans: vec![p("walk/scans")],
            out: p("map"),
            poses_out: Some(p("walk/estimate.tum")),
            odometry_poses_out: None,
            graph_poses_out: None,
            stereo: None,
            stereo_transform_out: None,
            origin: Some(origin),
            gps: Some(p("walk/gps.csv")),
            voxel_size_m: 0.05,
            refine_rounds: 0,
            refine_again_shift_m: 0.025,
            tile_size_m: priormap_formats::map::DEFAULT_TILE_SIZE_M,
            name: Some(format!("demo intersection ({})", args.preset)),
            json: false,
        })
    })?;
    let (build_eval, _) = eval::evaluate_files(&eval_args(
        &p("walk/poses.tum"),
        &p("walk/estimate.tum"),
        None,
    ))?;
    stage("4/6 annotate", &mut || {
        annotate::run(annotate::Args {
            map: p("map"),
            geojson: p("scene/annotations.geojson"),
            above_ground_m: 0.2,
            below_ground_m: 0.2,
            json: false,
        })
    })?;
    stage("5/6 session", &mut || {
        simulate::run(simulate::Command::Session(SessionArgs {
            scene: p("scene"),
            out: p("session.mcap"),
            duration_s: args.session_s,
            fps: args.fps,
            seg_error_rate: 0.1,
            pedestrians: 3,
            cars: 2,
            seed: 1,
        }))
    })?;
    let mut summary = Value::Null;
    stage("6/6 localize", &mut || {
        summary = localize::localize(&localize::Args {
            session: p("session.mcap"),
            map: p("map"),
            out: Some(p("estimate.tum")),
            truth_out: Some(p("truth.tum")),
            mcap_out: Some(p("estimate.mcap")),
            png: Some(p("trajectory.png")),
            config: None,
            camera_height_m: 1.6,
            region_half_m: 60.0,
            live: false,
            idle_timeout_s: 5.0,
            from_s: 0.0,
            to_s: None,
            json: false,
        })?;
        Ok(())
    })?;
    let (session_eval, _) = eval::evaluate_files(&eval_args(
        &p("truth.tum"),
        &p("estimate.tum"),
        Some(p("errors.png")),
    ))?;
    let total_s = started.elapsed().as_secs_f64();

    let report = report(&ReportInput {
        preset: &args.preset,
        seconds: &seconds,
        total_s,
        build: &build_eval,
        session: &session_eval,
        summary: &summary,
    });
    priormap_formats::fsutil::atomic_write(&p("report.md"), |w| {
        std::io::Write::write_all(w, report.as_bytes())
    })?;
    let figures = serde_json::json!({
        "preset": args.preset,
        "seconds": seconds.iter().map(|(n, s)| serde_json::json!({"stage": n, "seconds": s})).collect::<Vec<_>>(),
        "total_s": total_s,
        "build": {"scans": build_eval.poses, "ate_rmse_m": build_eval.ape.rmse, "ate_max_m": build_eval.ape.max},
        "localize": summary,
        "orientation_median_deg": session_eval.ape_rotation_deg.median,
    });
    priormap_formats::fsutil::atomic_write(&p("report.json"), |w| {
        std::io::Write::write_all(w, serde_json::to_string_pretty(&figures)?.as_bytes())
    })?;
    println!("{report}");
    println!("outputs in {}:", out.display());
    for (file, what) in [
        ("report.md", "this report"),
        ("report.json", "its figures"),
        (
            "trajectory.png",
            "truth, GPS and estimate over the map's bird's-eye raster",
        ),
        (
            "errors.png",
            "position error per frame over the safety bands",
        ),
        ("map/", "the built, annotated map (format v1)"),
        ("session.mcap", "the wearable's recording (rosbag2 MCAP)"),
        (
            "estimate.mcap",
            "the estimates for Foxglove (poses, covariance, WGS84 fixes)",
        ),
        ("estimate.tum", "the estimated camera poses (TUM)"),
        (
            "scene/",
            "the simulated intersection: truth mesh, glTF, GeoJSON",
        ),
    ] {
        println!("  {:<16} {what}", file);
    }
    Ok(())
}

fn eval_args(gt: &Path, est: &Path, plot: Option<PathBuf>) -> eval::Args {
    eval::Args {
        gt: gt.to_path_buf(),
        est: est.to_path_buf(),
        format: "tum".into(),
        align: false,
        max_diff_s: 0.01,
        delta: 1,
        plot,
        json: false,
    }
}

struct ReportInput<'a> {
    preset: &'a str,
    seconds: &'a [(&'a str, f64)],
    total_s: f64,
    build: &'a priormap_localizer::eval::Evaluation,
    session: &'a priormap_localizer::eval::Evaluation,
    summary: &'a Value,
}

/// The report in Markdown: stage times, the map's accuracy, and the localization next to GPS
/// alone.
fn report(r: &ReportInput) -> String {
    let truth = &r.summary["truth"];
    let gps = &truth["gps_alone"];
    let cm = |v: &Value| {
        v.as_f64()
            .map_or("–".into(), |m| format!("{:.1} cm", m * 100.0))
    };
    let share = |v: &Value| {
        v.as_f64()
            .map_or("–".into(), |s| format!("{:.1}%", s * 100.0))
    };
    let mut text = format!(
        "# priormap demo ({} intersection)\n\n## Time\n\n| stage | seconds |\n|---|---|\n",
        r.preset
    );
    for (name, s) in r.seconds {
        text += &format!("| {name} | {s:.1} |\n");
    }
    text += &format!("| **total** | **{:.1}** |\n\n", r.total_s);
    text += &format!(
        "## The map\n\n{} LiDAR scans built into a map georeferenced by RTK fixes: trajectory \
         error against the truth (no alignment) {:.1} cm RMSE, {:.1} cm at most.\n\n",
        r.build.poses,
        r.build.ape.rmse * 100.0,
        r.build.ape.max * 100.0
    );
    text += &format!(
        "## Localization\n\n{} frames over {:.1} s ({} matched against the map, the rest \
         carried from them by the IMU), localized at {:.1} frames/s ({:.2}× real time), \
         latency of matched frames median {:.0} ms; status {}.\n\n\
         Horizontal position error against the truth:\n\n\
         | | localized | GPS alone |\n|---|---|---|\n\
         | median | {} | {} |\n\
         | 95th percentile | {} | {} |\n\
         | safe (< 65 cm) | {} | {} |\n\
         | minor risk (65 cm – 1 m) | {} | {} |\n\
         | major risk (> 1 m) | {} | {} |\n\
         | `ok` frames over 1 m | {} | |\n\n",
        r.summary["frames"],
        r.summary["session_seconds"].as_f64().unwrap_or(0.0),
        r.summary["frames_matched"],
        r.summary["frames"].as_f64().unwrap_or(0.0)
            / r.summary["seconds"].as_f64().unwrap_or(1.0).max(1e-9),
        r.summary["real_time_factor"].as_f64().unwrap_or(0.0),
        r.summary["match_latency_ms_median"].as_f64().unwrap_or(0.0),
        r.summary["status"],
        cm(&truth["median_m"]),
        cm(&gps["median_m"]),
        cm(&truth["p95_m"]),
        cm(&gps["p95_m"]),
        share(&truth["share_under_65_cm"]),
        share(&gps["share_under_65_cm"]),
        share(&truth["share_65_cm_to_1_m"]),
        share(&gps["share_65_cm_to_1_m"]),
        share(&truth["share_over_1_m"]),
        share(&gps["share_over_1_m"]),
        truth["ok_over_1_m"],
    );
    if let Some((deg, s)) = r.session.recall_deg.first() {
        text += &format!(
            "Orientation error median {:.2}°; {:.1}% of frames within {deg}°.\n",
            r.session.ape_rotation_deg.median,
            s * 100.0
        );
    }
    text
}
