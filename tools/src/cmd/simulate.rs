//! `priormap simulate scene|lidar-walk|session`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};

use std::io::Write;

use priormap_formats::fsutil::atomic_write;
use priormap_formats::trajectory::{write_tum, StampedPose};
use priormap_localizer::estimate::yaw_pitch_roll;
use priormap_mapper::import::{import_clouds, ImportOptions};

use crate::sim::exports::write_png;
use crate::sim::lidar::{record_walk, LidarConfig};
use crate::sim::map_points::sample_mesh;
use crate::sim::params::{SceneParams, PRESETS};
use crate::sim::queries::{queries, query_at_time, QueryConfig};
use crate::sim::scene::Scene;
use crate::sim::session::{record_session, SessionConfig};

/// The simulator's subcommands.
#[derive(clap::Subcommand)]
pub enum Command {
    /// Generate an intersection: truth mesh, glTF, GeoJSON annotations, truth rasters.
    Scene(SceneArgs),
    /// Record a hand-held LiDAR walk through a scene: PCD scans, true poses (TUM), stereo cloud.
    LidarWalk(LidarArgs),
    /// Record a wearable session (RGB-D, segmentation, IMU, GPS, truth) as rosbag2 MCAP.
    Session(SessionArgs),
    /// Write a perfect labelled map of a scene: its truth mesh sampled, as map format v1.
    Map(MapArgs),
    /// Write one wearable frame: segmentation and depth PNGs, camera_info YAML, truth JSON.
    Frame(FrameArgs),
    /// Write frames along the walk: segmentation PNGs, their true poses (TUM), camera_info.
    Frames(FramesArgs),
}

