//! Clouds into a tiled, georeferenced map (format v1).
//!
//! The pipeline: interpret each cloud's labels in the scheme the user names → move every
//! cloud into the map frame (ENU about the origin) → drop dynamic classes → merge → split into
//! tiles → write a new map generation atomically.
//!
//! Georeference: a cloud that carries a CRS priormap understands ([`Crs`]) is converted point by
//! point into ENU about the map origin; the origin is `--origin`, or else the centre of the
//! first such cloud. A cloud without a CRS is taken as already in the map frame (ENU about
//! `--origin`; without it the map is not georeferenced). A CRS priormap cannot convert is an
//! error unless `ignore_crs` says to take its coordinates as map-frame metres.

use std::path::Path;

use priormap_formats::crs::Crs;
use priormap_formats::georef::{Georef, Wgs84};
use priormap_formats::map::Map;
use priormap_formats::{FormatError, LabelScheme, PointCloud};

use crate::georeference::{center_wgs84, to_map_frame};
use crate::tiling::write_map;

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
    /// Take the coordinates of clouds whose CRS priormap cannot convert as map-frame metres.
    pub ignore_crs: bool,
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            name: "map".into(),
            origin: None,
            labels: None,
            tile_size_m: priormap_formats::map::DEFAULT_TILE_SIZE_M,
            ignore_crs: false,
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
    clouds: Vec<(std::path::PathBuf, PointCloud)>,
    options: &ImportOptions,
    on_tile: &mut dyn FnMut(usize, usize),
) -> Result<(Map, ImportSummary), FormatError> {
    // Georeference: every cloud's CRS understood (or explicitly ignored), one map origin.
    let mut crss = Vec::with_capacity(clouds.len());
    for (path, cloud) in &clouds {
        crss.push(match &cloud.crs {
            None => None,
            Some(text) => match Crs::parse(text) {
                Some(crs) => Some(crs),
                None if options.ignore_crs => None,
                None => {
                    return Err(FormatError::unsupported(
                        path,
                        format!(
                            "carries a CRS priormap cannot convert (it converts WGS 84 / UTM and WGS 84 geographic): {}; \
                             reproject it first, or pass --ignore-crs to take its coordinates as metres in the map frame",
                            short(text)
                        ),
                    ))
                }
            },
        });
    }
    let origin = options.origin.or_else(|| {
        clouds
            .iter()
            .zip(&crss)
            .find_map(|((_, c), crs)| center_wgs84(c, (*crs)?))
    });
    if options.origin.is_none()
        && crss.iter().any(Option::is_some)
        && crss.iter().any(Option::is_none)
    {
        return Err(FormatError::unsupported(
            &clouds[crss.iter().position(Option::is_none).unwrap_or(0)].0,
            "has no CRS while other clouds have one: pass --origin LAT,LON,H to say where its frame lies",
        ));
    }
    let georef = origin.map(|origin| Georef { origin });

    // Labels: read in the named scheme, stored in the priormap taxonomy.
    let mut merged = PointCloud::default();
    let mut dropped = 0u64;
    for ((_, mut cloud), crs) in clouds.into_iter().zip(crss) {
        if let (Some(crs), Some(georef)) = (crs, &georef) {
            to_map_frame(&mut cloud, crs, georef);
        }
        cloud.crs = None;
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
    let (map, total) = write_map(
        dir,
        &merged,
        &options.name,
        georef,
        options.tile_size_m,
        on_tile,
    )?;
    let summary = ImportSummary {
        points: merged.len() as u64,
        dynamic_points_dropped: dropped,
        tiles: total,
        georeferenced: georef.is_some(),
    };
    Ok((map, summary))
}

fn short(text: &str) -> String {
    let t: String = text.chars().take(80).collect();
    if text.chars().count() > 80 {
        format!("{t}…")
    } else {
        t
    }
}
