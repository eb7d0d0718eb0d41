//! Bird's-eye label grids: square cells on the ground, each holding the class most of its
//! points show (ties to the higher priority). The map's raster and the camera's patch are built
//! by the same vote, from points no higher than `max_height_m` above the ground, so a building
//! lands on its footprint line at street level on both sides.

use priormap_formats::map::raster::LabelVotes;
use priormap_formats::map::{Raster, RasterData};
use priormap_formats::PointCloud;

use crate::ground::GroundGrid;

/// Empty cells (nothing seen, or no map data).
pub const EMPTY: u8 = priormap_formats::map::raster::EMPTY_CLASS;

/// A label grid: `width × height` cells of `cell_m`, row 0 at the south edge (`origin_xy_m`
/// is the south-west corner, map frame).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelGrid {
    /// The south-west corner, metres.
    pub origin_xy_m: [f64; 2],
    /// Cell side, metres.
    pub cell_m: f64,
    /// Cells along x.
    pub width: usize,
    /// Cells along y.
    pub height: usize,
    /// Class per cell, row-major from the south row ([`EMPTY`] where none).
    pub class: Vec<u8>,
}

impl LabelGrid {
    /// The grid of the static labelled points of `cloud` no higher than `max_height_m` above
    /// the ground of `ground`, over the box `min_xy_m`..`max_xy_m`.
    pub fn from_points(
        cloud: &PointCloud,
        ground: &GroundGrid,
        min_xy_m: [f64; 2],
        max_xy_m: [f64; 2],
        cell_m: f64,
        max_height_m: f64,
    ) -> LabelGrid {
        let classes = cloud.classes().unwrap_or_default();
        let width = ((max_xy_m[0] - min_xy_m[0]) / cell_m).ceil().max(1.0) as usize;
        let height = ((max_xy_m[1] - min_xy_m[1]) / cell_m).ceil().max(1.0) as usize;
        let mut votes = LabelVotes::new(width * height);
        for (i, c) in classes.iter().enumerate() {
            if !c.is_static_labelled() {
                continue;
            }
            let p = cloud.point(i);
            let (fx, fy) = ((p[0] - min_xy_m[0]) / cell_m, (p[1] - min_xy_m[1]) / cell_m);
            if fx < 0.0 || fy < 0.0 || fx >= width as f64 || fy >= height as f64 {
                continue;
            }
            let Some(g) = ground.height_at([p[0], p[1]]) else {
                continue;
            };
            if p[2] - g > max_height_m {
                continue;
            }
            votes.add(fy as usize * width + fx as usize, c.0);
        }
        LabelGrid {
            origin_xy_m: min_xy_m,
            cell_m,
            width,
            height,
            class: votes.winners(),
        }
    }

    /// The window `min_xy_m`..`max_xy_m` of a stored label raster (the map's `bev_label`
    /// layer, south row first), cells outside the raster empty; `None` when the raster is not
    /// of class ids or its cells are not `cell_m` wide.
    pub fn from_raster(
        raster: &Raster,
        min_xy_m: [f64; 2],
        max_xy_m: [f64; 2],
        cell_m: f64,
    ) -> Option<LabelGrid> {
        let RasterData::U8(cells) = &raster.data else {
            return None;
        };
        if (raster.resolution_m - cell_m).abs() > 1e-9 {
            return None;
        }
        // Snap the window to the raster's grid, so cells are copied, not resampled.
        let c0 = ((min_xy_m[0] - raster.origin_xy_m[0]) / cell_m).floor() as i64;
        let r0 = ((min_xy_m[1] - raster.origin_xy_m[1]) / cell_m).floor() as i64;
        let width = ((max_xy_m[0] - min_xy_m[0]) / cell_m).ceil().max(1.0) as usize;
        let height = ((max_xy_m[1] - min_xy_m[1]) / cell_m).ceil().max(1.0) as usize;
        let (rw, rh) = (raster.width as i64, raster.height as i64);
        let mut class = vec![EMPTY; width * height];
        for y in 0..height {
            let ry = r0 + y as i64;
            if ry < 0 || ry >= rh {
                continue;
            }
            for x in 0..width {
                let rx = c0 + x as i64;
                if rx >= 0 && rx < rw {
                    class[y * width + x] = cells[(ry * rw + rx) as usize];
                }
            }
        }
        Some(LabelGrid {
            origin_xy_m: [
                raster.origin_xy_m[0] + c0 as f64 * cell_m,
                raster.origin_xy_m[1] + r0 as f64 * cell_m,
            ],
            cell_m,
            width,
            height,
            class,
        })
    }

    /// The cell holding `xy_m`, if inside.
    pub fn cell_of(&self, xy_m: [f64; 2]) -> Option<(usize, usize)> {
        let fx = (xy_m[0] - self.origin_xy_m[0]) / self.cell_m;
        let fy = (xy_m[1] - self.origin_xy_m[1]) / self.cell_m;
        (fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64)
            .then_some((fx as usize, fy as usize))
    }

    /// The centre of cell (`ix`, `iy`), metres.
    pub fn centre_of(&self, ix: i64, iy: i64) -> [f64; 2] {
        [
            self.origin_xy_m[0] + (ix as f64 + 0.5) * self.cell_m,
            self.origin_xy_m[1] + (iy as f64 + 0.5) * self.cell_m,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_of_a_stored_raster_copies_its_cells() {
        let raster = Raster {
            name: "bev_label".into(),
            width: 4,
            height: 3,
            resolution_m: 0.5,
            origin_xy_m: [10.0, 20.0],
            data: RasterData::U8((0..12).collect()),
        };
        // From (10.5, 20.5) to (12.5, 21.5): columns 1–4 (4 outside), rows 1–2.
        let g = LabelGrid::from_raster(&raster, [10.6, 20.7], [12.6, 21.7], 0.5).unwrap();
        assert_eq!(g.origin_xy_m, [10.5, 20.5]);
        assert_eq!((g.width, g.height), (4, 2));
        assert_eq!(g.class, vec![5, 6, 7, EMPTY, 9, 10, 11, EMPTY]);
        assert!(LabelGrid::from_raster(&raster, [10.0, 20.0], [11.0, 21.0], 0.1).is_none());
    }
}