/// Arguments of `priormap simulate frames`.
#[derive(clap::Args)]
pub struct FramesArgs {
    /// A scene folder written by `priormap simulate scene`.
    #[arg(long)]
    pub scene: PathBuf,
    /// The folder to write (`seg/000000.png`…, `poses.tum`, `camera_info.yaml`).
    #[arg(long)]
    pub out: PathBuf,
    /// How many frames, evenly spread along the walk.
    #[arg(long, default_value_t = 100)]
    pub count: usize,
    /// Share of pixels the simulated segmentation network gets wrong.
    #[arg(long, default_value_t = 0.1)]
    pub seg_error_rate: f64,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Arguments of `priormap simulate map`.
#[derive(clap::Args)]
pub struct MapArgs {
    /// A scene folder written by `priormap simulate scene`.
    #[arg(long)]
    pub scene: PathBuf,
    /// The map folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Mean spacing of the sampled points, metres.
    #[arg(long, default_value_t = 0.07)]
    pub spacing_m: f64,
    /// Seed of the sampling.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Leave the points unlabelled (geometry and intensity only, as a fresh LiDAR walk gives),
    /// for annotation and auto-labelling.
    #[arg(long)]
    pub unlabelled: bool,
    /// Repeat the intersection on an N × N grid (N odd; the original in the middle), a city
    /// of identical blocks, to measure what a large map costs.
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
}

/// Arguments of `priormap simulate frame`.
#[derive(clap::Args)]
pub struct FrameArgs {
    /// A scene folder written by `priormap simulate scene`.
    #[arg(long)]
    pub scene: PathBuf,
    /// The folder to write (seg.png, depth.png, camera_info.yaml, truth.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Time along the pedestrian's walk, seconds.
    #[arg(long, default_value_t = 15.0)]
    pub t_s: f64,
    /// Share of pixels the simulated segmentation network gets wrong.
    #[arg(long, default_value_t = 0.1)]
    pub seg_error_rate: f64,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Arguments of `priormap simulate session`.
#[derive(clap::Args)]
pub struct SessionArgs {
    /// A scene folder written by `priormap simulate scene`.
    #[arg(long)]
    pub scene: PathBuf,
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Length, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub duration_s: f64,
    /// Camera frames per second.
    #[arg(long, default_value_t = 15.0)]
    pub fps: f64,
    /// Share of pixels the simulated segmentation network gets wrong.
    #[arg(long, default_value_t = 0.1)]
    pub seg_error_rate: f64,
    /// Pedestrians around the user (not in the map).
    #[arg(long, default_value_t = 3)]
    pub pedestrians: usize,
    /// Cars driving through (not in the map).
    #[arg(long, default_value_t = 2)]
    pub cars: usize,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Arguments of `priormap simulate lidar-walk`.
#[derive(clap::Args)]
pub struct LidarArgs {
    /// A scene folder written by `priormap simulate scene`.
    #[arg(long)]
    pub scene: PathBuf,
    /// The folder to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Keep every n-th sweep (10 Hz) as a scan.
    #[arg(long, default_value_t = 10)]
    pub keep_every: usize,
    /// Stop after this many scans (0: the whole walk).
    #[arg(long, default_value_t = 0)]
    pub max_scans: usize,
    /// Walk the loop round the junction this many times (the same streets, more scans).
    #[arg(long, default_value_t = 1)]
    pub laps: usize,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Arguments of `priormap simulate scene`.
#[derive(clap::Args)]
pub struct SceneArgs {
    /// A preset: plain, dense, wide-avenue, t-junction.
    #[arg(long, default_value = "plain")]
    pub preset: String,
    /// A TOML file of scene parameters (overrides the preset; missing keys take defaults).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Override the seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The folder to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs a simulator subcommand.
pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Scene(a) => scene(a),
        Command::LidarWalk(a) => lidar_walk(a),
        Command::Session(a) => session(a),
        Command::Map(a) => sample_map(a),
        Command::Frame(a) => frame(a),
        Command::Frames(a) => frames(a),
    }
}

fn sample_map(args: MapArgs) -> Result<()> {
    if args.spacing_m.is_nan() || args.spacing_m < 0.01 {
        bail!("expected --spacing-m of at least 0.01 m");
    }
    let scene = Scene::load(&args.scene)?;
    let t = Instant::now();
    if args.repeat == 0 || args.repeat.is_multiple_of(2) {
        bail!("expected an odd --repeat (1, 3, 5, …)");
    }
    let mut cloud = sample_mesh(&scene.mesh, args.spacing_m, args.seed);
    if args.unlabelled {
        cloud.labels = None;
    }
    if args.repeat > 1 {
        let period_m = 2.0 * scene.params.extent_m;
        let k = (args.repeat / 2) as i64;
        let block = cloud.clone();
        for i in -k..=k {
            for j in -k..=k {
                if (i, j) != (0, 0) {
                    let mut copy = block.clone();
                    copy.origin[0] += i as f64 * period_m;
                    copy.origin[1] += j as f64 * period_m;
                    cloud.append(&copy);
                }
            }
        }
    }
    let options = ImportOptions {
        name: "simulated".into(),
        origin: Some(scene.georef.origin),
        labels: None,
        tile_size_m: priormap_formats::map::DEFAULT_TILE_SIZE_M,
        ignore_crs: false,
    };
    let points = cloud.len();
    let (map, _) = import_clouds(
        &args.out,
        vec![(args.scene.join("mesh"), cloud)],
        &options,
        &mut |_, _| {},
    )
    .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "map: {points} {} points in {} tiles, written to {} in {:.1} s",
        if args.unlabelled {
            "unlabelled"
        } else {
            "labelled"
        },
        map.manifest().tiles.len(),
        args.out.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

fn frames(args: FramesArgs) -> Result<()> {
    let scene = Scene::load(&args.scene)?;
    let cfg = QueryConfig {
        seg_error_rate: args.seg_error_rate,
        seed: args.seed,
        ..QueryConfig::default()
    };
    let seg_dir = args.out.join("seg");
    std::fs::create_dir_all(&seg_dir).with_context(|| format!("creating {}", seg_dir.display()))?;
    let frames = queries(&scene, args.count, &cfg);
    let mut poses = Vec::with_capacity(frames.len());
    for (k, q) in frames.iter().enumerate() {
        let img = image::GrayImage::from_raw(q.camera.width, q.camera.height, q.labels.clone())
            .context("segmentation size")?;
        write_png(
            &seg_dir.join(format!("{k:06}.png")),
            &image::DynamicImage::ImageLuma8(img),
        )?;
        poses.push(StampedPose {
            stamp_ns: (q.t_s * 1e9).round() as i64,
            map_from_body: q.map_from_camera,
        });
    }
    write_tum(&args.out.join("poses.tum"), &poses)?;
    if let Some(q) = frames.first() {
        let yaml = priormap_formats::io::camera_info::to_yaml(&q.camera.to_camera_info(), "color");
        atomic_write(&args.out.join("camera_info.yaml"), |f| {
            f.write_all(yaml.as_bytes())
        })?;
    }
    eprintln!(
        "{} frames written to {} (seg/*.png, poses.tum: map_from_camera, optical frame)",
        frames.len(),
        args.out.display()
    );
    Ok(())
}

fn frame(args: FrameArgs) -> Result<()> {
    let scene = Scene::load(&args.scene)?;
    let cfg = QueryConfig {
        seg_error_rate: args.seg_error_rate,
        seed: args.seed,
        ..QueryConfig::default()
    };
    let q = query_at_time(&scene, args.t_s, &cfg);
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let (w, h) = (q.camera.width, q.camera.height);
    // Ignored pixels (sky, people, cars) keep their true class in the written image: the
    // network labels them; the localizer decides what to ignore.
    let seg: Vec<u8> = q.labels.clone();
    let seg_img = image::GrayImage::from_raw(w, h, seg).context("segmentation size")?;
    write_png(
        &args.out.join("seg.png"),
        &image::DynamicImage::ImageLuma8(seg_img),
    )?;
    let depth: Vec<u16> = q
        .depth_m
        .iter()
        .map(|&d| {
            if d.is_finite() {
                (d * 1000.0).round().clamp(0.0, 65535.0) as u16
            } else {
                0
            }
        })
        .collect();
    let depth_img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, depth)
        .context("depth size")?;
    write_png(
        &args.out.join("depth.png"),
        &image::DynamicImage::ImageLuma16(depth_img),
    )?;
    let yaml = priormap_formats::io::camera_info::to_yaml(&q.camera.to_camera_info(), "color");
    atomic_write(&args.out.join("camera_info.yaml"), |f| {
        f.write_all(yaml.as_bytes())
    })?;
    let m = q.map_from_camera.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect();
    let (yaw, pitch, roll) = yaw_pitch_roll(&q.map_from_camera);
    let p = q.map_from_camera.translation.vector;
    let truth = serde_json::json!({
        "t_s": q.t_s,
        "map_from_camera": rows,
        "position_m": [p.x, p.y, p.z],
        "yaw_deg": yaw.to_degrees(),
        "pitch_deg": pitch.to_degrees(),
        "roll_deg": roll.to_degrees(),
        "height_above_ground_m": p.z - scene.plan.surface_at(p.x, p.y).z_m,
        "prior": [q.prior.xy_m[0], q.prior.xy_m[1], q.prior.yaw_rad.to_degrees()],
    });
    let text = serde_json::to_string_pretty(&truth)?;
    atomic_write(&args.out.join("truth.json"), |f| {
        f.write_all(text.as_bytes())
    })?;
    eprintln!(
        "frame at {:.1} s: seg.png, depth.png, camera_info.yaml, truth.json in {}; a prior {:.0} m and {:.0}° off: --prior {:.2},{:.2},{:.1}",
        q.t_s,
        args.out.display(),
        cfg.offset_m,
        cfg.offset_rad.to_degrees(),
        q.prior.xy_m[0],
        q.prior.xy_m[1],
        q.prior.yaw_rad.to_degrees()
    );
    Ok(())
}

fn scene(args: SceneArgs) -> Result<()> {
    let mut params = match &args.params {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            SceneParams::from_toml(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?
        }
        None => match SceneParams::preset(&args.preset) {
            Some(p) => p,
            None => bail!(
                "unknown preset {:?}; expected one of {}",
                args.preset,
                PRESETS.join(", ")
            ),
        },
    };
    if let Some(seed) = args.seed {
        params.seed = seed;
    }
    let t = Instant::now();
    let scene = Scene::new(params);
    let files = scene.write(&args.out)?;
    eprintln!(
        "scene: {} triangles, {} crosswalks, written to {} in {:.2} s",
        scene.mesh.len(),
        scene.plan.crosswalks.len(),
        args.out.display(),
        t.elapsed().as_secs_f64()
    );
    for f in files {
        eprintln!("  {}", f.display());
    }
    Ok(())
}

fn lidar_walk(args: LidarArgs) -> Result<()> {
    let scene = Scene::load(&args.scene)?;
    let cfg = LidarConfig {
        keep_every: args.keep_every,
        max_scans: args.max_scans,
        laps: args.laps,
        seed: args.seed,
        ..Default::default()
    };
    let t = Instant::now();
    let bar = crate::progress::bar(0, "scans");
    let summary = record_walk(&scene, &cfg, &args.out, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    eprintln!(
        "lidar walk: {} scans, {} points over a {:.1} s walk, written to {} in {:.1} s",
        summary.scans,
        summary.points,
        summary.duration_s,
        args.out.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

fn session(args: SessionArgs) -> Result<()> {
    if !(args.duration_s > 0.0 && args.fps > 0.0 && (0.0..=0.5).contains(&args.seg_error_rate)) {
        bail!("expected a positive --duration-s and --fps, and --seg-error-rate in [0, 0.5]");
    }
    let scene = Scene::load(&args.scene)?;
    let cfg = SessionConfig {
        duration_s: args.duration_s,
        fps: args.fps,
        seg_error_rate: args.seg_error_rate,
        seed: args.seed,
        pedestrians: args.pedestrians,
        cars: args.cars,
        ..Default::default()
    };
    let t = Instant::now();
    let bar = crate::progress::bar(0, "frames");
    let s = record_session(&scene, &cfg, &args.out, &mut |done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let bytes = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    eprintln!(
        "session: {} frames, {} IMU samples, {} GPS fixes over {:.1} s, {:.1} MB, written to {} in {:.1} s",
        s.frames,
        s.imu,
        s.gps,
        s.duration_s,
        bytes as f64 / 1e6,
        args.out.display(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
