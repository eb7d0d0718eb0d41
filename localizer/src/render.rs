//! Rendering a label image of the map as one particle's camera would see it: cull the chunks
//! outside the frustum, pick each chunk's level of detail by its distance, project its points
//! and splat them into a z-buffer, nearest point winning. Splats grow as points come closer
//! (a point covers its spacing), so surfaces stay closed and near ones hide far ones.

use nalgebra::{Isometry3, Vector3};
use priormap_formats::ClassId;

use crate::camera::Camera;
use crate::scoring_view::ScoringView;

/// Depth and class buffers of one rendering, reused between particles.
#[derive(Debug, Clone, Default)]
pub struct RenderBuffers {
    /// Depth along the optical axis per pixel, metres (infinity where empty).
    pub depth_m: Vec<f32>,
    /// Class per pixel (`ClassId::UNLABELED` where empty).
    pub class: Vec<u8>,
    /// Points projected by the last rendering.
    pub points_drawn: usize,
}

/// What the renderer looks at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderConfig {
    /// Nearest distance drawn, metres.
    pub near_m: f32,
    /// Farthest distance drawn, metres.
    pub max_range_m: f32,
    /// Largest splat half-width, pixels.
    pub max_splat_px: i32,
    /// A chunk renders the coarsest level whose spacing is at most this many pixels at the
    /// chunk's nearest distance.
    pub lod_pixels: f32,
}

impl Default for RenderConfig {
    /// 0.3 m to 40 m; splats up to 4 px each way; levels at 1.5 px spacing.
    fn default() -> Self {
        RenderConfig {
            near_m: 0.3,
            max_range_m: 40.0,
            max_splat_px: 4,
            lod_pixels: 1.5,
        }
    }
}

/// Renders `view` from `map_from_camera` (optical frame) into `out` at `camera`'s size.
pub fn render(
    view: &ScoringView,
    camera: &Camera,
    map_from_camera: &Isometry3<f64>,
    cfg: &RenderConfig,
    out: &mut RenderBuffers,
) {
    let (w, h) = (camera.width as i32, camera.height as i32);
    let n = (w * h) as usize;
    out.depth_m.clear();
    out.depth_m.resize(n, f32::INFINITY);
    out.class.clear();
    out.class.resize(n, ClassId::UNLABELED.0);
    out.points_drawn = 0;
    // 1. The camera in the view frame and the frustum's planes.
    let origin = Vector3::from(view.origin);
    let center = map_from_camera.translation.vector - origin;
    let rotation = map_from_camera.rotation.to_rotation_matrix();
    let r = rotation.matrix();
    // Rows of camera_from_view's rotation: the camera axes in the view frame.
    let axis = |k: usize| [r[(0, k)] as f32, r[(1, k)] as f32, r[(2, k)] as f32];
    let (ax, ay, az) = (axis(0), axis(1), axis(2));
    let c = [center.x as f32, center.y as f32, center.z as f32];
    let planes = frustum_planes(camera, map_from_camera, &center, cfg);
    let dot = |a: &[f32; 3], b: &[f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (fx, fy, cx, cy) = (
        camera.fx as f32,
        camera.fy as f32,
        camera.cx as f32,
        camera.cy as f32,
    );
    let distorted = camera.is_distorted();
    // 2. Chunks in view, each at its level of detail; points projected and splatted.
    view.visit_chunks(&planes, |chunk| {
        let nearest: [f32; 3] = std::array::from_fn(|k| c[k].clamp(chunk.min[k], chunk.max[k]));
        let d = (0..3)
            .map(|k| (nearest[k] - c[k]).powi(2))
            .sum::<f32>()
            .sqrt()
            .max(cfg.near_m);
        let m_per_px = d / fx;
        let level = view
            .level_spacing_m
            .iter()
            .position(|&s| s <= cfg.lod_pixels * m_per_px)
            .unwrap_or(view.level_spacing_m.len() - 1);
        let spacing = view.level_spacing_m[level];
        let end = chunk.level_end[level] as usize;
        for i in chunk.start as usize..end {
            let p = view.xyz[i];
            let rel = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            let z = dot(&az, &rel);
            if z <= cfg.near_m || z > cfg.max_range_m {
                continue;
            }
            let (mut x, mut y) = (dot(&ax, &rel) / z, dot(&ay, &rel) / z);
            if distorted {
                let (dx, dy) = camera.distort(x as f64, y as f64);
                (x, y) = (dx as f32, dy as f32);
            }
            let u = (fx * x + cx + 0.5).floor() as i32;
            let v = (fy * y + cy + 0.5).floor() as i32;
            let half = ((0.5 * spacing * fx / z).round() as i32).min(cfg.max_splat_px);
            if u + half < 0 || u - half >= w || v + half < 0 || v - half >= h {
                continue;
            }
            out.points_drawn += 1;
            let class = view.class[i];
            for pv in (v - half).max(0)..=(v + half).min(h - 1) {
                let row = (pv * w) as usize;
                for pu in (u - half).max(0)..=(u + half).min(w - 1) {
                    let k = row + pu as usize;
                    if z < out.depth_m[k] {
                        out.depth_m[k] = z;
                        out.class[k] = class;
                    }
                }
            }
        }
    });
}

/// The frustum's near, far and four side planes in the view frame, inward normals.
fn frustum_planes(
    camera: &Camera,
    map_from_camera: &Isometry3<f64>,
    center: &Vector3<f64>,
    cfg: &RenderConfig,
) -> [([f32; 3], f32); 6] {
    let to_view = |v: Vector3<f64>| map_from_camera.rotation * v;
    let forward = to_view(Vector3::z());
    // Rays through the image corners, widened a little for splats reaching in from outside.
    let (w, h) = (camera.width as f64, camera.height as f64);
    let margin = cfg.max_splat_px as f64 + 1.0;
    let corners = [
        (-0.5 - margin, -0.5 - margin),
        (w - 0.5 + margin, -0.5 - margin),
        (w - 0.5 + margin, h - 0.5 + margin),
        (-0.5 - margin, h - 0.5 + margin),
    ]
    .map(|(u, v)| to_view(camera.unproject(u, v)));
    let plane = |n: Vector3<f64>, through: &Vector3<f64>| {
        let n = n.normalize();
        (
            [n.x as f32, n.y as f32, n.z as f32],
            -(n.dot(through)) as f32,
        )
    };
    let side = |a: usize, b: usize| {
        let mut n = corners[a].cross(&corners[b]);
        if n.dot(&forward) < 0.0 {
            n = -n;
        }
        plane(n, center)
    };
    [
        plane(forward, &(center + forward * cfg.near_m as f64)),
        plane(-forward, &(center + forward * cfg.max_range_m as f64)),
        side(0, 1),
        side(1, 2),
        side(2, 3),
        side(3, 0),
    ]
}
