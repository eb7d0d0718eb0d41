//! Who scores particles: the [`ParticleScorer`] trait, and [`CpuScorer`], which renders each
//! particle with [`crate::render`] on all cores. The GPU backend (`gpu` module, cargo feature
//! `gpu`) implements the same trait and returns the same counts.
//!
//! ```
//! use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
//! use priormap_formats::{cloud::Labels, ClassId, LabelScheme, PointCloud};
//! use priormap_localizer::camera::Camera;
//! use priormap_localizer::render::RenderConfig;
//! use priormap_localizer::score::Segmentation;
//! use priormap_localizer::scorer::{CpuScorer, ParticleScorer};
//! use priormap_localizer::scoring_view::{ScoringView, ViewConfig};
//!
//! // A wall 5 m ahead of a camera looking along +z of the map.
//! let mut cloud = PointCloud::default();
//! for i in 0..40 {
//!     for j in 0..40 {
//!         cloud.xyz.push([i as f32 * 0.1 - 2.0, j as f32 * 0.1 - 2.0, 5.0]);
//!     }
//! }
//! cloud.labels = Some(Labels {
//!     scheme: LabelScheme::Priormap,
//!     ids: vec![ClassId::BUILDING.0 as u32; 1600],
//! });
//! let view = ScoringView::new(&cloud, &ViewConfig::default());
//! let camera = Camera::pinhole(32, 24, 20.0, 20.0, 15.5, 11.5);
//! let seg = Segmentation::new(32, 24, vec![ClassId::BUILDING.0; 32 * 24]).unwrap();
//! let at = Isometry3::identity();
//! let counts = CpuScorer { view: &view }
//!     .confusions(&camera, &seg, &[at], &RenderConfig::default())
//!     .unwrap();
//! // The wall covers the middle of the image: its IoU is the share of the image it covers.
//! let wall = ClassId::BUILDING.0 as usize;
//! assert!(counts[0].intersection[wall] > 0);
//! assert_eq!(counts[0].union[wall], 32 * 24);
//! ```

use std::convert::Infallible;

use nalgebra::Isometry3;
use rayon::prelude::*;

use crate::camera::Camera;
use crate::render::{render, RenderBuffers, RenderConfig};
use crate::score::{confusion, Confusion, Segmentation};
use crate::scoring_view::ScoringView;

/// Renders particle poses and counts them against a segmentation.
pub trait ParticleScorer: Sync {
    /// What can go wrong (nothing, on the CPU).
    type Error;

    /// The intersection and union counts of the rendering from each of `map_from_cameras`
    /// (optical frame) at `camera`'s resolution against `segmentation` (the same size), in
    /// order.
    fn confusions(
        &self,
        camera: &Camera,
        segmentation: &Segmentation,
        map_from_cameras: &[Isometry3<f64>],
        render: &RenderConfig,
    ) -> Result<Vec<Confusion>, Self::Error>;

    /// A short name for reports: `cpu`, or the GPU adapter's name.
    fn name(&self) -> String;
}

/// Scoring on the CPU: one render per particle, in parallel over particles (rayon), one set
/// of buffers per worker (no allocation per particle once they have grown).
#[derive(Clone, Copy)]
pub struct CpuScorer<'a> {
    /// The map view rendered.
    pub view: &'a ScoringView,
}

impl ParticleScorer for CpuScorer<'_> {
    type Error = Infallible;

    fn confusions(
        &self,
        camera: &Camera,
        segmentation: &Segmentation,
        map_from_cameras: &[Isometry3<f64>],
        cfg: &RenderConfig,
    ) -> Result<Vec<Confusion>, Infallible> {
        Ok(map_from_cameras
            .par_iter()
            .map_init(RenderBuffers::default, |buffers, pose| {
                render(self.view, camera, pose, cfg, buffers);
                confusion(&segmentation.class, &buffers.class)
            })
            .collect())
    }

    fn name(&self) -> String {
        "cpu".into()
    }
}
