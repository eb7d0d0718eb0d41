//! Label transfer from segmented camera images with known poses: each map point takes the
//! vote of the pixels it projects to, across many frames, where a depth test says the camera
//! saw it (not a point behind a wall or a parked car's map neighbour).
//!
//! Per frame: (1) every point within range is moved into the camera and projected; (2) a
//! z-buffer at a fraction of the image's resolution keeps the nearest surface, each point
//! splatted as wide as its spacing appears at its depth, so gaps between near points do not
//! let far points show through; (3) the points within a tolerance of that surface vote for
//! the class of their pixel. Unlabelled and moving-class pixels (people, cars) cast no vote.
//! The winner of each point's votes (ties by [`BEV_PRIORITY`]) is its label.

use nalgebra::{Isometry3, Point3};
use priormap_formats::camera::Camera;
use priormap_formats::cloud::Labels;
use priormap_formats::map::raster::{winner, BEV_PRIORITY, EMPTY_CLASS};
use priormap_formats::{ClassId, LabelScheme, PointCloud};
use rayon::prelude::*;

/// Settings of the transfer, with units in their names.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferConfig {
    /// The z-buffer's resolution as a share of the image's.
    pub zbuffer_scale: f64,
    /// Mean spacing of the map's points, metres (the splat size).
    pub point_spacing_m: f64,
    /// Depth tolerance of the visibility test: metres plus a share of the depth.
    pub depth_tolerance_m: f64,
    /// The share of the depth added to the tolerance.
    pub depth_tolerance_ratio: f64,
    /// Points farther from the camera are not labelled from it, metres.
    pub max_range_m: f64,
}

impl Default for TransferConfig {
    fn default() -> Self {
        TransferConfig {
            zbuffer_scale: 0.25,
            point_spacing_m: 0.07,
            depth_tolerance_m: 0.1,
            depth_tolerance_ratio: 0.02,
            max_range_m: 25.0,
        }
    }
}

/// Classes a vote can go to: the static classes of the taxonomy (ids 1–17).
const VOTE_CLASSES: usize = 18;

/// Votes gathered over frames, one tally per map point.
pub struct LabelTransfer {
    votes: Vec<[u8; VOTE_CLASSES]>,
    cfg: TransferConfig,
}

/// What one frame added.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameVotes {
    /// Points seen (in the frustum, within range, passing the depth test).
    pub visible: usize,
    /// Of those, points that got a vote (their pixel held a static class).
    pub voted: usize,
}

impl LabelTransfer {
    /// Empty tallies for the `points` points of a cloud.
    pub fn new(points: usize, cfg: TransferConfig) -> LabelTransfer {
        LabelTransfer {
            votes: vec![[0; VOTE_CLASSES]; points],
            cfg,
        }
    }

