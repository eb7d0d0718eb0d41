//! Map format v1: a folder with `manifest.json`, binary tiles on a fixed grid and a GeoJSON
//! annotation layer. See `docs/map-format.md` for the layout, byte by byte.
//!
//! Readers load only the tiles a query needs and verify each tile's CRC-32 as they load it.
//! Writers ([`MapWriter`]) never touch the files the current manifest names: new tiles get new
//! names (their generation), the manifest is replaced by an atomic rename, and only then are
//! files of older generations removed, so a crash at any moment leaves a valid map.

pub mod annotation;
pub mod manifest;
pub mod raster;
pub mod tile;
mod writer;

use std::path::{Path, PathBuf};

pub use annotation::FeatureCollection;
pub use manifest::{Manifest, TileEntry, TileId, DEFAULT_TILE_SIZE_M, FORMAT_NAME, FORMAT_VERSION};
pub use raster::{Raster, RasterData};
pub use tile::Tile;
pub use writer::MapWriter;

use crate::cloud::{Aabb, PointCloud};
use crate::error::{FormatError, Location, Result};

/// The manifest's file name inside a map folder.
pub const MANIFEST_FILE: &str = "manifest.json";

/// An opened map: the manifest in memory, tiles read on demand.
#[derive(Debug, Clone)]
pub struct Map {
    dir: PathBuf,
    manifest: Manifest,
}

impl Map {
    /// True when `dir` holds a map manifest.
    pub fn is_map(dir: &Path) -> bool {
        dir.join(MANIFEST_FILE).is_file()
    }

    /// Opens the map in `dir`, reading and checking its manifest only.
    pub fn open(dir: &Path) -> Result<Map> {
        let path = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| FormatError::io(&path, e))?;
        let manifest: Manifest = serde_json::from_str(&text).map_err(|e| {
            FormatError::invalid(
                &path,
                Location::Line(e.line()),
                format!("expected a map manifest: {e}"),
            )
        })?;
        if manifest.format != FORMAT_NAME {
            return Err(FormatError::invalid(
                &path,
                Location::File,
                format!(
                    "expected format {FORMAT_NAME:?}, found {:?}",
                    manifest.format
                ),
            ));
        }
        if manifest.version != FORMAT_VERSION {
            return Err(FormatError::invalid(
                &path,
                Location::File,
                format!("expected map format version {FORMAT_VERSION}, found {} (made by a newer priormap?)", manifest.version),
            ));
        }
        if !(manifest.tile_size_m.is_finite() && manifest.tile_size_m > 0.0) {
            return Err(FormatError::invalid(
                &path,
                Location::File,
                format!(
                    "expected a positive tile_size_m, found {}",
                    manifest.tile_size_m
                ),
            ));
        }
        for t in &manifest.tiles {
            if t.file.contains("..") || Path::new(&t.file).is_absolute() {
                return Err(FormatError::invalid(
                    &path,
                    Location::File,
                    format!("tile {} names a file outside the map: {:?}", t.id, t.file),
                ));
            }
        }
        Ok(Map {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// The map folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The index entries of the tiles whose points intersect `region` in x and y.
    pub fn tiles_in(&self, region: &Aabb) -> Vec<&TileEntry> {
        self.manifest
            .tiles
            .iter()
            .filter(|t| t.bounds().intersects_xy(region))
            .collect()
    }

    /// Reads one tile, verifying its size and checksum against the index.
    pub fn load_tile(&self, id: TileId) -> Result<Tile> {
        let manifest_path = self.dir.join(MANIFEST_FILE);
        let entry = self
            .manifest
            .tiles
            .iter()
            .find(|t| t.id == id)
            .ok_or_else(|| {
                FormatError::invalid(
                    &manifest_path,
                    Location::File,
                    format!("the map has no tile {id}"),
                )
            })?;
        let path = self.dir.join(&entry.file);
        let data = std::fs::read(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => FormatError::invalid(
                &path,
                Location::File,
                format!("tile {id} is missing: the manifest names this file, which does not exist"),
            ),
            _ => FormatError::io(&path, e),
        })?;
        if data.len() as u64 != entry.bytes {
            return Err(FormatError::invalid(
                &path,
                Location::File,
                format!(
                    "tile {id} is corrupt: expected {} bytes, found {}",
                    entry.bytes,
                    data.len()
                ),
            ));
        }
        let crc = crc32fast::hash(&data);
        if crc != entry.crc32 {
            return Err(FormatError::invalid(
                &path,
                Location::File,
                format!(
                    "tile {id} is corrupt: checksum {crc:08x}, expected {:08x}",
                    entry.crc32
                ),
            ));
        }
        let tile = tile::decode(&path, &data)?;
        if tile.id != id || tile.points.len() as u64 != entry.points {
            return Err(FormatError::invalid(
                &path,
                Location::File,
                format!(
                    "tile {id}: the file holds tile {} with {} points, the index says {id} with {}",
                    tile.id,
                    tile.points.len(),
                    entry.points
                ),
            ));
        }
        Ok(tile)
    }

    /// Reads every tile whose points intersect `region` in x and y.
    pub fn load_region(&self, region: &Aabb) -> Result<Vec<Tile>> {
        self.tiles_in(region)
            .iter()
            .map(|t| self.load_tile(t.id))
            .collect()
    }

    /// All points of the tiles intersecting `region`, merged into one cloud.
    pub fn points_in(&self, region: &Aabb) -> Result<PointCloud> {
        let mut cloud = PointCloud::default();
        for tile in self.load_region(region)? {
            cloud.append(&tile.points);
        }
        Ok(cloud)
    }

    /// The annotation layer, or an empty collection when the map has none.
    pub fn annotations(&self) -> Result<FeatureCollection> {
        let Some(file) = &self.manifest.annotations else {
            return Ok(FeatureCollection::default());
        };
        let path = self.dir.join(file);
        let text = std::fs::read_to_string(&path).map_err(|e| FormatError::io(&path, e))?;
        FeatureCollection::from_json(&text)
            .map_err(|m| FormatError::invalid(&path, Location::File, m))
    }
}
