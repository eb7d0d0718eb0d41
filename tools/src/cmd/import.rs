//! `priormap import CLOUD... --out MAP`: clouds into a tiled map.

use std::path::PathBuf;

use anyhow::{Context, Result};
use priormap_formats::georef::Wgs84;
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_formats::LabelScheme;
use priormap_mapper::import::{import_clouds, ImportOptions};

use crate::progress::bar;

/// Arguments of `priormap import`.
#[derive(clap::Args)]
pub struct Args {
    /// Clouds to import (.pcd .ply .las .laz .bin).
    #[arg(required = true)]
    pub clouds: Vec<PathBuf>,
    /// The map folder to write (created; an existing map there is replaced atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// WGS84 origin of the map frame as LAT,LON,H (degrees, degrees, metres). May be omitted
    /// when a cloud carries a CRS; without either the map is not georeferenced.
    #[arg(long, value_parser = Wgs84::parse, allow_hyphen_values = true)]
    pub origin: Option<Wgs84>,
    /// The scheme the clouds' label fields are written in (default: each file's own).
    #[arg(long, value_parser = super::parse_scheme)]
    pub labels: Option<LabelScheme>,
    /// Tile edge in metres.
    #[arg(long, default_value_t = priormap_formats::map::DEFAULT_TILE_SIZE_M)]
    pub tile_size_m: f64,
    /// Map name stored in the manifest (default: the folder's name).
    #[arg(long)]
    pub name: Option<String>,
    /// Take coordinates of clouds with an unsupported CRS as map-frame metres.
    #[arg(long)]
    pub ignore_crs: bool,
    /// Skip points with NaN or infinite coordinates instead of failing.
    #[arg(long)]
    pub drop_non_finite: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let read_bar = bar(args.clouds.len() as u64, "reading");
    let mut clouds = Vec::with_capacity(args.clouds.len());
    for path in &args.clouds {
        let cloud = read_cloud(
            path,
            &ReadOptions {
                drop_non_finite: args.drop_non_finite,
            },
        )?;
        clouds.push((path.clone(), cloud));
        read_bar.inc(1);
    }
    read_bar.finish_and_clear();
    let name = args.name.clone().unwrap_or_else(|| {
        args.out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "map".into())
    });
    let options = ImportOptions {
        name,
        origin: args.origin,
        labels: args.labels,
        tile_size_m: args.tile_size_m,
        ignore_crs: args.ignore_crs,
    };
    let tile_bar = bar(0, "tiling");
    let (map, summary) = import_clouds(&args.out, clouds, &options, &mut |done, total| {
        tile_bar.set_length(total as u64);
        tile_bar.set_position(done as u64);
    })
    .with_context(|| format!("importing into {}", args.out.display()))?;
    tile_bar.finish_and_clear();
    if args.json {
        let mut v = super::info::map_info(&map);
        v["dynamic_points_dropped"] = summary.dynamic_points_dropped.into();
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        let georef = match map.manifest().georef {
            Some(g) => format!(
                "origin {:.7}, {:.7}, {:.2} m",
                g.origin.lat_deg, g.origin.lon_deg, g.origin.height_m
            ),
            None => "not georeferenced (local frame)".into(),
        };
        eprintln!(
            "imported {} points into {} tiles at {} ({georef}); {} dynamic points dropped",
            summary.points,
            summary.tiles,
            args.out.display(),
            summary.dynamic_points_dropped
        );
    }
    Ok(())
}
