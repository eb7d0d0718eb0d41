//! Ground segmentation of a map: which points lie on the walkable or drivable surface, and
//! the surface's height everywhere it was seen. It needs no labels, so it runs on a fresh walk.
//!
//! The surface is grown cell by cell from the lowest cells of each block: a neighbouring cell
//! joins when its lowest point is within `max_step_m` of the cell it is reached from. A curb
//! (15–20 cm) or a ramp is a small step and joins; a bench seat, a car roof or a canopy with
//! no ground seen under it is a large step and does not. A point is ground when it lies within
//! `band_m` above its cell's surface, or a neighbouring cell's (a cell that straddles a curb
//! holds both levels).

use std::collections::VecDeque;

use priormap_formats::cloud::Aabb;
use priormap_formats::PointCloud;

/// Settings of [`segment`], with units in their names.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundConfig {
    /// Side of a surface cell, metres.
    pub cell_m: f64,
    /// Largest height step between neighbouring ground cells, metres (above a curb's height).
    pub max_step_m: f64,
    /// Side of the blocks whose lowest cell seeds the growth, metres.
    pub seed_block_m: f64,
    /// Thickness of the ground layer above the surface, metres (sensor noise, paint, domes).
    pub band_m: f64,
}

impl Default for GroundConfig {
    fn default() -> Self {
        GroundConfig {
            cell_m: 0.25,
            max_step_m: 0.25,
            seed_block_m: 8.0,
            band_m: 0.08,
        }
    }
}

/// The ground surface: the lowest ground height per square cell, metres (map frame).
#[derive(Debug, Clone, PartialEq)]
pub struct GroundSurface {
    /// The south-west corner of cell (0, 0), metres.
    pub origin_xy_m: [f64; 2],
    /// Cell side, metres.
    pub cell_m: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Surface height per cell, metres; NaN where no ground was seen.
    pub height_m: Vec<f32>,
}

/// The result of [`segment`]: the surface and a ground flag per point.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundSegmentation {
    /// The ground surface.
    pub surface: GroundSurface,
    /// True for the points on the ground, in the cloud's order.
    pub is_ground: Vec<bool>,
}

impl GroundSurface {
    fn cell_index(&self, xy_m: [f64; 2]) -> Option<(usize, usize)> {
        let fx = (xy_m[0] - self.origin_xy_m[0]) / self.cell_m;
        let fy = (xy_m[1] - self.origin_xy_m[1]) / self.cell_m;
        (fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64)
            .then_some((fx as usize, fy as usize))
    }

    /// The surface height at `xy_m` (map frame, metres): its cell's, else the nearest ground
    /// cell's within `reach_m`; `None` where no ground was seen that close.
    pub fn height_at(&self, xy_m: [f64; 2], reach_m: f64) -> Option<f64> {
        let (cx, cy) = self.cell_index(xy_m)?;
        let reach = (reach_m / self.cell_m).ceil() as i64;
        let mut best: Option<(i64, f32)> = None;
        for r in 0..=reach {
            for dy in -r..=r {
                for dx in -r..=r {
                    if dx.abs().max(dy.abs()) != r {
                        continue;
                    }
                    let (x, y) = (cx as i64 + dx, cy as i64 + dy);
                    if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
                        continue;
                    }
                    let h = self.height_m[y as usize * self.width + x as usize];
                    let d2 = dx * dx + dy * dy;
                    if !h.is_nan() && best.is_none_or(|(b, _)| d2 < b) {
                        best = Some((d2, h));
                    }
                }
            }
            if best.is_some() {
                break;
            }
        }
        best.map(|(_, h)| h as f64)
    }
}

/// Segments `cloud` into ground and the rest (see the module text).
///
/// ```
/// use priormap_formats::PointCloud;
/// use priormap_mapper::ground::{segment, GroundConfig};
/// // A flat floor at z = 0 and a table top 0.7 m above part of it.
/// let mut pts = Vec::new();
/// for i in 0..40 {
///     for j in 0..40 {
///         pts.push([i as f64 * 0.1, j as f64 * 0.1, 0.0]);
///         if (10..20).contains(&i) && (10..20).contains(&j) {
///             pts.push([i as f64 * 0.1, j as f64 * 0.1, 0.7]);
///         }
///     }
/// }
/// let seg = segment(&PointCloud::from_points([0.0; 3], pts), &GroundConfig::default());
/// assert_eq!(seg.is_ground.iter().filter(|g| **g).count(), 1600);
/// ```
pub fn segment(cloud: &PointCloud, cfg: &GroundConfig) -> GroundSegmentation {
    let mut cells = LowestCells::new(cloud.bounds(), cfg);
    cells.add(cloud);
    let surface = cells.surface(cfg);
    let is_ground = surface.classify(cloud, cfg);
    GroundSegmentation { surface, is_ground }
}

