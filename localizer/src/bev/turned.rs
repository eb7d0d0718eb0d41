//! The patch turned to each yaw of a search: every cell's offset from the camera's cell on the
//! grid, and the corner of each block of cells for the coarse levels' bounds.
//!
//! The patch is sorted by class once per search (the scored classes first, in slot order), so
//! every turned copy keeps that order. Its cells are gathered into blocks once per search too,
//! squares of the patch's own frame: turned, a block's cells stay within a box found from the
//! block's centre and extent alone, so a yaw turns one point per block, not its every cell.
//! Turning is done in fixed point (positions in 2⁻¹⁴ of a cell, sines and cosines in 2⁻²⁸),
//! with no float-to-integer conversion per cell.

use std::sync::OnceLock;

use super::count::{sanitize, ScoredClasses, SEARCH_CLASSES};
use super::patch::BevPatch;

/// Fractional bits of a cell position.
const POS_BITS: u32 = 14;
/// Fractional bits of a sine or cosine.
const TRIG_BITS: u32 = 28;

/// A patch's cells sorted by class, in fixed point, with its scored classes and their blocks.
pub(super) struct SortedPatch {
    /// The scored classes (their slots are the first runs).
    pub scored: ScoredClasses,
    /// Cell centres, 2⁻¹⁴ cells: forward, left.
    xy: Vec<[i64; 2]>,
    /// The first and last cell of each row (cells of equal `left`): every corner of the
    /// patch's convex hull is one, so they give its turned extent exactly.
    extremes: Vec<[i64; 2]>,
    /// (class, start, end) of each class's cells; the scored classes' runs first.
    runs: Vec<(u8, usize, usize)>,
    /// The scored classes' cells in blocks, per block size asked for.
    pub blocks: Vec<Blocks>,
}

impl SortedPatch {
    /// The cells of `patch` on a grid of `cell_m`, the classes of `scored` counted, gathered
    /// into blocks of each of `block_sizes` cells (powers of two).
    pub fn new(
        patch: &BevPatch,
        cell_m: f64,
        scored: ScoredClasses,
        block_sizes: &[i32],
    ) -> SortedPatch {
        let mut rank = [usize::MAX; SEARCH_CLASSES as usize];
        for (slot, &(c, _)) in scored.classes.iter().enumerate() {
            rank[c as usize] = slot;
        }
        let mut next = scored.classes.len();
        for cell in &patch.cells {
            let k = sanitize(cell.class) as usize;
            if rank[k] == usize::MAX {
                rank[k] = next;
                next += 1;
            }
        }
        let mut order: Vec<usize> = (0..patch.cells.len()).collect();
        order.sort_by_key(|&i| rank[sanitize(patch.cells[i].class) as usize]);
        let scale = (1u64 << POS_BITS) as f64 / cell_m;
        let mut runs: Vec<(u8, usize, usize)> = Vec::new();
        let mut xy = Vec::with_capacity(order.len());
        for (j, &i) in order.iter().enumerate() {
            let cell = &patch.cells[i];
            let k = sanitize(cell.class);
            match runs.last_mut() {
                Some(run) if run.0 == k => run.2 = j + 1,
                _ => runs.push((k, j, j + 1)),
            }
            xy.push([
                (cell.x_m as f64 * scale).round() as i64,
                (cell.y_m as f64 * scale).round() as i64,
            ]);
        }
        let mut rows: std::collections::BTreeMap<i64, [i64; 2]> = Default::default();
        for &[x, y] in &xy {
            let row = rows.entry(y).or_insert([x, x]);
            *row = [row[0].min(x), row[1].max(x)];
        }
        let extremes = rows
            .into_iter()
            .flat_map(|(y, [a, b])| [[a, y], [b, y]])
            .collect();
        let mut sorted = SortedPatch {
            scored,
            xy,
            extremes,
            runs,
            blocks: Vec::new(),
        };
        sorted.blocks = block_sizes.iter().map(|&b| sorted.gather(b)).collect();
        sorted
    }

