//! Raster layers of a tile: a regular grid over the ground plane (bird's-eye labels, heights),
//! and the vote that decides a bird's-eye label cell.

use crate::taxonomy::ClassId;

/// The cell values of a raster.
#[derive(Debug, Clone, PartialEq)]
pub enum RasterData {
    /// One byte per cell (class ids).
    U8(Vec<u8>),
    /// One float per cell (heights in metres, intensities); NaN marks an empty cell.
    F32(Vec<f32>),
}

impl RasterData {
    /// Number of cells.
    pub fn len(&self) -> usize {
        match self {
            RasterData::U8(v) => v.len(),
            RasterData::F32(v) => v.len(),
        }
    }

    /// True when the raster has no cells.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A grid of `width × height` cells of `resolution_m` metres; cell `(col, row)` covers
/// `origin_xy_m + (col, row) × resolution_m` to one cell further in x and y (row 0 is the
/// southern edge, column 0 the western). Stored row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Raster {
    /// The layer's name (`bev_label`, `ground_height_m`, `intensity`, …).
    pub name: String,
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell size, metres.
    pub resolution_m: f64,
    /// The grid's minimum corner (x, y) in the map frame, metres.
    pub origin_xy_m: [f64; 2],
    /// Cell values, row-major from the south-west corner.
    pub data: RasterData,
}

impl Raster {
    /// The cell holding map position (x, y) metres, if inside.
    pub fn cell_of(&self, x_m: f64, y_m: f64) -> Option<(u32, u32)> {
        let c = ((x_m - self.origin_xy_m[0]) / self.resolution_m).floor();
        let r = ((y_m - self.origin_xy_m[1]) / self.resolution_m).floor();
        (c >= 0.0 && r >= 0.0 && c < self.width as f64 && r < self.height as f64)
            .then_some((c as u32, r as u32))
    }
}

/// The label of a cell nothing was seen in.
pub const EMPTY_CLASS: u8 = 0;

/// Classes in the order they win a tie (first wins): what a pedestrian most needs to see.
pub const BEV_PRIORITY: [ClassId; 17] = [
    ClassId::TACTILE_WARNING,
    ClassId::TACTILE_GUIDING,
    ClassId::CROSSWALK,
    ClassId::CURB_RAMP,
    ClassId::CURB,
    ClassId::STAIRS,
    ClassId::POLE,
    ClassId::TRAFFIC_SIGNAL,
    ClassId::TRAFFIC_SIGN,
    ClassId::STREET_FURNITURE,
    ClassId::BUILDING,
    ClassId::WALL_FENCE,
    ClassId::VEGETATION,
    ClassId::WATER,
    ClassId::SIDEWALK,
    ClassId::TERRAIN,
    ClassId::ROAD,
];

/// Per-cell class counts, decided by majority with [`BEV_PRIORITY`] breaking ties.
pub struct LabelVotes {
    counts: Vec<[u16; 32]>,
}

impl LabelVotes {
    /// Votes over `cells` cells.
    pub fn new(cells: usize) -> LabelVotes {
        LabelVotes {
            counts: vec![[0; 32]; cells],
        }
    }

    /// One vote for `class` (below 32) in `cell`.
    pub fn add(&mut self, cell: usize, class: u8) {
        let slot = &mut self.counts[cell][class as usize % 32];
        *slot = slot.saturating_add(1);
    }

    /// As [`LabelVotes::winners`] over a grid `width` cells wide, with each empty cell given
    /// the winner of its 3 × 3 neighbourhood's votes (sampling gaps close; wider gaps stay
    /// empty).
    pub fn winners_filled(&self, width: usize) -> Vec<u8> {
        let height = self.counts.len() / width.max(1);
        let mut out = self.winners();
        for y in 0..height {
            for x in 0..width {
                if out[y * width + x] != EMPTY_CLASS {
                    continue;
                }
                let mut sum = [0u16; 32];
                for ny in y.saturating_sub(1)..(y + 2).min(height) {
                    for nx in x.saturating_sub(1)..(x + 2).min(width) {
                        for (s, c) in sum.iter_mut().zip(&self.counts[ny * width + nx]) {
                            *s = s.saturating_add(*c);
                        }
                    }
                }
                out[y * width + x] = winner(&sum);
            }
        }
        out
    }

