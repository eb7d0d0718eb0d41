//! Annotating a map: the annotation layer checked against the map, point labels painted from
//! its areas, every tile's bird's-eye rasters made again, all as one new map generation (the
//! old map stays valid until the new manifest is in place).

use priormap_formats::map::{FeatureCollection, Map, MapWriter, Tile};
use priormap_formats::{ClassId, FormatError};

use crate::annotation::{self, AnnotationErrors};
use crate::autolabel::{autolabel, proposals, AutoLabelConfig, AutoLabels};
use crate::ground::{self, GroundConfig};
use crate::paint::{paint, PaintConfig, PaintReport};
use crate::rasters::RasterConfig;
use crate::tiling::tiles_with_rasters;

/// Why a map could not be annotated.
#[derive(Debug, thiserror::Error)]
pub enum AnnotateError {
    /// Reading or writing the map failed.
    #[error(transparent)]
    Format(#[from] FormatError),
    /// The annotations have problems (every one is listed).
    #[error(transparent)]
    Annotations(#[from] AnnotationErrors),
    /// GeoJSON is WGS84 and the map has no georeference to place it.
    #[error("the map at {0} is not georeferenced, so WGS84 annotations cannot be placed on it (import it with --origin)")]
    NotGeoreferenced(String),
}

/// Settings of [`annotate_map`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AnnotateConfig {
    /// Ground segmentation.
    pub ground: GroundConfig,
    /// Painting.
    pub paint: PaintConfig,
    /// The bird's-eye rasters.
    pub rasters: RasterConfig,
}

/// What [`annotate_map`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct AnnotateSummary {
    /// The map's points.
    pub points: usize,
    /// Points the segmentation put on the ground.
    pub ground_points: usize,
    /// Areas painted.
    pub areas: usize,
    /// Destinations.
    pub destinations: usize,
    /// Painted points.
    pub paint: PaintReport,
    /// Tiles written.
    pub tiles: usize,
}

/// Checks `fc` against `map`, paints the map's labels from it, makes the rasters again and
/// writes the result with `fc` (outer rings counter-clockwise) as its annotation layer;
/// `on_tile(done, total)` reports progress. Returns the new map.
pub fn annotate_map(
    map: &Map,
    fc: &FeatureCollection,
    cfg: &AnnotateConfig,
    on_tile: &mut dyn FnMut(usize, usize),
) -> Result<(Map, AnnotateSummary), AnnotateError> {
    let georef = map
        .manifest()
        .georef
        .ok_or_else(|| AnnotateError::NotGeoreferenced(map.dir().display().to_string()))?;
    let bounds = map.manifest().bounds();
    let annotations = annotation::from_geojson(fc, &georef, Some(&bounds))?;
    let mut cloud = map.points_in(&bounds)?;
    let seg = ground::segment(&cloud, &cfg.ground);
    let report = paint(&mut cloud, &seg.surface, &annotations.areas, &cfg.paint);
    let tiles = tiles_with_rasters(
        &cloud,
        &seg,
        &annotations.areas,
        map.manifest().tile_size_m,
        &cfg.rasters,
    );
    let new_map = write_generation(map, &tiles, fc, on_tile)?;
    Ok((
        new_map,
        AnnotateSummary {
            points: cloud.len(),
            ground_points: seg.is_ground.iter().filter(|g| **g).count(),
            areas: annotations.areas.len(),
            destinations: annotations.destinations.len(),
            paint: report,
            tiles: tiles.len(),
        },
    ))
}

/// What [`autolabel_map`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct AutoLabelSummary {
    /// The findings.
    pub found: AutoLabels,
    /// The proposed annotations (`source=auto`), WGS84.
    pub proposals: FeatureCollection,
    /// Tiles written.
    pub tiles: usize,
}

/// Auto-labels `map` (see [`crate::autolabel`]): its unlabelled ground points take the classes
/// found, its rasters are made again, and its annotation layer keeps what people drew and
/// takes the new proposals in place of any older ones (`source=auto`). One new generation.
pub fn autolabel_map(
    map: &Map,
    cfg: &AnnotateConfig,
    auto: &AutoLabelConfig,
    on_tile: &mut dyn FnMut(usize, usize),
) -> Result<(Map, AutoLabelSummary), AnnotateError> {
    let georef = map
        .manifest()
        .georef
        .ok_or_else(|| AnnotateError::NotGeoreferenced(map.dir().display().to_string()))?;
    let bounds = map.manifest().bounds();
    let mut cloud = map.points_in(&bounds)?;
    let seg = ground::segment(&cloud, &cfg.ground);
    let found = autolabel(&mut cloud, &seg, auto);
    let proposals = proposals(&found, &georef);
    let mut layer = map.annotations()?;
    layer
        .features
        .retain(|f| f.properties.get("source").and_then(|s| s.as_str()) != Some("auto"));
    // Drawn outlines sharpen the rasters; the proposals are in the points' labels already.
    let areas = annotation::from_geojson(&layer, &georef, None)?.areas;
    layer.features.extend(proposals.features.iter().cloned());
    let tiles = tiles_with_rasters(
        &cloud,
        &seg,
        &areas,
        map.manifest().tile_size_m,
        &cfg.rasters,
    );
    let new_map = write_generation(map, &tiles, &layer, on_tile)?;
    Ok((
        new_map,
        AutoLabelSummary {
            found,
            proposals,
            tiles: tiles.len(),
        },
    ))
}

/// Writes `tiles` and `layer` (outer rings counter-clockwise) as the next generation of `map`.
fn write_generation(
    map: &Map,
    tiles: &[Tile],
    layer: &FeatureCollection,
    on_tile: &mut dyn FnMut(usize, usize),
) -> Result<Map, FormatError> {
    let mut writer = MapWriter::update(map)?;
    for (done, tile) in tiles.iter().enumerate() {
        writer.put_tile(tile)?;
        on_tile(done + 1, tiles.len());
    }
    writer.set_annotations(&annotation::right_hand_rule(layer))?;
    writer.commit()
}

/// The painted point counts as `name: count` pairs, for reports.
pub fn per_class_text(report: &PaintReport) -> String {
    report
        .per_class
        .iter()
        .map(|(c, n): &(ClassId, usize)| format!("{}: {n}", c.name()))
        .collect::<Vec<_>>()
        .join(", ")
}
