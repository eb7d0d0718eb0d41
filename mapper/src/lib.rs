//! Algorithms that make maps from point clouds.
//!
//! - [`annotate`]: a map annotated: annotations checked, labels painted, rasters, new generation.
//! - [`annotation`]: the GeoJSON annotation layer read into the map frame and checked.
//! - [`autolabel`]: road, sidewalk, curbs and crosswalks found with no annotation given.
//! - [`build`]: a map from a LiDAR walk: odometry, loop closures, pose graph, merge, tiles.
//! - [`colorize`]: stereo-to-LiDAR co-registration and colourization of the map.
//! - [`preprocess`]: voxel downsampling, outlier removal, normals, crops, dynamic classes.
//! - [`neighbors`]: k-d tree queries and local shapes (covariance, normal).
//! - [`registration`]: point-to-point ICP, point-to-plane ICP and GICP.
//! - [`odometry`]: KISS-ICP-style scan-to-local-map odometry with motion compensation.
//! - [`pose_graph`]: SE(3) pose-graph optimization (faer sparse Cholesky).
//! - [`ground`]: ground segmentation (no labels needed) and the ground surface's height.
//! - [`paint`]: point labels painted from annotation areas (priority for overlaps).
//! - [`rasters`]: a tile's bird's-eye rasters (labels, ground height, intensity).
//! - [`transfer`]: point labels voted from segmented camera images with known poses.
//! - [`tiling`]: splitting a cloud in the map frame into the tiles of map format v1.
//! - [`spill`]: a map written from parts that arrive one at a time, never whole in memory.
//! - [`georeference`]: clouds that carry a CRS into a map's ENU frame.
//! - [`import`]: clouds (any label scheme, any georeference) into a tiled map.

pub mod annotate;
pub mod annotation;
pub mod autolabel;
pub mod build;
pub mod colorize;
mod geometry;
pub mod georeference;
pub mod ground;
pub mod import;
pub mod neighbors;
pub mod odometry;
pub mod paint;
pub mod pose_graph;
pub mod preprocess;
pub mod rasters;
pub mod registration;
pub mod spill;
pub mod tiling;
pub mod transfer;
mod voxel_grid;
