//! `priormap localize SESSION.mcap --map MAP [--out POSES.tum] [--live]`: one pose per frame
//! of a recorded (or streaming, `-` for standard input) session, by bird's-eye tracking with
//! the IMU between frames and relocalization around GPS.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use priormap_formats::map::Map;
use priormap_formats::session::{Payload, SessionConfig, SessionReader};
use priormap_formats::trajectory::{write_tum, StampedPose};
use priormap_localizer::estimate::Status;
use priormap_localizer::map_view::MapView;
use priormap_localizer::session::{Localizer, LocalizerConfig, PoseEstimate};

use crate::sim::exports::{bev_picture, draw_text, write_png, BevRaster};

/// Arguments of `priormap localize`.
#[derive(clap::Args)]
pub struct Args {
    /// The session: a rosbag2 MCAP file, or `-` to read a stream from standard input.
    pub session: PathBuf,
    /// The map folder.
    #[arg(long)]
    pub map: PathBuf,
    /// Write the estimates as a TUM trajectory (`map_from_camera`, optical frame).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the session's ground-truth poses (when it carries them) as a TUM trajectory,
    /// for `priormap eval`.
    #[arg(long)]
    pub truth_out: Option<PathBuf>,
    /// Write the estimates as MCAP for Foxglove: PoseStamped, PoseWithCovarianceStamped and
    /// foxglove.LocationFix (WGS84).
    #[arg(long)]
    pub mcap_out: Option<PathBuf>,
    /// Draw the trajectory over the map's bird's-eye raster: truth, GPS and estimate, with a
    /// legend and a scale bar.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// A session config (TOML: topics, segmentation_labels); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The camera's height above the ground, metres.
    #[arg(long, default_value_t = 1.6)]
    pub camera_height_m: f64,
    /// Half the side of the square of map held around the user, metres (at least 40: the
    /// next square is loaded 35 m from the held one's edge).
    #[arg(long, default_value_t = 60.0)]
    pub region_half_m: f64,
    /// Print each estimate as a JSON line the moment it is made. A session file is followed
    /// while it grows (a recorder still writing it) until its end record, or until it has
    /// not grown for `--idle-timeout-s`.
    #[arg(long)]
    pub live: bool,
    /// With `--live` on a file: stop after this long without new bytes, seconds.
    #[arg(long, default_value_t = 5.0)]
    pub idle_timeout_s: f64,
    /// Localize from this many seconds after the session's first message (the sensors'
    /// calibration messages before it are still read).
    #[arg(long, default_value_t = 0.0)]
    pub from_s: f64,
    /// … up to this many seconds after it (the whole session when absent).
    #[arg(long)]
    pub to_s: Option<f64>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let summary = localize(&args)?;
    if let Some(e) = summary["stream_error"].as_str() {
        eprintln!("note: the session ended early ({e}); the frames before it were localized");
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else if !args.live {
        eprintln!(
            "{} frames ({} matched, the rest carried by the IMU) in {:.1} s ({:.1}× real time; map opened in {:.1} s); status: {}; latency median {:.0} ms, of matched frames {:.0} ms{}",
            summary["frames"],
            summary["frames_matched"],
            summary["seconds"].as_f64().unwrap_or(0.0),
            summary["real_time_factor"].as_f64().unwrap_or(0.0),
            summary["map_seconds"].as_f64().unwrap_or(0.0),
            summary["status"],
            summary["latency_ms_median"].as_f64().unwrap_or(0.0),
            summary["match_latency_ms_median"].as_f64().unwrap_or(0.0),
            match summary["truth"]["share_under_65_cm"].as_f64() {
                Some(s) => format!(
                    "; against the truth: {:.1}% under 65 cm, median {:.3} m",
                    100.0 * s,
                    summary["truth"]["median_m"].as_f64().unwrap_or(f64::NAN)
                ),
                None => String::new(),
            }
        );
    }
    Ok(())
}

/// Localizes the session and writes the outputs asked for; returns the summary (what
/// `--json` prints).
pub fn localize(args: &Args) -> Result<serde_json::Value> {
    let started = Instant::now();
    let cfg = match &args.config {
        Some(p) => SessionConfig::from_toml(
            &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        )
        .map_err(|e| anyhow!("{}: {e}", p.display()))?,
        None => SessionConfig::default(),
    };
    // 1. The map: opened; the square around the user is loaded as they move.
    let map = Map::open(&args.map)?;
    if !(args.region_half_m >= 40.0 && args.region_half_m.is_finite()) {
        bail!("--region-half-m must be at least 40 (the next region loads 35 m from the edge)");
    }
    let loc_cfg = LocalizerConfig {
        camera_height_m: args.camera_height_m,
        region_half_m: args.region_half_m,
        ..LocalizerConfig::default()
    };
    let mut localizer = Localizer::new(&map, loc_cfg);
    let map_s = started.elapsed().as_secs_f64();

    // 2. The session, event by event.
    let stdin = std::io::stdin();
    let reader: Box<dyn Iterator<Item = _>> = if args.session == Path::new("-") {
        Box::new(SessionReader::new(
            stdin.lock(),
            Path::new("<stdin>"),
            &cfg,
        )?)
    } else if args.live {
        // Live from a file: follow it while the recorder still writes it.
        let idle = std::time::Duration::from_secs_f64(args.idle_timeout_s.max(0.0));
        let file = priormap_formats::growing::GrowingFile::open(&args.session, idle)
            .with_context(|| format!("opening {}", args.session.display()))?;
        Box::new(SessionReader::new(
            std::io::BufReader::new(file),
            &args.session,
            &cfg,
        )?)
    } else {
        Box::new(SessionReader::open(&args.session, &cfg)?)
    };
    let bar = crate::progress::bar(0, "frames");
    let mut estimates: Vec<PoseEstimate> = Vec::new();
    let mut truth: Vec<(i64, [f64; 3])> = Vec::new();
    let mut truth_poses: Vec<StampedPose> = Vec::new();
    let mut gps: Vec<(i64, [f64; 2])> = Vec::new();
    let (mut first_ns, mut last_ns) = (i64::MAX, i64::MIN);
    let mut stream_error = None;
    // Resident memory at the start of each minute of the session (it must not grow).
    let mut rss_by_minute: Vec<u64> = Vec::new();
    let out = std::io::stdout();
    let mut session_start_ns = None;
    for event in reader {
        let event = match event {
            Ok(e) => e,
            Err(e) => {
                stream_error = Some(e.to_string());
                break;
            }
        };
        // The time range asked for (calibration is kept from before it).
        let start = *session_start_ns.get_or_insert(event.log_time_ns);
        let since_s = event.log_time_ns.saturating_sub(start) as f64 * 1e-9;
        if args.to_s.is_some_and(|to| since_s > to) {
            break;
        }
        let calibration = matches!(
            event.payload,
            Payload::CameraInfo(_) | Payload::StaticTransforms(_)
        );
        if since_s < args.from_s && !calibration {
            continue;
        }
        match &event.payload {
            Payload::GroundTruth(p) => {
                truth.push((p.header.stamp_ns, p.position));
                let [x, y, z, w] = p.orientation_xyzw;
                truth_poses.push(StampedPose {
                    stamp_ns: p.header.stamp_ns,
                    map_from_body: nalgebra::Isometry3::from_parts(
                        nalgebra::Translation3::from(nalgebra::Vector3::from(p.position)),
                        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                            w, x, y, z,
                        )),
                    ),
                });
            }
            Payload::Gps(f) => {
                if let Some(g) = map.manifest().georef {
                    let e = g.to_enu(priormap_formats::georef::Wgs84 {
                        lat_deg: f.latitude_deg,
                        lon_deg: f.longitude_deg,
                        height_m: f.altitude_m,
                    });
                    gps.push((f.header.stamp_ns, [e[0], e[1]]));
                }
            }
            _ => {}
        }
        let Some(est) = localizer
            .push(&event)
            .with_context(|| format!("reading the map {}", args.map.display()))?
        else {
            continue;
        };
        (first_ns, last_ns) = (first_ns.min(est.stamp_ns), last_ns.max(est.stamp_ns));
        if est.stamp_ns - first_ns >= rss_by_minute.len() as i64 * 60_000_000_000 {
            rss_by_minute.push(crate::memory::rss_bytes());
        }
        if args.live {
            let mut o = out.lock();
            writeln!(o, "{}", estimate_json(&est))?;
            o.flush()?;
        }
        bar.inc(1);
        estimates.push(est);
    }
    bar.finish_and_clear();
    if let Some(path) = &args.out {
        let poses: Vec<StampedPose> = estimates
            .iter()
            .map(|e| StampedPose {
                stamp_ns: e.stamp_ns,
                map_from_body: e.map_from_camera,
            })
            .collect();
        write_tum(path, &poses)?;
    }
    if let Some(path) = &args.truth_out {
        if truth_poses.is_empty() {
            bail!("--truth-out: the session carries no ground-truth poses");
        }
        write_tum(path, &truth_poses)?;
    }
    if let Some(path) = &args.mcap_out {
        super::localize_mcap::write(path, &estimates)?;
    }
    if let Some(path) = &args.png {
        let est_xy: Vec<[f64; 2]> = estimates
            .iter()
            .map(|e| {
                [
                    e.map_from_camera.translation.x,
                    e.map_from_camera.translation.y,
                ]
            })
            .collect();
        let truth_xy: Vec<[f64; 2]> = truth.iter().map(|(_, p)| [p[0], p[1]]).collect();
        let gps_xy: Vec<[f64; 2]> = gps.iter().map(|g| g.1).collect();
        // The raster under the tracks only (20 m around them), not the whole map.
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for p in est_xy.iter().chain(&truth_xy).chain(&gps_xy) {
            for k in 0..2 {
                (lo[k], hi[k]) = (lo[k].min(p[k]), hi[k].max(p[k]));
            }
        }
        if lo[0] > hi[0] {
            bail!("--png: no estimates to draw");
        }
        let centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        let half = 0.5 * (hi[0] - lo[0]).max(hi[1] - lo[1]) + 20.0;
        let view = MapView::load_around(&map, centre, half)?;
        let label = view
            .label_raster
            .as_ref()
            .context("the map has no bird's-eye raster to draw on")?;
        let img = trajectory_picture(label, &map.manifest().name, &truth_xy, &gps_xy, &est_xy)?;
        write_png(path, &image::DynamicImage::ImageRgb8(img))?;
    }
    Ok(summarize(
        localizer.regions_loaded(),
        &estimates,
        &truth,
        &gps,
        first_ns,
        last_ns,
        started,
        map_s,
        stream_error,
        &rss_by_minute,
    ))
}