    /// The scored classes' cells gathered into squares `size` cells wide of the patch's
    /// frame (from its origin), each with the box of its cells.
    fn gather(&self, size: i32) -> Blocks {
        let mut out = Blocks::default();
        let shift = POS_BITS + size.trailing_zeros();
        let mut boxes: std::collections::BTreeMap<[i64; 2], ([i64; 2], [i64; 2], u32)> =
            Default::default();
        for &(class, start, end) in self.groups() {
            boxes.clear();
            for &[x, y] in &self.xy[start..end] {
                let b = boxes
                    .entry([y >> shift, x >> shift])
                    .or_insert(([x, y], [x, y], 0));
                b.0 = [b.0[0].min(x), b.0[1].min(y)];
                b.1 = [b.1[0].max(x), b.1[1].max(y)];
                b.2 += 1;
            }
            let first = out.counts.len();
            for (min, max, count) in boxes.values() {
                let centre = [(min[0] + max[0]) >> 1, (min[1] + max[1]) >> 1];
                out.centres.push(centre);
                out.halves
                    .push([0, 1].map(|k| (max[k] - centre[k]).max(centre[k] - min[k])));
                out.counts.push(*count);
            }
            out.runs.push((class, first, out.counts.len()));
        }
        out
    }

    /// Cells in the patch.
    pub fn len(&self) -> usize {
        self.xy.len()
    }

    /// (class, start, end) of each scored class's cells, in slot order.
    pub fn groups(&self) -> &[(u8, usize, usize)] {
        &self.runs[..self.scored.classes.len().min(self.runs.len())]
    }

    /// Where the cells of classes not scored begin.
    pub fn scored_end(&self) -> usize {
        self.groups().last().map_or(0, |g| g.2)
    }
}

/// The cells of the scored classes gathered into blocks: squares of the patch's frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Blocks {
    /// Cells in each block.
    pub counts: Vec<u32>,
    /// (class, start, end) of each scored class's blocks, in slot order.
    pub runs: Vec<(u8, usize, usize)>,
    /// Centre of each block's cells, 2⁻¹⁴ cells.
    centres: Vec<[i64; 2]>,
    /// Half the side of the box of each block's cells around its centre, 2⁻¹⁴ cells.
    halves: Vec<[i64; 2]>,
}

/// The patch turned to one yaw.
pub(super) struct Turned {
    pub yaw_rad: f64,
    /// Sine and cosine, 2⁻²⁸.
    trig: [i64; 2],
    /// The grid's width, cells.
    width: usize,
    /// Linear offsets (dy · width + dx) of the cells, in the sorted patch's order: made when
    /// first asked for (most yaws of a search are dropped before their fine levels).
    offsets: OnceLock<Vec<i32>>,
    /// Largest |dx| and |dy|, cells.
    pub reach: [i64; 2],
    /// Lowest dx and dy of a turned cell, cells.
    lo: [i32; 2],
    /// Per block size of the patch, each block's lowest reach: the linear offset
    /// (dy · width + dx) of the corner of a box holding its turned cells; made when first
    /// asked for (most yaws are dropped before the finer levels).
    blocks: Vec<OnceLock<Vec<i32>>>,
}

impl Turned {
    /// `patch` turned to `yaw_rad` on a grid `width` cells wide; its blocks' corners are
    /// made when first asked for, when `blocks`.
    pub fn new(patch: &SortedPatch, yaw_rad: f64, width: usize, blocks: bool) -> Turned {
        let (s, c) = yaw_rad.sin_cos();
        let scale = (1u64 << TRIG_BITS) as f64;
        let trig = [(s * scale).round() as i64, (c * scale).round() as i64];
        // The turned extent (rounding keeps order, so the extreme cells give it).
        let (mut lo, mut hi) = ([i32::MAX; 2], [i32::MIN; 2]);
        for &xy in &patch.extremes {
            let [dx, dy] = turn(trig, xy);
            lo = [lo[0].min(dx), lo[1].min(dy)];
            hi = [hi[0].max(dx), hi[1].max(dy)];
        }
        let reach = if patch.extremes.is_empty() {
            [0, 0]
        } else {
            [0, 1].map(|k| i64::from(lo[k].abs().max(hi[k].abs())))
        };
        let blocks = if blocks { patch.blocks.len() } else { 0 };
        Turned {
            yaw_rad,
            trig,
            width,
            offsets: OnceLock::new(),
            reach,
            lo,
            blocks: (0..blocks).map(|_| OnceLock::new()).collect(),
        }
    }

    /// Block sizes with corners.
    pub fn block_levels(&self) -> usize {
        self.blocks.len()
    }

