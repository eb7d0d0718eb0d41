//! The patch turned to each yaw of a search: every cell's offset from the camera's cell on the
//! grid, and the cells gathered into blocks for the coarse levels' bounds.
//!
//! The patch is sorted by class once per search (the scored classes first, in slot order), so
//! every turned copy keeps that order. Turning is done in fixed point (positions in 2⁻¹⁴ of a
//! cell, sines and cosines in 2⁻²⁸), with no float-to-integer conversion per cell.

use std::sync::OnceLock;

use super::count::{sanitize, ScoredClasses, SEARCH_CLASSES};
use super::patch::BevPatch;

/// Fractional bits of a cell position.
const POS_BITS: u32 = 14;
/// Fractional bits of a sine or cosine.
const TRIG_BITS: u32 = 28;

/// A patch's cells sorted by class, in fixed point, with its scored classes.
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
}

impl SortedPatch {
    /// The cells of `patch` on a grid of `cell_m`, the classes of `scored` counted.
    pub fn new(patch: &BevPatch, cell_m: f64, scored: ScoredClasses) -> SortedPatch {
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
        SortedPatch {
            scored,
            xy,
            extremes,
            runs,
        }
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

/// The cells of the scored classes gathered into square blocks, aligned to the patch's
/// lowest offsets (so a block's corner lies on the grid wherever its cells do).
#[derive(Debug, Clone, Default, PartialEq)]
pub(super) struct Blocks {
    /// Linear offset (dy · width + dx) of each block's corner.
    pub offsets: Vec<i32>,
    /// Cells in each block.
    pub counts: Vec<u32>,
    /// (class, start, end) of each scored class's blocks, in slot order.
    pub runs: Vec<(u8, usize, usize)>,
    /// Corner (dx, dy) of each block, cells.
    corners: Vec<[i32; 2]>,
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
    /// Per block size asked for, its blocks.
    pub blocks: Vec<Blocks>,
}

impl Turned {
    /// `patch` turned to `yaw_rad` on a grid `width` cells wide, with blocks of each of
    /// `block_sizes` (cells; powers of two, each twice the one before).
    pub fn new(patch: &SortedPatch, yaw_rad: f64, width: usize, block_sizes: &[i32]) -> Turned {
        let (s, c) = yaw_rad.sin_cos();
        let scale = (1u64 << TRIG_BITS) as f64;
        let trig = [(s * scale).round() as i64, (c * scale).round() as i64];
        // 1. The turned extent (rounding keeps order, so the extreme cells give it).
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
        // 2. The blocks of the scored classes, each size gathered from the one below.
        let mut blocks: Vec<Blocks> = Vec::new();
        let mut scratch = Scratch::default();
        for &size in block_sizes {
            let mut out = Blocks::default();
            match blocks.last() {
                None => {
                    for &(k, start, end) in patch.groups() {
                        let items = patch.xy[start..end].iter().map(|&xy| (turn(trig, xy), 1));
                        scratch.gather(items, k, size, [lo, hi], &mut out);
                    }
                }
                Some(below) => {
                    for &(k, start, end) in &below.runs {
                        let items = (start..end).map(|i| (below.corners[i], below.counts[i]));
                        scratch.gather(items, k, size, [lo, hi], &mut out);
                    }
                }
            }
            out.offsets = out
                .corners
                .iter()
                .map(|&[x, y]| y * width as i32 + x)
                .collect();
            blocks.push(out);
        }
        Turned {
            yaw_rad,
            trig,
            width,
            offsets: OnceLock::new(),
            reach,
            blocks,
        }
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
    let (half, shift) = (1i64 << (POS_BITS + TRIG_BITS - 1), POS_BITS + TRIG_BITS);
    [
        ((c * x - s * y + half) >> shift) as i32,
        ((s * x + c * y + half) >> shift) as i32,
    ]
}

/// Reused buffers for gathering blocks.
#[derive(Default)]
struct Scratch {
    counts: Vec<u32>,
    touched: Vec<u32>,
}

impl Scratch {
    /// Gathers `items` ((dx, dy), count) of class `class`, all within the bounds `[lo, hi]`
    /// (cells), into blocks of `size` cells (a power of two) counted from `lo`, appended to
    /// `out` row by row as one run.
    fn gather(
        &mut self,
        items: impl Iterator<Item = ([i32; 2], u32)>,
        class: u8,
        size: i32,
        [lo, hi]: [[i32; 2]; 2],
        out: &mut Blocks,
    ) {
        let shift = size.trailing_zeros();
        let n = [
            ((hi[0] - lo[0]) >> shift) as usize + 1,
            ((hi[1] - lo[1]) >> shift) as usize + 1,
        ];
        if self.counts.len() < n[0] * n[1] {
            self.counts.resize(n[0] * n[1], 0);
        }
        self.touched.clear();
        for ([dx, dy], count) in items {
            let i = ((dy - lo[1]) >> shift) as usize * n[0] + ((dx - lo[0]) >> shift) as usize;
            if self.counts[i] == 0 {
                self.touched.push(i as u32);
            }
            self.counts[i] += count;
        }
        self.touched.sort_unstable();
        let start = out.counts.len();
        for &i in &self.touched {
            let i = i as usize;
            out.corners.push([
                lo[0] + (i % n[0]) as i32 * size,
                lo[1] + (i / n[0]) as i32 * size,
            ]);
            out.counts.push(std::mem::take(&mut self.counts[i]));
        }
        out.runs.push((class, start, out.counts.len()));
    }
}
