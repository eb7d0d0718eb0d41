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
//! at level h stands for 2^h × 2^h positions; the pooled grid of level h says, per cell and
//! class, whether the class lies within the 2^h × 2^h cells from it, so the patch cells of c
//! that find c there bound I_c from above for every position of the node, and IoU_c ≤ I_c /
//! P_c: mean_c min(1, Î_c / P_c) bounds the score. A node's four children are bounded in one
//! pass ([`Quads`]: one read per patch cell says which of the four find its class). From
//! level 3 up, the patch's cells are counted in blocks (squares of the patch's frame), each
//! looked up once in a grid pooled over the wider window its turned cells can reach. Leaves
//! are screened the same way (their hits at level 0) before their exact score. Nodes are
//! taken best first over all yaws together; those whose bound is below the best score so far
//! are dropped.

use std::collections::BinaryHeap;

use rayon::prelude::*;

use super::count::{sanitize, ScoredClasses, SlotCounts, SEARCH_CLASSES};
use super::grid::LabelGrid;
use super::patch::BevPatch;
use super::quads::Quads;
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

/// A grid prepared for searching: the labels and the quads of their max-pooled levels.
pub struct Searcher {
    grid: LabelGrid,
    /// Level h (0 to the top): the quads of siblings 2^h cells apart, from the level's
    /// window below [`BLOCKS_FROM`] and from the window of [`block_window`] cells (where a
    /// node's block of cells can land) from it up.
    quads: Vec<Quads>,
    /// A class counts from this share of the patch's cells.
    pub min_class_share: f64,
}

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

/// Pooled cells (bit c set where the window holds class c) combined with the cells `s` to
/// the east, north and north-east (those off the grid left out): the window of each grows
/// by `s` cells.
fn pool(prev: &[u32], w: usize, h: usize, s: usize) -> Vec<u32> {
    let mut next = prev.to_vec();
    for y in 0..h {
        for x in 0..w {
            let mut bits = prev[y * w + x];
            for (xx, yy) in [(x + s, y), (x, y + s), (x + s, y + s)] {
                if xx < w && yy < h {
                    bits |= prev[yy * w + xx];
                }
            }
            next[y * w + x] = bits;
        }
    }
    next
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
    /// wide). Class ids from 24 up (the taxonomy has 23) count as empty, in the grid and in
    /// patches.
    pub fn new(mut grid: LabelGrid, levels: usize) -> Searcher {
        let levels = levels.max(1);
        let (w, h) = (grid.width, grid.height);
        for c in &mut grid.class {
            *c = sanitize(*c);
        }
        let mut pooled: Vec<u32> = grid.class.iter().map(|&c| (1u32 << c) & !1).collect();
        let mut quads = Vec::with_capacity(levels);
        for level in 0..levels {
            if level > 0 {
                pooled = pool(&pooled, w, h, 1 << (level - 1));
            }
            let half = 1 << level;
            if level < BLOCKS_FROM {
                quads.push(Quads::new(&pooled, w, h, half));
            } else {
                // The block bounds' window, from the largest power-of-two window inside.
                let size = block_window(level);
                let wide = pool(&pooled, w, h, size - (1 << level));
                quads.push(Quads::new(&wide, w, h, half));
            }
        }
        Searcher {
            grid,
            quads,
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
        let top = self.quads.len() - 1;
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
            scored.count(cells, base, &offsets[start..end], &mut under);
            inter[g] = under[g] - before;
        }
        scored.count(cells, base, &offsets[p.scored_end()..], &mut under);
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

    /// The bounds, counting hits only (IoU_c ≤ Î_c / P_c), of the four nodes of `level` from
    /// `o` and 2^level cells east, north and north-east of it (siblings, when `o` is the
    /// first child of a node). From [`BLOCKS_FROM`] up the patch is counted in blocks: a
    /// block's cells land within [`block_window`] cells of its corner plus the node's cell,
    /// so the quads of the wide windows say which classes can be there (the map cells of c
    /// under other classes, which would tighten the bound, are seldom certain in such wide
    /// windows).
    fn sibling_bounds(&self, p: &SortedPatch, t: &Turned, level: usize, o: [i64; 2]) -> [f64; 4] {
        let quads = &self.quads[level];
        let base = (o[1] * self.grid.width as i64 + o[0]) as isize;
        let blocks = level
            .checked_sub(BLOCKS_FROM)
            .filter(|&l| l < t.block_levels().min(p.blocks.len()));
        let mut total = [0.0f64; 4];
        for (g, &(class, cells)) in p.scored.classes.iter().enumerate() {
            let Some(q) = quads.of(class) else {
                continue;
            };
            let hits = match blocks {
                Some(l) => {
                    let (b, corners) = (&p.blocks[l], t.corners(p, l));
                    let (_, start, end) = b.runs[g];
                    Quads::hits(q, base, &corners[start..end], Some(&b.counts[start..end]))
                }
                None => {
                    let (_, start, end) = p.groups()[g];
                    Quads::hits(q, base, &t.offsets(p)[start..end], None)
                }
            };
            for k in 0..4 {
                total[k] += (f64::from(hits[k]) / cells as f64).min(1.0);
            }
        }
        let n = p.scored.classes.len().max(1) as f64;
        total.map(|t| t / n)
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
        let top = self.quads.len() - 1;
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
                            let bound = self.sibling_bounds(patch, t, top, [ox, oy])[0];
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
                        work += self.entries(prepared, n.yaw, n.level - 1);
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
                    let (level, half) = (n.level - 1, 1i64 << (n.level - 1));
                    let siblings = self.sibling_bounds(patch, t, level, n.cell);
                    let (mut bounded, mut out) = (0, [None; 4]);
                    for (k, (dx, dy)) in [(0, 0), (half, 0), (0, half), (half, half)]
                        .into_iter()
                        .enumerate()
                    {
                        let c = [n.cell[0] + dx, n.cell[1] + dy];
                        if c[0] > cells.max[0] || c[1] > cells.max[1] {
                            continue;
                        }
                        // A leaf's bound is its exact score, computed where its hits
                        // (IoU_c ≤ I_c / P_c) leave it within reach of the best.
                        let bound = if level == 0 && siblings[k] >= cut {
                            self.score(patch, t, c)
                        } else {
                            siblings[k]
                        };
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
            .filter(|&l| l < t.block_levels())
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
const WORK_PER_THREAD: usize = 400_000;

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
