//! Rendering a label image of the map as one particle's camera would see it: cull the chunks
//! outside the frustum, pick each chunk's level of detail by its distance, project its points
//! and splat them into a z-buffer, nearest point winning. Splats grow as points come closer
//! (a point covers its spacing), so surfaces stay closed and near ones hide far ones.
//!
//! Visibility is decided by a [`depth_key`]: the depth quantized to 2⁻²⁴ of the range with the
//! class in the low byte, the smallest key winning. The result is the same whatever order the
//! points are drawn in, which is what lets the GPU backend (`gpu`), drawing them in parallel
//! with `atomicMin`-style updates, give the same images.

use nalgebra::{Isometry3, Vector3};
use priormap_formats::ClassId;

use crate::camera::Camera;
use crate::scoring_view::ScoringView;

/// Depth and class buffers of one rendering, reused between particles.
#[derive(Debug, Clone, Default)]
pub struct RenderBuffers {
    /// [`depth_key`] of the nearest point per pixel (`u32::MAX` where empty).
    pub depth_key: Vec<u32>,
    /// Class per pixel (`ClassId::UNLABELED` where empty).
    pub class: Vec<u8>,
    /// Points projected by the last rendering.
    pub points_drawn: usize,
    /// The chunks the last rendering drew.
    pub runs: Vec<Draw>,
}

impl RenderBuffers {
    /// The depth per pixel of the last rendering with `cfg`, metres (to the key's step,
    /// `max_range_m` / 2²⁴; infinity where empty).
    pub fn depth_m(&self, cfg: &RenderConfig) -> Vec<f32> {
        let step_m = 1.0 / key_scale(cfg);
        self.depth_key
            .iter()
            .map(|&k| {
                if k == u32::MAX {
                    f32::INFINITY
                } else {
                    (k >> 8) as f32 * step_m
                }
            })
            .collect()
    }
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
    /// A splat is this many point spacings wide (above 1, so that an unevenly sampled
    /// surface stays closed).
    pub splat_factor: f32,
    /// A chunk renders the coarsest level whose spacing is at most this many pixels at the
    /// chunk's nearest distance.
    pub lod_pixels: f32,
}

impl Default for RenderConfig {
    /// 0.3 m to 40 m; splats up to 9 px wide, 1.5 point spacings; the coarsest level whose
    /// spacing is at most a pixel.
    fn default() -> Self {
        RenderConfig {
            near_m: 0.3,
            max_range_m: 40.0,
            max_splat_px: 4,
            splat_factor: 1.5,
            lod_pixels: 1.0,
        }
    }
}

/// A run of points to draw: one chunk at its level of detail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    /// First point.
    pub start: u32,
    /// One past the last point.
    pub end: u32,
    /// Point spacing at that level, metres.
    pub spacing_m: f32,
}

/// Renders `view` from `map_from_camera` (optical frame) into `out` at `camera`'s size:
/// [`cull`] then [`draw`].
pub fn render(
    view: &ScoringView,
    camera: &Camera,
    map_from_camera: &Isometry3<f64>,
    cfg: &RenderConfig,
    out: &mut RenderBuffers,
) {
    let mut runs = std::mem::take(&mut out.runs);
    cull(view, camera, map_from_camera, cfg, &mut runs);
    draw(view, camera, map_from_camera, cfg, &runs, out);
    out.runs = runs;
}

/// Stage 1: the chunks inside the frustum, each at the coarsest level whose spacing is at most
/// `cfg.lod_pixels` at the chunk's nearest distance.
pub fn cull(
    view: &ScoringView,
    camera: &Camera,
    map_from_camera: &Isometry3<f64>,
    cfg: &RenderConfig,
    runs: &mut Vec<Draw>,
) {
    runs.clear();
    let center = map_from_camera.translation.vector - Vector3::from(view.origin);
    let c = [center.x as f32, center.y as f32, center.z as f32];
    let planes = frustum_planes(camera, map_from_camera, &center, cfg);
    let px_per_m = camera.fx as f32 / cfg.lod_pixels;
    let finest = view.level_spacing_m.len() - 1;
    view.visit_chunks(&planes, |chunk| {
        let d2: f32 = (0..3)
            .map(|k| (c[k].clamp(chunk.min[k], chunk.max[k]) - c[k]).powi(2))
            .sum();
        let max_spacing = d2.sqrt().max(cfg.near_m) / px_per_m;
        let level = view
            .level_spacing_m
            .iter()
            .position(|&s| s <= max_spacing)
            .unwrap_or(finest);
        runs.push(Draw {
            start: chunk.start,
            end: chunk.level_end[level],
            spacing_m: view.level_spacing_m[level],
        });
    });
}

