//! The part of a map a query needs: the static labelled points of the tiles within range of
//! a prior position, and their stored bird's-eye label raster. Tiles outside the range are
//! never read.

use priormap_formats::map::raster::{mosaic, BEV_LABEL_LAYER};
use priormap_formats::map::{Map, Raster, TileId};
use priormap_formats::{Aabb, FormatError, PointCloud};

/// Labelled static points around a prior, in the map frame.
#[derive(Debug, Clone)]
pub struct MapView {
    /// Points whose class may be matched (no unlabeled or dynamic points).
    pub points: PointCloud,
    /// The tiles that were read.
    pub tiles: Vec<TileId>,
    /// Their bird's-eye label rasters as one (`None` unless every tile read carries one).
    pub label_raster: Option<Raster>,
}

impl MapView {
    /// Loads the tiles whose points lie within `range_m` (in x and y) of `center_xy_m`.
    pub fn load_around(
        map: &Map,
        center_xy_m: [f64; 2],
        range_m: f64,
    ) -> Result<MapView, FormatError> {
        let region = Aabb {
            min: [
                center_xy_m[0] - range_m,
                center_xy_m[1] - range_m,
                f64::NEG_INFINITY,
            ],
            max: [
                center_xy_m[0] + range_m,
                center_xy_m[1] + range_m,
                f64::INFINITY,
            ],
        };
        let mut points = PointCloud::default();
        let mut tiles = Vec::new();
        let mut rasters = Vec::new();
        for tile in map.load_region(&region)? {
            tiles.push(tile.id);
            rasters.extend(
                tile.rasters
                    .iter()
                    .find(|r| r.name == BEV_LABEL_LAYER)
                    .cloned(),
            );
            let Some(classes) = tile.points.classes() else {
                continue;
            };
            let keep: Vec<usize> = (0..tile.points.len())
                .filter(|&i| classes[i].is_static_labelled())
                .collect();
            points.append(&tile.points.select(&keep));
        }
        let label_raster = (rasters.len() == tiles.len())
            .then(|| mosaic(&rasters.iter().collect::<Vec<_>>()))
            .flatten();
        Ok(MapView {
            points,
            tiles,
            label_raster,
        })
    }
}
