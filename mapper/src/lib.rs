//! Algorithms that make maps from point clouds.
//!
//! - [`build`]: a map from a LiDAR walk: odometry, loop closures, pose graph, merge, tiles.
//! - [`colorize`]: stereo-to-LiDAR co-registration and colourization of the map.
//! - [`preprocess`]: voxel downsampling, outlier removal, normals, crops, dynamic classes.
//! - [`neighbors`]: k-d tree queries and local shapes (covariance, normal).
//! - [`registration`]: point-to-point ICP, point-to-plane ICP and GICP.
//! - [`odometry`]: KISS-ICP-style scan-to-local-map odometry with motion compensation.
//! - [`pose_graph`]: SE(3) pose-graph optimization (faer sparse Cholesky).
//! - [`tiling`]: splitting a cloud in the map frame into the tiles of map format v1.
//! - [`georeference`]: clouds that carry a CRS into a map's ENU frame.
//! - [`import`]: clouds (any label scheme, any georeference) into a tiled map.

pub mod build;
pub mod colorize;
mod geometry;
pub mod georeference;
pub mod import;
pub mod neighbors;
pub mod odometry;
pub mod pose_graph;
pub mod preprocess;
pub mod registration;
pub mod tiling;
