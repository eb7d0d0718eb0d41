//! Algorithms that make maps from point clouds.
//!
//! - [`preprocess`]: voxel downsampling, outlier removal, normals, crops, dynamic classes.
//! - [`neighbors`]: k-d tree queries and local shapes (covariance, normal).
//! - [`registration`]: point-to-point ICP, point-to-plane ICP and GICP.
//! - [`tiling`]: splitting a cloud in the map frame into the tiles of map format v1.
//! - [`georeference`]: clouds that carry a CRS into a map's ENU frame.
//! - [`import`]: clouds (any label scheme, any georeference) into a tiled map.

pub mod georeference;
pub mod import;
pub mod neighbors;
pub mod preprocess;
pub mod registration;
pub mod tiling;
