//! Point labels painted from annotation areas: a point inside an area and within a height band
//! of the local ground takes the area's class. Where areas overlap, the class first in
//! [`BEV_PRIORITY`](priormap_formats::map::raster::BEV_PRIORITY) wins (tactile plates over crosswalks over curb ramps over curbs over
//! sidewalks over road), so a plate drawn on a crosswalk stays a plate. Painting describes
//! surfaces: points that already carry a structure, nature or object class (a pole's foot, a
//! wall's base) keep it; unlabelled and ground-class points are repainted.

use priormap_formats::cloud::Labels;
use priormap_formats::taxonomy::ClassKind;
use priormap_formats::{ClassId, LabelScheme, PointCloud};
use rayon::prelude::*;

use crate::annotation::{Area, AreaIndex};
use crate::ground::GroundSurface;

/// Settings of [`paint`], metres.
#[derive(Debug, Clone, PartialEq)]
pub struct PaintConfig {
    /// How far below the local ground a painted point may lie, metres.
    pub below_ground_m: f64,
    /// How far above the local ground a painted point may lie, metres (a curb's face and top).
    pub above_ground_m: f64,
    /// How far to look for ground under a point where its own cell saw none, metres.
    pub ground_reach_m: f64,
}

impl Default for PaintConfig {
    fn default() -> Self {
        PaintConfig {
            below_ground_m: 0.2,
            above_ground_m: 0.2,
            ground_reach_m: 1.0,
        }
    }
}

/// What [`paint`] changed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PaintReport {
    /// Points that took an area's class.
    pub painted: usize,
    /// Painted points per class, in class order.
    pub per_class: Vec<(ClassId, usize)>,
}

/// Paints `cloud`'s labels from `areas` (map frame) over the ground `surface`. Deterministic
/// for any thread count.
pub fn paint(
    cloud: &mut PointCloud,
    surface: &GroundSurface,
    areas: &[Area],
    cfg: &PaintConfig,
) -> PaintReport {
    let mut classes = cloud
        .classes()
        .unwrap_or_else(|| vec![ClassId::UNLABELED; cloud.len()]);
    let index = AreaIndex::new(areas);
    let cloud_ref = &*cloud;
    let new: Vec<Option<ClassId>> = (0..cloud.len())
        .into_par_iter()
        .map(|i| {
            let kind = classes[i].info().map_or(ClassKind::None, |c| c.kind);
            if !matches!(kind, ClassKind::None | ClassKind::Ground) {
                return None;
            }
            let p = cloud_ref.point(i);
            let xy = [p[0], p[1]];
            let class = index.class_at(xy)?;
            let g = surface.height_at(xy, cfg.ground_reach_m)?;
            (p[2] >= g - cfg.below_ground_m && p[2] <= g + cfg.above_ground_m).then_some(class)
        })
        .collect();
    let mut counts = [0usize; 256];
    for (c, n) in classes.iter_mut().zip(&new) {
        if let Some(n) = n {
            *c = *n;
            counts[n.0 as usize] += 1;
        }
    }
    cloud.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: classes.iter().map(|c| c.0 as u32).collect(),
    });
    PaintReport {
        painted: counts.iter().sum(),
        per_class: counts
            .iter()
            .enumerate()
            .filter(|(_, n)| **n > 0)
            .map(|(c, n)| (ClassId(c as u8), *n))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotation::Shape;
    use crate::ground::{segment, GroundConfig};

    fn rect(id: &str, class: ClassId, x0: f64, y0: f64, x1: f64, y1: f64) -> Area {
        Area {
            id: id.into(),
            class,
            shape: Shape::Polygon {
                outer_m: vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]],
                holes_m: Vec::new(),
            },
        }
    }

    #[test]
    fn priority_decides_overlaps_and_the_band_keeps_raised_points() {
        let mut pts = Vec::new();
        for i in 0..100 {
            for j in 0..100 {
                pts.push([i as f64 * 0.1 + 0.05, j as f64 * 0.1 + 0.05, 0.0]);
            }
        }
        pts.push([5.05, 5.05, 1.5]);
        let mut cloud = PointCloud::from_points([0.0; 3], pts);
        let seg = segment(&cloud, &GroundConfig::default());
        let areas = [
            rect("road", ClassId::ROAD, 0.0, 0.0, 10.0, 10.0),
            rect("cw", ClassId::CROSSWALK, 2.0, 2.0, 8.0, 8.0),
            rect("plate", ClassId::TACTILE_WARNING, 4.0, 4.0, 6.0, 6.0),
        ];
        let report = paint(&mut cloud, &seg.surface, &areas, &PaintConfig::default());
        let c = cloud.classes().unwrap();
        let at = |x: usize, y: usize| c[x * 100 + y];
        assert_eq!(at(1, 1), ClassId::ROAD);
        assert_eq!(at(30, 30), ClassId::CROSSWALK);
        assert_eq!(at(50, 50), ClassId::TACTILE_WARNING);
        assert_eq!(c[10_000], ClassId::UNLABELED, "1.5 m above the ground");
        assert_eq!(report.painted, 10_000);
        assert_eq!(
            report.per_class,
            vec![
                (ClassId::ROAD, 6400),
                (ClassId::CROSSWALK, 3200),
                (ClassId::TACTILE_WARNING, 400)
            ]
        );
    }
}
