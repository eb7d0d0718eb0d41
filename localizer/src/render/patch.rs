//! Drawing a patch (a planar rectangle of one class, of ground or wall) into the z-buffer:
//! the pixels whose centres its rectangle covers, each at the depth where the ray through the
//! centre meets its plane, so that it meets the points drawn around it as their own splats
//! would.
//! Straight edges stay straight only in an undistorted image: a distorted camera draws the
//! patches' points instead (see [`super::cull`]).

use super::vector::truncate_below_2_24;
use super::{at_least, at_most, DEPTH_STEPS};
use crate::scoring_view::Patch;

/// A camera's frame and image, for [`draw_patch`].
pub(super) struct PatchFrame {
    /// Camera centre, view frame, metres.
    pub center: [f32; 3],
    /// Camera axes x, y, z (optical frame) in the view frame.
    pub axes: [[f32; 3]; 3],
    /// Focal lengths, pixels.
    pub focal: [f32; 2],
    /// Principal point plus half a pixel, so that pixel p's centre lies at p + 0.5.
    pub principal: [f32; 2],
    /// Image width and height, pixels.
    pub size: [i32; 2],
    /// The z-buffer's row length and margin, pixels.
    pub pitch: usize,
    /// The margin, pixels.
    pub margin: usize,
    /// Nearest and farthest depth drawn, metres.
    pub range_m: [f32; 2],
    /// Depth steps per metre of the keys.
    pub key_scale: f32,
}

/// Most corners of a rectangle clipped by the near plane.
const MAX_CORNERS: usize = 5;

/// Pixels a row is drawn in at a time (one vector of keys). The lanes past a row's end fall
/// in the z-buffer's margins (its right one and the next row's left, or the rows below the
/// image) and keep their keys.
const RUN: usize = 8;

/// Each lane's offset in a [`RUN`], as a float.
const RUN_OFFSET: [f32; RUN] = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];