/// The trajectory over the label raster (north up): truth green, GPS fixes red, estimate blue.
fn trajectory_picture(
    label: &priormap_formats::map::Raster,
    name: &str,
    truth: &[[f64; 2]],
    gps: &[[f64; 2]],
    estimate: &[[f64; 2]],
) -> Result<image::RgbImage> {
    let bev = BevRaster::from_raster(label).context("the label raster is not u8")?;
    let mut img = bev_picture(&bev, &format!("{name}: trajectory"));
    let px = |p: [f64; 2]| {
        (
            ((p[0] - bev.origin_xy_m[0]) / bev.resolution_m) as i64,
            bev.height as i64 - 1 - ((p[1] - bev.origin_xy_m[1]) / bev.resolution_m) as i64,
        )
    };
    let dot = |img: &mut image::RgbImage, (x, y): (i64, i64), r: i64, rgb: [u8; 3]| {
        for dy in -r..=r {
            for dx in -r..=r {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && v >= 0 && u < bev.width as i64 && v < bev.height as i64 {
                    img.put_pixel(u as u32, v as u32, image::Rgb(rgb));
                }
            }
        }
    };
    let line = |img: &mut image::RgbImage, pts: &[[f64; 2]], rgb: [u8; 3]| {
        for w in pts.windows(2) {
            let (a, b) = (px(w[0]), px(w[1]));
            let n = (b.0 - a.0).abs().max((b.1 - a.1).abs()).max(1);
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let p = (
                    a.0 + ((b.0 - a.0) as f64 * t).round() as i64,
                    a.1 + ((b.1 - a.1) as f64 * t).round() as i64,
                );
                dot(img, p, 1, rgb);
            }
        }
    };
    const TRUTH: [u8; 3] = [0, 170, 0];
    const GPS: [u8; 3] = [220, 0, 0];
    const ESTIMATE: [u8; 3] = [0, 60, 255];
    line(&mut img, truth, TRUTH);
    for g in gps {
        dot(&mut img, px(*g), 3, GPS);
    }
    line(&mut img, estimate, ESTIMATE);
    let (x0, y0) = (bev.width + 12, img.height() - 110);
    for (k, (what, rgb)) in [("truth", TRUTH), ("GPS fixes", GPS), ("estimate", ESTIMATE)]
        .iter()
        .enumerate()
    {
        let y = y0 + k as u32 * 26;
        for yy in y + 4..y + 12 {
            for xx in x0..x0 + 28 {
                img.put_pixel(xx, yy, image::Rgb(*rgb));
            }
        }
        draw_text(&mut img, x0 + 36, y, what, 2, [0, 0, 0]);
    }
    Ok(img)
}

