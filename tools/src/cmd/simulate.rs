//! `priormap simulate scene|lidar-walk|session`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};

use crate::sim::lidar::{record_walk, LidarConfig};
use crate::sim::params::{SceneParams, PRESETS};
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
    }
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
