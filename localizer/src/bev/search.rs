//! Matching a patch against the map's label grid over x, y and yaw.
//!
//! The score of a pose is the mIoU over the patch's classes (those holding at least
//! `min_class_share` of its cells): for class c, with P_c the patch cells of c, M_c the map
//! cells of c under the patch and I_c the cells where both say c, IoU_c = I_c / (P_c + M_c −
//! I_c). The camera stands at a cell centre (positions step by one cell).
//!
//! Two searches give the same optimum: [`Searcher::exhaustive`] scores every pose of a grid
//! (the source system's method, and the reference); [`Searcher::fast`] is branch and bound
//! over max-pooled grids in the style of Cartographer's fast correlative scan matcher. A node
//! at level h stands for 2^h × 2^h positions; the pooled grid of level h holds, per cell, the
//! set of classes within the 2^h × 2^h cells from it, so the patch cells of c that find c
//! there bound I_c from above for every position of the node, and P_c bounds the union from
//! below: mean_c min(1, Î_c / P_c) bounds the score. At levels 0 and 1 the bound also counts
//! the patch cells of other classes whose whole window is c (they add to the union). From
//! level 3 up, the patch's cells are counted in blocks (squares of the patch's frame), each
//! looked up once in a grid pooled over the wider window its turned cells can reach. The
//! bounds that count hits only read a bitmap per class, so their scattered reads stay in
//! cache. Nodes are taken best first over all yaws together; those whose bound is below the
//! best score so far are dropped.

use std::collections::BinaryHeap;

use rayon::prelude::*;

use super::count::{sanitize, ScoredClasses, SlotCounts, CLASS_BITS, SEARCH_CLASSES};
use super::grid::LabelGrid;
use super::patch::BevPatch;
use super::turned::{SortedPatch, Turned};

/// The poses searched: positions within a square around a centre, yaws within a range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchWindow {
    /// Centre of the positions, map frame, metres.
    pub center_xy_m: [f64; 2],
    /// Half the side of the square of positions, metres.
    pub half_extent_m: f64,
    /// Centre of the yaws, radians (counter-clockwise from +x).
    pub yaw_center_rad: f64,
    /// Yaws within this either side of the centre, radians (π: all around).
    pub yaw_half_range_rad: f64,
    /// Step between yaws, radians.
    pub yaw_step_rad: f64,
}

impl SearchWindow {
    /// Whether `m` lies on the window's edge: within `margin_m` of a side of the square, or
    /// within one and a half steps of either end of the yaws (a window all around has no yaw
    /// edge). The best pose there may be the slope of a better one outside the window.
    ///
    /// ```
    /// use priormap_localizer::bev::search::{Match, SearchWindow};
    /// let w = SearchWindow {
    ///     center_xy_m: [10.0, 0.0],
    ///     half_extent_m: 1.5,
    ///     yaw_center_rad: 0.0,
    ///     yaw_half_range_rad: 4f64.to_radians(),
    ///     yaw_step_rad: 1f64.to_radians(),
    /// };
    /// let at = |x: f64, yaw_deg: f64| Match {
    ///     xy_m: [x, 0.3],
    ///     yaw_rad: yaw_deg.to_radians(),
    ///     score: 0.5,
    /// };
    /// assert!(!w.on_edge(&at(10.2, 1.0), 0.15));
    /// assert!(w.on_edge(&at(11.45, 1.0), 0.15)); // 5 cm from the side
    /// assert!(w.on_edge(&at(10.2, -4.0), 0.15)); // the last yaw
    /// ```
    pub fn on_edge(&self, m: &Match, margin_m: f64) -> bool {
        let near_side =
            (0..2).any(|k| (m.xy_m[k] - self.center_xy_m[k]).abs() > self.half_extent_m - margin_m);
        let all_around = self.yaw_half_range_rad >= std::f64::consts::PI - 1e-9;
        let off_centre = crate::estimate::angle_diff(m.yaw_rad, self.yaw_center_rad).abs();
        near_side || (!all_around && off_centre > self.yaw_half_range_rad - 1.5 * self.yaw_step_rad)
    }
}

