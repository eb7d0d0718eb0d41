//! Rendering a label image of the map as one particle's camera would see it: cull the chunks
//! outside the frustum, pick each chunk's level of detail by its distance, project its points
//! and splat them into a z-buffer, nearest point winning. Splats grow as points come closer
//! (a point covers its spacing), so surfaces stay closed and near ones hide far ones. A splat
//! covers the pixels whose centres lie in the point's footprint (as rays through the pixel
//! centres would see it), and a point on the ground has a footprint foreshortened as the
//! ground is: splats neither widen what they draw nor bleed the ground up over what stands
//! behind it, which would pull the best score away from the true pose. The patches of
//! ground and walls (planar rectangles of one class) are rasterized instead of their points
//! where the camera is undistorted (`patch.rs`).
//!
//! Visibility is decided by a [`depth_key`]: the depth quantized to 2⁻²⁴ of the range with the
//! class in the low byte, the smallest key winning. The result is the same whatever order the
//! points are drawn in, which is what lets the GPU backend (`gpu`), drawing them in parallel
//! with `atomicMin`-style updates, give the same images.

use nalgebra::{Isometry3, Vector3};

use crate::camera::Camera;
use crate::scoring_view::ScoringView;

mod fill;
mod frustum;
mod patch;
#[cfg(test)]
mod tests;
mod vector;

use fill::{fill_holes, FillScratch};
use frustum::frustum_planes;
pub use frustum::widest_ray_r2;
use patch::{draw_patch, PatchFrame};
use vector::{
    group, shifted_pixel, to_i32, truncate_below_2_24, Tail, BLOCK, GROUPS, LANES, NARROW,
    NEAR_SHIFT, PAST_SPLAT, SHIFT, VISIBLE_AMONG_EIGHT,
};

/// Depth and class buffers of one rendering, reused between particles.
#[derive(Debug, Clone, Default)]
pub struct RenderBuffers {
    /// Class per pixel (`ClassId::UNLABELED` where empty), row by row, the holes between a
    /// surface's points closed ([`fill_holes`]).
    pub class: Vec<u8>,
    /// Points projected by the last rendering.
    pub points_drawn: usize,
    /// Pixels their splats covered (with overdraw), last rendering.
    pub splat_pixels: usize,
    /// Patches (of ground and walls) drawn by the last rendering.
    pub patches_drawn: usize,
    /// Pixels they covered (with overdraw).
    pub patch_pixels: usize,
    /// The chunks the last rendering drew.
    pub runs: Vec<Draw>,
    /// The z-buffer ([`depth_key`] per pixel, `u32::MAX` where empty) with a margin of
    /// `margin` pixels around the image, where splats are drawn.
    padded_keys: Vec<u32>,
    /// Its row length, pixels.
    pitch: usize,
    /// The hole filling's images.
    scratch: FillScratch,
    /// The margin, pixels.
    margin: usize,
}

impl RenderBuffers {
    /// The [`depth_key`] per pixel of the last rendering, row by row (`u32::MAX` where empty;
    /// the splats' own keys, holes left empty).
    pub fn depth_keys(&self) -> Vec<u32> {
        let w = self.pitch.saturating_sub(2 * self.margin);
        let h = self.class.len() / w.max(1);
        (0..h)
            .flat_map(|v| {
                let start = (v + self.margin) * self.pitch + self.margin;
                self.padded_keys[start..start + w].iter().copied()
            })
            .collect()
    }

