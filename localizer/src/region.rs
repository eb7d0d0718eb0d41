//! The part of a map a moving user needs: the bird's-eye label grid (pooled for searching)
//! and the ground heights of a square around them, loaded from the tiles it touches. A
//! session's [`crate::session::Localizer`] loads one where the user is and another when they
//! near its edge, so memory follows the region's size, not the map's.

use priormap_formats::map::Map;
use priormap_formats::FormatError;

use crate::bev::grid::LabelGrid;
use crate::bev::search::Searcher;
use crate::ground::GroundGrid;
use crate::map_view::MapView;

/// Levels of the bird's-eye search's pooled grids (the coarsest node 2⁷ cells wide).
pub const SEARCH_LEVELS: usize = 8;

/// A square of the map, ready to localize in.
pub struct MapRegion {
    /// The label grid, pooled for branch and bound.
    pub searcher: Searcher,
    /// Ground heights, 1 m cells.
    pub ground: GroundGrid,
    /// The square's corners (clipped to the map), map frame, metres.
    pub min_xy_m: [f64; 2],
    /// …
    pub max_xy_m: [f64; 2],
    /// Which of the square's sides (−x, −y, +x, +y) are the map's own edge: nothing lies
    /// beyond them to load.
    pub map_edge: [bool; 4],
}

impl MapRegion {
    /// Loads the square of half side `half_m` around `center_xy_m` (clipped to the map's
    /// bounds) at `cell_m` cells: the map's stored label raster when its tiles carry one,
    /// else a grid voted from the labelled points up to `max_height_m` above the ground.
    /// Tiles outside the square are not read.
    pub fn load(
        map: &Map,
        center_xy_m: [f64; 2],
        half_m: f64,
        cell_m: f64,
        max_height_m: f64,
    ) -> Result<MapRegion, FormatError> {
        let view = MapView::load_around(map, center_xy_m, half_m)?;
        let ground = GroundGrid::new(&view.points, 1.0);
        let bounds = map.manifest().bounds();
        let lo = [
            (center_xy_m[0] - half_m).max(bounds.min[0]),
            (center_xy_m[1] - half_m).max(bounds.min[1]),
        ];
        let hi = [
            (center_xy_m[0] + half_m)
                .min(bounds.max[0])
                .max(lo[0] + cell_m),
            (center_xy_m[1] + half_m)
                .min(bounds.max[1])
                .max(lo[1] + cell_m),
        ];
        let grid = view
            .label_raster
            .as_ref()
            .and_then(|r| LabelGrid::from_raster(r, lo, hi, cell_m))
            .unwrap_or_else(|| {
                LabelGrid::from_points(&view.points, &ground, lo, hi, cell_m, max_height_m)
            });
        let map_edge = [
            lo[0] <= bounds.min[0],
            lo[1] <= bounds.min[1],
            hi[0] >= bounds.max[0],
            hi[1] >= bounds.max[1],
        ];
        Ok(MapRegion {
            searcher: Searcher::new(grid, SEARCH_LEVELS),
            ground,
            min_xy_m: lo,
            max_xy_m: hi,
            map_edge,
        })
    }

    /// A whole map's grid and ground already at hand (a test, a small map in memory).
    pub fn from_parts(grid: LabelGrid, ground: GroundGrid) -> MapRegion {
        let min_xy_m = grid.origin_xy_m;
        let max_xy_m = [
            min_xy_m[0] + grid.width as f64 * grid.cell_m,
            min_xy_m[1] + grid.height as f64 * grid.cell_m,
        ];
        MapRegion {
            searcher: Searcher::new(grid, SEARCH_LEVELS),
            ground,
            min_xy_m,
            max_xy_m,
            map_edge: [true; 4],
        }
    }

    /// Whether the region serves a user at `xy_m`: at least `margin_m` inside each side,
    /// or the map ends there anyway.
    pub fn covers(&self, xy_m: [f64; 2], margin_m: f64) -> bool {
        (0..2).all(|k| {
            (self.map_edge[k] || xy_m[k] - self.min_xy_m[k] >= margin_m)
                && (self.map_edge[k + 2] || self.max_xy_m[k] - xy_m[k] >= margin_m)
        })
    }
}
