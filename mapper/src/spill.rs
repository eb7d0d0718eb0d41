//! A map written from parts that arrive one at a time (the bands of a long walk's merge), so
//! that the whole map never lies in memory: each part is split by tile into files in a folder
//! beside the map, and at the end each tile is made from its own parts alone. The ground is
//! segmented over the whole map as [`crate::ground::segment`] would (the lowest point of every
//! cell gathered tile by tile first), so the tiles and their rasters are those that
//! [`crate::tiling::write_map`] makes of the parts put together.
//!
//! ```
//! use priormap_formats::PointCloud;
//! use priormap_mapper::spill::TileSpill;
//! let dir = std::env::temp_dir().join(format!("spill-doc-{}", std::process::id()));
//! let out = dir.join("map");
//! std::fs::create_dir_all(&dir).unwrap();
//! let mut spill = TileSpill::new(&out, 20.0).unwrap();
//! // Two parts, the second reaching into a tile the first began.
//! spill.add(&PointCloud::from_points([0.0; 3], [[1.0, 1.0, 0.0], [5.0, 2.0, 0.0]])).unwrap();
//! spill.add(&PointCloud::from_points([0.0; 3], [[3.0, 4.0, 0.0], [25.0, 1.0, 0.0]])).unwrap();
//! assert_eq!(spill.points(), 4);
//! let (map, tiles) = spill.write_map(&out, "doc", None, &mut |_, _| {}).unwrap();
//! assert_eq!(tiles, 2);
//! assert_eq!(map.manifest().tiles.iter().map(|t| t.points).sum::<u64>(), 4);
//! std::fs::remove_dir_all(&dir).unwrap();
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use priormap_formats::cloud::Aabb;
use priormap_formats::georef::Georef;
use priormap_formats::map::{tile, Map, MapWriter, Tile, TileId};
use priormap_formats::{FormatError, PointCloud};

use crate::annotation::AreaIndex;
use crate::ground::{GroundConfig, LowestCells};
use crate::rasters::{square_rasters, RasterConfig};
use crate::tiling::{tile_members, tile_of};

/// The parts of a map waiting to be written as tiles.
#[derive(Debug)]
pub struct TileSpill {
    /// The folder holding the parts (removed when the spill is dropped).
    dir: PathBuf,
    tile_size_m: f64,
    /// Parts per tile, in the order they came.
    parts: BTreeMap<TileId, usize>,
    bounds: Aabb,
    points: usize,
}

impl TileSpill {
    /// A spill for the map to be written at `map_dir`, on tiles of `tile_size_m`: its parts
    /// go to a new folder beside `map_dir` (made with its parents).
    pub fn new(map_dir: &Path, tile_size_m: f64) -> Result<TileSpill, FormatError> {
        // Hidden and unique to the process, as other writes in progress are.
        let dir = priormap_formats::fsutil::temp_path_beside(map_dir);
        std::fs::create_dir_all(&dir).map_err(|e| FormatError::io(&dir, e))?;
        Ok(TileSpill {
            dir,
            tile_size_m,
            parts: BTreeMap::new(),
            bounds: Aabb::EMPTY,
            points: 0,
        })
    }

    /// Points added so far.
    pub fn points(&self) -> usize {
        self.points
    }

    /// Adds `cloud` (map frame; the fields every part has): its points of each tile to that
    /// tile's parts.
    pub fn add(&mut self, cloud: &PointCloud) -> Result<(), FormatError> {
        self.bounds.union(&cloud.bounds());
        self.points += cloud.len();
        // One tile's copy at a time.
        for (id, indices) in tile_members(cloud, self.tile_size_m) {
            let part = tile_of(cloud, id, &indices, self.tile_size_m);
            let count = self.parts.get(&id).copied().unwrap_or(0);
            let path = self.part_path(id, count);
            std::fs::write(&path, tile::encode(&part)).map_err(|e| FormatError::io(&path, e))?;
            self.parts.insert(id, count + 1);
        }
        Ok(())
    }

    /// Writes the map as a new generation at `dir` (replacing one there atomically), each tile
    /// with its rasters over the whole map's ground; `on_tile(done, total)` reports progress.
    /// Returns the map and its tile count.
    pub fn write_map(
        self,
        dir: &Path,
        name: &str,
        georef: Option<Georef>,
        on_tile: &mut dyn FnMut(usize, usize),
    ) -> Result<(Map, usize), FormatError> {
        // 1. The ground over the whole map, from each tile's lowest points. (Each tile's parts
        //    are read twice: the ground must be whole before any tile's rasters are made.)
        let ground_cfg = GroundConfig::default();
        let mut cells = LowestCells::new(self.bounds, &ground_cfg);
        for &id in self.parts.keys() {
            cells.add(&self.tile_points(id)?);
        }
        let surface = cells.surface(&ground_cfg);
        drop(cells);
        // 2. Each tile from its parts, with its rasters, written as it is made.
        let mut writer = MapWriter::create(dir, name, georef, self.tile_size_m)?;
        let cfg = RasterConfig::default();
        let no_areas = AreaIndex::new(&[]);
        let total = self.parts.len();
        for (done, &id) in self.parts.keys().enumerate() {
            let points = self.tile_points(id)?;
            let is_ground = surface.classify(&points, &ground_cfg);
            let classes = points.classes();
            let indices: Vec<usize> = (0..points.len()).collect();
            let min_xy_m = [
                id.x as f64 * self.tile_size_m,
                id.y as f64 * self.tile_size_m,
            ];
            let rasters = square_rasters(
                &points,
                classes.as_deref(),
                &indices,
                &surface,
                &is_ground,
                &no_areas,
                min_xy_m,
                self.tile_size_m,
                &cfg,
            );
            writer.put_tile(&Tile {
                id,
                points,
                rasters,
            })?;
            on_tile(done + 1, total);
        }
        Ok((writer.commit()?, total))
    }

