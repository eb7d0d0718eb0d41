//! Matching a patch against the map's label grid over x, y and yaw.
//!
//! The score of a pose is the mIoU over the patch's classes (those holding at least
//! `min_class_share` of its cells): for class c, with P_c the patch cells of c, M_c the map
//! cells of c under the patch and I_c the cells where both say c, IoU_c = I_c / (P_c + M_c −
//! I_c). The camera stands at a cell centre (positions step by one cell).
//!
//! Two searches give the same optimum: [`exhaustive`] scores every pose of a grid (the source
//! system's method, and the reference); [`fast`] is branch and bound over max-pooled grids in
//! the style of Cartographer's fast correlative scan matcher. A node at level h stands for
//! 2^h × 2^h positions; the pooled grid of level h holds, per cell, the set of classes within
//! the 2^h × 2^h cells from it, so the patch cells of c that find c there bound I_c from above
//! for every position of the node, and P_c bounds the union from below: mean_c min(1,
//! Î_c / P_c) bounds the score. Nodes whose bound is below the best score so far are dropped.

use std::collections::BinaryHeap;

use rayon::prelude::*;

use super::count::{count_bit, ScoredClasses, SlotCounts};
use super::grid::LabelGrid;
use super::patch::BevPatch;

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
    /// Level h: per cell, the bit set of classes within 2^h × 2^h cells from it.
    pooled: Vec<Vec<u32>>,
    /// Level h: per cell, the one class of all cells within 2^h × 2^h cells from it (on the
    /// grid), or 0 where they differ.
    uniform: Vec<Vec<u8>>,
    /// A class counts from this share of the patch's cells.
    pub min_class_share: f64,
}

/// The patch turned to one yaw, as cell offsets from the camera's cell.
struct Turned {
    yaw_rad: f64,
    /// Linear offsets (dy · width + dx), grouped by class.
    offsets: Vec<isize>,
    /// (class, start, end) of each scored class's group within `offsets`.
    groups: Vec<(u8, usize, usize)>,
    /// Largest |dx| and |dy|, cells.
    reach: [i64; 2],
    /// For the coarse levels (index h − BLOCKS_FROM): the cells gathered into 2^h × 2^h
    /// blocks of their offsets, as (block corner dx, dy in cells, class, count).
    blocks: Vec<Vec<(i64, i64, u8, u32)>>,
}

impl Turned {
    /// Where the cells of classes not scored begin in `offsets`.
    fn scored_end(&self) -> usize {
        self.groups.last().map_or(0, |g| g.2)
    }
}