/// The lowest point of every cell over a known extent, gathered from clouds one at a time
/// (a map too large to hold whole is segmented so, tile by tile).
#[derive(Debug, Clone, PartialEq)]
pub struct LowestCells {
    grid: Grid,
    lowest: Vec<f32>,
}

impl LowestCells {
    /// Cells of `cfg.cell_m` covering `bounds` (map frame, metres), none seen yet.
    pub fn new(bounds: Aabb, cfg: &GroundConfig) -> LowestCells {
        if bounds.is_empty() {
            return LowestCells {
                grid: Grid {
                    origin_xy_m: [0.0; 2],
                    cell_m: cfg.cell_m,
                    width: 0,
                    height: 0,
                },
                lowest: Vec::new(),
            };
        }
        let origin_xy_m = [
            (bounds.min[0] / cfg.cell_m).floor() * cfg.cell_m,
            (bounds.min[1] / cfg.cell_m).floor() * cfg.cell_m,
        ];
        let width = ((bounds.max[0] - origin_xy_m[0]) / cfg.cell_m).floor() as usize + 1;
        let height = ((bounds.max[1] - origin_xy_m[1]) / cfg.cell_m).floor() as usize + 1;
        LowestCells {
            grid: Grid {
                origin_xy_m,
                cell_m: cfg.cell_m,
                width,
                height,
            },
            lowest: vec![f32::INFINITY; width * height],
        }
    }

    /// Lowers each cell to the lowest point of `cloud` in it (points outside the extent go to
    /// the nearest edge cell).
    pub fn add(&mut self, cloud: &PointCloud) {
        if self.lowest.is_empty() {
            return;
        }
        for i in 0..cloud.len() {
            let p = cloud.point(i);
            let c = self.grid.cell_of(p);
            self.lowest[c] = self.lowest[c].min(p[2] as f32);
        }
    }

    /// The ground surface these cells make (steps 2 to 4 of the module text).
    pub fn surface(&self, cfg: &GroundConfig) -> GroundSurface {
        let (width, height, lowest) = (self.grid.width, self.grid.height, &self.lowest);
        let surface = |height_m: Vec<f32>| GroundSurface {
            origin_xy_m: self.grid.origin_xy_m,
            cell_m: self.grid.cell_m,
            width,
            height,
            height_m,
        };
        if lowest.is_empty() {
            return surface(Vec::new());
        }
        // 2. Seeds: the lowest cell of every block.
        let block = ((cfg.seed_block_m / cfg.cell_m).round() as usize).max(1);
        let mut ground = vec![f32::NAN; width * height];
        let mut queue = VecDeque::new();
        for by in (0..height).step_by(block) {
            for bx in (0..width).step_by(block) {
                let mut seed: Option<usize> = None;
                for y in by..(by + block).min(height) {
                    for x in bx..(bx + block).min(width) {
                        let c = y * width + x;
                        if lowest[c].is_finite() && seed.is_none_or(|s| lowest[c] < lowest[s]) {
                            seed = Some(c);
                        }
                    }
                }
                if let Some(s) = seed {
                    queue.push_back(s);
                }
            }
        }

        // 3. Growth over small steps (8-connected, breadth first, one component per seed: the
        //    same input gives the same surface).
        let step = cfg.max_step_m as f32;
        let mut component = vec![u32::MAX; width * height];
        let mut seeds: Vec<usize> = queue.drain(..).collect();
        seeds.sort_by(|a, b| lowest[*a].total_cmp(&lowest[*b]).then(a.cmp(b)));
        let mut components = 0u32;
        for seed in seeds {
            if component[seed] != u32::MAX {
                continue;
            }
            component[seed] = components;
            queue.push_back(seed);
            while let Some(c) = queue.pop_front() {
                for n in neighbours(c, width, height) {
                    if component[n] == u32::MAX && (lowest[n] - lowest[c]).abs() <= step {
                        component[n] = components;
                        queue.push_back(n);
                    }
                }
            }
            components += 1;
        }

        // 4. A component that stands above what surrounds it (a roof, a bench seat, a canopy with
        //    nothing seen under it) is not ground: a quarter or more of its edge drops by more
        //    than a step (roofs may meet taller roofs on other sides). The largest component is
        //    the street and always ground.
        let mut drops = vec![(0u32, 0u32); components as usize];
        for c in 0..width * height {
            let k = component[c];
            if k == u32::MAX {
                continue;
            }
            for n in neighbours(c, width, height) {
                if component[n] != k && lowest[n].is_finite() {
                    let d = &mut drops[k as usize];
                    d.1 += 1;
                    if lowest[c] - lowest[n] > step {
                        d.0 += 1;
                    }
                }
            }
        }
        let mut size = vec![0usize; components as usize];
        for &k in component.iter().filter(|k| **k != u32::MAX) {
            size[k as usize] += 1;
        }
        let largest = (0..components as usize).max_by_key(|&k| (size[k], std::cmp::Reverse(k)));
        let raised = |k: usize| Some(k) != largest && drops[k].0 * 4 >= drops[k].1.max(1);
        for c in 0..width * height {
            let k = component[c];
            if k != u32::MAX && !raised(k as usize) {
                ground[c] = lowest[c];
            }
        }
        surface(ground)
    }
}

