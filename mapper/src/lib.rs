//! Algorithms that make maps from point clouds.
//!
//! - [`tiling`]: splitting a cloud in the map frame into the tiles of map format v1.
//! - [`import`]: clouds (any label scheme, any georeference) into a tiled map.

pub mod import;
pub mod tiling;
