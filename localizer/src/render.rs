//! Rendering a label image of the map as one particle's camera would see it: cull the chunks
//! outside the frustum, pick each chunk's level of detail by its distance, project its points
//! and splat them into a z-buffer, nearest point winning. Splats grow as points come closer
//! (a point covers its spacing), so surfaces stay closed and near ones hide far ones. A splat
//! covers the pixels whose centres lie in the point's footprint (as rays through the pixel
//! centres would see it), and a point on the ground has a footprint foreshortened as the
//! ground is: splats neither widen what they draw nor bleed the ground up over what stands
//! behind it, which would pull the best score away from the true pose.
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
    /// Class per pixel (`ClassId::UNLABELED` where empty), row by row, the holes between a
    /// surface's points closed ([`fill_holes`]).
    pub class: Vec<u8>,
    /// Points projected by the last rendering.
    pub points_drawn: usize,
    /// Pixels their splats covered (with overdraw), last rendering.
    pub splat_pixels: usize,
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
}

impl Default for RenderConfig {
    /// 0.3 m to 40 m; splats up to 9 px wide, 1.2 point spacings; the coarsest level whose
    /// spacing is at most a pixel, up to 4 times coarser on foreshortened ground.
    fn default() -> Self {
        RenderConfig {
            near_m: 0.3,
            max_range_m: 40.0,
            max_splat_px: 4,
            splat_factor: 1.2,
            lod_pixels: 1.0,
            flat_stretch: 4.0,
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
    let (mut drawn, mut splat_pixels) = (0, 0);
    let (mut depth, mut image_x, mut image_y) = ([0f32; BLOCK], [0f32; BLOCK], [0f32; BLOCK]);
    let mut tall = [0f32; BLOCK];
    let mut inverse = [0f32; BLOCK];
    let (mut at, mut width, mut height) = ([0i32; BLOCK], [0i32; BLOCK], [0i32; BLOCK]);
    let mut steps = [0u32; BLOCK];
    // (Room for the eight lanes written past the last visible point.)
    let mut visible = [0u16; BLOCK + 8];
    for run in runs {
        let size_scale = cfg.splat_factor * run.spacing_m * fx;
        for block_start in (run.start as usize..run.end as usize).step_by(BLOCK) {
            let block = block_start..(block_start + BLOCK).min(run.end as usize);
            let n = block.len();
            let (xs, ys, zs) = (
                &view.x[block.clone()],
                &view.y[block.clone()],
                &view.z[block.clone()],
            );
            let flat = &view.flat[block.clone()];
            // a. Project a block of points without branches (so it vectorizes). A point on the
            //    ground is seen foreshortened by the sine of the ray's depression (at most the
            //    camera's height over it by the depth): `tall` is its splat's height over its
            //    width (1 for other points). The depth's inverse is kept for the splats.
            for k in 0..n {
                let rel = [xs[k] - c[0], ys[k] - c[1], zs[k] - c[2]];
                depth[k] = dot(&az, &rel);
                let inv_z = 1.0 / depth[k];
                inverse[k] = inv_z;
                image_x[k] = dot(&ax, &rel) * inv_z;
                image_y[k] = dot(&ay, &rel) * inv_z;
                let sine = (-rel[2] * inv_z).clamp(0.0, 1.0);
                tall[k] = 1.0 - flat[k] as f32 * (1.0 - sine);
            }
            if distorted {
                for k in 0..n {
                    (image_x[k], image_y[k]) = distort_f32(&distortion, image_x[k], image_y[k]);
                }
            }
            // b. Each point's splat: the pixels whose centres lie within its footprint, a
            //    square `splat_factor` point spacings wide (`tall` times as high) centred on
            //    the point; none when it is out of range, off the image, or covers no centre
            //    (a point smaller than a pixel is seen only where it lies on a centre, as a
            //    ray through the centre would see it).
            let (block_widths, height, at) = (&mut width, &mut height[..n], &mut at[..n]);
            let width = &mut block_widths[..n];
            let (zs, steps, tall) = (&depth[..n], &mut steps[..n], &tall[..n]);
            let (xs, ys, inverse) = (&image_x[..n], &image_y[..n], &inverse[..n]);
            for k in 0..n {
                let (z, x, y) = (zs[k], xs[k], ys[k]);
                // (In floats, so that it vectorizes; every value is an integer below 2²¹,
                // exact in an f32.)
                let size_px = size_scale * inverse[k];
                let half_w = 0.5 * size_px.min(max_size_f);
                let half_h = half_w * tall[k];
                // The centre's pixel coordinates kept within ±2²⁰ (less a margin) once, so
                // that its edges need no clamp: a point beyond is off any image either way.
                let xe = (fx * x + cx).clamp(-NEAR_SHIFT, NEAR_SHIFT);
                let ye = (fy * y + cy).clamp(-NEAR_SHIFT, NEAR_SHIFT);
                let (left, right) = (
                    shifted_pixel(xe - half_w + 0.5),
                    shifted_pixel(xe + half_w - 0.5),
                );
                let (top, bottom) = (
                    shifted_pixel(ye - half_h + 0.5),
                    shifted_pixel(ye + half_h - 0.5),
                );
                let (u0, v0) = (left - SHIFT, top - SHIFT);
                let size = (right - left + 1.0).max(0.0);
                let rows = (bottom - top + 1.0).max(0.0);
                let visible = (z > near_m)
                    & (z <= max_range_m)
                    & (size > 0.0)
                    & (rows > 0.0)
                    & (u0 + size > 0.0)
                    & (u0 < w_f)
                    & (v0 + rows > 0.0)
                    & (v0 < h_f);
                width[k] = if visible { to_i32(size) } else { 0 };
                height[k] = to_i32(rows);
                // The depth part of the key (as `depth_key`; below 2²⁴, so the truncation is
                // exact).
                steps[k] = truncate_below_2_24((z * key_scale).max(0.0).min(DEPTH_STEPS as f32));
                // The splat's first pixel in integers: worked out in floats it was exact only
                // below 2²² pixels (the rounding trick), fewer than a 4K image holds.
                at[k] = if visible {
                    let (row, col) = (to_i32(v0 + margin_f), to_i32(u0 + margin_f));
                    row.wrapping_mul(pitch).wrapping_add(col)
                } else {
                    0
                };
            }
            // c. The visible ones, listed without branches (which of them are is random, so
            //    a branch per point would mostly be mispredicted), eight at a time: the
            //    mask of the visible among eight picks their offsets from a table.
            let padded = n.next_multiple_of(8);
            block_widths[n..padded].fill(0);
            let mut visible_count = 0;
            for (g, eight) in block_widths[..padded].chunks_exact(8).enumerate() {
                let mask = eight
                    .iter()
                    .enumerate()
                    .fold(0, |m, (j, &size)| m | usize::from(size != 0) << j);
                let base = (8 * g) as u16;
                let dst = &mut visible[visible_count..visible_count + 8];
                for (d, &pick) in dst.iter_mut().zip(&VISIBLE_AMONG_EIGHT[mask]) {
                    *d = base + pick as u16;
                }
                visible_count += mask.count_ones() as usize;
            }
            // d. Splat them into the z-buffer, nearest winning.
            let classes = &view.class[block];
            for &k in &visible[..visible_count] {
                let k = k as usize;
                let size = block_widths[k] as usize;
                let rows = height[k] as usize;
                drawn += 1;
                let key = steps[k] << 8 | classes[k] as u32;
                let first = at[k] as usize;
                splat_pixels += size * rows;
                if size <= NARROW && rows <= NARROW {
                    // Small splats (most) as rows of a fixed width, one vector each, the lanes
                    // past the splat keeping their keys (the margin leaves room); most are
                    // one row high.
                    let past = &PAST_SPLAT[size];
                    for row in 0..rows {
                        let start = first + row * pitch_usize;
                        let dst = &mut keys[start..start + NARROW];
                        let old: [u32; NARROW] = (&*dst).try_into().unwrap_or_default();
                        let new: [u32; NARROW] = std::array::from_fn(|j| old[j].min(key | past[j]));
                        dst.copy_from_slice(&new);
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
    // e. The classes of the image (the low byte of each key) without the margin, with the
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
    out.points_drawn = drawn;
    out.splat_pixels = splat_pixels;
}

/// The classes of the `w × h` image held in `keys` (rows `pitch` apart, behind a margin of
/// `margin` pixels; `u32::MAX` where empty) into `class`. A splat covers only the pixel
/// centres in its point's footprint, so a surface sampled unevenly leaves empty pixels between
/// its points, a fifth of them or more, and fewer where its points lie closer together: an
/// image that holes more at one pose than at another would pull the best score towards the
/// poses that draw denser. So an empty pixel whose neighbours on two opposite sides (left and
/// right, above and below, or either diagonal) are drawn takes the class of its nearest
/// neighbour (smallest key): the holes close, and a silhouette, with drawn neighbours on one
/// side only, does not grow. This runs twice, the second time on the first one's image, so
/// that holes two pixels wide close too (the mean mIoU at the true pose over 100 simulated
/// frames rose from 0.605 to 0.609, and a few more frames localized within 30 cm). Neighbours outside the image count as empty, as
/// on the GPU (the ring of pixels around the image is cleared for it: `margin` must be at
/// least 1). `scratch` holds the passes' images.
#[inline(always)]
fn fill_holes(
    keys: &mut [u32],
    pitch: usize,
    margin: usize,
    w: usize,
    h: usize,
    class: &mut Vec<u8>,
    scratch: &mut FillScratch,
) {
    const EMPTY: u32 = u32::MAX;
    // The ring around the image, empty.
    let first = margin * pitch + margin;
    for v in [margin - 1, margin + h] {
        let row = v * pitch + margin - 1;
        keys[row..row + w + 2].fill(EMPTY);
    }
    for v in 0..h {
        keys[first + v * pitch - 1] = EMPTY;
        keys[first + v * pitch + w] = EMPTY;
    }
    // The passes write the image's pixels only: the ring around it stays empty from when the
    // buffers were laid out.
    let layout = [keys.len(), pitch, first];
    if scratch.layout != layout {
        scratch.once.clear();
        scratch.once.resize(keys.len(), EMPTY);
        scratch.layout = layout;
    }
    // The second pass writes the classes (the low byte of each key) straight away.
    let once = &mut scratch.once;
    fill_pass(keys, once, (first, pitch), first, pitch, w, h, |k| k);
    class.clear();
    class.resize(w * h, ClassId::UNLABELED.0);
    let unlabeled = ClassId::UNLABELED.0;
    let to_class = |k: u32| if k == EMPTY { unlabeled } else { k as u8 };
    fill_pass(once, class, (0, w), first, pitch, w, h, to_class);
}

/// The image of [`fill_holes`]' first pass, reused between renderings.
#[derive(Debug, Clone, Default)]
struct FillScratch {
    /// Laid out as the z-buffer.
    once: Vec<u32>,
    /// The z-buffer's length, pitch and first pixel they are laid out for.
    layout: [usize; 3],
}

/// One pass of [`fill_holes`]: the image of `from` (its first pixel at `first`, rows `pitch`
/// apart, an empty ring around it) into `to` (its first pixel and row pitch `to_at`), holes
/// between opposite drawn neighbours closed, each key written as `convert` makes it.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fill_pass<T>(
    from: &[u32],
    to: &mut [T],
    to_at: (usize, usize),
    first: usize,
    pitch: usize,
    w: usize,
    h: usize,
    convert: impl Fn(u32) -> T,
) {
    const EMPTY: u32 = u32::MAX;
    for v in 0..h {
        // The row and the rows above and below it, each from one pixel left of the image to
        // one right of it.
        let at = |dv: usize| {
            let start = first + (v + dv) * pitch - pitch - 1;
            &from[start..start + w + 2]
        };
        let (above, row, below) = (at(0), at(1), at(2));
        let (l, c, r) = (&row[..w], &row[1..w + 1], &row[2..]);
        let (ul, u, ur) = (&above[..w], &above[1..w + 1], &above[2..]);
        let (dl, d, dr) = (&below[..w], &below[1..w + 1], &below[2..]);
        let out = &mut to[to_at.0 + v * to_at.1..to_at.0 + v * to_at.1 + w];
        // A hole is filled where both pixels of one of the four opposite pairs are drawn:
        // where the smaller of the pairs' larger keys is not empty (empty is the largest).
        for i in 0..w {
            let pairs = [(l[i], r[i]), (u[i], d[i]), (ul[i], dr[i]), (ur[i], dl[i])];
            let nearest = pairs.iter().fold(EMPTY, |m, &(a, b)| m.min(a.min(b)));
            let both = pairs.iter().fold(EMPTY, |m, &(a, b)| m.min(a.max(b)));
            let filled = if both == EMPTY { EMPTY } else { nearest };
            out[i] = convert(if c[i] == EMPTY { filled } else { c[i] });
        }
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

/// Splats at most this wide are drawn as fixed-width rows.
const NARROW: usize = 4;

/// Per splat width up to [`NARROW`], the bits that leave a row's lanes past the splat as they
/// are (all ones, so the key's minimum with a lane keeps the lane).
const PAST_SPLAT: [[u32; NARROW]; NARROW + 1] = {
    let mut past = [[0; NARROW]; NARROW + 1];
    let mut size = 0;
    while size <= NARROW {
        let mut j = size;
        while j < NARROW {
            past[size][j] = u32::MAX;
            j += 1;
        }
        size += 1;
    }
    past
};

/// Per mask of eight lanes, the lanes set in it in order (the rest 0).
const VISIBLE_AMONG_EIGHT: [[u8; 8]; 256] = {
    let mut picks = [[0; 8]; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut lane, mut count) = (0, 0);
        while lane < 8 {
            if mask >> lane & 1 == 1 {
                picks[mask][count] = lane as u8;
                count += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    picks
};

/// Points projected per block (whole eights, for the visible list).
const BLOCK: usize = 256;
const _: () = assert!(BLOCK.is_multiple_of(8));

/// Adding this rounds an f32 below 2²² in magnitude to the nearest integer (ties to even):
/// 1.5 · 2²³, whose bit pattern has no fraction bits left.
const ROUNDER: f32 = 12_582_912.0;

/// The bit pattern of [`ROUNDER`].
const ROUNDER_BITS: i32 = 0x4B40_0000;

/// The shift of [`shifted_pixel`], 2²⁰.
const SHIFT: f32 = 1_048_576.0;

/// How far from 0 a splat's centre is kept, pixels: [`SHIFT`] less 16, so that the edges of
/// splats up to 31 pixels wide stay within ±[`SHIFT`]. (An edge beyond belongs to a splat
/// far off any image, which is not drawn whatever its edges.)
const NEAR_SHIFT: f32 = SHIFT - 16.0;

/// The pixel of image coordinate `x` (pixel edges at integers, |x| ≤ 2²⁰), plus [`SHIFT`]:
/// ⌊x + 2²⁰⌋ in f32, which snaps x to 1/8 pixel first, exactly as the GPU backend computes it.
/// (`floor` is one instruction with SSE4.1 and later, which every copy that `pulp` dispatches
/// to has; emulating it with adds and compares took 18% of each rendering.)
#[inline]
fn shifted_pixel(x: f32) -> f32 {
    (x + SHIFT).floor()
}

/// `x as u32` for 0 ≤ x < 2²⁴, from the float's bits: the mantissa with its leading one,
/// shifted right by what the exponent leaves of it (a saturating cast runs lane by lane: with
/// the row-by-row splats below, the change took 12–14% off each particle's time).
#[inline]
fn truncate_below_2_24(x: f32) -> u32 {
    let bits = x.to_bits();
    let shift = (150 - (bits >> 23) as i32).clamp(0, 31) as u32;
    ((bits & 0x7F_FFFF) | 0x80_0000).wrapping_shr(shift)
}

/// An integral f32 below 2²¹ in magnitude as an i32, without a saturating cast.
#[inline]
fn to_i32(integral: f32) -> i32 {
    (integral + ROUNDER).to_bits() as i32 - ROUNDER_BITS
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
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::scoring_view::labelled_cloud;
    use nalgebra::{Translation3, UnitQuaternion};
    use priormap_formats::PointCloud;

    /// The classes [`fill_holes`] makes of `keys` (rows `pitch` apart behind `margin`).
    fn filled(keys: &mut [u32], pitch: usize, margin: usize, w: usize, h: usize) -> Vec<u8> {
        let mut class = Vec::new();
        fill_holes(
            keys,
            pitch,
            margin,
            w,
            h,
            &mut class,
            &mut Default::default(),
        );
        class
    }

    /// A rendering of `points` (x, y, z, class) seen from the origin looking along +z.
    fn image_of(points: &[([f32; 3], u8)]) -> Vec<u8> {
        let cloud = labelled_cloud(
            points.iter().map(|p| p.0).collect(),
            points.iter().map(|p| p.1 as u32).collect(),
        );
        let view = ScoringView::new(&cloud, &crate::scoring_view::ViewConfig::default());
        let camera = Camera::pinhole(32, 24, 100.0, 100.0, 15.5, 11.5);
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
    fn a_4k_image_draws_each_point_where_it_projects() {
        // A pole 1 px wide (2 mm points at 5 m, 2000 px focal length) down the lower right
        // of a 3840 × 2160 image, where pixel indices pass 2²² (4.2 million).
        let pole = ClassId::POLE.0;
        let cloud = labelled_cloud(
            (0..745)
                .map(|k| [2.702, 1.2 + k as f32 * 0.002, 5.0])
                .collect(),
            vec![pole as u32; 745],
        );
        let fine = crate::scoring_view::ViewConfig {
            base_spacing_m: 0.002,
            ..Default::default()
        };
        let view = ScoringView::new(&cloud, &fine);
        let camera = Camera::pinhole(3840, 2160, 2000.0, 2000.0, 1919.5, 1079.5);
        let mut out = RenderBuffers::default();
        let cfg = RenderConfig::default();
        render(&view, &camera, &Isometry3::identity(), &cfg, &mut out);
        let drawn: Vec<(usize, usize)> = (0..out.class.len())
            .filter(|&i| out.class[i] == pole)
            .map(|i| (i % 3840, i / 3840))
            .collect();
        // u = 2000 · 2.702 / 5 + 1919.5 = 3000.3; rows 1559.5 to 2155.
        assert!(drawn.len() > 500, "{} pixels drawn", drawn.len());
        assert!(drawn.iter().any(|&(_, v)| v > 2100));
        assert!(drawn.iter().all(|&(u, _)| u == 3000), "{drawn:?}");
    }

    /// A street-like cloud of `n` points (seeded): ground of three flat classes, walls and
    /// poles, 0.5–45 m ahead of the origin along +z (the optical axis), y down.
    fn scattered_cloud(n: usize, seed: u64) -> PointCloud {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut next = move || rng.random::<f32>();
        let (mut xyz, mut ids) = (Vec::new(), Vec::new());
        for i in 0..n {
            let (x, z) = (next() * 40.0 - 20.0, next() * 45.0 + 0.5);
            let (p, class) = match i % 4 {
                // Ground 1.6 m below the camera, a curb step on the right.
                0 | 1 => {
                    let class = [ClassId::ROAD, ClassId::SIDEWALK, ClassId::CROSSWALK][i % 3];
                    ([x, if x > 4.0 { 1.45 } else { 1.6 }, z], class)
                }
                2 => (
                    [8.0 + next() * 0.2, next() * 9.0 - 7.4, z],
                    ClassId::BUILDING,
                ),
                _ => (
                    [-3.0 + next() * 0.1, next() * 5.0 - 3.4, 6.0 + next() * 0.1],
                    ClassId::POLE,
                ),
            };
            xyz.push(p);
            ids.push(class.0 as u32);
        }
        labelled_cloud(xyz, ids)
    }

    /// The z-buffer of the chunks `runs` of `view` drawn one point at a time in plain scalar
    /// arithmetic, as the renderer is specified: each point's splat the pixel centres in its
    /// footprint, the smallest key winning (holes not filled; `u32::MAX` where empty).
    fn plain_zbuffer(
        view: &ScoringView,
        camera: &Camera,
        map_from_camera: &Isometry3<f64>,
        cfg: &RenderConfig,
        runs: &[Draw],
    ) -> Vec<u32> {
        let (w, h) = (camera.width as i64, camera.height as i64);
        let mut keys = vec![u32::MAX; (w * h) as usize];
        let center = map_from_camera.translation.vector - Vector3::from(view.origin);
        let c = [center.x as f32, center.y as f32, center.z as f32];
        let r = map_from_camera.rotation.to_rotation_matrix();
        let axis = |k: usize| [0, 1, 2].map(|i| r.matrix()[(i, k)] as f32);
        let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let (fx, fy) = (camera.fx as f32, camera.fy as f32);
        let (cx, cy) = (camera.cx as f32 + 0.5, camera.cy as f32 + 0.5);
        let distortion = camera.distortion.map(|d| d as f32);
        let pixel = |x: f32| (x.clamp(-SHIFT, SHIFT) + SHIFT).floor() - SHIFT;
        let max_size = (2 * cfg.max_splat_px + 1) as f32;
        for run in runs {
            for i in run.start as usize..run.end as usize {
                let rel = [view.x[i] - c[0], view.y[i] - c[1], view.z[i] - c[2]];
                let z = dot(axis(2), rel);
                let inv_z = 1.0 / z;
                let (mut x, mut y) = (dot(axis(0), rel) * inv_z, dot(axis(1), rel) * inv_z);
                if camera.is_distorted() {
                    (x, y) = distort_f32(&distortion, x, y);
                }
                let sine = (-rel[2] * inv_z).clamp(0.0, 1.0);
                let tall = 1.0 - view.flat[i] as f32 * (1.0 - sine);
                let half_w = 0.5 * (cfg.splat_factor * run.spacing_m * fx * inv_z).min(max_size);
                let half_h = half_w * tall;
                let (xe, ye) = (fx * x + cx, fy * y + cy);
                let (u0, v0) = (pixel(xe - half_w + 0.5), pixel(ye - half_h + 0.5));
                let (u1, v1) = (pixel(xe + half_w - 0.5), pixel(ye + half_h - 0.5));
                if !(z > cfg.near_m && z <= cfg.max_range_m) {
                    continue;
                }
                let key = depth_key(z, view.class[i], key_scale(cfg));
                for v in (v0 as i64).max(0)..=(v1 as i64).min(h - 1) {
                    for u in (u0 as i64).max(0)..=(u1 as i64).min(w - 1) {
                        let k = &mut keys[(v * w + u) as usize];
                        *k = (*k).min(key);
                    }
                }
            }
        }
        keys
    }

    #[test]
    fn the_splats_are_those_drawn_one_point_at_a_time() {
        let view = ScoringView::new(
            &scattered_cloud(40_000, 7),
            &crate::scoring_view::ViewConfig::default(),
        );
        let cfg = RenderConfig::default();
        let pinhole = Camera::pinhole(106, 60, 53.0, 53.0, 52.5, 29.5);
        let distorted = Camera {
            distortion: [-0.1, 0.02, 0.001, -0.002, 0.0],
            ..Camera::pinhole(212, 120, 106.0, 106.0, 105.5, 59.5)
        };
        let mut out = RenderBuffers::default();
        let mut drawn = 0;
        for (k, camera) in [pinhole, distorted].iter().cycle().take(12).enumerate() {
            // Poses turned and shifted about the origin, some seeing the curb and the poles
            // close up, some mostly the far ground.
            let turn = UnitQuaternion::from_euler_angles(
                0.05 * (k % 3) as f64,
                0.4 * k as f64 - 2.0,
                0.02 * k as f64,
            );
            let pose = Isometry3::from_parts(
                Translation3::new(0.7 * k as f64 - 4.0, 0.1 * (k % 2) as f64, 0.5 * k as f64),
                turn,
            );
            render(&view, camera, &pose, &cfg, &mut out);
            let expected = plain_zbuffer(&view, camera, &pose, &cfg, &out.runs);
            assert_eq!(out.depth_keys(), expected, "pose {k}");
            drawn += out.points_drawn;
        }
        assert!(drawn > 10_000, "{drawn} points drawn");
    }

    #[test]
    fn holes_close_as_the_rule_says_on_random_images() {
        // Sparse images of random keys: an empty pixel takes its nearest neighbour's key
        // where both pixels of an opposite pair (left and right, above and below, either
        // diagonal) are drawn, twice over.
        let (w, h, margin) = (37usize, 23usize, 2usize);
        let pitch = w + 2 * margin;
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut next = move || rng.random::<u32>();
        let once = |image: &[u32]| -> Vec<u32> {
            let at = |u: i64, v: i64| {
                let inside = (0..w as i64).contains(&u) && (0..h as i64).contains(&v);
                if inside {
                    image[v as usize * w + u as usize]
                } else {
                    u32::MAX
                }
            };
            let mut out = image.to_vec();
            for v in 0..h as i64 {
                for u in 0..w as i64 {
                    if at(u, v) != u32::MAX {
                        continue;
                    }
                    let pairs = [
                        ((-1, 0), (1, 0)),
                        ((0, -1), (0, 1)),
                        ((-1, -1), (1, 1)),
                        ((1, -1), (-1, 1)),
                    ];
                    let between = pairs.iter().any(|&((a, b), (c, d))| {
                        at(u + a, v + b) != u32::MAX && at(u + c, v + d) != u32::MAX
                    });
                    if between {
                        let nearest = pairs
                            .iter()
                            .flat_map(|&((a, b), (c, d))| [at(u + a, v + b), at(u + c, v + d)])
                            .min()
                            .unwrap_or(u32::MAX);
                        out[v as usize * w + u as usize] = nearest;
                    }
                }
            }
            out
        };
        for density in [0.2, 0.5, 0.8] {
            let image: Vec<u32> = (0..w * h)
                .map(|_| {
                    let r = next();
                    if (r % 1000) as f64 / 1000.0 < density {
                        (r >> 10) << 8 | r & 0xFF
                    } else {
                        u32::MAX
                    }
                })
                .collect();
            let mut keys = vec![next(); pitch * (h + 2 * margin)];
            for v in 0..h {
                let row = (v + margin) * pitch + margin;
                keys[row..row + w].copy_from_slice(&image[v * w..(v + 1) * w]);
            }
            let class = filled(&mut keys, pitch, margin, w, h);
            let expected: Vec<u8> = once(&once(&image))
                .iter()
                .map(|&k| {
                    if k == u32::MAX {
                        ClassId::UNLABELED.0
                    } else {
                        k as u8
                    }
                })
                .collect();
            assert_eq!(class, expected, "density {density}");
        }
    }

    #[test]
    fn truncation_from_the_bits_is_the_cast() {
        let edges = [
            0.0,
            0.25,
            0.5,
            0.999_999,
            1.0,
            1.5,
            2.0,
            3.75,
            255.5,
            8_388_607.5,
        ];
        let top = [8_388_608.0, 8_388_609.0, 16_777_214.0, 16_777_215.0];
        let sweep = (0..100_000).map(|i| (i as f32 * 167.77).powf(1.3) % 16_777_215.0);
        for x in edges.into_iter().chain(top).chain(sweep) {
            assert_eq!(truncate_below_2_24(x), x as u32, "{x}");
        }
    }

    #[test]
    fn holes_between_drawn_pixels_close_and_silhouettes_do_not_grow() {
        // A 5 × 3 image behind a margin of 1: its middle row drawn but for the third pixel
        // (between a far class 3 and a near class 4) and the last one (at the image's edge).
        let (w, h, margin, pitch) = (5, 3, 1, 7);
        let mut keys = vec![u32::MAX; pitch * (h + 2 * margin)];
        let row = (1 + margin) * pitch + margin;
        keys[row] = 10 << 8 | 3;
        keys[row + 1] = 10 << 8 | 3;
        keys[row + 3] = 5 << 8 | 4;
        // Splat data in the margin beside the last pixel does not count: outside is empty.
        keys[row + 5] = 5 << 8 | 4;
        let class = filled(&mut keys, pitch, margin, w, h);
        let e = ClassId::UNLABELED.0;
        assert_eq!(
            class,
            [[e; 5], [3, 3, 4, 4, e], [e; 5]].concat(),
            "the hole takes the nearer neighbour's class; nothing grows past an edge"
        );
    }

    #[test]
    fn the_image_does_not_depend_on_the_order_points_are_drawn_in() {
        let (building, curb, pole) = (ClassId::BUILDING.0, ClassId::CURB.0, ClassId::POLE.0);
        // Two points at the same depth whose splats (12 cm, 2.4 px wide) overlap on the
        // centre pixel (the lower class wins there either way), and a nearer one beside them
        // that hides part of a farther one.
        let points = [
            ([-0.02, 0.0, 5.0], curb),
            ([0.03, 0.0, 5.0], building),
            ([0.3, 0.0, 4.0], pole),
            ([0.34, 0.0, 6.0], building),
        ];
        let forward = image_of(&points);
        let mut reversed = points;
        reversed.reverse();
        assert_eq!(forward, image_of(&reversed));
        let centre = 12 * 32 + 16;
        assert_eq!(forward[centre], building.min(curb));
        assert_eq!(
            forward[12 * 32 + 22],
            pole,
            "the nearer point hides the farther"
        );
        assert!(forward.contains(&pole));
    }
}