    /// The winning class of each cell ([`EMPTY_CLASS`] where no votes).
    pub fn winners(&self) -> Vec<u8> {
        self.counts.iter().map(winner).collect()
    }
}

/// The class with the most votes; in priority order, so the first of equals wins.
pub fn winner(counts: &[u16; 32]) -> u8 {
    let mut best = (0u16, EMPTY_CLASS);
    for c in BEV_PRIORITY {
        let n = counts[c.0 as usize];
        if n > best.0 {
            best = (n, c.0);
        }
    }
    best.1
}

/// Layer name of the bird's-eye label raster (u8 class ids, [`EMPTY_CLASS`] where nothing).
pub const BEV_LABEL_LAYER: &str = "bev_label";
/// Layer name of the ground-height raster (f32 metres, map frame; NaN where unknown).
pub const GROUND_HEIGHT_LAYER: &str = "ground_height_m";
/// Layer name of the ground-intensity raster (f32, the source's units; NaN where unknown).
pub const INTENSITY_LAYER: &str = "intensity";

/// One raster over the union of `tiles` (all of the same name, type and resolution, aligned
/// to one grid, as a map's tile rasters are); cells no tile covers are [`EMPTY_CLASS`] or
/// NaN. `None` when `tiles` is empty or they do not match.
///
/// ```
/// use priormap_formats::map::{Raster, RasterData};
/// use priormap_formats::map::raster::mosaic;
/// let tile = |x: f64, v: u8| Raster {
///     name: "bev_label".into(), width: 2, height: 2, resolution_m: 0.5,
///     origin_xy_m: [x, 0.0], data: RasterData::U8(vec![v; 4]),
/// };
/// let (a, b) = (tile(0.0, 1), tile(1.0, 2));
/// let m = mosaic(&[&a, &b]).unwrap();
/// assert_eq!((m.width, m.height), (4, 2));
/// assert_eq!(m.data, RasterData::U8(vec![1, 1, 2, 2, 1, 1, 2, 2]));
/// ```
pub fn mosaic(tiles: &[&Raster]) -> Option<Raster> {
    let first = tiles.first()?;
    let res = first.resolution_m;
    let mut min = [f64::INFINITY; 2];
    let mut max = [f64::NEG_INFINITY; 2];
    for t in tiles {
        let same_kind = std::mem::discriminant(&t.data) == std::mem::discriminant(&first.data);
        if t.name != first.name || (t.resolution_m - res).abs() > 1e-9 || !same_kind {
            return None;
        }
        for k in 0..2 {
            let size = [t.width, t.height][k] as f64 * res;
            min[k] = min[k].min(t.origin_xy_m[k]);
            max[k] = max[k].max(t.origin_xy_m[k] + size);
        }
    }
    let width = ((max[0] - min[0]) / res).round() as usize;
    let height = ((max[1] - min[1]) / res).round() as usize;
    let mut data = match first.data {
        RasterData::U8(_) => RasterData::U8(vec![EMPTY_CLASS; width * height]),
        RasterData::F32(_) => RasterData::F32(vec![f32::NAN; width * height]),
    };
    for t in tiles {
        let c0 = ((t.origin_xy_m[0] - min[0]) / res).round() as usize;
        let r0 = ((t.origin_xy_m[1] - min[1]) / res).round() as usize;
        let tw = t.width as usize;
        for r in 0..t.height as usize {
            let dst = (r0 + r) * width + c0;
            let src = r * tw;
            match (&mut data, &t.data) {
                (RasterData::U8(d), RasterData::U8(s)) => {
                    d[dst..dst + tw].copy_from_slice(&s[src..src + tw])
                }
                (RasterData::F32(d), RasterData::F32(s)) => {
                    d[dst..dst + tw].copy_from_slice(&s[src..src + tw])
                }
                _ => return None,
            }
        }
    }
    Some(Raster {
        name: first.name.clone(),
        width: width as u32,
        height: height as u32,
        resolution_m: res,
        origin_xy_m: min,
        data,
    })
}
