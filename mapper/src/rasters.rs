//! The bird's-eye rasters of a tile: what a pedestrian's camera would see of each cell from
//! above (labels), the ground's height and the ground's LiDAR intensity. Bird's-eye
//! localization matches against the label raster.
//!
//! - `bev_label`: the static labelled points no higher than `max_height_m` above the ground
//!   vote, the majority wins and ties go by [`BEV_PRIORITY`](priormap_formats::map::raster::BEV_PRIORITY)
//!   (a building lands on its footprint, a canopy above the sidewalk does not hide it); an
//!   empty cell takes the vote of its 3 × 3 neighbourhood, so sampling gaps close. Where
//!   annotation areas are given, a cell whose centre lies in one takes the area's class (over
//!   mapped ground, for ground classes) unless its points voted for something that is not ground (a pole, a
//!   wall): a drawn outline is sharper than the points' vote.
//! - `ground_height_m`: the mean height of the ground points of the cell; where the cell holds
//!   none, the ground surface's height there; NaN off the mapped ground.
//! - `intensity`: the mean intensity of the cell's ground points (only for clouds that carry
//!   intensity); NaN where none.

use priormap_formats::map::raster::{
    LabelVotes, BEV_LABEL_LAYER, GROUND_HEIGHT_LAYER, INTENSITY_LAYER,
};
use priormap_formats::map::{Raster, RasterData};
use priormap_formats::taxonomy::ClassKind;
use priormap_formats::{ClassId, PointCloud};

use crate::annotation::AreaIndex;

use crate::ground::GroundSurface;

/// Settings of the rasters, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct RasterConfig {
    /// Cell side, metres (it should divide the tile size).
    pub resolution_m: f64,
    /// Highest point above the ground that votes for a label, metres.
    pub max_height_m: f64,
}

impl Default for RasterConfig {
    fn default() -> Self {
        RasterConfig {
            resolution_m: 0.1,
            max_height_m: 2.0,
        }
    }
}

/// The rasters of the square `min_xy_m` .. `min_xy_m + size_m` from the points `indices` of
/// `cloud` (with their map classes `classes`, of the whole cloud, when it is labelled), whose
/// ground is `surface` (computed over the whole map) and `is_ground` (a flag per point of
/// `cloud`), with the annotation `areas` (none for a map not yet annotated).
#[allow(clippy::too_many_arguments)]
pub fn square_rasters(
    cloud: &PointCloud,
    classes: Option<&[ClassId]>,
    indices: &[usize],
    surface: &GroundSurface,
    is_ground: &[bool],
    areas: &AreaIndex,
    min_xy_m: [f64; 2],
    size_m: f64,
    cfg: &RasterConfig,
) -> Vec<Raster> {
    let n = (size_m / cfg.resolution_m).round().max(1.0) as usize;
    let mut votes = LabelVotes::new(n * n);
    let mut height_sum = vec![(0.0f64, 0u32); n * n];
    let mut intensity_sum = vec![(0.0f64, 0u32); n * n];
    for &i in indices {
        let p = cloud.point(i);
        let (fx, fy) = (
            (p[0] - min_xy_m[0]) / cfg.resolution_m,
            (p[1] - min_xy_m[1]) / cfg.resolution_m,
        );
        if fx < 0.0 || fy < 0.0 || fx >= n as f64 || fy >= n as f64 {
            continue;
        }
        let cell = fy as usize * n + fx as usize;
        if is_ground[i] {
            let h = &mut height_sum[cell];
            *h = (h.0 + p[2], h.1 + 1);
            if let Some(v) = &cloud.intensity {
                let s = &mut intensity_sum[cell];
                *s = (s.0 + v[i] as f64, s.1 + 1);
            }
        }
        if let Some(c) = classes.map(|c| c[i]) {
            if c.is_static_labelled()
                && surface
                    .height_at([p[0], p[1]], 1.0)
                    .is_some_and(|g| p[2] - g <= cfg.max_height_m)
            {
                votes.add(cell, c.0);
            }
        }
    }
    let centre = |cell: usize| {
        [
            min_xy_m[0] + ((cell % n) as f64 + 0.5) * cfg.resolution_m,
            min_xy_m[1] + ((cell / n) as f64 + 0.5) * cfg.resolution_m,
        ]
    };
    let mut labels = votes.winners_filled(n);
    for (cell, label) in labels.iter_mut().enumerate() {
        let voted = ClassId(*label).info().map_or(ClassKind::None, |c| c.kind);
        if !matches!(voted, ClassKind::None | ClassKind::Ground) {
            continue;
        }
        let xy = centre(cell);
        if let Some(c) = areas.class_at(xy) {
            // Ground classes need mapped ground under them; a drawn footprint (a building)
            // holds its class even where no point was seen inside it.
            let is_ground = c.info().is_some_and(|i| i.kind == ClassKind::Ground);
            if !is_ground || surface.height_at(xy, cfg.resolution_m).is_some() {
                *label = c.0;
            }
        }
    }
    let raster = |name: &str, data: RasterData| Raster {
        name: name.to_string(),
        width: n as u32,
        height: n as u32,
        resolution_m: cfg.resolution_m,
        origin_xy_m: min_xy_m,
        data,
    };
    let heights = height_sum
        .iter()
        .enumerate()
        .map(|(cell, (sum, count))| {
            if *count > 0 {
                return (sum / *count as f64) as f32;
            }
            surface
                .height_at(centre(cell), 0.0)
                .map_or(f32::NAN, |h| h as f32)
        })
        .collect();
    let mut out = vec![
        raster(BEV_LABEL_LAYER, RasterData::U8(labels)),
        raster(GROUND_HEIGHT_LAYER, RasterData::F32(heights)),
    ];
    if cloud.intensity.is_some() {
        let mean = intensity_sum
            .iter()
            .map(|(s, c)| {
                if *c > 0 {
                    (s / *c as f64) as f32
                } else {
                    f32::NAN
                }
            })
            .collect();
        out.push(raster(INTENSITY_LAYER, RasterData::F32(mean)));
    }
    out
}
