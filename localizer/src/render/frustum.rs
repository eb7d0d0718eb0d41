//! The frustum a rendering culls with: the near and far planes, and four side planes through
//! the camera's centre that hold every ray the image (widened by the largest splat) shows,
//! whatever the lens distortion.

use std::cell::RefCell;

use nalgebra::{Isometry3, Vector2, Vector3};

use super::RenderConfig;
use crate::camera::Camera;

/// Points sampled along each side of a distorted image.
const SAMPLES_PER_SIDE: usize = 16;

/// The frustum's near, far and four side planes in the view frame, inward normals.
pub(super) fn frustum_planes(
    camera: &Camera,
    map_from_camera: &Isometry3<f64>,
    center: &Vector3<f64>,
    cfg: &RenderConfig,
) -> [([f32; 3], f32); 6] {
    let to_view = |v: Vector3<f64>| map_from_camera.rotation * v;
    let forward = to_view(Vector3::z());
    let plane = |n: Vector3<f64>, through: &Vector3<f64>| {
        let n = n.normalize();
        (
            [n.x as f32, n.y as f32, n.z as f32],
            -(n.dot(through)) as f32,
        )
    };
    let (sides, _) = side_lines(camera, margin_px(cfg));
    // A line a·x + b·y + c ≥ 0 of the image plane at depth 1 is the plane (a, b, c)·p ≥ 0
    // through the camera's centre.
    let side = |[a, b, c]: [f64; 3]| plane(to_view(Vector3::new(a, b, c)), center);
    [
        plane(forward, &(center + forward * cfg.near_m as f64)),
        plane(-forward, &(center + forward * cfg.max_range_m as f64)),
        side(sides[0]),
        side(sides[1]),
        side(sides[2]),
        side(sides[3]),
    ]
}

/// The frustum is widened by this many pixels, for splats reaching in from outside.
fn margin_px(cfg: &RenderConfig) -> f64 {
    cfg.max_splat_px as f64 + 1.0
}

/// The squared tangent of the widest ray in the frustum (the farthest of its corners from
/// the axis, at depth 1): a lens model may fold a wider ray back into the image (a barrel
/// distortion's radius shrinks again past its largest), so the renderer leaves such points
/// out. (A point in a chunk the frustum cuts may lie far outside it.)
pub fn widest_ray_r2(camera: &Camera, cfg: &RenderConfig) -> f32 {
    side_lines(camera, margin_px(cfg)).1 as f32
}

/// The side lines of a camera, and the squared radius of their corners' farthest.
type Sides = ([[f64; 3]; 4], f64);

thread_local! {
    /// The last camera's sides (a rendering's particles share one camera).
    static LAST: RefCell<Option<(Camera, f64, Sides)>> = const { RefCell::new(None) };
}

/// The image's four sides (top, right, bottom, left), `margin_px` pixels out, as lines
/// a·x + b·y + c ≥ 0 inside, in the camera's undistorted image plane at depth 1. A pinhole
/// camera's are the lines through the corners' rays. A lens bends the sides: barrel
/// distortion pulls their middles in, pincushion pushes them out, and the widened corners of
/// a wide lens may lie past the largest radius its model reaches. So each side is sampled,
/// each sample's ray taken (or, past that radius, the outermost ray towards it), and the line
/// through the corners' rays moved out until every sample lies inside.
fn side_lines(camera: &Camera, margin_px: f64) -> Sides {
    let cached = LAST.with(|last| {
        last.borrow()
            .as_ref()
            .filter(|(c, m, _)| c == camera && *m == margin_px)
            .map(|(_, _, lines)| *lines)
    });
    if let Some(lines) = cached {
        return lines;
    }
    let lines = compute_side_lines(camera, margin_px);
    LAST.with(|last| *last.borrow_mut() = Some((*camera, margin_px, lines)));
    lines
}

/// [`side_lines`], worked out.
fn compute_side_lines(camera: &Camera, margin_px: f64) -> Sides {
    let (w, h) = (camera.width as f64, camera.height as f64);
    let (lo_u, hi_u) = (-0.5 - margin_px, w - 0.5 + margin_px);
    let (lo_v, hi_v) = (-0.5 - margin_px, h - 0.5 + margin_px);
    let corners = [(lo_u, lo_v), (hi_u, lo_v), (hi_u, hi_v), (lo_u, hi_v)];
    let samples = if camera.is_distorted() {
        SAMPLES_PER_SIDE
    } else {
        1
    };
    // Per side, its points from one corner towards the next, as rays at depth 1.
    let rays: Vec<Vec<Vector2<f64>>> = (0..4)
        .map(|s| {
            let (a, b) = (corners[s], corners[(s + 1) % 4]);
            (0..samples)
                .map(|k| {
                    let t = k as f64 / samples as f64;
                    ray_towards(camera, a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
                })
                .collect()
        })
        .collect();
    let lines: [[f64; 3]; 4] = std::array::from_fn(|s| {
        let (a, b) = (rays[s][0], rays[(s + 1) % 4][0]);
        // The line through the two corners, facing the principal point (inside).
        let along = b - a;
        let mut n = Vector2::new(-along.y, along.x);
        let mut c = -n.dot(&a);
        if c < 0.0 {
            (n, c) = (-n, -c);
        }
        let lowest = rays
            .iter()
            .flatten()
            .map(|p| n.dot(p) + c)
            .fold(0.0, f64::min);
        // (A millionth of the line's scale more, for the rounding.)
        [n.x, n.y, c - lowest + 1e-6 * n.norm()]
    });
    // The corners where adjacent sides meet.
    let widest = (0..4)
        .map(|s| {
            let ([a1, b1, c1], [a2, b2, c2]) = (lines[(s + 3) % 4], lines[s]);
            let det = a1 * b2 - a2 * b1;
            let (x, y) = ((b1 * c2 - b2 * c1) / det, (a2 * c1 - a1 * c2) / det);
            x * x + y * y
        })
        .fold(0.0, f64::max);
    // (A little more, for the rounding of the points' f32 coordinates; no wider than the
    // lens model's radius grows to.)
    (lines, (widest * (1.0 + 1e-4)).min(camera.unfolded_r2()))
}

/// The ray at depth 1 through pixel (`u`, `v`), or where the lens model reaches no ray
/// there (none within [`Camera::unfolded_r2`] projects to it), the outermost one towards it
/// from the principal point.
fn ray_towards(camera: &Camera, u: f64, v: f64) -> Vector2<f64> {
    let unfolded_r2 = camera.unfolded_r2();
    let ray_at = |s: f64| {
        let (pu, pv) = (
            camera.cx + s * (u - camera.cx),
            camera.cy + s * (v - camera.cy),
        );
        let r = camera.unproject(pu, pv);
        let ray = Vector2::new(r.x / r.z, r.y / r.z);
        let reached = ray.norm_squared() <= unfolded_r2
            && camera
                .project(&r)
                .is_some_and(|(ru, rv)| (ru - pu).abs() < 1e-3 && (rv - pv).abs() < 1e-3);
        (ray, reached)
    };
    let (ray, reached) = ray_at(1.0);
    if reached {
        return ray;
    }
    // Bisect for the farthest pixel along the way that the model reaches.
    let (mut inside, mut outside) = (0.0, 1.0);
    for _ in 0..40 {
        let mid = 0.5 * (inside + outside);
        if ray_at(mid).1 {
            inside = mid;
        } else {
            outside = mid;
        }
    }
    ray_at(inside).0
}
