//! The simulator: procedural intersections, the sensor data a mapping crew and a wearable would
//! record in them, and the exact truth behind every number. Deterministic for a given seed.
//!
//! - [`params`]: scene parameters (TOML) and presets.
//! - [`layout`]: the 2-D plan: surfaces, objects, annotation features.
//! - [`mesh`]: the truth mesh, a class and material per triangle.
//! - [`raycast`]: a BVH over the mesh.
//! - [`exports`]: mesh PLY/GLB, GeoJSON truth, truth raster, bird's-eye picture.
//! - [`scene`]: building a scene and writing its folder.
//! - [`walk`]: a person walking a path, with sway.
//! - [`camera`]: the wearable camera model and a z-buffer rasterizer.
//! - [`session`]: the wearable session written as rosbag2 MCAP.
//! - [`lidar`]: the mapping walk: LiDAR scans, true poses, the stereo cloud.
//! - [`map_points`]: a perfect labelled map, the truth mesh sampled.
//! - [`queries`]: localization queries along the walk, with priors off the truth.

pub mod camera;
pub mod exports;
pub mod layout;
pub mod lidar;
pub mod map_points;
pub mod mesh;
pub mod params;
pub mod queries;
pub mod raycast;
pub mod scene;
pub mod session;
pub mod walk;

/// One draw of a standard normal variable.
pub fn gauss(rng: &mut impl rand::Rng) -> f64 {
    rand_distr::Distribution::<f64>::sample(&rand_distr::StandardNormal, rng)
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tracking_tests;