fn estimate_json(e: &PoseEstimate) -> serde_json::Value {
    let p = e.map_from_camera.translation.vector;
    serde_json::json!({
        "stamp_ns": e.stamp_ns, "position_m": [p.x, p.y, p.z], "yaw_deg": e.yaw_rad.to_degrees(),
        "wgs84": e.wgs84.map(|w| [w.lat_deg, w.lon_deg, w.height_m]),
        "method": e.method, "status": e.status.name(), "relocalized": e.relocalized,
        "score": e.score, "latency_ms": e.latency_ms,
    })
}

#[allow(clippy::too_many_arguments)]
fn summarize(
    regions_loaded: usize,
    estimates: &[PoseEstimate],
    truth: &[(i64, [f64; 3])],
    gps: &[(i64, [f64; 2])],
    first_ns: i64,
    last_ns: i64,
    started: Instant,
    map_s: f64,
    stream_error: Option<String>,
    rss_by_minute: &[u64],
) -> serde_json::Value {
    let seconds = started.elapsed().as_secs_f64();
    let span_s = if last_ns > first_ns {
        (last_ns - first_ns) as f64 * 1e-9
    } else {
        0.0
    };
    let mut latency: Vec<f64> = estimates.iter().map(|e| e.latency_ms).collect();
    latency.sort_by(f64::total_cmp);
    // The frames matched against the map (the others are carried from them by the IMU).
    let mut match_latency: Vec<f64> = estimates
        .iter()
        .filter(|e| e.method != "imu")
        .map(|e| e.latency_ms)
        .collect();
    match_latency.sort_by(f64::total_cmp);
    let pct = |v: &[f64], q: f64| v.get(((v.len().max(1) - 1) as f64 * q) as usize).copied();
    let share = |v: &[f64], pred: &dyn Fn(f64) -> bool| {
        v.iter().filter(|e| pred(**e)).count() as f64 / v.len().max(1) as f64
    };
    let mut status = serde_json::Map::new();
    for s in [
        Status::Ok,
        Status::Ambiguous,
        Status::NoSignal,
        Status::Lost,
    ] {
        let n = estimates.iter().filter(|e| e.status == s).count();
        status.insert(s.name().into(), n.into());
    }
    // Errors against the true pose of the same stamp, when the session carries one.
    let mut by_stamp: Vec<(i64, [f64; 3])> = truth.to_vec();
    by_stamp.sort_by_key(|t| t.0);
    let mut errors: Vec<f64> = Vec::new();
    let mut ok_over_1m = 0;
    for e in estimates {
        let at = by_stamp.binary_search_by_key(&e.stamp_ns, |t| t.0);
        if let Some((_, p)) = at.ok().map(|i| &by_stamp[i]) {
            let q = e.map_from_camera.translation.vector;
            let err = ((q.x - p[0]).powi(2) + (q.y - p[1]).powi(2)).sqrt();
            ok_over_1m += usize::from(err > 1.0 && e.status == Status::Ok);
            errors.push(err);
        }
    }
    errors.sort_by(f64::total_cmp);
    // GPS alone: each fix against the true position nearest in time (within 50 ms).
    let mut gps_errors: Vec<f64> = gps
        .iter()
        .filter_map(|(stamp, xy)| {
            let i = by_stamp.partition_point(|t| t.0 < *stamp);
            let (t, p) = by_stamp[i.saturating_sub(1)..(i + 1).min(by_stamp.len())]
                .iter()
                .min_by_key(|(t, _)| (t - stamp).abs())?;
            ((t - stamp).abs() <= 50_000_000)
                .then(|| ((xy[0] - p[0]).powi(2) + (xy[1] - p[1]).powi(2)).sqrt())
        })
        .collect();
    gps_errors.sort_by(f64::total_cmp);
    // The safety bands and percentiles of sorted position errors (metres).
    let bands = |sorted: &[f64], count_name: &str| {
        serde_json::json!({
            count_name: sorted.len(),
            "share_under_65_cm": share(sorted, &|e| e < 0.65),
            "share_65_cm_to_1_m": share(sorted, &|e| (0.65..=1.0).contains(&e)),
            "share_over_1_m": share(sorted, &|e| e > 1.0),
            "median_m": pct(sorted, 0.5), "p95_m": pct(sorted, 0.95), "max_m": sorted.last(),
        })
    };
    let gps_json = if gps_errors.is_empty() {
        serde_json::Value::Null
    } else {
        bands(&gps_errors, "fixes")
    };
    let truth_json = if errors.is_empty() {
        serde_json::Value::Null
    } else {
        let mut j = bands(&errors, "frames");
        j["ok_over_1_m"] = ok_over_1m.into();
        j["gps_alone"] = gps_json;
        j
    };
    serde_json::json!({
        "frames": estimates.len(), "seconds": seconds, "map_seconds": map_s,
        "session_seconds": span_s,
        "real_time_factor": if seconds > 0.0 { span_s / seconds } else { 0.0 },
        "latency_ms_median": pct(&latency, 0.5), "latency_ms_p95": pct(&latency, 0.95),
        "frames_matched": match_latency.len(),
        "match_latency_ms_median": pct(&match_latency, 0.5),
        "match_latency_ms_p95": pct(&match_latency, 0.95),
        "status": status, "truth": truth_json, "stream_error": stream_error,
        "regions_loaded": regions_loaded,
        "memory": {
            "peak_rss_mb": crate::memory::peak_rss_bytes() as f64 / 1e6,
            "rss_mb_by_session_minute": rss_by_minute.iter().map(|&b| b as f64 / 1e6).collect::<Vec<_>>(),
        },
    })
}