/// Stage 2: projects the points of `runs` and splats them into the z-buffer, nearest winning.
pub fn draw(
    view: &ScoringView,
    camera: &Camera,
    map_from_camera: &Isometry3<f64>,
    cfg: &RenderConfig,
    runs: &[Draw],
    out: &mut RenderBuffers,
) {
    let (w, h) = (camera.width as i32, camera.height as i32);
    let n = (w * h) as usize;
    out.depth_key.clear();
    out.depth_key.resize(n, u32::MAX);
    out.class.clear();
    out.class.resize(n, ClassId::UNLABELED.0);
    out.points_drawn = 0;
    // The camera axes in the view frame (rows of camera_from_view's rotation).
    let center = map_from_camera.translation.vector - Vector3::from(view.origin);
    let c = [center.x as f32, center.y as f32, center.z as f32];
    let r = map_from_camera.rotation.to_rotation_matrix();
    let r = r.matrix();
    let axis = |k: usize| [r[(0, k)] as f32, r[(1, k)] as f32, r[(2, k)] as f32];
    let (ax, ay, az) = (axis(0), axis(1), axis(2));
    let dot = |a: &[f32; 3], b: &[f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (fx, fy, cx, cy) = (
        camera.fx as f32,
        camera.fy as f32,
        camera.cx as f32 + 0.5,
        camera.cy as f32 + 0.5,
    );
    let distortion = camera.distortion.map(|d| d as f32);
    let distorted = camera.is_distorted();
    let key_scale = key_scale(cfg);
    let max_size = 2 * cfg.max_splat_px + 1;
    let mut drawn = 0;
    let mut splats = [Splat::default(); BLOCK];
    let (mut depth, mut image_x, mut image_y) = ([0f32; BLOCK], [0f32; BLOCK], [0f32; BLOCK]);
    for run in runs {
        let size_scale = cfg.splat_factor * run.spacing_m * fx;
        for block_start in (run.start as usize..run.end as usize).step_by(BLOCK) {
            let block = block_start..(block_start + BLOCK).min(run.end as usize);
            let n = block.len();
            let (xs, ys, zs) = (
                &view.x[block.clone()],
                &view.y[block.clone()],
                &view.z[block],
            );
            // a. Project a block of points without branches (so it vectorizes): each gets a
            //    square splat as wide as the point spacing (at least a pixel) centred on its
            //    pixel, or size 0 when it is out of range or off the image.
            for k in 0..n {
                let rel = [xs[k] - c[0], ys[k] - c[1], zs[k] - c[2]];
                depth[k] = dot(&az, &rel);
                let inv_z = 1.0 / depth[k];
                image_x[k] = dot(&ax, &rel) * inv_z;
                image_y[k] = dot(&ay, &rel) * inv_z;
            }
            if distorted {
                for k in 0..n {
                    (image_x[k], image_y[k]) = distort_f32(&distortion, image_x[k], image_y[k]);
                }
            }
            for (k, s) in splats[..n].iter_mut().enumerate() {
                let z = depth[k];
                // (Rounding by casts: `floor` and `ceil` are library calls on baseline x86-64.)
                let size = ((size_scale * (1.0 / z) + 0.999) as i32).clamp(1, max_size);
                let u0 = floor_i32(fx * image_x[k] + cx) - (size - 1) / 2;
                let v0 = floor_i32(fy * image_y[k] + cy) - (size - 1) / 2;
                let visible = (z > cfg.near_m)
                    & (z <= cfg.max_range_m)
                    & (u0 + size > 0)
                    & (u0 < w)
                    & (v0 + size > 0)
                    & (v0 < h);
                *s = Splat {
                    z,
                    u0,
                    v0,
                    size: if visible { size } else { 0 },
                };
            }
            // b. Splat the visible ones into the z-buffer, nearest winning.
            for (s, &class) in splats[..n]
                .iter()
                .zip(&view.class[block_start..block_start + n])
            {
                if s.size == 0 {
                    continue;
                }
                drawn += 1;
                let key = depth_key(s.z, class, key_scale);
                let (u0, u1) = (s.u0.max(0) as usize, (s.u0 + s.size).min(w) as usize);
                for pv in s.v0.max(0)..(s.v0 + s.size).min(h) {
                    let row = (pv * w) as usize;
                    let keys = &mut out.depth_key[row + u0..row + u1];
                    let classes = &mut out.class[row + u0..row + u1];
                    for (d, k) in keys.iter_mut().zip(classes.iter_mut()) {
                        if key < *d {
                            *d = key;
                            *k = class;
                        }
                    }
                }
            }
        }
    }
    out.points_drawn = drawn;
}

/// The visibility key of a point at depth `z_m` (metres, within the range) of `class`: the
/// depth in steps of `1 / key_scale` metres in the high 24 bits, the class in the low 8, so
/// that the nearer point wins and equally near ones (within a step) go to the lower class.
#[inline]
pub fn depth_key(z_m: f32, class: u8, key_scale: f32) -> u32 {
    ((z_m * key_scale) as u32).min(DEPTH_STEPS) << 8 | class as u32
}

/// The depth steps of [`depth_key`] per metre for `cfg`'s range (2²⁴ − 1 over the range).
pub fn key_scale(cfg: &RenderConfig) -> f32 {
    DEPTH_STEPS as f32 / cfg.max_range_m
}

/// The largest depth step of a key.
const DEPTH_STEPS: u32 = (1 << 24) - 1;

/// Plumb-bob distortion of normalized image coordinates in `f32` (k1, k2, p1, p2, k3), as
/// the GPU backend computes it.
#[inline]
pub fn distort_f32(d: &[f32; 5], x: f32, y: f32) -> (f32, f32) {
    let [k1, k2, p1, p2, k3] = *d;
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    (
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// Points projected per block.
const BLOCK: usize = 256;

/// A projected point: depth, top-left pixel and side of its splat (0: not drawn).
#[derive(Debug, Clone, Copy, Default)]
struct Splat {
    z: f32,
    u0: i32,
    v0: i32,
    size: i32,
}

/// `⌊x⌋` for |x| < 2²⁰ without a call to `floor`: far outside any image either way.
#[inline]
fn floor_i32(x: f32) -> i32 {
    const SHIFT: i32 = 1 << 20;
    (x.clamp(-(SHIFT as f32), SHIFT as f32) + SHIFT as f32) as i32 - SHIFT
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

#[cfg(test)]
mod tests {
    use super::*;
    use priormap_formats::cloud::Labels;
    use priormap_formats::{LabelScheme, PointCloud};

    /// A rendering of `points` (x, y, z, class) seen from the origin looking along +z.
    fn image_of(points: &[([f32; 3], u8)]) -> Vec<u8> {
        let cloud = PointCloud {
            xyz: points.iter().map(|p| p.0).collect(),
            labels: Some(Labels {
                scheme: LabelScheme::Priormap,
                ids: points.iter().map(|p| p.1 as u32).collect(),
            }),
            ..Default::default()
        };
        let view = ScoringView::new(&cloud, &crate::scoring_view::ViewConfig::default());
        let camera = Camera::pinhole(16, 12, 10.0, 10.0, 7.5, 5.5);
        let mut out = RenderBuffers::default();
        render(
            &view,
            &camera,
            &Isometry3::identity(),
            &RenderConfig::default(),
            &mut out,
        );
        out.class
    }

    #[test]
    fn the_image_does_not_depend_on_the_order_points_are_drawn_in() {
        let (road, curb, pole) = (ClassId::ROAD.0, ClassId::CURB.0, ClassId::POLE.0);
        // Two points at the same depth on one pixel (20 cm apart, 50 cm pixels: the lower class
        // wins either way), and a nearer one beside them that hides part of a farther one.
        let points = [
            ([0.0, 0.0, 5.0], curb),
            ([0.2, 0.0, 5.0], road),
            ([1.0, 0.0, 4.0], pole),
            ([1.05, 0.0, 6.0], road),
        ];
        let forward = image_of(&points);
        let mut reversed = points;
        reversed.reverse();
        assert_eq!(forward, image_of(&reversed));
        let centre = 6 * 16 + 8;
        assert_eq!(forward[centre], road.min(curb));
        assert!(forward.contains(&pole));
    }
}
