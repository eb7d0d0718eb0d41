//! Clouds into a tiled, georeferenced map (format v1).
//!
//! The pipeline: interpret each cloud's labels in the scheme the user names → move every
//! cloud into the map frame (ENU about the origin) → drop dynamic classes → merge → split into
//! tiles → write a new map generation atomically.

use std::path::Path;

use priormap_formats::georef::{Georef, Wgs84};
use priormap_formats::map::{Map, MapWriter};
use priormap_formats::{FormatError, LabelScheme, PointCloud};

use crate::tiling::split_into_tiles;

/// How clouds are imported.
#[derive(Debug, Clone)]
pub struct ImportOptions {
    /// Map name stored in the manifest.
    pub name: String,
    /// WGS84 position of the clouds' frame origin, the map frame being ENU about it. `None`:
    /// the map is not georeferenced and keeps the clouds' own frame.
    pub origin: Option<Wgs84>,
    /// The scheme the clouds' label fields are written in; `None` keeps each file's own
    /// (LAS: ASPRS codes, KITTI: SemanticKITTI, PCD/PLY: priormap unless their header says).
    pub labels: Option<LabelScheme>,
    /// Tile edge, metres (default 20).
    pub tile_size_m: f64,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            name: "map".into(),
            origin: None,
            labels: None,
            tile_size_m: priormap_formats::map::DEFAULT_TILE_SIZE_M,
        }
    }
}

/// What an import did.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportSummary {
    /// Points written into the map.
    pub points: u64,
    /// Points dropped because their class is dynamic (person, car, …).
    pub dynamic_points_dropped: u64,
    /// Tiles written.
    pub tiles: usize,
    /// Whether the map is georeferenced.
    pub georeferenced: bool,
}

/// Imports `clouds` into a new map at `dir` (an existing map there is replaced atomically).
/// `on_tile(done, total)` reports progress as tiles are written.
pub fn import_clouds(
    dir: &Path,
    clouds: Vec<PointCloud>,
    options: &ImportOptions,
    on_tile: &mut dyn FnMut(usize, usize),
) -> Result<(Map, ImportSummary), FormatError> {
    // Labels: read in the named scheme, stored in the priormap taxonomy.
    let mut merged = PointCloud::default();
    let mut dropped = 0u64;
    for mut cloud in clouds {
        if let Some(scheme) = options.labels {
            cloud.set_label_scheme(scheme);
        }
        cloud.labels_to_priormap();
        cloud.extras.clear();
        // Dynamic classes never enter a map.
        if let Some(classes) = cloud.classes() {
            let keep: Vec<usize> = (0..cloud.len())
                .filter(|&i| !classes[i].is_dynamic())
                .collect();
            dropped += (cloud.len() - keep.len()) as u64;
            if keep.len() != cloud.len() {
                cloud = cloud.select(&keep);
            }
        }
        merged.append(&cloud);
    }

    // Tiles, written as one new generation.
    let georef = options.origin.map(|origin| Georef { origin });
    let tiles = split_into_tiles(&merged, options.tile_size_m);
    let mut writer = MapWriter::create(dir, &options.name, georef, options.tile_size_m)?;
    let total = tiles.len();
    for (done, tile) in tiles.iter().enumerate() {
        writer.put_tile(tile)?;
        on_tile(done + 1, total);
    }
    let map = writer.commit()?;
    let summary = ImportSummary {
        points: merged.len() as u64,
        dynamic_points_dropped: dropped,
        tiles: total,
        georeferenced: georef.is_some(),
    };
    Ok((map, summary))
}
