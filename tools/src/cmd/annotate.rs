//! `priormap annotate MAP --geojson FILE`: the annotation layer checked, point labels painted
//! from it and the bird's-eye rasters made again, as one atomic new map generation.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{anyhow, Context, Result};
use priormap_formats::map::{FeatureCollection, Map};
use priormap_mapper::annotate::{annotate_map, per_class_text, AnnotateConfig};

use crate::progress::bar;

/// Arguments of `priormap annotate`.
#[derive(clap::Args)]
pub struct Args {
    /// The map folder (annotated in place; it stays valid if anything fails).
    pub map: PathBuf,
    /// The annotation layer: a GeoJSON FeatureCollection in WGS84 (RFC 7946).
    #[arg(long)]
    pub geojson: PathBuf,
    /// How far above the local ground a point may lie and still be painted, metres.
    #[arg(long, default_value_t = 0.2)]
    pub above_ground_m: f64,
    /// How far below the local ground a point may lie and still be painted, metres.
    #[arg(long, default_value_t = 0.2)]
    pub below_ground_m: f64,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    let map = Map::open(&args.map)?;
    let text = std::fs::read_to_string(&args.geojson)
        .with_context(|| format!("reading {}", args.geojson.display()))?;
    let fc = FeatureCollection::from_json(&text)
        .map_err(|e| anyhow!("{}: {e}", args.geojson.display()))?;
    let mut cfg = AnnotateConfig::default();
    cfg.paint.above_ground_m = args.above_ground_m;
    cfg.paint.below_ground_m = args.below_ground_m;
    let tile_bar = bar(0, "writing tiles");
    let (_, summary) = annotate_map(&map, &fc, &cfg, &mut |done, total| {
        tile_bar.set_length(total as u64);
        tile_bar.set_position(done as u64);
    })
    .map_err(|e| anyhow!("{}: {e}", args.geojson.display()))
    .with_context(|| format!("annotating {}", args.map.display()))?;
    tile_bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    if args.json {
        let per_class: serde_json::Map<String, serde_json::Value> = summary
            .paint
            .per_class
            .iter()
            .map(|(c, n)| (c.name().to_string(), (*n).into()))
            .collect();
        let v = serde_json::json!({
            "map": args.map, "points": summary.points, "ground_points": summary.ground_points,
            "areas": summary.areas, "destinations": summary.destinations,
            "painted": summary.paint.painted, "painted_per_class": per_class,
            "tiles": summary.tiles, "seconds": seconds,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        eprintln!(
            "annotated {} from {}: {} areas, {} destinations; {} of {} points painted ({}); {} on the ground; {} tiles with rasters in {seconds:.1} s",
            args.map.display(),
            args.geojson.display(),
            summary.areas,
            summary.destinations,
            summary.paint.painted,
            summary.points,
            per_class_text(&summary.paint),
            summary.ground_points,
            summary.tiles,
        );
    }
    Ok(())
}
