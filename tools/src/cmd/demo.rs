//! `priormap demo`: the main job on built-in data, no input files needed. Until the simulator
//! and localizers exist, it imports the bundled sample corner into a georeferenced map and
//! prints what the map holds.

use std::path::PathBuf;

use anyhow::{Context, Result};
use priormap_formats::georef::Wgs84;
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_mapper::import::{import_clouds, ImportOptions};

/// The sample corner (`maps/sample/corner.ply`, written by `examples/make_sample.rs`).
const SAMPLE_PLY: &[u8] = include_bytes!("../../../maps/sample/corner.ply");

/// Where the sample corner is placed: Forbes Avenue at Morewood Avenue, Pittsburgh.
const SAMPLE_ORIGIN: Wgs84 = Wgs84 {
    lat_deg: 40.444_6,
    lon_deg: -79.942_7,
    height_m: 270.0,
};

/// Arguments of `priormap demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder for the demo's outputs (default: priormap-demo in the system's temp folder).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let out = args
        .out
        .unwrap_or_else(|| std::env::temp_dir().join("priormap-demo"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let sample = out.join("corner.ply");
    priormap_formats::fsutil::atomic_write(&sample, |w| std::io::Write::write_all(w, SAMPLE_PLY))?;
    let cloud = read_cloud(&sample, &ReadOptions::default())?;
    let map_dir = out.join("corner.map");
    let options = ImportOptions {
        name: "sample corner".into(),
        origin: Some(SAMPLE_ORIGIN),
        ..Default::default()
    };
    let (map, summary) = import_clouds(
        &map_dir,
        vec![(sample.clone(), cloud)],
        &options,
        &mut |_, _| {},
    )?;
    println!(
        "priormap demo: imported the bundled sample corner ({} points, {} tiles)",
        summary.points, summary.tiles
    );
    println!("  cloud  {}", sample.display());
    println!("  map    {}", map_dir.display());
    println!();
    super::info::run(super::info::Args {
        path: map.dir().to_path_buf(),
        labels: None,
        drop_non_finite: false,
        json: false,
    })
}