/// One scored pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Camera position, map frame, metres.
    pub xy_m: [f64; 2],
    /// Viewing direction, radians.
    pub yaw_rad: f64,
    /// mIoU, 0 to 1.
    pub score: f64,
}

/// A grid prepared for searching: the labels and their max-pooled levels.
pub struct Searcher {
    grid: LabelGrid,
    /// Level h: per cell, the bit set of classes within 2^h × 2^h cells from it (bits 0 to
    /// 23) and the one class of all those cells on the grid, or 0 where they differ (bits 24
    /// to 31): one load serves both halves of a bound.
    pooled: Vec<Vec<u32>>,
    /// Level h from [`BLOCKS_FROM`] (index h − BLOCKS_FROM), per class: one bit per cell,
    /// set where the window of [`block_window`] cells (where a node's block of cells can
    /// land) holds the class.
    wide: Vec<Vec<Vec<u64>>>,
    /// Levels from [`UNION_BELOW`] below [`BLOCKS_FROM`] (index h − UNION_BELOW), per class:
    /// one bit per cell, set where the level's window holds the class (an eighth of the
    /// memory of `pooled`, so a bound's scattered reads stay in cache).
    class_bits: Vec<Vec<Vec<u64>>>,
    /// A class counts from this share of the patch's cells.
    pub min_class_share: f64,
}

/// Below this level, the bounds count the union's other classes too (N_c); from it up they
/// count hits only (measured: N_c at level 2 changed the nodes searched by under 1%, and
/// dropping it at level 1 added 1–10%).
const UNION_BELOW: usize = 2;

/// From this level up, bounds are computed from blocks of cells rather than cell by cell.
const BLOCKS_FROM: usize = 3;
/// The blocks of level h are 2^(h − BLOCK_SHRINK) cells wide: smaller blocks cost more to
/// count and give tighter bounds.
const BLOCK_SHRINK: usize = 1;

/// The side of level `level`'s blocks, cells.
fn block_side(level: usize) -> i32 {
    1 << level.saturating_sub(BLOCK_SHRINK)
}

/// The cells a block's cells can reach over the 2^level camera cells of a node at
/// `level`, counted from the block's corner: 2^level + ⌈b·√2⌉ for blocks b cells wide (a
/// square of side b turned to any yaw spans less than b·√2 cells, so its cells' rounded
/// positions span at most ⌈b·√2⌉ + 1).
fn block_window(level: usize) -> usize {
    let b = block_side(level) as usize;
    // ⌈b·√2⌉: the least k with k² ≥ 2b².
    let k = (0..).find(|k: &usize| k * k >= 2 * b * b).unwrap_or(2 * b);
    (1 << level) + k
}

/// Pooled cells (see [`Searcher`]) combined with the cells `s` to the east, north and
/// north-east (those off the grid left out): the window of each grows by `s` cells.
fn pool(prev: &[u32], w: usize, h: usize, s: usize) -> Vec<u32> {
    if s == 0 {
        return prev.to_vec();
    }
    let mut next = prev.to_vec();
    for y in 0..h {
        for x in 0..w {
            let a = prev[y * w + x];
            let (mut bits, mut same) = (a & CLASS_BITS, true);
            for (xx, yy) in [(x + s, y), (x, y + s), (x + s, y + s)] {
                if xx < w && yy < h {
                    let b = prev[yy * w + xx];
                    bits |= b & CLASS_BITS;
                    same &= b >> 24 == a >> 24;
                }
            }
            let only = if same { a & !CLASS_BITS } else { 0 };
            next[y * w + x] = bits | only;
        }
    }
    next
}

/// Per class id below [`SEARCH_CLASSES`], a bitmap of the cells of `pooled` (see
/// [`Searcher`]) holding it (none for class 0, the empty class).
fn class_bitmaps(pooled: &[u32]) -> Vec<Vec<u64>> {
    (0..SEARCH_CLASSES)
        .map(|c| {
            let mut bits = vec![0u64; pooled.len().div_ceil(64)];
            if c > 0 {
                for (i, &v) in pooled.iter().enumerate() {
                    bits[i >> 6] |= u64::from(v >> c & 1) << (i & 63);
                }
            }
            bits
        })
        .collect()
}

