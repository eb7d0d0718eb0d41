//! The ground as a fine raster: a low quantile of the height and the mean intensity of the ground points per cell, and
//! which cells lie at road level.

use priormap_formats::PointCloud;

use crate::ground::GroundSegmentation;

/// The height quantile a cell takes, percent.
const LOW_QUANTILE_PERCENT: usize = 20;

/// Ground heights and intensities on square cells, row 0 at the south edge.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundRaster {
    /// The south-west corner, metres.
    pub origin_xy_m: [f64; 2],
    /// Cell side, metres.
    pub cell_m: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Ground height per cell (its points' 20th percentile), metres; NaN where no ground
    /// point fell.
    pub height_m: Vec<f32>,
    /// Mean intensity of the ground points per cell; NaN where none (or no intensity field).
    pub intensity: Vec<f32>,
}

impl GroundRaster {
    /// The raster of the ground points of `cloud` (as `seg` found them).
    pub fn new(cloud: &PointCloud, seg: &GroundSegmentation, cell_m: f64) -> GroundRaster {
        let b = cloud.bounds();
        let origin_xy_m = [
            (b.min[0] / cell_m).floor() * cell_m,
            (b.min[1] / cell_m).floor() * cell_m,
        ];
        let width = ((b.max[0] - origin_xy_m[0]) / cell_m).floor() as usize + 1;
        let height = ((b.max[1] - origin_xy_m[1]) / cell_m).floor() as usize + 1;
        let mut heights: Vec<(u32, f32)> = Vec::new();
        let mut v = vec![(0.0f64, 0u32); width * height];
        for i in (0..cloud.len()).filter(|i| seg.is_ground[*i]) {
            let p = cloud.point(i);
            let x = (((p[0] - origin_xy_m[0]) / cell_m) as usize).min(width - 1);
            let y = (((p[1] - origin_xy_m[1]) / cell_m) as usize).min(height - 1);
            let c = y * width + x;
            heights.push((c as u32, p[2] as f32));
            if let Some(values) = &cloud.intensity {
                v[c] = (v[c].0 + values[i] as f64, v[c].1 + 1);
            }
        }
        // The low quantile of each cell: a cell that holds part of a curb's face takes the
        // level of its pavement, not a mix of both levels.
        heights.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let mut height_m = vec![f32::NAN; width * height];
        for run in heights.chunk_by(|a, b| a.0 == b.0) {
            height_m[run[0].0 as usize] = run[(run.len() - 1) * LOW_QUANTILE_PERCENT / 100].1;
        }
        let intensity = v
            .iter()
            .map(|(sum, n)| {
                if *n > 0 {
                    (sum / *n as f64) as f32
                } else {
                    f32::NAN
                }
            })
            .collect();
        GroundRaster {
            origin_xy_m,
            cell_m,
            width,
            height,
            height_m,
            intensity,
        }
    }

    /// The centre of cell `c`, metres.
    pub fn centre(&self, c: usize) -> [f64; 2] {
        [
            self.origin_xy_m[0] + ((c % self.width) as f64 + 0.5) * self.cell_m,
            self.origin_xy_m[1] + ((c / self.width) as f64 + 0.5) * self.cell_m,
        ]
    }

    /// The cell holding `xy_m`, if inside.
    pub fn cell_of(&self, xy_m: [f64; 2]) -> Option<usize> {
        let fx = (xy_m[0] - self.origin_xy_m[0]) / self.cell_m;
        let fy = (xy_m[1] - self.origin_xy_m[1]) / self.cell_m;
        (fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64)
            .then(|| fy as usize * self.width + fx as usize)
    }

    /// The ground's slope at every cell (rise over run): the larger of the central differences
    /// across `reach` cells either way along x and y; infinity where a side has no ground.
    pub fn slope(&self, reach: usize) -> Vec<f32> {
        let (w, h) = (self.width, self.height);
        let span = (2 * reach) as f32 * self.cell_m as f32;
        (0..w * h)
            .map(|c| {
                let (x, y) = (c % w, c / w);
                if x < reach || y < reach || x + reach >= w || y + reach >= h {
                    return f32::INFINITY;
                }
                let dx = self.height_m[c + reach] - self.height_m[c - reach];
                let dy = self.height_m[c + reach * w] - self.height_m[c - reach * w];
                let s = (dx.abs().max(dy.abs())) / span;
                if s.is_nan() {
                    f32::INFINITY
                } else {
                    s
                }
            })
            .collect()
    }

    /// The lowest ground height within `radius_m` (a square window) of every cell: the road
    /// level nearby. NaN where the window holds no ground.
    pub fn low_envelope(&self, radius_m: f64) -> Vec<f32> {
        let r = (radius_m / self.cell_m).round() as usize;
        let (w, h) = (self.width, self.height);
        let value = |v: f32| if v.is_nan() { f32::INFINITY } else { v };
        // Separable minimum: along rows, then along columns.
        let mut rows = vec![f32::INFINITY; w * h];
        for y in 0..h {
            for x in 0..w {
                let (a, b) = (x.saturating_sub(r), (x + r + 1).min(w));
                rows[y * w + x] = (a..b)
                    .map(|k| value(self.height_m[y * w + k]))
                    .fold(f32::INFINITY, f32::min);
            }
        }
        let mut out = vec![f32::NAN; w * h];
        for y in 0..h {
            for x in 0..w {
                let (a, b) = (y.saturating_sub(r), (y + r + 1).min(h));
                let m = (a..b)
                    .map(|k| rows[k * w + x])
                    .fold(f32::INFINITY, f32::min);
                if m.is_finite() {
                    out[y * w + x] = m;
                }
            }
        }
        out
    }
}