/// Draws `patch` into `keys` (nearest winning), returning the pixels it covered.
#[inline(always)]
pub(super) fn draw_patch(patch: &Patch, frame: &PatchFrame, keys: &mut [u32]) -> usize {
    let dot = |a: &[f32; 3], b: &[f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let [ax, ay, az] = &frame.axes;
    let to_camera = |v: &[f32; 3]| [dot(ax, v), dot(ay, v), dot(az, v)];
    let c = &frame.center;
    let [near_m, max_range_m] = frame.range_m;
    // 1. The corners in the camera's frame: the first and its two sides.
    let first: [f32; 3] = std::array::from_fn(|k| patch.corner[k] - c[k]);
    let q = to_camera(&first);
    let along_x = to_camera(&patch.side_u);
    let along_y = to_camera(&patch.side_v);
    let add = |a: [f32; 3], b: [f32; 3]| [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
    let corners = [
        q,
        add(q, along_x),
        add(add(q, along_x), along_y),
        add(q, along_y),
    ];
    let (nearest, farthest) = corners
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, u), p| (l.min(p[2]), u.max(p[2])));
    if farthest < near_m || nearest > max_range_m {
        return 0;
    }
    // 2. Clipped to the near plane (Sutherland–Hodgman) where it crosses it, and projected
    //    into pixel coordinates (pixel p's centre at p + 0.5).
    let mut clipped = [[0f32; 3]; MAX_CORNERS];
    let n = if nearest >= near_m {
        clipped[..4].copy_from_slice(&corners);
        4
    } else {
        let mut n = 0;
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            if a[2] >= near_m {
                clipped[n] = a;
                n += 1;
            }
            if (a[2] >= near_m) != (b[2] >= near_m) {
                let t = (near_m - a[2]) / (b[2] - a[2]);
                clipped[n] = std::array::from_fn(|i| a[i] + t * (b[i] - a[i]));
                n += 1;
            }
        }
        n
    };
    let [fx, fy] = frame.focal;
    let [cx, cy] = frame.principal;
    let mut image = [[0f32; 2]; MAX_CORNERS];
    for (q, p) in clipped[..n].iter().zip(&mut image) {
        let inverse = 1.0 / q[2];
        *p = [fx * q[0] * inverse + cx, fy * q[1] * inverse + cy];
    }
    let image = &image[..n];
    let [w, h] = frame.size;
    let (low, high) = image
        .iter()
        .fold(([f32::MAX; 2], [f32::MIN; 2]), |(l, u), p| {
            (
                [l[0].min(p[0]), l[1].min(p[1])],
                [u[0].max(p[0]), u[1].max(p[1])],
            )
        });
    // (Off the image: no centre between its extremes.)
    let first_row = ((low[1] - 0.5).ceil()).max(0.0);
    let last_row = ((high[1] - 0.5).floor()).min((h - 1) as f32);
    let off = high[0] < 0.5 || low[0] > w as f32 - 0.5;
    if off || first_row > last_row {
        return 0;
    }
    // 3. The inverse depth is affine in the pixel coordinates over a plane: with the plane's
    //    normal n (camera frame) and n·X = k on it, 1/z = (n·ray)/k for the ray (x, y, 1).
    let (u, v) = (&patch.side_u, &patch.side_v);
    let normal_view = [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ];
    let normal = to_camera(&normal_view);
    let k = dot(&normal_view, &first);
    if k * k < 1e-8 * dot(&normal_view, &normal_view) {
        // (The camera lies within 0.1 mm of its plane: it covers no area.)
        return 0;
    }
    let per_x = normal[0] / (fx * k);
    let per_y = normal[1] / (fy * k);
    let constant = (normal[2] - normal[0] * cx / fx - normal[1] * cy / fy) / k;
    // 4. Its edges, as x at the edge's upper end and x's change per row.
    let mut edges = [[0f32; 4]; MAX_CORNERS];
    let mut m = 0;
    for e in 0..n {
        let (a, b) = (image[e], image[(e + 1) % n]);
        if a[1] == b[1] {
            continue;
        }
        let (top, bottom) = if a[1] < b[1] { (a, b) } else { (b, a) };
        edges[m] = [
            top[1],
            bottom[1],
            top[0],
            (bottom[0] - top[0]) / (bottom[1] - top[1]),
        ];
        m += 1;
    }
    let edges = &edges[..m];
    // 5. Row by row, the centres between its edges, a run of pixels at a time.
    let class = patch.class as u32;
    let mut covered = 0;
    for v in first_row as i32..=last_row as i32 {
        let y = v as f32 + 0.5;
        let (mut left, mut right) = (f32::MAX, f32::MIN);
        for &[top, bottom, x_top, per_row] in edges {
            if top <= y && y < bottom {
                let x = x_top + (y - top) * per_row;
                left = left.min(x);
                right = right.max(x);
            }
        }
        let first = ((left - 0.5).ceil()).max(0.0);
        let last = ((right - 0.5).floor()).min((w - 1) as f32);
        if first > last {
            continue;
        }
        let count = last - first + 1.0;
        let row_inverse = per_y * y + constant;
        let start = (v as usize + frame.margin) * frame.pitch + frame.margin + first as usize;
        let x = first + 0.5;
        let (mut done, mut at) = (0.0, start);
        // (Lanes past its end, or out of range, are all ones: the minimum keeps the key.)
        while done < count {
            let Some(dst) = keys[at..].first_chunk_mut::<RUN>() else {
                break;
            };
            let run: [u32; RUN] = std::array::from_fn(|j| {
                let offset = done + RUN_OFFSET[j];
                let z = 1.0 / (per_x * (x + offset) + row_inverse);
                let steps = at_most(at_least(z * frame.key_scale, 0.0), DEPTH_STEPS as f32);
                let key = truncate_below_2_24(steps) << 8 | class;
                let drawn = (offset < count) & (z > near_m) & (z <= max_range_m);
                key | u32::from(drawn).wrapping_sub(1)
            });
            *dst = std::array::from_fn(|j| dst[j].min(run[j]));
            (done, at) = (done + RUN as f32, at + RUN);
        }
        covered += count as usize;
    }
    covered
}