/// Bit `i` of a bitmap, 0 or 1.
#[inline]
fn bit_at(bits: &[u64], i: isize) -> u32 {
    let i = i as usize;
    (bits[i >> 6] >> (i & 63)) as u32 & 1
}

/// A match with its yaw index and camera cell, for a deterministic order of equal scores.
type Ranked = (Match, usize, [i64; 2]);

/// Best score first; equal scores by yaw index, then y, then x (both searches rank alike).
fn rank_order(a: &Ranked, b: &Ranked) -> std::cmp::Ordering {
    b.0.score
        .total_cmp(&a.0.score)
        .then(a.1.cmp(&b.1))
        .then(a.2[1].cmp(&b.2[1]))
        .then(a.2[0].cmp(&b.2[0]))
}

/// Positions (camera cells) of a window, inclusive.
#[derive(Debug, Clone, Copy)]
struct Cells {
    min: [i64; 2],
    max: [i64; 2],
}

impl Searcher {
    /// Pools `grid` for a search of `levels` levels (the coarsest node 2^(levels−1) cells
    /// wide; one more pooled level serves the coarse bounds). Class ids from
    /// 24 up (the taxonomy has 23) count as empty, in the grid and in patches.
    pub fn new(mut grid: LabelGrid, levels: usize) -> Searcher {
        let levels = levels.max(1) + 1;
        let (w, h) = (grid.width, grid.height);
        for c in &mut grid.class {
            *c = sanitize(*c);
        }
        let first: Vec<u32> = grid
            .class
            .iter()
            .map(|&c| {
                if c == 0 {
                    0
                } else {
                    1u32 << c | u32::from(c) << 24
                }
            })
            .collect();
        let mut pooled = vec![first];
        for level in 1..levels {
            pooled.push(pool(&pooled[level - 1], w, h, 1 << (level - 1)));
        }
        // The windows of the block bounds (see `block_window`), from the largest power-of-two
        // window inside, shifted.
        let wide = (BLOCKS_FROM..levels.saturating_sub(1))
            .map(|level| {
                let size = block_window(level);
                let k = size.ilog2() as usize;
                class_bitmaps(&pool(&pooled[k], w, h, size - (1 << k)))
            })
            .collect();
        // Per class, one bit per cell of the pooled levels whose bounds count only hits.
        let class_bits = (UNION_BELOW..BLOCKS_FROM.min(levels))
            .map(|level| class_bitmaps(&pooled[level]))
            .collect();
        Searcher {
            grid,
            pooled,
            class_bits,
            wide,
            min_class_share: 0.01,
        }
    }

    /// The grid searched.
    pub fn grid(&self) -> &LabelGrid {
        &self.grid
    }

    /// The patch's scored classes and their cell counts.
    fn scored_classes(&self, patch: &BevPatch) -> Vec<(u8, usize)> {
        let mut counts = [0usize; 32];
        for c in &patch.cells {
            counts[sanitize(c.class) as usize] += 1;
        }
        let min = (self.min_class_share * patch.cells.len() as f64).max(1.0);
        (1..SEARCH_CLASSES)
            .filter(|&c| counts[c as usize] as f64 >= min)
            .map(|c| (c, counts[c as usize]))
            .collect()
    }

    /// `patch` sorted for turning, its classes scored, its blocks of the coarse levels
    /// gathered when `blocks`.
    fn sort(&self, patch: &BevPatch, blocks: bool) -> SortedPatch {
        let scored = ScoredClasses::new(self.scored_classes(patch));
        let top = self.pooled.len().saturating_sub(2);
        let sizes: Vec<i32> = if blocks {
            (BLOCKS_FROM..=top).map(block_side).collect()
        } else {
            Vec::new()
        };
        SortedPatch::new(patch, self.grid.cell_m, scored, &sizes)
    }