/// The cell grid of a surface.
#[derive(Debug, Clone, PartialEq)]
struct Grid {
    origin_xy_m: [f64; 2],
    cell_m: f64,
    width: usize,
    height: usize,
}

impl Grid {
    /// The cell of `p` (map frame, metres), clamped to the grid.
    fn cell_of(&self, p: [f64; 3]) -> usize {
        let x = (((p[0] - self.origin_xy_m[0]) / self.cell_m) as usize).min(self.width - 1);
        let y = (((p[1] - self.origin_xy_m[1]) / self.cell_m) as usize).min(self.height - 1);
        y * self.width + x
    }
}

impl GroundSurface {
    /// Whether each point of `cloud` is ground: within `cfg.band_m` above its cell's surface
    /// or a neighbour's (step 5 of the module text; false everywhere for an empty surface).
    pub fn classify(&self, cloud: &PointCloud, cfg: &GroundConfig) -> Vec<bool> {
        if self.height_m.is_empty() {
            return vec![false; cloud.len()];
        }
        let grid = Grid {
            origin_xy_m: self.origin_xy_m,
            cell_m: self.cell_m,
            width: self.width,
            height: self.height,
        };
        let (ground, width, height) = (&self.height_m, self.width, self.height);
        let band = cfg.band_m as f32;
        let near = |h: f32, z: f32| !h.is_nan() && z >= h - band && z <= h + band;
        (0..cloud.len())
            .map(|i| {
                let p = cloud.point(i);
                let c = grid.cell_of(p);
                let z = p[2] as f32;
                near(ground[c], z) || neighbours(c, width, height).any(|n| near(ground[n], z))
            })
            .collect()
    }
}

/// The 8-connected neighbours of cell `c` inside the grid.
fn neighbours(c: usize, width: usize, height: usize) -> impl Iterator<Item = usize> {
    let (x, y) = ((c % width) as i64, (c / width) as i64);
    NEIGHBOURS.iter().filter_map(move |(dx, dy)| {
        let (nx, ny) = (x + dx, y + dy);
        (nx >= 0 && ny >= 0 && nx < width as i64 && ny < height as i64)
            .then(|| ny as usize * width + nx as usize)
    })
}

const NEIGHBOURS: [(i64, i64); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

#[cfg(test)]
mod tests {
    use super::*;

    /// A road at z = 0 for x < 0, a 15 cm curb, a sidewalk at 0.15 m, a bench seat at 0.45 m
    /// over the sidewalk with no ground seen under it, and a wall from the sidewalk up.
    #[test]
    fn curbs_join_the_ground_and_raised_things_do_not() {
        let mut pts = Vec::new();
        let mut truth = Vec::new();
        for i in -60..60 {
            for j in 0..60 {
                let (x, y) = (i as f64 * 0.05, j as f64 * 0.05);
                let under_bench = (1.0..1.5).contains(&x) && (1.0..2.0).contains(&y);
                let z = if x < 0.0 { 0.0 } else { 0.15 };
                if under_bench {
                    pts.push([x, y, 0.45]);
                    truth.push(false);
                } else {
                    pts.push([x, y, z + 0.01 * ((i * 7 + j * 3) % 3) as f64]);
                    truth.push(true);
                }
            }
            for k in 0..30 {
                pts.push([2.95, i as f64 * 0.05 + 3.0, 0.15 + k as f64 * 0.1]);
                truth.push(k == 0);
            }
        }
        let seg = segment(
            &PointCloud::from_points([0.0; 3], pts.iter().copied()),
            &GroundConfig::default(),
        );
        let wrong = seg
            .is_ground
            .iter()
            .zip(&truth)
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(wrong, 0, "{wrong} points misclassified");
        let h = seg.surface.height_at([1.2, 1.5], 1.0).unwrap();
        assert!((h - 0.15).abs() < 0.03, "surface under the bench {h}");
        assert!((seg.surface.height_at([-1.0, 1.0], 0.5).unwrap()).abs() < 0.02);
    }
}