    /// The corners of the blocks of size index `level` of `patch` (see `blocks`).
    pub fn corners(&self, patch: &SortedPatch, level: usize) -> &[i32] {
        self.blocks[level].get_or_init(|| {
            // Each block's corner: its centre turned, less how far its box reaches when
            // turned (never below the patch's own lowest cell).
            let (trig, lo, width) = (self.trig, self.lo, self.width as i32);
            let (sa, ca) = (trig[0].abs(), trig[1].abs());
            let b = &patch.blocks[level];
            b.centres
                .iter()
                .zip(&b.halves)
                .map(|(&[x, y], &[hx, hy])| {
                    let reach = [hx * ca + hy * sa, hx * sa + hy * ca];
                    let turned = [trig[1] * x - trig[0] * y, trig[0] * x + trig[1] * y];
                    let [dx, dy] = [0, 1]
                        .map(|k| (((turned[k] - reach[k] + HALF) >> SHIFT) as i32).max(lo[k]));
                    dy * width + dx
                })
                .collect()
        })
    }

    /// The cells' linear offsets (dy · width + dx), in the sorted patch's order.
    pub fn offsets(&self, patch: &SortedPatch) -> &[i32] {
        self.offsets.get_or_init(|| {
            let w = self.width as i32;
            patch
                .xy
                .iter()
                .map(|&xy| {
                    let [dx, dy] = turn(self.trig, xy);
                    dy * w + dx
                })
                .collect()
        })
    }
}

/// A cell centre (2⁻¹⁴ cells) turned by `[sin, cos]` (2⁻²⁸), rounded to a cell (halves up).
#[inline]
fn turn([s, c]: [i64; 2], [x, y]: [i64; 2]) -> [i32; 2] {
    [
        ((c * x - s * y + HALF) >> SHIFT) as i32,
        ((s * x + c * y + HALF) >> SHIFT) as i32,
    ]
}

/// Fractional bits of a turned position (2⁻⁴² cells).
const SHIFT: u32 = POS_BITS + TRIG_BITS;
/// Half a cell in turned positions: rounding halves up.
const HALF: i64 = 1 << (SHIFT - 1);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bev::patch::PatchCell;

    #[test]
    fn every_cell_of_a_block_lands_within_its_corner_s_reach() {
        // A wedge of cells of three classes, some off the cell centres.
        let mut cells = Vec::new();
        for i in 0..120 {
            for j in -60..60i32 {
                if j.unsigned_abs() as i32 > i {
                    continue;
                }
                let class = 1 + ((i / 7 + j.rem_euclid(5)) % 3) as u8;
                let jitter = ((i * 31 + j * 17).rem_euclid(9) as f32 - 4.0) * 0.004;
                cells.push(PatchCell {
                    x_m: i as f32 * 0.1 + jitter,
                    y_m: j as f32 * 0.1 - jitter,
                    class,
                });
            }
        }
        let patch = BevPatch { cell_m: 0.1, cells };
        let counts: Vec<(u8, usize)> = (1..=3u8)
            .map(|c| (c, patch.cells.iter().filter(|p| p.class == c).count()))
            .collect();
        let sizes = [2, 4, 8, 16, 32];
        let sorted = SortedPatch::new(&patch, 0.1, ScoredClasses::new(counts), &sizes);
        let width = 1000i32;
        for yaw_deg in (0..360).step_by(7) {
            let t = Turned::new(
                &sorted,
                f64::from(yaw_deg).to_radians(),
                width as usize,
                true,
            );
            for (level, &b) in sizes.iter().enumerate() {
                let reach = (0..).find(|k: &i32| k * k >= 2 * b * b).unwrap_or(2 * b);
                let shift = POS_BITS + b.trailing_zeros();
                for (g, &(_, start, end)) in sorted.groups().iter().enumerate() {
                    // The run's blocks, in the order they were gathered (by key).
                    let mut keys: Vec<[i64; 2]> = sorted.xy[start..end]
                        .iter()
                        .map(|&[x, y]| [y >> shift, x >> shift])
                        .collect();
                    keys.sort_unstable();
                    keys.dedup();
                    let run = sorted.blocks[level].runs[g];
                    assert_eq!(run.2 - run.1, keys.len());
                    for &[x, y] in &sorted.xy[start..end] {
                        let Ok(k) = keys.binary_search(&[y >> shift, x >> shift]) else {
                            panic!("a cell outside every block of its class");
                        };
                        let off = t.corners(&sorted, level)[run.1 + k];
                        let dy = (off + width / 2).div_euclid(width);
                        let dx = off - dy * width;
                        let [cx, cy] = turn(t.trig, [x, y]);
                        assert!(
                            (0..=reach).contains(&(cx - dx)) && (0..=reach).contains(&(cy - dy)),
                            "yaw {yaw_deg}°, blocks of {b}: cell at ({cx}, {cy}), corner ({dx}, {dy})"
                        );
                    }
                }
            }
        }
    }
}