    /// `patch` turned to `yaw_rad`, with its blocks' corners when `blocks`.
    fn turn(&self, patch: &SortedPatch, yaw_rad: f64, blocks: bool) -> Turned {
        Turned::new(patch, yaw_rad, self.grid.width, blocks)
    }

    /// The camera cells of `window` whose whole patch lies on the grid.
    fn cells(&self, window: &SearchWindow, reach: [i64; 2]) -> Option<Cells> {
        let g = &self.grid;
        let lo = |k: usize| {
            (((window.center_xy_m[k] - window.half_extent_m - g.origin_xy_m[k]) / g.cell_m).ceil()
                as i64)
                .max(reach[k])
        };
        let hi = |k: usize, n: usize| {
            (((window.center_xy_m[k] + window.half_extent_m - g.origin_xy_m[k]) / g.cell_m).floor()
                as i64)
                .min(n as i64 - 1 - reach[k])
        };
        let cells = Cells {
            min: [lo(0), lo(1)],
            max: [hi(0, g.width), hi(1, g.height)],
        };
        (cells.min[0] <= cells.max[0] && cells.min[1] <= cells.max[1]).then_some(cells)
    }

    /// The exact score of the turned patch with the camera in cell `o`.
    fn score(&self, p: &SortedPatch, t: &Turned, o: [i64; 2]) -> f64 {
        let (scored, offsets) = (&p.scored, t.offsets(p));
        let base = (o[1] * self.grid.width as i64 + o[0]) as isize;
        // M_c: the map cells of c under the whole patch; I_c: those under the cells of c.
        let cells = &self.grid.class[..];
        let (mut under, mut inter): (SlotCounts, SlotCounts) = ([0; 32], [0; 32]);
        for (g, &(_, start, end)) in p.groups().iter().enumerate() {
            let before = under[g];
            scored.count_pooled(cells, base, &offsets[start..end], 0, &mut under);
            inter[g] = under[g] - before;
        }
        scored.count_pooled(cells, base, &offsets[p.scored_end()..], 0, &mut under);
        let total: f64 = scored
            .classes
            .iter()
            .enumerate()
            .map(|(g, &(_, p))| {
                let (i, m) = (inter[g] as f64, under[g] as f64);
                i / (p as f64 + m - i)
            })
            .sum();
        total / scored.classes.len().max(1) as f64
    }

    /// The upper bound of the score over the 2^level × 2^level cells from `o`.
    fn bound(&self, p: &SortedPatch, t: &Turned, level: usize, o: [i64; 2]) -> f64 {
        if level >= BLOCKS_FROM && level - BLOCKS_FROM < t.blocks.len().min(p.blocks.len()) {
            return self.block_bound(p, t, level, o);
        }
        let (scored, offsets) = (&p.scored, t.offsets(p));
        let pooled = &self.pooled[level];
        let base = (o[1] * self.grid.width as i64 + o[0]) as isize;
        if level >= UNION_BELOW {
            let total: f64 = p
                .groups()
                .iter()
                .zip(&scored.classes)
                .map(|(&(c, start, end), &(_, cells))| {
                    let bits = &self.class_bits[level - UNION_BELOW][c as usize];
                    let hits: u32 = offsets[start..end]
                        .iter()
                        .map(|&off| bit_at(bits, base + off as isize))
                        .sum();
                    (f64::from(hits) / cells as f64).min(1.0)
                })
                .sum();
            return total / scored.classes.len().max(1) as f64;
        }
        // Î_c: cells of c whose window holds c. N_c: cells of other classes whose window holds
        // nothing but c (all cells whose window is c only, less those of c itself).
        let (mut hits, mut own, mut only): (SlotCounts, SlotCounts, SlotCounts) =
            ([0; 32], [0; 32], [0; 32]);
        for (g, &(c, start, end)) in p.groups().iter().enumerate() {
            let before = only[g];
            hits[g] = scored.count_pooled(&pooled[..], base, &offsets[start..end], c, &mut only);
            own[g] = only[g] - before;
        }
        scored.count_pooled(&pooled[..], base, &offsets[p.scored_end()..], 0, &mut only);
        let total: f64 = scored
            .classes
            .iter()
            .enumerate()
            .map(|(g, &(_, p))| {
                let extra = (only[g] - own[g]) as f64;
                (hits[g] as f64 / (p as f64 + extra)).min(1.0)
            })
            .sum();
        total / scored.classes.len().max(1) as f64
    }

