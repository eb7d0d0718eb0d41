//! Algorithms that use maps: localizing a pedestrian's camera against a prior map.
//!
//! - [`camera`]: pinhole and plumb-bob distortion, scaled scoring resolutions.
//! - [`map_view`]: the labelled static points of the tiles around a prior.
//! - [`scoring_view`]: those points in chunks under a BVH, with levels of detail.
//! - [`ground`]: the ground's height under a particle.
//! - [`region`]: the square of map a moving user needs, loaded by tiles.
//! - [`render`]: a particle's label image (cull, project, z-buffered splats).
//! - [`score`]: mIoU against the segmentation, and its weighted variant.
//! - [`scorer`]: who scores particles ([`scorer::CpuScorer`]; the GPU's in `gpu`).
//! - `gpu` (cargo feature `gpu`): particle scoring in wgpu compute shaders.
//! - [`particles`]: the particle search and its estimate.
//! - [`depth_fit`]: a pose refined on the camera's depth image (point-to-plane ICP).
//! - [`bev`]: bird's-eye patch matching (branch and bound) and its estimate.
//! - [`walking`]: whether the user walks, from the accelerometer.
//! - [`estimate`]: status values and the camera-pose convention.
//! - [`session`]: the [`session::Localizer`]: a session's events in, one pose per frame out.
//! - [`eval`]: trajectory errors against ground truth (APE, RPE, recall, safety), as evo.

pub mod bev;
pub mod camera;
pub mod depth_fit;
pub mod estimate;
pub mod eval;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod ground;
pub mod map_view;
pub mod particles;
pub mod region;
pub mod render;
pub mod score;
pub mod scorer;
pub mod scoring_view;
pub mod session;
pub mod walking;
