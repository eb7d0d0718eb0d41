//! Algorithms that make maps from point clouds.
//!
//! - [`tiling`]: splitting a cloud in the map frame into the tiles of map format v1.
//! - [`georeference`]: clouds that carry a CRS into a map's ENU frame.
//! - [`import`]: clouds (any label scheme, any georeference) into a tiled map.

pub mod georeference;
pub mod import;
pub mod tiling;