    /// Tile `id`'s points: its parts in the order they came, at the tile's origin.
    fn tile_points(&self, id: TileId) -> Result<PointCloud, FormatError> {
        let mut points = PointCloud::default();
        for k in 0..self.parts.get(&id).copied().unwrap_or(0) {
            let path = self.part_path(id, k);
            let data = std::fs::read(&path).map_err(|e| FormatError::io(&path, e))?;
            let part = tile::decode(&path, &data)?.points;
            if k == 0 {
                points = part;
            } else {
                points.append(&part);
            }
        }
        Ok(points)
    }

    fn part_path(&self, id: TileId, k: usize) -> PathBuf {
        self.dir.join(format!("{}_{}_{k}.tile", id.x, id.y))
    }
}

impl Drop for TileSpill {
    fn drop(&mut self) {
        // The parts are scratch: whether the map was written or not, they go.
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tiling::write_map;
    use priormap_formats::cloud::Labels;
    use priormap_formats::map::RasterData;
    use priormap_formats::{ClassId, LabelScheme};
    use rand::{RngExt, SeedableRng};

    /// A street 70 m long: a road with a curb to a sidewalk, a wall, a bench seat, labelled and
    /// with intensities.
    fn street() -> PointCloud {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut xyz = Vec::new();
        let mut ids = Vec::new();
        for _ in 0..60_000 {
            let (x, y) = (rng.random_range(-30.0..40.0), rng.random_range(-6.0..6.0));
            let (z, class) = match rng.random_range(0..10) {
                0 => (rng.random_range(0.15..4.0), ClassId::BUILDING),
                1 if (2.0..4.0).contains(&x) => (0.6, ClassId::VEGETATION),
                _ if y > 2.0 => (0.15 + rng.random_range(0.0..0.01), ClassId::SIDEWALK),
                _ => (rng.random_range(0.0..0.01), ClassId::ROAD),
            };
            let y = if class == ClassId::BUILDING { 6.0 } else { y };
            xyz.push([x, y, z]);
            ids.push(class.0 as u32);
        }
        let mut cloud = PointCloud::from_points([0.0; 3], xyz);
        cloud.intensity = Some((0..cloud.len()).map(|k| (k % 97) as f32).collect());
        cloud.labels = Some(Labels {
            scheme: LabelScheme::Priormap,
            ids,
        });
        cloud
    }

    #[test]
    fn a_map_spilled_in_bands_is_the_map_written_whole() {
        let dir = std::env::temp_dir().join(format!("spill-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cloud = street();
        // Three bands along x, cut inside tiles, as a merge hands them over.
        let mut spill = TileSpill::new(&dir.join("spilled"), 20.0).unwrap();
        let mut whole_again = PointCloud::default();
        for (lo, hi) in [(-30.0, -5.0), (-5.0, 13.0), (13.0, 40.0)] {
            let band: Vec<usize> = (0..cloud.len())
                .filter(|&i| (lo..hi).contains(&cloud.point(i)[0]))
                .collect();
            let part = cloud.select(&band);
            spill.add(&part).unwrap();
            if whole_again.is_empty() {
                whole_again = part;
            } else {
                whole_again.append(&part);
            }
        }
        let parts_dir = spill.dir.clone();
        let (spilled, tiles) = spill
            .write_map(&dir.join("spilled"), "t", None, &mut |_, _| {})
            .unwrap();
        assert!(!parts_dir.exists(), "the parts are removed");
        // The whole map, in the bands' order, written at once.
        let (whole, _) = write_map(
            &dir.join("whole"),
            &whole_again,
            "t",
            None,
            20.0,
            &mut |_, _| {},
        )
        .unwrap();
        assert_eq!(tiles, whole.manifest().tiles.len());
        let mut ground_differs = 0;
        for entry in &whole.manifest().tiles {
            let a = whole.load_tile(entry.id).unwrap();
            let b = spilled.load_tile(entry.id).unwrap();
            assert_eq!(a.points.len(), b.points.len());
            for i in 0..a.points.len() {
                let (p, q) = (a.points.point(i), b.points.point(i));
                assert!((0..3).all(|k| (p[k] - q[k]).abs() < 1e-5), "{p:?} {q:?}");
            }
            assert_eq!(a.points.labels, b.points.labels);
            assert_eq!(a.points.intensity, b.points.intensity);
            assert_eq!(a.rasters.len(), b.rasters.len());
            for (ra, rb) in a.rasters.iter().zip(&b.rasters) {
                assert_eq!(
                    (&ra.name, ra.width, ra.origin_xy_m),
                    (&rb.name, rb.width, rb.origin_xy_m)
                );
                match (&ra.data, &rb.data) {
                    (RasterData::U8(x), RasterData::U8(y)) => assert_eq!(x, y, "{}", ra.name),
                    (RasterData::F32(x), RasterData::F32(y)) => {
                        for (u, v) in x.iter().zip(y) {
                            let same = (u.is_nan() && v.is_nan()) || (u - v).abs() < 1e-4;
                            ground_differs += usize::from(!same);
                        }
                    }
                    _ => panic!("{}: another raster type", ra.name),
                }
            }
        }
        assert_eq!(ground_differs, 0, "raster cells differ");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