    /// Adds one frame: `labels` holds a priormap class id per pixel of `camera`'s image
    /// (row-major), seen from `map_from_camera` (optical frame).
    pub fn add_frame(
        &mut self,
        cloud: &PointCloud,
        camera: &Camera,
        map_from_camera: &Isometry3<f64>,
        labels: &[u8],
    ) -> FrameVotes {
        let cfg = &self.cfg;
        let camera_from_map = map_from_camera.inverse();
        let (w, h) = (camera.width as usize, camera.height as usize);
        let zb = camera.scaled(cfg.zbuffer_scale);
        let (zw, zh) = (zb.width as usize, zb.height as usize);
        let eye = map_from_camera.translation.vector;
        let range2 = cfg.max_range_m * cfg.max_range_m;
        // (A ray the lens model folds back into the image belongs to no pixel.)
        let unfolded_r2 = camera.unfolded_r2();
        // 1. Projection of the points within range.
        let projected: Vec<Option<(u32, f32)>> = (0..cloud.len())
            .into_par_iter()
            .map(|i| {
                let p = cloud.point(i);
                let d = [p[0] - eye.x, p[1] - eye.y, p[2] - eye.z];
                if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > range2 {
                    return None;
                }
                let c = camera_from_map * Point3::new(p[0], p[1], p[2]);
                if c.z <= 0.1 || (c.x * c.x + c.y * c.y) / (c.z * c.z) > unfolded_r2 {
                    return None;
                }
                let (u, v) = camera.project(&c.coords)?;
                // Pixel centres lie at integer coordinates (the ROS convention).
                let (u, v) = ((u + 0.5).floor(), (v + 0.5).floor());
                if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                    return None;
                }
                Some(((v as usize * w + u as usize) as u32, c.z as f32))
            })
            .collect();
        // 2. The z-buffer, each point splatted over its apparent spacing.
        let mut zbuf = vec![f32::INFINITY; zw * zh];
        let f = zb.fx.max(zb.fy);
        for &(pixel, z) in projected.iter().flatten() {
            let (u, v) = ((pixel as usize % w) as f64, (pixel as usize / w) as f64);
            let (zu, zv) = (
                (u * cfg.zbuffer_scale) as i64,
                (v * cfg.zbuffer_scale) as i64,
            );
            let r = ((f * cfg.point_spacing_m / z as f64) * 0.5).clamp(0.0, 3.0) as i64;
            for y in (zv - r).max(0)..=(zv + r).min(zh as i64 - 1) {
                for x in (zu - r).max(0)..=(zu + r).min(zw as i64 - 1) {
                    let cell = &mut zbuf[y as usize * zw + x as usize];
                    *cell = cell.min(z);
                }
            }
        }
        // 3. Votes of the visible points.
        let counts: Vec<(bool, bool)> = self
            .votes
            .par_iter_mut()
            .zip(&projected)
            .map(|(tally, p)| {
                let Some((pixel, z)) = *p else {
                    return (false, false);
                };
                let (u, v) = (pixel as usize % w, pixel as usize / w);
                let zu = ((u as f64 * cfg.zbuffer_scale) as usize).min(zw - 1);
                let zv = ((v as f64 * cfg.zbuffer_scale) as usize).min(zh - 1);
                let surface = zbuf[zv * zw + zu];
                let tolerance = cfg.depth_tolerance_m + cfg.depth_tolerance_ratio * z as f64;
                if (z - surface) as f64 > tolerance {
                    return (false, false);
                }
                let class = labels.get(pixel as usize).copied().unwrap_or(EMPTY_CLASS);
                if class == EMPTY_CLASS || class as usize >= VOTE_CLASSES {
                    return (true, false);
                }
                let slot = &mut tally[class as usize];
                *slot = slot.saturating_add(1);
                (true, true)
            })
            .collect();
        FrameVotes {
            visible: counts.iter().filter(|c| c.0).count(),
            voted: counts.iter().filter(|c| c.1).count(),
        }
    }

    /// The winning class of each point (`None` where it got no vote).
    pub fn winners(&self) -> Vec<Option<ClassId>> {
        self.votes
            .iter()
            .map(|t| {
                let mut counts = [0u16; 32];
                for (c, n) in counts.iter_mut().zip(t) {
                    *c = *n as u16;
                }
                let w = winner(&counts);
                (w != EMPTY_CLASS).then_some(ClassId(w))
            })
            .collect()
    }

    /// Labels `cloud`'s points with their winners (points without votes keep their label);
    /// returns how many points changed or took a label.
    pub fn apply(&self, cloud: &mut PointCloud) -> usize {
        let mut classes = cloud
            .classes()
            .unwrap_or_else(|| vec![ClassId::UNLABELED; cloud.len()]);
        let mut changed = 0;
        for (c, w) in classes.iter_mut().zip(self.winners()) {
            if let Some(w) = w.filter(|w| w != c) {
                *c = w;
                changed += 1;
            }
        }
        cloud.labels = Some(Labels {
            scheme: LabelScheme::Priormap,
            ids: classes.iter().map(|c| c.0 as u32).collect(),
        });
        changed
    }
}

// The vote covers every class the bird's-eye priority knows.
const _: () = assert!(BEV_PRIORITY.len() + 1 == VOTE_CLASSES);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_the_lens_model_folds_into_the_image_gets_no_vote() {
        // A barrel lens whose model turns rays wider than 61° back towards the middle: a
        // point 73° off the axis would land 85 px left of the centre.
        let camera = Camera {
            distortion: [-0.1, 0.0, 0.0, 0.0, 0.0],
            ..Camera::pinhole(848, 480, 606.0, 606.0, 423.5, 239.5)
        };
        assert!(camera
            .project(&nalgebra::Vector3::new(3.23, 0.0, 1.0))
            .is_some_and(|(u, _)| (0.0..848.0).contains(&u)));
        let labels = vec![ClassId::ROAD.0; 848 * 480];
        for (point, seen) in [([3.23, 0.0, 1.0], 0), ([0.0, 0.0, 3.0], 1)] {
            let cloud = PointCloud::from_points([0.0; 3], [point]);
            let mut transfer = LabelTransfer::new(1, TransferConfig::default());
            let votes = transfer.add_frame(&cloud, &camera, &Isometry3::identity(), &labels);
            assert_eq!((votes.visible, votes.voted), (seen, seen), "{point:?}");
        }
    }
}
