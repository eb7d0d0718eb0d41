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

use std::sync::atomic::{AtomicU64, Ordering};

use rayon::prelude::*;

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
    /// Class of each offset.
    class: Vec<u8>,
    /// (class, start, end) of each scored class's group within `offsets`.
    groups: Vec<(u8, usize, usize)>,
    /// Largest |dx| and |dy|, cells.
    reach: [i64; 2],
    /// For the coarse levels (index h − BLOCKS_FROM): the cells gathered into 2^h × 2^h
    /// blocks of their offsets, as (block corner dx, dy in cells, class, count).
    blocks: Vec<Vec<(i64, i64, u8, u32)>>,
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
        let mut by_class: Vec<Vec<isize>> = vec![Vec::new(); 32];
        let mut reach = [0i64; 2];
        for cell in &patch.cells {
            let (x, y) = (cell.x_m as f64, cell.y_m as f64);
            let dx = (0.5 + (c * x - s * y) * inv).floor() as i64;
            let dy = (0.5 + (s * x + c * y) * inv).floor() as i64;
            reach = [reach[0].max(dx.abs()), reach[1].max(dy.abs())];
            by_class[cell.class as usize % 32].push(dy as isize * w + dx as isize);
        }
        let mut turned = Turned {
            yaw_rad,
            offsets: Vec::with_capacity(patch.cells.len()),
            class: Vec::with_capacity(patch.cells.len()),
            groups: Vec::new(),
            reach,
            blocks: Vec::new(),
        };
        // Scored classes first, as groups; the rest only count towards M_c.
        let is_scored = |k: usize| scored.iter().any(|&(c, _)| c as usize == k);
        for (k, offs) in by_class.iter().enumerate() {
            if is_scored(k) {
                let start = turned.offsets.len();
                turned.offsets.extend(offs);
                turned
                    .class
                    .extend(std::iter::repeat_n(k as u8, offs.len()));
                turned.groups.push((k as u8, start, turned.offsets.len()));
            }
        }
        for (k, offs) in by_class.iter().enumerate() {
            if !is_scored(k) {
                turned.offsets.extend(offs);
                turned
                    .class
                    .extend(std::iter::repeat_n(k as u8, offs.len()));
            }
        }
        // The coarse levels' blocks: counts on a dense grid of blocks, per scored class.
        let top = self.pooled.len().saturating_sub(2);
        for level in BLOCKS_FROM..=top {
            let size = 1i64 << level;
            let first = [
                -reach[0].div_euclid(size) - 1,
                -reach[1].div_euclid(size) - 1,
            ];
            let n = [
                (reach[0].div_euclid(size) - first[0] + 2) as usize,
                (reach[1].div_euclid(size) - first[1] + 2) as usize,
            ];
            let present: Vec<u8> = (0..32u8)
                .filter(|&k| !by_class[k as usize].is_empty())
                .collect();
            let mut counts = vec![0u32; n[0] * n[1] * present.len()];
            for (g, &k) in present.iter().enumerate() {
                for &off in &by_class[k as usize] {
                    let (dx, dy) = split(off, w);
                    let (kx, ky) = (
                        dx.div_euclid(size) - first[0],
                        dy.div_euclid(size) - first[1],
                    );
                    counts[(g * n[1] + ky as usize) * n[0] + kx as usize] += 1;
                }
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
            turned.blocks.push(blocks);
        }
        turned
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
    fn score(&self, t: &Turned, scored: &[(u8, usize)], o: [i64; 2]) -> f64 {
        let base = (o[1] * self.grid.width as i64 + o[0]) as isize;
        let (mut inter, mut under) = ([0u32; 32], [0u32; 32]);
        for (&off, &c) in t.offsets.iter().zip(&t.class) {
            let m = self.grid.class[(base + off) as usize];
            under[m as usize % 32] += 1;
            inter[m as usize % 32] += u32::from(m == c);
        }
        let total: f64 = scored
            .iter()
            .map(|&(c, p)| {
                let (i, m) = (inter[c as usize] as f64, under[c as usize] as f64);
                i / (p as f64 + m - i)
            })
            .sum();
        total / scored.len().max(1) as f64
    }

    /// The upper bound of the score over the 2^level × 2^level cells from `o`.
    fn bound(&self, t: &Turned, scored: &[(u8, usize)], level: usize, o: [i64; 2]) -> f64 {
        if level >= BLOCKS_FROM && level - BLOCKS_FROM < t.blocks.len() {
            return self.block_bound(t, scored, level, o);
        }
        let (pooled, uniform) = (&self.pooled[level], &self.uniform[level]);
        let base = (o[1] * self.grid.width as i64 + o[0]) as isize;
        let mut tally = Tally::new(scored);
        for (&off, &k) in t.offsets.iter().zip(&t.class) {
            let i = (base + off) as usize;
            tally.add(k, 1, pooled[i], uniform[i]);
        }
        tally.bound(scored)
    }

    /// The bound from blocks: a block's cells land within 2^(level+1) cells of its corner
    /// plus `o`, so the pooled grids one level up say which classes can be there.
    fn block_bound(&self, t: &Turned, scored: &[(u8, usize)], level: usize, o: [i64; 2]) -> f64 {
        let (pooled, uniform) = (&self.pooled[level + 1], &self.uniform[level + 1]);
        let w = self.grid.width as i64;
        let mut tally = Tally::new(scored);
        for &(bx, by, k, count) in &t.blocks[level - BLOCKS_FROM] {
            let i = ((o[1] + by).max(0) * w + (o[0] + bx).max(0)) as usize;
            tally.add(k, count, pooled[i], uniform[i]);
        }
        tally.bound(scored)
    }

    /// The score of the pose reached by always taking the child with the best bound.
    fn descend(&self, t: &Turned, scored: &[(u8, usize)], top: usize, cells: &Cells) -> f64 {
        let size = 1i64 << top;
        let mut node: Option<(f64, [i64; 2])> = None;
        for oy in (cells.min[1]..=cells.max[1]).step_by(size as usize) {
            for ox in (cells.min[0]..=cells.max[0]).step_by(size as usize) {
                let b = self.bound(t, scored, top, [ox, oy]);
                if node.is_none_or(|n| b > n.0) {
                    node = Some((b, [ox, oy]));
                }
            }
        }
        let Some((_, mut o)) = node else {
            return 0.0;
        };
        for level in (0..top).rev() {
            let half = 1i64 << level;
            let mut next: Option<(f64, [i64; 2])> = None;
            for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
                let c = [o[0] + dx, o[1] + dy];
                if c[0] > cells.max[0] || c[1] > cells.max[1] {
                    continue;
                }
                let b = if level == 0 {
                    self.score(t, scored, c)
                } else {
                    self.bound(t, scored, level, c)
                };
                if next.is_none_or(|n| b > n.0) {
                    next = Some((b, c));
                }
            }
            match next {
                Some((_, c)) => o = c,
                None => break,
            }
        }
        self.score(t, scored, o)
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
        let scored = self.scored_classes(patch);
        if scored.is_empty() {
            return Vec::new();
        }
        let step = step_cells.max(1);
        let mut all: Vec<Ranked> = Self::yaws(window)
            .into_par_iter()
            .enumerate()
            .flat_map_iter(|(k, yaw)| {
                let t = self.turn(patch, yaw, &scored);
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
        let scored = self.scored_classes(patch);
        let turned = if scored.is_empty() {
            Vec::new()
        } else {
            Self::yaws(window)
                .into_par_iter()
                .map(|yaw| {
                    let t = self.turn(patch, yaw, &scored);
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
    pub fn fast_prepared(&self, prepared: &Prepared, keep_from: Option<f64>) -> FastResult {
        let scored = &prepared.scored;
        let mut result = FastResult::default();
        if scored.is_empty() {
            return result;
        }
        let top = self.pooled.len() - 2;
        // The best score so far, shared by all yaws (a monotone maximum of f64 bits; scores
        // are non-negative, so their bits order as the numbers do).
        let best = AtomicU64::new(0f64.to_bits());
        if keep_from.is_none() {
            // A first guess for every yaw (follow the best child down to one pose), so that
            // pruning is strong from the start.
            let guess = prepared
                .turned
                .par_iter()
                .map(|tc| {
                    tc.as_ref()
                        .map_or(0.0, |(t, cells)| self.descend(t, scored, top, cells))
                })
                .reduce(|| 0.0, f64::max);
            best.store(guess.to_bits(), Ordering::Relaxed);
        }
        let floor = |keep: Option<f64>| keep.map_or(0.0, |k| k.max(0.0));
        let found: Vec<(Vec<Ranked>, usize)> = prepared
            .turned
            .par_iter()
            .enumerate()
            .map(|(k, tc)| {
                let Some((t, cells)) = tc.as_ref() else {
                    return (Vec::new(), 0);
                };
                let (t, cells, scored) = (t, *cells, scored.as_slice());
                let threshold = || match keep_from {
                    Some(keep) => keep,
                    None => f64::from_bits(best.load(Ordering::Relaxed)),
                };
                let mut out: Vec<Ranked> = Vec::new();
                let mut nodes = 0usize;
                let size = 1i64 << top;
                let mut stack: Vec<(f64, usize, [i64; 2])> = Vec::new();
                for oy in (cells.min[1]..=cells.max[1]).step_by(size as usize) {
                    for ox in (cells.min[0]..=cells.max[0]).step_by(size as usize) {
                        nodes += 1;
                        stack.push((self.bound(t, scored, top, [ox, oy]), top, [ox, oy]));
                    }
                }
                stack.sort_by(|a, b| a.0.total_cmp(&b.0));
                while let Some((bound, level, o)) = stack.pop() {
                    if bound < threshold().max(floor(keep_from)) {
                        continue;
                    }
                    if level == 0 {
                        let s = self.score(t, scored, o);
                        if s >= threshold() {
                            if keep_from.is_none() {
                                best.fetch_max(s.to_bits(), Ordering::Relaxed);
                            }
                            out.push((self.to_match(t, o, s), k, o));
                        }
                        continue;
                    }
                    let half = 1i64 << (level - 1);
                    let mut children: Vec<(f64, usize, [i64; 2])> = Vec::with_capacity(4);
                    for (dx, dy) in [(0, 0), (half, 0), (0, half), (half, half)] {
                        let c = [o[0] + dx, o[1] + dy];
                        if c[0] > cells.max[0] || c[1] > cells.max[1] {
                            continue;
                        }
                        nodes += 1;
                        let b = self.bound(t, scored, level - 1, c);
                        if b >= threshold() {
                            children.push((b, level - 1, c));
                        }
                    }
                    children.sort_by(|a, b| a.0.total_cmp(&b.0));
                    stack.extend(children);
                }
                (out, nodes)
            })
            .collect();
        let mut all: Vec<Ranked> = Vec::new();
        for (out, nodes) in found {
            result.nodes += nodes;
            all.extend(out);
        }
        let best = f64::from_bits(best.load(Ordering::Relaxed));
        all.retain(|a| keep_from.is_some() || a.0.score >= best);
        all.sort_by(rank_order);
        result.matches = all.into_iter().map(|a| a.0).collect();
        result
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

/// A linear offset `dy · width + dx` back into (dx, dy), for |dx| < width / 2.
fn split(off: isize, width: isize) -> (i64, i64) {
    let dy = (off + width / 2).div_euclid(width);
    ((off - dy * width) as i64, dy as i64)
}

/// A patch turned to every yaw of a window ([`Searcher::prepare`]).
pub struct Prepared {
    scored: Vec<(u8, usize)>,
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
