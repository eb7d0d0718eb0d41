//! Writing a map generation: new files first, the manifest last (atomic rename), old files
//! removed after.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::manifest::{Manifest, TileEntry};
use super::tile::{self, Tile};
use super::{FeatureCollection, Map, MANIFEST_FILE};
use crate::error::{FormatError, Result};
use crate::fsutil::atomic_write;
use crate::georef::Georef;

const TILE_DIR: &str = "tiles";

/// Builds the next generation of a map. Nothing is visible to readers until
/// [`MapWriter::commit`]; dropping the writer leaves the previous map as it was.
pub struct MapWriter {
    dir: PathBuf,
    manifest: Manifest,
    tiles: BTreeMap<super::TileId, TileEntry>,
}

impl MapWriter {
    /// Starts a new map in `dir` (created if missing). An existing map there is replaced on
    /// commit; any other non-empty folder is refused, so no one's files are overwritten.
    pub fn create(
        dir: &Path,
        name: &str,
        georef: Option<Georef>,
        tile_size_m: f64,
    ) -> Result<MapWriter> {
        if dir.exists() && !dir.is_dir() {
            return Err(FormatError::unsupported(dir, "exists and is not a folder"));
        }
        let previous = if Map::is_map(dir) {
            Some(Map::open(dir)?)
        } else {
            None
        };
        if previous.is_none()
            && dir.is_dir()
            && std::fs::read_dir(dir)
                .map_err(|e| FormatError::io(dir, e))?
                .next()
                .is_some()
        {
            return Err(FormatError::unsupported(
                dir,
                "is a non-empty folder that holds no priormap map; choose a new or empty folder",
            ));
        }
        if !(tile_size_m.is_finite() && tile_size_m > 0.0) {
            return Err(FormatError::unsupported(
                dir,
                format!("tile size must be a positive number of metres, got {tile_size_m}"),
            ));
        }
        let mut manifest = Manifest::new(name, georef, tile_size_m);
        manifest.generation = previous.map_or(0, |m| m.manifest().generation) + 1;
        Self::start(dir, manifest, BTreeMap::new())
    }

    /// Starts the next generation of `map`, keeping its tiles and annotations until changed.
    pub fn update(map: &Map) -> Result<MapWriter> {
        let mut manifest = map.manifest().clone();
        manifest.generation += 1;
        let tiles = manifest.tiles.drain(..).map(|t| (t.id, t)).collect();
        Self::start(map.dir(), manifest, tiles)
    }

    fn start(
        dir: &Path,
        manifest: Manifest,
        tiles: BTreeMap<super::TileId, TileEntry>,
    ) -> Result<MapWriter> {
        let tile_dir = dir.join(TILE_DIR);
        std::fs::create_dir_all(&tile_dir).map_err(|e| FormatError::io(&tile_dir, e))?;
        Ok(MapWriter {
            dir: dir.to_path_buf(),
            manifest,
            tiles,
        })
    }

    /// The tile size of the map being written, metres.
    pub fn tile_size_m(&self) -> f64 {
        self.manifest.tile_size_m
    }

    /// The georeference of the map being written.
    pub fn georef(&self) -> Option<Georef> {
        self.manifest.georef
    }

    /// Writes `tile` (replacing a tile with the same id). Labels are converted into the
    /// priormap taxonomy; the file is not referenced until commit.
    pub fn put_tile(&mut self, tile: &Tile) -> Result<()> {
        let mut tile = tile.clone();
        tile.points.labels_to_priormap();
        tile.points.extras.clear();
        let bytes = tile::encode(&tile);
        let file = format!("{TILE_DIR}/{}.g{}.pmt", tile.id, self.manifest.generation);
        let path = self.dir.join(&file);
        atomic_write(&path, |w| std::io::Write::write_all(w, &bytes))?;
        let b = tile.points.bounds();
        let mut classes = BTreeMap::new();
        for (class, count) in tile.points.class_counts() {
            classes.insert(class.name().to_string(), count as u64);
        }
        for f in tile.points.field_names() {
            if !self.manifest.fields.contains(&f) {
                self.manifest.fields.push(f);
            }
        }
        self.tiles.insert(
            tile.id,
            TileEntry {
                id: tile.id,
                file,
                bounds_min: b.min,
                bounds_max: b.max,
                points: tile.points.len() as u64,
                bytes: bytes.len() as u64,
                crc32: crc32fast::hash(&bytes),
                classes,
                rasters: tile.rasters.iter().map(|r| r.name.clone()).collect(),
            },
        );
        Ok(())
    }

    /// Sets the annotation layer written with this generation.
    pub fn set_annotations(&mut self, annotations: &FeatureCollection) -> Result<()> {
        let file = format!("annotations.g{}.geojson", self.manifest.generation);
        let path = self.dir.join(&file);
        annotations
            .validate()
            .map_err(|m| FormatError::unsupported(&path, m))?;
        atomic_write(&path, |w| {
            std::io::Write::write_all(w, annotations.to_json().as_bytes())
        })?;
        self.manifest.annotations = Some(file);
        Ok(())
    }

    /// Publishes the generation: the manifest is replaced atomically, then files no manifest
    /// names any more are removed.
    pub fn commit(mut self) -> Result<Map> {
        self.manifest.tiles = std::mem::take(&mut self.tiles).into_values().collect();
        let manifest_path = self.dir.join(MANIFEST_FILE);
        let text = serde_json::to_string_pretty(&self.manifest)
            .map_err(|e| FormatError::unsupported(&manifest_path, e.to_string()))?;
        atomic_write(&manifest_path, |w| {
            std::io::Write::write_all(w, text.as_bytes())
        })?;
        self.remove_unreferenced();
        Map::open(&self.dir)
    }

    /// Removes tile and annotation files of other generations (best effort: a file left
    /// behind is only wasted space, never a broken map).
    fn remove_unreferenced(&self) {
        let mut keep: BTreeSet<PathBuf> = self
            .manifest
            .tiles
            .iter()
            .map(|t| self.dir.join(&t.file))
            .collect();
        if let Some(a) = &self.manifest.annotations {
            keep.insert(self.dir.join(a));
        }
        let candidates = std::fs::read_dir(self.dir.join(TILE_DIR))
            .into_iter()
            .flatten()
            .chain(std::fs::read_dir(&self.dir).into_iter().flatten())
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                let name = p
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                name.ends_with(".pmt")
                    || (name.starts_with("annotations.g") && name.ends_with(".geojson"))
            });
        for p in candidates {
            if !keep.contains(&p) {
                let _ = std::fs::remove_file(p);
            }
        }
    }
}
