//! The map manifest (`manifest.json`): version, georeference, tile grid, label table, tile index.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::cloud::Aabb;
use crate::georef::Georef;
use crate::taxonomy::{ClassId, CLASSES};

/// The `format` string of every manifest.
pub const FORMAT_NAME: &str = "priormap-map";
/// The format version this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Default tile edge, metres.
pub const DEFAULT_TILE_SIZE_M: f64 = 20.0;

/// A tile's place on the grid: it covers `[x, x+1) × [y, y+1)` tile sizes in the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct TileId {
    /// Column, eastward.
    pub x: i32,
    /// Row, northward.
    pub y: i32,
}

impl TileId {
    /// The tile holding map position (x, y) metres.
    pub fn containing(x_m: f64, y_m: f64, tile_size_m: f64) -> TileId {
        TileId {
            x: (x_m / tile_size_m).floor() as i32,
            y: (y_m / tile_size_m).floor() as i32,
        }
    }

    /// The tile's extent in x and y, metres (heights unbounded).
    pub fn extent(self, tile_size_m: f64) -> Aabb {
        Aabb {
            min: [
                self.x as f64 * tile_size_m,
                self.y as f64 * tile_size_m,
                f64::NEG_INFINITY,
            ],
            max: [
                (self.x + 1) as f64 * tile_size_m,
                (self.y + 1) as f64 * tile_size_m,
                f64::INFINITY,
            ],
        }
    }
}

impl std::fmt::Display for TileId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}_{}", self.x, self.y)
    }
}

/// One row of the label table as a manifest stores it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelEntry {
    /// Class id.
    pub id: ClassId,
    /// Class name.
    pub name: String,
    /// Display colour.
    pub rgb: [u8; 3],
}

/// One tile of the index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TileEntry {
    /// Grid position.
    pub id: TileId,
    /// File, relative to the map folder.
    pub file: String,
    /// Smallest x, y, z of the tile's points, metres.
    pub bounds_min: [f64; 3],
    /// Largest x, y, z of the tile's points, metres.
    pub bounds_max: [f64; 3],
    /// Number of points.
    pub points: u64,
    /// File size, bytes.
    pub bytes: u64,
    /// CRC-32 (IEEE) of the whole file.
    pub crc32: u32,
    /// Points per class name.
    pub classes: BTreeMap<String, u64>,
    /// Names of the raster layers in the tile.
    pub rasters: Vec<String>,
}

impl TileEntry {
    /// The tile's point bounds.
    pub fn bounds(&self) -> Aabb {
        Aabb {
            min: self.bounds_min,
            max: self.bounds_max,
        }
    }
}

/// The map manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Always [`FORMAT_VERSION`] for this crate.
    pub version: u32,
    /// Human name of the map.
    pub name: String,
    /// Incremented by every write; tile files carry it in their names.
    pub generation: u64,
    /// WGS84 origin of the ENU map frame, or `None` when the map is in an unreferenced
    /// local frame.
    pub georef: Option<Georef>,
    /// `"enu"` (east, north, up metres from the georeference origin) or `"local"`.
    pub frame: String,
    /// Edge of the square tiles, metres.
    pub tile_size_m: f64,
    /// The label table the tiles' class ids refer to.
    pub labels: Vec<LabelEntry>,
    /// Per-point fields the tiles carry.
    pub fields: Vec<String>,
    /// The tile index, sorted by id.
    pub tiles: Vec<TileEntry>,
    /// The annotation layer (GeoJSON), relative to the map folder.
    pub annotations: Option<String>,
}

impl Manifest {
    /// A manifest for a new, empty map.
    pub fn new(name: &str, georef: Option<Georef>, tile_size_m: f64) -> Manifest {
        Manifest {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            name: name.into(),
            generation: 0,
            georef,
            frame: if georef.is_some() { "enu" } else { "local" }.into(),
            tile_size_m,
            labels: CLASSES
                .iter()
                .map(|c| LabelEntry {
                    id: c.id,
                    name: c.name.into(),
                    rgb: c.rgb,
                })
                .collect(),
            fields: Vec::new(),
            tiles: Vec::new(),
            annotations: None,
        }
    }

    /// Total points over all tiles.
    pub fn point_count(&self) -> u64 {
        self.tiles.iter().map(|t| t.points).sum()
    }

    /// Bounds of all tiles' points.
    pub fn bounds(&self) -> Aabb {
        let mut b = Aabb::EMPTY;
        for t in &self.tiles {
            b.union(&t.bounds());
        }
        b
    }

    /// Points per class name over all tiles.
    pub fn class_counts(&self) -> BTreeMap<String, u64> {
        let mut out = BTreeMap::new();
        for t in &self.tiles {
            for (k, v) in &t.classes {
                *out.entry(k.clone()).or_insert(0) += v;
            }
        }
        out
    }
}
