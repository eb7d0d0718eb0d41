//! Splitting a cloud in the map frame into map-format tiles on the fixed grid.

use std::collections::BTreeMap;

use std::path::Path;

use priormap_formats::georef::Georef;
use priormap_formats::map::{Map, MapWriter, Tile, TileId};
use priormap_formats::{FormatError, PointCloud};

use crate::annotation::{Area, AreaIndex};
use crate::ground::{self, GroundConfig, GroundSegmentation};
use crate::rasters::{square_rasters, RasterConfig};

/// Writes `cloud` (map frame) as a new map generation at `dir`, replacing an existing map
/// there atomically, each tile with its bird's-eye rasters (default settings);
/// `on_tile(done, total)` reports progress. Returns the map and its tile count.
pub fn write_map(
    dir: &Path,
    cloud: &PointCloud,
    name: &str,
    georef: Option<Georef>,
    tile_size_m: f64,
    on_tile: &mut dyn FnMut(usize, usize),
) -> Result<(Map, usize), FormatError> {
    let seg = ground::segment(cloud, &GroundConfig::default());
    let mut writer = MapWriter::create(dir, name, georef, tile_size_m)?;
    // One tile at a time, written as it is made: the tiles never all lie in memory at once.
    let cfg = RasterConfig::default();
    let tiles = TileMaker::new(cloud, &seg, &[], tile_size_m, &cfg);
    let total = tiles.members.len();
    for (done, (id, indices)) in tiles.members.iter().enumerate() {
        writer.put_tile(&tiles.make(*id, indices))?;
        on_tile(done + 1, total);
    }
    Ok((writer.commit()?, total))
}

/// Splits `cloud` (positions in the map frame, metres) into tiles of `tile_size_m`, sorted by
/// tile id. Each tile's origin is its south-west corner at the cloud's origin height, so the
/// `f32` offsets stay within one tile edge.
///
/// ```
/// use priormap_formats::PointCloud;
/// use priormap_mapper::tiling::split_into_tiles;
/// let cloud = PointCloud::from_points([0.0; 3], [[1.0, 1.0, 0.0], [25.0, -3.0, 0.0]]);
/// let tiles = split_into_tiles(&cloud, 20.0);
/// assert_eq!(tiles.len(), 2);
/// assert_eq!((tiles[1].id.x, tiles[1].id.y), (1, -1));
/// ```
pub fn split_into_tiles(cloud: &PointCloud, tile_size_m: f64) -> Vec<Tile> {
    tile_members(cloud, tile_size_m)
        .into_iter()
        .map(|(id, indices)| tile_of(cloud, id, &indices, tile_size_m))
        .collect()
}

/// As [`split_into_tiles`], each tile with its bird's-eye rasters over the ground `seg` of
/// the whole cloud and the annotation `areas`.
pub fn tiles_with_rasters(
    cloud: &PointCloud,
    seg: &GroundSegmentation,
    areas: &[Area],
    tile_size_m: f64,
    cfg: &RasterConfig,
) -> Vec<Tile> {
    let tiles = TileMaker::new(cloud, seg, areas, tile_size_m, cfg);
    tiles
        .members
        .iter()
        .map(|(id, indices)| tiles.make(*id, indices))
        .collect()
}

/// What each tile with rasters is made from: the cloud split by tile, its classes, the ground
/// and the annotation areas.
struct TileMaker<'a> {
    cloud: &'a PointCloud,
    /// Labels read as map classes once, not once per tile.
    classes: Option<Vec<priormap_formats::ClassId>>,
    members: BTreeMap<TileId, Vec<usize>>,
    seg: &'a GroundSegmentation,
    index: AreaIndex<'a>,
    tile_size_m: f64,
    cfg: &'a RasterConfig,
}

impl<'a> TileMaker<'a> {
    fn new(
        cloud: &'a PointCloud,
        seg: &'a GroundSegmentation,
        areas: &'a [Area],
        tile_size_m: f64,
        cfg: &'a RasterConfig,
    ) -> TileMaker<'a> {
        TileMaker {
            cloud,
            classes: cloud.classes(),
            members: tile_members(cloud, tile_size_m),
            seg,
            index: AreaIndex::new(areas),
            tile_size_m,
            cfg,
        }
    }

    /// Tile `id` of the points `indices`, with its rasters.
    fn make(&self, id: TileId, indices: &[usize]) -> Tile {
        let mut tile = tile_of(self.cloud, id, indices, self.tile_size_m);
        let min_xy_m = [
            id.x as f64 * self.tile_size_m,
            id.y as f64 * self.tile_size_m,
        ];
        tile.rasters = square_rasters(
            self.cloud,
            self.classes.as_deref(),
            indices,
            &self.seg.surface,
            &self.seg.is_ground,
            &self.index,
            min_xy_m,
            self.tile_size_m,
            self.cfg,
        );
        tile
    }
}

/// The indices of the points of each tile, by tile id. Counted first, so that each tile's list
/// is allocated once at its size (a list grown by doubling holds up to twice the indices).
pub(crate) fn tile_members(cloud: &PointCloud, tile_size_m: f64) -> BTreeMap<TileId, Vec<usize>> {
    let tile = |i: usize| {
        let p = cloud.point(i);
        TileId::containing(p[0], p[1], tile_size_m)
    };
    let mut counts: BTreeMap<TileId, usize> = BTreeMap::new();
    for i in 0..cloud.len() {
        *counts.entry(tile(i)).or_default() += 1;
    }
    let mut members: BTreeMap<TileId, Vec<usize>> = counts
        .into_iter()
        .map(|(id, n)| (id, Vec::with_capacity(n)))
        .collect();
    for i in 0..cloud.len() {
        if let Some(m) = members.get_mut(&tile(i)) {
            m.push(i);
        }
    }
    members
}

/// Tile `id` of the points `indices` of `cloud`, at the tile's origin (no rasters).
pub(crate) fn tile_of(cloud: &PointCloud, id: TileId, indices: &[usize], tile_size_m: f64) -> Tile {
    let mut points = cloud.select(indices);
    points.set_origin([
        id.x as f64 * tile_size_m,
        id.y as f64 * tile_size_m,
        cloud.origin[2].round(),
    ]);
    Tile {
        id,
        points,
        rasters: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_point_lands_in_the_tile_that_contains_it() {
        let pts: Vec<[f64; 3]> = (0..1000)
            .map(|i| {
                [
                    (i as f64 * 0.37) % 97.0 - 40.0,
                    (i as f64 * 0.91) % 61.0 - 20.0,
                    1.0,
                ]
            })
            .collect();
        let cloud = PointCloud::from_points([0.0; 3], pts.iter().copied());
        let tiles = split_into_tiles(&cloud, 20.0);
        assert_eq!(tiles.iter().map(|t| t.points.len()).sum::<usize>(), 1000);
        for t in &tiles {
            let ext = t.id.extent(20.0);
            for i in 0..t.points.len() {
                let p = t.points.point(i);
                assert!(
                    p[0] >= ext.min[0] - 1e-4
                        && p[0] < ext.max[0] + 1e-4
                        && p[1] >= ext.min[1] - 1e-4
                        && p[1] < ext.max[1] + 1e-4
                );
            }
        }
    }
}
