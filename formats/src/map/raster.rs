//! Raster layers of a tile: a regular grid over the ground plane (bird's-eye labels, heights).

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