    /// The bound from blocks: a block's cells land within [`block_window`] cells of its
    /// corner plus `o`, so the wide grids say which classes can be there; IoU_c ≤ Î_c / P_c
    /// (the map cells of c under other classes, which would tighten it, are seldom certain in
    /// such wide windows).
    fn block_bound(&self, p: &SortedPatch, t: &Turned, level: usize, o: [i64; 2]) -> f64 {
        let wide = &self.wide[level - BLOCKS_FROM];
        let (blocks, offsets) = (
            &p.blocks[level - BLOCKS_FROM],
            &t.blocks[level - BLOCKS_FROM],
        );
        let base = (o[1] * self.grid.width as i64 + o[0]) as isize;
        let total: f64 = p
            .scored
            .classes
            .iter()
            .zip(&blocks.runs)
            .map(|(&(_, cells), &(class, start, end))| {
                let bits = &wide[class as usize];
                let hits: u32 = offsets[start..end]
                    .iter()
                    .zip(&blocks.counts[start..end])
                    .map(|(&off, &count)| count * bit_at(bits, base + off as isize))
                    .sum();
                (f64::from(hits) / cells as f64).min(1.0)
            })
            .sum();
        total / p.scored.classes.len().max(1) as f64
    }

    fn yaws(window: &SearchWindow) -> Vec<f64> {
        let step = window.yaw_step_rad.max(1e-6);
        if window.yaw_half_range_rad >= std::f64::consts::PI - 1e-9 {
            let n = (std::f64::consts::TAU / step).round().max(1.0) as usize;
            (0..n)
                .map(|k| window.yaw_center_rad + k as f64 * step)
                .collect()
        } else {
            let n = (window.yaw_half_range_rad / step).floor() as i64;
            (-n..=n)
                .map(|k| window.yaw_center_rad + k as f64 * step)
                .collect()
        }
    }

    fn to_match(&self, t: &Turned, o: [i64; 2], score: f64) -> Match {
        Match {
            xy_m: self.grid.centre_of(o[0], o[1]),
            yaw_rad: t.yaw_rad,
            score,
        }
    }

    /// Every pose of `window` at `step_cells` positions apart, each scored; the best first
    /// (ties to the lower yaw, then y, then x). Empty when the window misses the grid.
    pub fn exhaustive(
        &self,
        patch: &BevPatch,
        window: &SearchWindow,
        step_cells: usize,
    ) -> Vec<Match> {
        let sorted = self.sort(patch, false);
        if sorted.scored.classes.is_empty() {
            return Vec::new();
        }
        let step = step_cells.max(1);
        let mut all: Vec<Ranked> = Self::yaws(window)
            .into_par_iter()
            .enumerate()
            .flat_map_iter(|(k, yaw)| {
                let t = self.turn(&sorted, yaw, false);
                let mut out = Vec::new();
                if let Some(cells) = self.cells(window, t.reach) {
                    let first = self.cells(window, [0, 0]).map_or(cells.min, |c| c.min);
                    for oy in (first[1]..=cells.max[1]).step_by(step) {
                        for ox in (first[0]..=cells.max[0]).step_by(step) {
                            if ox < cells.min[0] || oy < cells.min[1] {
                                continue;
                            }
                            let s = self.score(&sorted, &t, [ox, oy]);
                            out.push((self.to_match(&t, [ox, oy], s), k, [ox, oy]));
                        }
                    }
                }
                out
            })
            .collect();
        all.sort_by(rank_order);
        all.into_iter().map(|a| a.0).collect()
    }

