//! The ground's height under a particle: the median height of the map's ground-class points
//! per square cell, so a particle stands at its camera height above the pavement it is on.

use std::collections::HashMap;

use priormap_formats::{ClassId, PointCloud};

/// Ground heights on a square grid, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundGrid {
    cell_m: f64,
    heights: HashMap<[i64; 2], f64>,
}

/// Classes a pedestrian stands on.
fn is_walkable(c: ClassId) -> bool {
    [
        ClassId::ROAD,
        ClassId::SIDEWALK,
        ClassId::CROSSWALK,
        ClassId::TACTILE_WARNING,
        ClassId::TACTILE_GUIDING,
        ClassId::CURB_RAMP,
        ClassId::TERRAIN,
    ]
    .contains(&c)
}

impl GroundGrid {
    /// The median height of the walkable points of `cloud` in each `cell_m` cell.
    pub fn new(cloud: &PointCloud, cell_m: f64) -> GroundGrid {
        let mut cells: HashMap<[i64; 2], Vec<f64>> = HashMap::new();
        if let Some(classes) = cloud.classes() {
            for (i, c) in classes.iter().enumerate() {
                if is_walkable(*c) {
                    let p = cloud.point(i);
                    let key = [
                        (p[0] / cell_m).floor() as i64,
                        (p[1] / cell_m).floor() as i64,
                    ];
                    cells.entry(key).or_default().push(p[2]);
                }
            }
        }
        let heights = cells
            .into_iter()
            .map(|(k, mut z)| {
                z.sort_by(f64::total_cmp);
                (k, z[z.len() / 2])
            })
            .collect();
        GroundGrid { cell_m, heights }
    }

    /// The ground height at `xy_m` (map frame): its cell's, or the nearest cell's within two
    /// cells; `None` off the mapped ground.
    pub fn height_at(&self, xy_m: [f64; 2]) -> Option<f64> {
        let key = [
            (xy_m[0] / self.cell_m).floor() as i64,
            (xy_m[1] / self.cell_m).floor() as i64,
        ];
        if let Some(z) = self.heights.get(&key) {
            return Some(*z);
        }
        let mut best: Option<(i64, f64)> = None;
        for dx in -2i64..=2 {
            for dy in -2i64..=2 {
                if let Some(z) = self.heights.get(&[key[0] + dx, key[1] + dy]) {
                    let d = dx * dx + dy * dy;
                    if best.is_none_or(|b| d < b.0) {
                        best = Some((d, *z));
                    }
                }
            }
        }
        best.map(|b| b.1)
    }
}
