//! `priormap autolabel MAP [--proposals OUT.geojson]`: road, sidewalk, curbs and crosswalks
//! found with no annotation given; point labels, rasters and proposed annotations in one new
//! map generation.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use priormap_formats::fsutil::atomic_write;
use priormap_formats::map::Map;
use priormap_mapper::annotate::{autolabel_map, AnnotateConfig};
use priormap_mapper::autolabel::AutoLabelConfig;

use crate::progress::bar;

/// Arguments of `priormap autolabel`.
#[derive(clap::Args)]
pub struct Args {
    /// The map folder (labelled in place; it stays valid if anything fails).
    pub map: PathBuf,
    /// Also write the proposed annotations (GeoJSON, `source=auto`) to this file, to review
    /// in QGIS and bring back with `priormap annotate`.
    #[arg(long)]
    pub proposals: Option<PathBuf>,
    /// Smallest height step taken as a curb, metres.
    #[arg(long, default_value_t = 0.08)]
    pub min_curb_step_m: f64,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let started = Instant::now();
    let map = Map::open(&args.map)?;
    let auto = AutoLabelConfig {
        min_curb_step_m: args.min_curb_step_m,
        ..Default::default()
    };
    let tile_bar = bar(0, "writing tiles");
    let (_, summary) = autolabel_map(
        &map,
        &AnnotateConfig::default(),
        &auto,
        &mut |done, total| {
            tile_bar.set_length(total as u64);
            tile_bar.set_position(done as u64);
        },
    )
    .with_context(|| format!("auto-labelling {}", args.map.display()))?;
    tile_bar.finish_and_clear();
    if let Some(out) = &args.proposals {
        atomic_write(out, |w| w.write_all(summary.proposals.to_json().as_bytes()))
            .with_context(|| format!("writing {}", out.display()))?;
    }
    let found = &summary.found;
    let curb_m: f64 = found
        .curb_lines_m
        .iter()
        .flat_map(|l| l.windows(2))
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
        .sum();
    let labelled: Vec<String> = found
        .labelled
        .iter()
        .map(|(c, n)| format!("{}: {n}", c.name()))
        .collect();
    let seconds = started.elapsed().as_secs_f64();
    if args.json {
        let v = serde_json::json!({
            "map": args.map,
            "crosswalks": found.crosswalks.iter().map(|c| serde_json::json!({
                "bearing_deg": c.bearing_deg, "stripes": c.stripes, "ring_m": c.ring_m,
            })).collect::<Vec<_>>(),
            "curb_lines": found.curb_lines_m.len(), "curb_length_m": curb_m,
            "labelled": found.labelled.iter().map(|(c, n)| (c.name().to_string(), serde_json::Value::from(*n))).collect::<serde_json::Map<_, _>>(),
            "tiles": summary.tiles, "seconds": seconds,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        eprintln!(
            "auto-labelled {}: {} crosswalks, {} curb lines ({curb_m:.1} m); ground points labelled {}; {} tiles in {seconds:.1} s{}",
            args.map.display(),
            found.crosswalks.len(),
            found.curb_lines_m.len(),
            labelled.join(", "),
            summary.tiles,
            args.proposals.as_ref().map_or(String::new(), |p| format!("; proposals in {}", p.display())),
        );
    }
    Ok(())
}