    /// The depth per pixel of the last rendering with `cfg`, metres (to the key's step,
    /// `max_range_m` / 2²⁴; infinity where empty).
    pub fn depth_m(&self, cfg: &RenderConfig) -> Vec<f32> {
        let step_m = 1.0 / key_scale(cfg);
        self.depth_keys()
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
    /// A chunk of ground alone may be up to this many times coarser, as far as the ground's
    /// foreshortening makes up for it (its points keep about `lod_pixels`² pixels apiece).
    pub flat_stretch: f32,
    /// Whether the patches of ground and walls are drawn whole (rasterized) rather than as
    /// their points; only for an undistorted camera (a distorted one draws the points either
    /// way).
    pub patches: bool,
}

impl Default for RenderConfig {
    /// 0.3 m to 40 m; splats up to 9 px wide, 1.2 point spacings; the coarsest level whose
    /// spacing is at most a pixel, up to 4 times coarser on foreshortened ground; patches
    /// drawn whole.
    fn default() -> Self {
        RenderConfig {
            near_m: 0.3,
            max_range_m: 40.0,
            max_splat_px: 4,
            splat_factor: 1.2,
            lod_pixels: 1.0,
            flat_stretch: 4.0,
            patches: true,
        }
    }
}

/// A run of points to draw (one chunk at its level of detail), and the patches drawn
/// with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Draw {
    /// First point.
    pub start: u32,
    /// One past the last point.
    pub end: u32,
    /// Point spacing at that level, metres.
    pub spacing_m: f32,
    /// Its patches: indices into the view's patches, first and one past the last.
    pub patches: [u32; 2],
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
/// `cfg.lod_pixels` at the chunk's nearest distance, with its patches (where
/// `cfg.patches` and the camera is undistorted) or else the points they replace.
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
    let patches = cfg.patches && !camera.is_distorted();
    view.visit_chunks(&planes, |chunk| {
        let d2: f32 = (0..3)
            .map(|k| (c[k].clamp(chunk.min[k], chunk.max[k]) - c[k]).powi(2))
            .sum();
        let d = d2.sqrt().max(cfg.near_m);
        // The ground is foreshortened by the camera's height over it to the distance.
        let stretch = if chunk.flat {
            let below = (c[2] - chunk.max[2]).max(0.01);
            (d / below).sqrt().clamp(1.0, cfg.flat_stretch.max(1.0))
        } else {
            1.0
        };
        let max_spacing = d * stretch / px_per_m;
        let level = view
            .level_spacing_m
            .iter()
            .position(|&s| s <= max_spacing)
            .unwrap_or(finest);
        let spacing_m = view.level_spacing_m[level];
        // (Every chunk draws its patches whatever its distance: drawing a far chunk's points
        // instead, where they were fewer than 8 a patch, made poses that turned more chunks
        // into patches score higher, and 2 of 100 t-junction answers `ok` 35-47 cm off.)
        let covered_start = chunk.level_end[finest];
        runs.push(Draw {
            start: chunk.start,
            end: chunk.level_end[level],
            spacing_m,
            patches: if patches { chunk.patches } else { [0; 2] },
        });
        if !patches && chunk.covered_end[level] > covered_start {
            runs.push(Draw {
                start: covered_start,
                end: chunk.covered_end[level],
                spacing_m,
                patches: [0; 2],
            });
        }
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
    // Compiled for the widest vector instructions the CPU has (AVX2 on most x86-64), chosen
    // at run time; the results are the same bits either way (no fused multiply-adds).
    pulp::Arch::new().dispatch(Drawing {
        view,
        camera,
        map_from_camera,
        cfg,
        runs,
        out,
    });
}

/// [`draw`]'s arguments, for [`pulp`]'s dispatch (a closure would not be inlined into the
/// copy compiled for each instruction set).
struct Drawing<'a> {
    view: &'a ScoringView,
    camera: &'a Camera,
    map_from_camera: &'a Isometry3<f64>,
    cfg: &'a RenderConfig,
    runs: &'a [Draw],
    out: &'a mut RenderBuffers,
}

impl pulp::WithSimd for Drawing<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        draw_with(self);
    }
}