/// From this level up, bounds are computed from blocks of cells rather than cell by cell.
const BLOCKS_FROM: usize = 3;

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
    /// wide; one more pooled level serves the coarse bounds).
    pub fn new(grid: LabelGrid, levels: usize) -> Searcher {
        let levels = levels.max(1) + 1;
        let (w, h) = (grid.width, grid.height);
        let mut pooled: Vec<Vec<u32>> = vec![grid
            .class
            .iter()
            .map(|&c| if c == 0 { 0 } else { 1u32 << (c % 32) })
            .collect()];
        for level in 1..levels.max(1) {
            let prev = &pooled[level - 1];
            let s = 1usize << (level - 1);
            let mut next = prev.clone();
            for y in 0..h {
                for x in 0..w {
                    let mut bits = prev[y * w + x];
                    if x + s < w {
                        bits |= prev[y * w + x + s];
                    }
                    if y + s < h {
                        bits |= prev[(y + s) * w + x];
                        if x + s < w {
                            bits |= prev[(y + s) * w + x + s];
                        }
                    }
                    next[y * w + x] = bits;
                }
            }
            pooled.push(next);
        }
        let mut uniform: Vec<Vec<u8>> = vec![grid.class.clone()];
        for level in 1..levels {
            let prev = &uniform[level - 1];
            let s = 1usize << (level - 1);
            let mut next = prev.clone();
            for y in 0..h {
                for x in 0..w {
                    let a = prev[y * w + x];
                    let same = |xx: usize, yy: usize| xx >= w || yy >= h || prev[yy * w + xx] == a;
                    next[y * w + x] = if same(x + s, y) && same(x, y + s) && same(x + s, y + s) {
                        a
                    } else {
                        0
                    };
                }
            }
            uniform.push(next);
        }
        Searcher {
            grid,
            pooled,
            uniform,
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
            counts[c.class as usize % 32] += 1;
        }
        let min = (self.min_class_share * patch.cells.len() as f64).max(1.0);
        (1..32u8)
            .filter(|&c| counts[c as usize] as f64 >= min)
            .map(|c| (c, counts[c as usize]))
            .collect()
    }

    fn turn(&self, patch: &BevPatch, yaw_rad: f64, scored: &[(u8, usize)]) -> Turned {
        let (s, c) = yaw_rad.sin_cos();
        let w = self.grid.width as isize;
        let inv = 1.0 / self.grid.cell_m;
        // 1. Each cell turned to its offset (dx, dy) from the camera's cell.
        let mut cells: Vec<(i64, i64, u8)> = Vec::with_capacity(patch.cells.len());
        let mut reach = [0i64; 2];
        let mut per_class = [0usize; 32];
        for cell in &patch.cells {
            let (x, y) = (cell.x_m as f64, cell.y_m as f64);
            let dx = round_to_cell((c * x - s * y) * inv);
            let dy = round_to_cell((s * x + c * y) * inv);
            reach = [reach[0].max(dx.abs()), reach[1].max(dy.abs())];
            let k = cell.class % 32;
            per_class[k as usize] += 1;
            cells.push((dx, dy, k));
        }
        // 2. Grouped by class (a counting sort): scored classes first, in slot order, then
        //    the rest, which only count towards M_c.
        let mut is_scored = [false; 32];
        for &(k, _) in scored {
            is_scored[k as usize % 32] = true;
        }
        let order: Vec<usize> = (0..32)
            .filter(|&k| is_scored[k])
            .chain((0..32).filter(|&k| !is_scored[k]))
            .collect();
        let mut start = [0usize; 32];
        let mut groups = Vec::with_capacity(scored.len());
        let mut next = 0;
        for &k in &order {
            start[k] = next;
            next += per_class[k];
            if is_scored[k] {
                groups.push((k as u8, start[k], next));
            }
        }
        let mut offsets = vec![0isize; cells.len()];
        for &(dx, dy, k) in &cells {
            let i = &mut start[k as usize];
            offsets[*i] = dy as isize * w + dx as isize;
            *i += 1;
        }
        // 3. The coarse levels' blocks, each level from the one below.
        let top = self.pooled.len().saturating_sub(2);
        let mut blocks: Vec<Vec<(i64, i64, u8, u32)>> = Vec::new();
        for level in BLOCKS_FROM..=top {
            let size = 1i64 << level;
            let below: Vec<(i64, i64, u8, u32)> = match blocks.last() {
                Some(b) => b.clone(),
                None => cells.iter().map(|&(dx, dy, k)| (dx, dy, k, 1)).collect(),
            };
            blocks.push(gather_blocks(&below, size, reach));
        }
        Turned {
            yaw_rad,
            offsets,
            groups,
            reach,
            blocks,
        }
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
    fn score(&self, t: &Turned, scored: &ScoredClasses, o: [i64; 2]) -> f64 {
        let base = (o[1] * self.grid.width as i64 + o[0]) as isize;
        let class = &self.grid.class;
        // M_c: the map cells of c under the whole patch; I_c: those under the cells of c.
        let (mut under, mut inter): (SlotCounts, SlotCounts) = ([0; 32], [0; 32]);
        for (g, &(_, start, end)) in t.groups.iter().enumerate() {
            let before = under[g];
            scored.count(class, base, &t.offsets[start..end], &mut under);
            inter[g] = under[g] - before;
        }
        scored.count(class, base, &t.offsets[t.scored_end()..], &mut under);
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
    fn bound(&self, t: &Turned, scored: &ScoredClasses, level: usize, o: [i64; 2]) -> f64 {
        if level >= BLOCKS_FROM && level - BLOCKS_FROM < t.blocks.len() {
            return self.block_bound(t, scored, level, o);
        }
        let (pooled, uniform) = (&self.pooled[level], &self.uniform[level]);
        let base = (o[1] * self.grid.width as i64 + o[0]) as isize;
        // Î_c: cells of c whose window holds c. N_c: cells of other classes whose window holds
        // nothing but c (all cells whose window is c only, less those of c itself).
        let (mut hits, mut own, mut only): (SlotCounts, SlotCounts, SlotCounts) =
            ([0; 32], [0; 32], [0; 32]);
        for (g, &(c, start, end)) in t.groups.iter().enumerate() {
            let offs = &t.offsets[start..end];
            hits[g] = count_bit(pooled, base, offs, u32::from(c % 32));
            let before = only[g];
            scored.count(uniform, base, offs, &mut only);
            own[g] = only[g] - before;
        }
        scored.count(uniform, base, &t.offsets[t.scored_end()..], &mut only);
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

    /// The bound from blocks: a block's cells land within 2^(level+1) cells of its corner
    /// plus `o`, so the pooled grids one level up say which classes can be there.
    fn block_bound(&self, t: &Turned, scored: &ScoredClasses, level: usize, o: [i64; 2]) -> f64 {
        let (pooled, uniform) = (&self.pooled[level + 1], &self.uniform[level + 1]);
        let w = self.grid.width as i64;
        let mut tally = Tally::new(&scored.classes);
        for &(bx, by, k, count) in &t.blocks[level - BLOCKS_FROM] {
            let i = ((o[1] + by).max(0) * w + (o[0] + bx).max(0)) as usize;
            tally.add(k, count, pooled[i], uniform[i]);
        }
        tally.bound(&scored.classes)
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
        let scored = ScoredClasses::new(self.scored_classes(patch));
        if scored.classes.is_empty() {
            return Vec::new();
        }
        let step = step_cells.max(1);
        let mut all: Vec<Ranked> = Self::yaws(window)
            .into_par_iter()
            .enumerate()
            .flat_map_iter(|(k, yaw)| {
                let t = self.turn(patch, yaw, &scored.classes);
                let mut out = Vec::new();
                if let Some(cells) = self.cells(window, t.reach) {
                    let first = self.cells(window, [0, 0]).map_or(cells.min, |c| c.min);
                    for oy in (first[1]..=cells.max[1]).step_by(step) {
                        for ox in (first[0]..=cells.max[0]).step_by(step) {
                            if ox < cells.min[0] || oy < cells.min[1] {
                                continue;
                            }
                            let s = self.score(&t, &scored, [ox, oy]);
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
        let scored = ScoredClasses::new(self.scored_classes(patch));
        let turned = if scored.classes.is_empty() {
            Vec::new()
        } else {
            Self::yaws(window)
                .into_par_iter()
                .map(|yaw| {
                    let t = self.turn(patch, yaw, &scored.classes);
                    let cells = self.cells(window, t.reach);
                    cells.map(|c| (t, c))
                })
                .collect()
        };
        Prepared { scored, turned }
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
        let scored = &prepared.scored;
        let mut result = FastResult::default();
        if scored.classes.is_empty() {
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
                            let bound = self.bound(t, scored, top, [ox, oy]);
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
            let mut batch = Vec::with_capacity(BATCH_PER_THREAD * threads);
            while batch.len() < BATCH_PER_THREAD * threads {
                match heap.peek() {
                    Some(n) if n.bound >= threshold => batch.extend(heap.pop()),
                    _ => break,
                }
            }
            if batch.is_empty() {
                break;
            }
            let cut = threshold;
            let split: Vec<(usize, Vec<Node>)> = batch
                .par_iter()
                .map(|n| {
                    let Some((t, cells)) = prepared.turned[n.yaw].as_ref() else {
                        return (0, Vec::new());
                    };
                    let half = 1i64 << (n.level - 1);
                    let (mut bounded, mut out) = (0, Vec::with_capacity(4));
                    for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
                        let c = [n.cell[0] + dx, n.cell[1] + dy];
                        if c[0] > cells.max[0] || c[1] > cells.max[1] {
                            continue;
                        }
                        // A leaf's bound is its score (level 0 pools nothing).
                        let bound = self.bound(t, scored, n.level - 1, c);
                        bounded += 1;
                        if bound >= cut {
                            out.push(Node::new(bound, n.level - 1, n.yaw, c));
                        }
                    }
                    (bounded, out)
                })
                .collect();
            for (bounded, out) in split {
                result.nodes += bounded;
                children.extend(out);
            }
        }
        leaves.retain(|a| a.0.score >= threshold);
        leaves.sort_by(rank_order);
        result.matches = leaves.into_iter().map(|a| a.0).collect();
        result
    }

    fn turned<'p>(&self, prepared: &'p Prepared, yaw: usize) -> &'p Turned {
        #[allow(clippy::expect_used)] // nodes are only made for yaws with a patch
        &prepared.turned[yaw]
            .as_ref()
            .expect("a node's yaw has a patch")
            .0
    }
}

/// Nodes split per thread in one step of the best-first search.
const BATCH_PER_THREAD: usize = 8;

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
            OrderedBound(self.bound),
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

/// A bound ordered by `total_cmp`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OrderedBound(f64);
impl Eq for OrderedBound {}
impl PartialOrd for OrderedBound {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for OrderedBound {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// Counts towards a bound. For class c: Î_c, the patch cells of c whose window holds c (at
/// least I_c at any position of the node), and N_c, the patch cells of other classes whose
/// window holds nothing but c (at most the map cells of c under them, which the union
/// counts): IoU_c ≤ Î_c / (P_c + N_c).
struct Tally {
    /// Index into the scored classes, per class id (`u8::MAX`: not scored).
    slot: [u8; 32],
    hits: [u32; 32],
    extra: [u32; 32],
}

impl Tally {
    fn new(scored: &[(u8, usize)]) -> Tally {
        let mut slot = [u8::MAX; 32];
        for (g, &(c, _)) in scored.iter().enumerate() {
            slot[c as usize % 32] = g as u8;
        }
        Tally {
            slot,
            hits: [0; 32],
            extra: [0; 32],
        }
    }

    #[inline]
    fn add(&mut self, class: u8, count: u32, classes_there: u32, only_class_there: u8) {
        let g = self.slot[class as usize % 32];
        if g != u8::MAX && classes_there & (1u32 << (class % 32)) != 0 {
            self.hits[g as usize] += count;
        }
        if only_class_there != 0 && only_class_there != class {
            let u = self.slot[only_class_there as usize % 32];
            if u != u8::MAX {
                self.extra[u as usize] += count;
            }
        }
    }

    fn bound(&self, scored: &[(u8, usize)]) -> f64 {
        let total: f64 = scored
            .iter()
            .enumerate()
            .map(|(g, &(_, p))| (self.hits[g] as f64 / (p as f64 + self.extra[g] as f64)).min(1.0))
            .sum();
        total / scored.len().max(1) as f64
    }
}

/// The nearest whole number of cells to `v` (halves up), for |v| < 2^20: by a cast, since
/// `floor` is a library call on baseline x86-64.
#[inline]
fn round_to_cell(v: f64) -> i64 {
    const SHIFT: f64 = (1u64 << 20) as f64;
    (v + 0.5 + SHIFT) as i64 - (1i64 << 20)
}

/// Counts `(dx, dy, class, count)` (cells, or blocks of the level below, by their corner)
/// gathered into blocks of `size` cells, as (corner dx, dy in cells, class, count); the
/// offsets lie within `reach` of the camera's cell. Blocks come in class, row, column order.
fn gather_blocks(
    below: &[(i64, i64, u8, u32)],
    size: i64,
    reach: [i64; 2],
) -> Vec<(i64, i64, u8, u32)> {
    let first = [
        -reach[0].div_euclid(size) - 1,
        -reach[1].div_euclid(size) - 1,
    ];
    let n = [
        (reach[0].div_euclid(size) - first[0] + 2) as usize,
        (reach[1].div_euclid(size) - first[1] + 2) as usize,
    ];
    let shift = size.trailing_zeros();
    let mut slot = [usize::MAX; 32];
    let mut present = Vec::new();
    for &(_, _, k, _) in below {
        if slot[k as usize % 32] == usize::MAX {
            slot[k as usize % 32] = 0;
            present.push(k);
        }
    }
    present.sort_unstable();
    for (g, &k) in present.iter().enumerate() {
        slot[k as usize % 32] = g;
    }
    let mut counts = vec![0u32; n[0] * n[1] * present.len()];
    for &(dx, dy, k, count) in below {
        // An arithmetic shift floors, as div_euclid by a power of two does.
        let (kx, ky) = ((dx >> shift) - first[0], (dy >> shift) - first[1]);
        counts[(slot[k as usize % 32] * n[1] + ky as usize) * n[0] + kx as usize] += count;
    }
    let mut blocks = Vec::new();
    for (i, &count) in counts.iter().enumerate().filter(|(_, &c)| c > 0) {
        let (g, rest) = (i / (n[0] * n[1]), i % (n[0] * n[1]));
        let (ky, kx) = ((rest / n[0]) as i64, (rest % n[0]) as i64);
        blocks.push((
            (kx + first[0]) * size,
            (ky + first[1]) * size,
            present[g],
            count,
        ));
    }
    blocks
}

/// A patch turned to every yaw of a window ([`Searcher::prepare`]).
pub struct Prepared {
    scored: ScoredClasses,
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