    /// The patch turned to every yaw of `window`, ready for [`Searcher::fast_prepared`]
    /// (one preparation serves several searches of the same patch).
    pub fn prepare(&self, patch: &BevPatch, window: &SearchWindow) -> Prepared {
        let sorted = self.sort(patch, true);
        let turned = if sorted.scored.classes.is_empty() {
            Vec::new()
        } else {
            Self::yaws(window)
                .into_par_iter()
                .map(|yaw| {
                    let t = self.turn(&sorted, yaw, true);
                    let cells = self.cells(window, t.reach);
                    cells.map(|c| (t, c))
                })
                .collect()
        };
        Prepared {
            patch: sorted,
            turned,
        }
    }

    /// Branch and bound over every position (one cell apart) and yaw of `window`: the best
    /// pose, the same as [`Searcher::exhaustive`] at one cell finds (ties to the lower yaw,
    /// then y, then x), and every pose scoring at least `keep_from` (when given), best first.
    pub fn fast(
        &self,
        patch: &BevPatch,
        window: &SearchWindow,
        keep_from: Option<f64>,
    ) -> FastResult {
        self.fast_prepared(&self.prepare(patch, window), keep_from)
    }

    /// [`Searcher::fast`] on a prepared patch.
    ///
    /// Best first over the nodes of every yaw together: a batch of the nodes with the highest
    /// bounds is split into its children in parallel, each leaf reached raises the best score,
    /// and nodes bounded below it are dropped. Every leaf scoring at least the final best is
    /// reached (its ancestors' bounds are no lower), so the answer does not depend on the
    /// order; the nodes counted depend only on the thread count.
    pub fn fast_prepared(&self, prepared: &Prepared, keep_from: Option<f64>) -> FastResult {
        let patch = &prepared.patch;
        let mut result = FastResult::default();
        if patch.scored.classes.is_empty() {
            return result;
        }
        let top = self.pooled.len() - 2;
        // With `keep_from`, the threshold stays there; else it is the best score so far.
        let mut threshold = keep_from.map_or(0.0, |k| k.max(0.0));
        let raise = keep_from.is_none();
        let mut leaves: Vec<Ranked> = Vec::new();
        let mut heap: BinaryHeap<Node> = BinaryHeap::new();
        let roots: Vec<Node> = prepared
            .turned
            .par_iter()
            .enumerate()
            .flat_map_iter(|(k, tc)| {
                let mut out = Vec::new();
                if let Some((t, cells)) = tc.as_ref() {
                    let size = 1usize << top;
                    for oy in (cells.min[1]..=cells.max[1]).step_by(size) {
                        for ox in (cells.min[0]..=cells.max[0]).step_by(size) {
                            let bound = self.bound(patch, t, top, [ox, oy]);
                            out.push(Node::new(bound, top, k, [ox, oy]));
                        }
                    }
                }
                out
            })
            .collect();
        result.nodes += roots.len();
        let threads = rayon::current_num_threads().max(1);
        let mut children: Vec<Node> = roots;
        loop {
            // 1. The nodes just bounded: leaves raise the best score, the rest wait their turn.
            for n in children.drain(..) {
                if n.bound < threshold {
                    continue;
                }
                if n.level == 0 {
                    if raise {
                        threshold = threshold.max(n.bound);
                    }
                    let t = &self.turned(prepared, n.yaw);
                    leaves.push((self.to_match(t, n.cell, n.bound), n.yaw, n.cell));
                } else {
                    heap.push(n);
                }
            }
            // 2. The most promising nodes, split into their children in parallel.
            //    A batch holds about `WORK_PER_THREAD` cells or blocks to visit per thread:
            //    enough to be worth the threads, few enough that a leaf found in it soon
            //    prunes the rest.
            let (mut batch, mut work) = (Vec::new(), 0);
            while work < WORK_PER_THREAD * threads {
                match heap.peek() {
                    Some(n) if n.bound >= threshold => {
                        work += 4 * self.entries(prepared, n.yaw, n.level - 1);
                        batch.extend(heap.pop());
                    }
                    _ => break,
                }
            }
            if batch.is_empty() {
                break;
            }
            let cut = threshold;
            let split: Vec<(usize, [Option<Node>; 4])> = batch
                .par_iter()
                .map(|n| {
                    let Some((t, cells)) = prepared.turned[n.yaw].as_ref() else {
                        return (0, [None; 4]);
                    };
                    let half = 1i64 << (n.level - 1);
                    let (mut bounded, mut out) = (0, [None; 4]);
                    for (k, (dx, dy)) in [(0, 0), (half, 0), (0, half), (half, half)]
                        .into_iter()
                        .enumerate()
                    {
                        let c = [n.cell[0] + dx, n.cell[1] + dy];
                        if c[0] > cells.max[0] || c[1] > cells.max[1] {
                            continue;
                        }
                        // A leaf's bound is its score (level 0 pools nothing).
                        let bound = self.bound(patch, t, n.level - 1, c);
                        bounded += 1;
                        if bound >= cut {
                            out[k] = Some(Node::new(bound, n.level - 1, n.yaw, c));
                        }
                    }
                    (bounded, out)
                })
                .collect();
            for (bounded, out) in split {
                result.nodes += bounded;
                children.extend(out.into_iter().flatten());
            }
        }
        leaves.retain(|a| a.0.score >= threshold);
        leaves.sort_by(rank_order);
        result.matches = leaves.into_iter().map(|a| a.0).collect();
        result
    }