/// [`draw`]'s body, inlined into each instruction set's copy.
#[inline(always)]
fn draw_with(
    Drawing {
        view,
        camera,
        map_from_camera,
        cfg,
        runs,
        out,
    }: Drawing,
) {
    let (w, h) = (camera.width as i32, camera.height as i32);
    // The z-buffer has a margin as wide as the largest splat on every side, so that a splat
    // touching the image is drawn whole, without clipping.
    let max_size = 2 * cfg.max_splat_px.max(0) + 1;
    let margin = max_size.max(NARROW as i32);
    let pitch = w + 2 * margin;
    let pitch_usize = pitch as usize;
    let (max_size_f, margin_f) = (max_size as f32, margin as f32);
    let (w_f, h_f) = (w as f32, h as f32);
    let (near_m, max_range_m) = (cfg.near_m, cfg.max_range_m);
    let keys = &mut out.padded_keys;
    keys.clear();
    keys.resize((pitch * (h + 2 * margin)) as usize, u32::MAX);
    // (A slice, whose start and length stay in registers through the splats.)
    let keys = keys.as_mut_slice();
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
    let widest_r2 = widest_ray_r2(camera, cfg);
    let key_scale = key_scale(cfg);
    let mut drawn = 0;
    // Per block, lanes in groups of [`LANES`] (the last group running past the block's end
    // into the points after it, or zeros past the view's end, and never drawn), so that
    // every loop runs in whole vectors: a chunk at a coarse level holds few points, and the
    // scalar remainders of the loops took a tenth of each rendering.
    let mut depth = [[0f32; LANES]; GROUPS];
    let mut image_x = [[0f32; LANES]; GROUPS];
    let mut image_y = [[0f32; LANES]; GROUPS];
    let mut tall = [[0f32; LANES]; GROUPS];
    let mut inverse = [[0f32; LANES]; GROUPS];
    let (mut at, mut width) = ([[0i32; LANES]; GROUPS], [[0i32; LANES]; GROUPS]);
    let mut height = [[0i32; LANES]; GROUPS];
    let mut key = [[0u32; LANES]; GROUPS];
    // Per lane, its bit among eight (1 << lane % 8) where visible, else 0.
    let mut bit = [[0u32; LANES]; GROUPS];
    // Pixels the splats cover, per lane.
    let mut area = [0u32; LANES];
    let mut tail = Tail::default();
    // (Room for the eight lanes written past the last visible point.)
    let mut visible = [0u8; BLOCK + 8];
    for run in runs {
        let size_scale = cfg.splat_factor * run.spacing_m * fx;
        for block_start in (run.start as usize..run.end as usize).step_by(BLOCK) {
            let block = block_start..(block_start + BLOCK).min(run.end as usize);
            let n = block.len();
            let n_f = n as f32;
            let groups = n.div_ceil(LANES);
            let lanes = groups * LANES;
            let points = tail.lanes(view, block_start, lanes);
            let (xs, ys, zs, flat) = (points.x, points.y, points.z, points.flat);
            // a. Project a block of points without branches (so it vectorizes). A point on the
            //    ground is seen foreshortened by the sine of the ray's depression (at most the
            //    camera's height over it by the depth): `tall` is its splat's height over its
            //    width (1 for other points). The depth's inverse is kept for the splats.
            for g in 0..groups {
                let s = g * LANES;
                let (x, y, z, f) = (group(xs, s), group(ys, s), group(zs, s), group(flat, s));
                for j in 0..LANES {
                    let rel = [x[j] - c[0], y[j] - c[1], z[j] - c[2]];
                    let d = dot(&az, &rel);
                    let inv_z = 1.0 / d;
                    depth[g][j] = d;
                    inverse[g][j] = inv_z;
                    image_x[g][j] = dot(&ax, &rel) * inv_z;
                    image_y[g][j] = dot(&ay, &rel) * inv_z;
                    let sine = at_most(at_least(-rel[2] * inv_z, 0.0), 1.0);
                    tall[g][j] = 1.0 - f[j] as f32 * (1.0 - sine);
                }
            }
            if distorted {
                // (A ray wider than the frustum's widest, which a lens model may fold back
                // into the image, is not drawn.)
                let (depth, image_x) = (depth.as_flattened_mut(), image_x.as_flattened_mut());
                let image_y = image_y.as_flattened_mut();
                for k in 0..lanes {
                    let r2 = image_x[k] * image_x[k] + image_y[k] * image_y[k];
                    depth[k] = if r2 <= widest_r2 { depth[k] } else { -1.0 };
                    (image_x[k], image_y[k]) = distort_f32(&distortion, image_x[k], image_y[k]);
                }
            }
            // b. Each point's splat: the pixels whose centres lie within its footprint, a
            //    square `splat_factor` point spacings wide (`tall` times as high) centred on
            //    the point; none when it is out of range, off the image, or covers no centre
            //    (a point smaller than a pixel is seen only where it lies on a centre, as a
            //    ray through the centre would see it).
            for g in 0..groups {
                let classes = group(points.class, g * LANES);
                let live = n_f - (g * LANES) as f32;
                for j in 0..LANES {
                    let (z, x, y) = (depth[g][j], image_x[g][j], image_y[g][j]);
                    // (In floats, so that it vectorizes; every value is an integer below 2²¹,
                    // exact in an f32. Minima and maxima are comparisons, one instruction
                    // each: every value stays finite, a NaN (from a point at the camera's
                    // centre, say) taking the bound.)
                    let size_px = size_scale * inverse[g][j];
                    let half_w = 0.5 * at_most(size_px, max_size_f);
                    let half_h = half_w * tall[g][j];
                    // The centre's pixel coordinates kept within ±2²⁰ (less a margin) once, so
                    // that its edges need no clamp: a point beyond is off any image either way.
                    let xe = at_most(at_least(fx * x + cx, -NEAR_SHIFT), NEAR_SHIFT);
                    let ye = at_most(at_least(fy * y + cy, -NEAR_SHIFT), NEAR_SHIFT);
                    let (left, right) = (
                        shifted_pixel(xe - half_w + 0.5),
                        shifted_pixel(xe + half_w - 0.5),
                    );
                    let (top, bottom) = (
                        shifted_pixel(ye - half_h + 0.5),
                        shifted_pixel(ye + half_h - 0.5),
                    );
                    let (u0, v0) = (left - SHIFT, top - SHIFT);
                    let size = right - left + 1.0;
                    let rows = bottom - top + 1.0;
                    // Drawn where in range, covering a centre and overlapping the image: the
                    // least of the splat's extents and overlaps with the image is positive.
                    let overlap = at_most(
                        at_most(at_most(size, rows), at_most(u0 + size, w_f - u0)),
                        at_most(v0 + rows, h_f - v0),
                    );
                    // (The lanes past the block are not drawn.)
                    let visible =
                        LANE_INDEX[j] < live && z > near_m && z <= max_range_m && overlap > 0.0;
                    let keep = if visible { -1 } else { 0 };
                    width[g][j] = to_i32(size) & keep;
                    bit[g][j] = (1 << (j % 8)) & keep as u32;
                    height[g][j] = to_i32(rows);
                    area[j] += (width[g][j] * height[g][j]) as u32;
                    // The key, as `depth_key` (the depth below 2²⁴, so its truncation is
                    // exact).
                    let steps = at_most(at_least(z * key_scale, 0.0), DEPTH_STEPS as f32);
                    key[g][j] = truncate_below_2_24(steps) << 8 | classes[j] as u32;
                    // The splat's first pixel in integers: worked out in floats it was exact
                    // only below 2²² pixels (the rounding trick), fewer than a 4K image holds.
                    let (row, col) = (to_i32(v0 + margin_f), to_i32(u0 + margin_f));
                    at[g][j] = row.wrapping_mul(pitch).wrapping_add(col) & keep;
                }
            }
            // c. The visible ones, listed without branches (which of them are is random, so
            //    a branch per point would mostly be mispredicted), eight at a time: the mask
            //    of the visible among eight (their bits, set in b, or-ed; a mask built here
            //    from the widths compiled to twice the instructions) picks their offsets
            //    from a table.
            let mut visible_count = 0;
            for (g, eight) in bit.as_flattened()[..lanes].chunks_exact(8).enumerate() {
                let mask = eight.iter().fold(0, |m, &bit| m | bit) as usize;
                let base = (8 * g) as u8;
                let dst = &mut visible[visible_count..visible_count + 8];
                for (d, &pick) in dst.iter_mut().zip(&VISIBLE_AMONG_EIGHT[mask]) {
                    *d = base + pick;
                }
                visible_count += mask.count_ones() as usize;
            }
            drawn += visible_count;
            // (Arrays of a block's 256 lanes indexed by a u8: no bounds checks.)
            let (widths, height) = (lanes_of(&width), lanes_of(&height));
            let (keys_of, at) = (lanes_of(&key), lanes_of(&at));
            // d. Splat them into the z-buffer, nearest winning.
            for &k in &visible[..visible_count] {
                let k = k as usize;
                let size = widths[k] as usize;
                let rows = height[k] as usize;
                let key = keys_of[k];
                let first = at[k] as usize;
                if size <= NARROW && rows <= NARROW {
                    // Small splats (most) as rows of a fixed width, one vector each, the lanes
                    // past the splat keeping their keys (the margin leaves room); most are
                    // one row high.
                    let past = &PAST_SPLAT[size];
                    let splat: [u32; NARROW] = std::array::from_fn(|j| key | past[j]);
                    // (A visible splat has a row at least: the loop tests after each.)
                    let mut start = first;
                    let end = first + rows * pitch_usize;
                    while let Some(dst) = keys[start..].first_chunk_mut::<NARROW>() {
                        *dst = std::array::from_fn(|j| dst[j].min(splat[j]));
                        start += pitch_usize;
                        if start >= end {
                            break;
                        }
                    }
                    continue;
                }
                for row in 0..rows {
                    let start = first + row * pitch_usize;
                    for d in &mut keys[start..start + size] {
                        *d = (*d).min(key);
                    }
                }
            }
        }
    }
    // e. The patches, whole.
    let frame = PatchFrame {
        center: c,
        axes: [ax, ay, az],
        focal: [fx, fy],
        principal: [cx, cy],
        size: [w, h],
        pitch: pitch_usize,
        margin: margin as usize,
        range_m: [near_m, max_range_m],
        key_scale,
    };
    let (mut patches_drawn, mut patch_pixels) = (0, 0);
    for run in runs {
        for patch in &view.patches[run.patches[0] as usize..run.patches[1] as usize] {
            patch_pixels += draw_patch(patch, &frame, keys);
            patches_drawn += 1;
        }
    }
    out.patches_drawn = patches_drawn;
    out.patch_pixels = patch_pixels;
    // f. The classes of the image (the low byte of each key) without the margin, with the
    //    holes between a surface's points closed (see [`fill_holes`]).
    fill_holes(
        keys,
        pitch_usize,
        margin as usize,
        w as usize,
        h as usize,
        &mut out.class,
        &mut out.scratch,
    );
    (out.pitch, out.margin) = (pitch as usize, margin as usize);
    let splat_pixels: u32 = area.iter().sum();
    out.points_drawn = drawn;
    out.splat_pixels = splat_pixels as usize;
}

/// The larger of `v` and `bound`, `bound` where `v` is NaN (one instruction, unlike
/// `f32::max`).
#[inline(always)]
fn at_least(v: f32, bound: f32) -> f32 {
    if v > bound {
        v
    } else {
        bound
    }
}

/// The smaller of `v` and `bound`, `bound` where `v` is NaN.
#[inline(always)]
fn at_most(v: f32, bound: f32) -> f32 {
    if v < bound {
        v
    } else {
        bound
    }
}

/// Each lane's index in its group, as a float.
const LANE_INDEX: [f32; LANES] = {
    let mut index = [0.0; LANES];
    let mut j = 0;
    while j < LANES {
        index[j] = j as f32;
        j += 1;
    }
    index
};

/// A block's lanes as one array.
#[inline(always)]
fn lanes_of<T>(groups: &[[T; LANES]; GROUPS]) -> &[T; BLOCK] {
    match groups.as_flattened().try_into() {
        Ok(lanes) => lanes,
        Err(_) => unreachable!("GROUPS groups of LANES lanes"),
    }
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
pub(crate) const DEPTH_STEPS: u32 = (1 << 24) - 1;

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
