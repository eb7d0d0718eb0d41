//! `priormap transfer-labels MAP --seg-dir DIR --poses POSES.tum --camera-info CAM.yaml`:
//! point labels voted from segmented camera images with known poses (a depth test keeps
//! hidden points out), as one new map generation with its rasters.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use priormap_formats::camera::Camera;
use priormap_formats::io::camera_info;
use priormap_formats::map::{Map, MapWriter};
use priormap_formats::trajectory::read_tum;
use priormap_formats::LabelScheme;
use priormap_mapper::annotation::from_geojson;
use priormap_mapper::ground::{self, GroundConfig};
use priormap_mapper::rasters::RasterConfig;
use priormap_mapper::tiling::tiles_with_rasters;
use priormap_mapper::transfer::{LabelTransfer, TransferConfig};

use crate::progress::bar;

/// Arguments of `priormap transfer-labels`.
#[derive(clap::Args)]
pub struct Args {
    /// The map folder (labelled in place; it stays valid if anything fails).
    pub map: PathBuf,
    /// A folder of segmentation PNGs (class ids, grey 8 or 16 bit), one per pose, in
    /// file-name order.
    #[arg(long)]
    pub seg_dir: PathBuf,
    /// The camera's poses in the map frame (TUM: `stamp x y z qx qy qz qw`,
    /// `map_from_camera`, optical frame), one line per image.
    #[arg(long)]
    pub poses: PathBuf,
    /// The camera (ROS camera_info YAML).
    #[arg(long)]
    pub camera_info: PathBuf,
    /// The scheme of the segmentation's class ids.
    #[arg(long, default_value = "priormap", value_parser = super::parse_scheme)]
    pub seg_labels: LabelScheme,
    /// Mean spacing of the map's points, metres (how wide each point hides what is behind).
    #[arg(long, default_value_t = 0.07)]
    pub point_spacing_m: f64,
    /// Points farther from the camera are not labelled from it, metres.
    #[arg(long, default_value_t = 25.0)]
    pub max_range_m: f64,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    let map = Map::open(&args.map)?;
    let camera = Camera::from_camera_info(&camera_info::read(&args.camera_info)?);
    let poses = read_tum(&args.poses)?;
    let mut images: Vec<PathBuf> = std::fs::read_dir(&args.seg_dir)
        .with_context(|| format!("reading {}", args.seg_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
        .collect();
    images.sort();
    if images.len() != poses.len() {
        bail!(
            "{} holds {} PNG images and {} holds {} poses: expected one pose per image",
            args.seg_dir.display(),
            images.len(),
            args.poses.display(),
            poses.len()
        );
    }
    let bounds = map.manifest().bounds();
    let mut cloud = map.points_in(&bounds)?;
    let cfg = TransferConfig {
        point_spacing_m: args.point_spacing_m,
        max_range_m: args.max_range_m,
        ..Default::default()
    };
    let mut transfer = LabelTransfer::new(cloud.len(), cfg);
    let frame_bar = bar(images.len() as u64, "frames");
    let mut seen = 0usize;
    for (path, pose) in images.iter().zip(&poses) {
        let seg = super::localize_frame::read_segmentation(path, args.seg_labels)?;
        if (seg.width, seg.height) != (camera.width, camera.height) {
            bail!(
                "{}: expected a {} × {} image (the camera's), found {} × {}",
                path.display(),
                camera.width,
                camera.height,
                seg.width,
                seg.height
            );
        }
        seen += transfer
            .add_frame(&cloud, &camera, &pose.map_from_body, &seg.class)
            .visible;
        frame_bar.inc(1);
    }
    frame_bar.finish_and_clear();
    let labelled = transfer.apply(&mut cloud);
    // The rasters follow the new labels (and the map's drawn outlines, if any).
    let seg = ground::segment(&cloud, &GroundConfig::default());
    let areas = match map.manifest().georef {
        Some(g) => from_geojson(&map.annotations()?, &g, None)
            .map(|a| a.areas)
            .unwrap_or_default(),
        None => Vec::new(),
    };
    let tiles = tiles_with_rasters(
        &cloud,
        &seg,
        &areas,
        map.manifest().tile_size_m,
        &RasterConfig::default(),
    );
    let mut writer = MapWriter::update(&map)?;
    for tile in &tiles {
        writer.put_tile(tile)?;
    }
    writer.commit()?;
    eprintln!(
        "transferred labels from {} frames onto {}: {labelled} of {} points took a label ({seen} sightings); {} tiles in {:.1} s",
        images.len(),
        args.map.display(),
        cloud.len(),
        tiles.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