    /// The cells or blocks a bound at `level` visits.
    fn entries(&self, prepared: &Prepared, yaw: usize, level: usize) -> usize {
        let (t, p) = (self.turned(prepared, yaw), &prepared.patch);
        match level
            .checked_sub(BLOCKS_FROM)
            .filter(|&l| l < t.blocks.len())
        {
            Some(l) => p.blocks[l].counts.len(),
            None => p.len(),
        }
    }

    fn turned<'p>(&self, prepared: &'p Prepared, yaw: usize) -> &'p Turned {
        #[allow(clippy::expect_used)] // nodes are only made for yaws with a patch
        &prepared.turned[yaw]
            .as_ref()
            .expect("a node's yaw has a patch")
            .0
    }
}

/// Cells or blocks visited per thread in one step of the best-first search.
const WORK_PER_THREAD: usize = 200_000;

/// A node of the search: 2^level × 2^level camera cells from `cell`, at yaw index `yaw`.
#[derive(Debug, Clone, Copy)]
struct Node {
    bound: f64,
    level: usize,
    yaw: usize,
    cell: [i64; 2],
}

impl Node {
    fn new(bound: f64, level: usize, yaw: usize, cell: [i64; 2]) -> Node {
        Node {
            bound,
            level,
            yaw,
            cell,
        }
    }

    /// Highest bound first; among equal bounds the deeper node (nearer a leaf), then a fixed
    /// order of yaw and cell, so the search runs the same way every time.
    fn key(&self) -> impl Ord {
        (
            // Bounds are not negative, so their bits order as the numbers do.
            self.bound.to_bits(),
            std::cmp::Reverse(self.level),
            std::cmp::Reverse(self.yaw),
            std::cmp::Reverse(self.cell[1]),
            std::cmp::Reverse(self.cell[0]),
        )
    }
}

impl PartialEq for Node {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == std::cmp::Ordering::Equal
    }
}
impl Eq for Node {}
impl PartialOrd for Node {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Node {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.key().cmp(&other.key())
    }
}

/// A patch turned to every yaw of a window ([`Searcher::prepare`]).
pub struct Prepared {
    patch: SortedPatch,
    turned: Vec<Option<(Turned, Cells)>>,
}

/// What [`Searcher::fast`] found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FastResult {
    /// The best pose first; with `keep_from`, every pose scoring at least that, best first.
    pub matches: Vec<Match>,
    /// Nodes whose bound was computed.
    pub nodes: usize,
}
