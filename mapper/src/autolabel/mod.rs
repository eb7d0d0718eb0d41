//! Auto-labelling of a map's ground with no annotation given: road and sidewalk from height,
//! curbs from height steps, crosswalks from painted stripes. The results are point labels and
//! proposed annotations (`source=auto`) for a person to accept or edit.
//!
//! 1. Ground segmentation, then a 10 cm raster of ground height and intensity.
//! 2. Low ground: within `road_band_m` of the lowest ground within `road_window_m` (a street
//!    sloping more than about `road_band_m / road_window_m` needs a plane fit, not yet done).
//! 3. Curbs: low cells stepping up by `min_curb_step_m` or more within two cells; the edge
//!    points chained into lines; the raised cells within `curb_width_m` of an edge are curb.
//!    Sidewalk is the ground reached from the curbs' tops without stepping down (it may sink
//!    by `max_slope`); road is the low ground that is not sidewalk; other raised ground is
//!    sidewalk too.
//! 4. Crosswalks: bright road cells (Otsu) on flat ground, bar-shaped blobs, rows of parallel
//!    bars.
//! 5. Tactile plates: beyond each crosswalk end, off the flat road, the largest patch whose
//!    intensity stands out from that pavement's median.

pub mod crosswalks;
pub mod curbs;
pub mod plates;
pub mod surface;

use priormap_formats::cloud::Labels;
use priormap_formats::georef::Georef;
use priormap_formats::map::annotation::{Feature, Geometry};
use priormap_formats::map::FeatureCollection;
use priormap_formats::{ClassId, LabelScheme, PointCloud};

use crate::ground::GroundSegmentation;
use crosswalks::{self as crossw, FoundCrosswalk, StripeConfig};
use surface::GroundRaster;

/// Settings of [`autolabel`], with units in their names.
#[derive(Debug, Clone, PartialEq)]
pub struct AutoLabelConfig {
    /// Raster cell, metres.
    pub cell_m: f64,
    /// Half side of the window in which the lowest ground is the road level, metres.
    pub road_window_m: f64,
    /// Ground within this height of the road level is road, metres.
    pub road_band_m: f64,
    /// How fast the level carried from a curb may sink, per metre walked away from it (rise
    /// over run; curbs run all along a sidewalk, so this only needs to cover its cross slope).
    pub max_slope: f64,
    /// Smallest height step that is a curb, metres.
    pub min_curb_step_m: f64,
    /// Width of the curb stones behind the edge, metres.
    pub curb_width_m: f64,
    /// Shortest curb line kept, metres.
    pub min_curb_length_m: f64,
    /// Fewest share of the road's intensity variance the paint threshold must explain (0–1);
    /// below it the road is taken to hold no paint.
    pub min_paint_separation: f64,
    /// Steepest ground that paint stripes are looked for on (rise over run).
    pub max_paint_slope: f64,
    /// Stripes.
    pub stripes: StripeConfig,
}

impl Default for AutoLabelConfig {
    fn default() -> Self {
        AutoLabelConfig {
            cell_m: 0.1,
            road_window_m: 3.0,
            road_band_m: 0.05,
            max_slope: 0.01,
            min_curb_step_m: 0.08,
            curb_width_m: 0.15,
            min_curb_length_m: 1.0,
            min_paint_separation: 0.6,
            max_paint_slope: 0.04,
            stripes: StripeConfig::default(),
        }
    }
}

/// What the auto-labeller found.
#[derive(Debug, Clone, PartialEq)]
pub struct AutoLabels {
    /// Curb face lines, metres (map frame).
    pub curb_lines_m: Vec<Vec<[f64; 2]>>,
    /// Crosswalks.
    pub crosswalks: Vec<FoundCrosswalk>,
    /// Tactile warning plates at the crosswalks' ends.
    pub plates: Vec<plates::FoundPlate>,
    /// Ground points labelled, per class (road, sidewalk, curb, crosswalk, tactile_warning).
    pub labelled: Vec<(ClassId, usize)>,
}

/// Labels the unlabelled ground points of `cloud` (road, sidewalk, curb, crosswalk, tactile
/// plate) and returns
/// what was found. Points that carry a label keep it.
pub fn autolabel(
    cloud: &mut PointCloud,
    seg: &GroundSegmentation,
    cfg: &AutoLabelConfig,
) -> AutoLabels {
    // 1. The ground raster.
    let g = GroundRaster::new(cloud, seg, cfg.cell_m);
    let n = g.width * g.height;

    // 2. Low ground: within `road_band_m` of the lowest ground nearby.
    let low = g.low_envelope(cfg.road_window_m);
    let is_low =
        |c: usize| !g.height_m[c].is_nan() && g.height_m[c] - low[c] <= cfg.road_band_m as f32;
    let low_cells: Vec<bool> = (0..n).map(is_low).collect();

    // 3. Curbs where low ground steps up; the sidewalk is the raised ground reached from
    //    their tops; road is the low ground that is not sidewalk.
    let edges = curbs::edges(&g, &low_cells, cfg.min_curb_step_m);
    let raised = curbs::raised_from_curbs(&g, &edges, 0.04, cfg.road_band_m, cfg.max_slope);
    let road: Vec<bool> = (0..n).map(|c| low_cells[c] && !raised[c]).collect();
    // The curbs proper: steps up from the road itself (not from a sidewalk to a wall's foot).
    let points: Vec<[f64; 2]> = curbs::edges(&g, &road, cfg.min_curb_step_m)
        .iter()
        .map(|e| e.xy_m)
        .collect();
    let curb_lines_m = curbs::chain(
        &curbs::thin(&points, cfg.cell_m),
        2.5 * cfg.cell_m,
        0.03,
        cfg.min_curb_length_m,
    );
    let mut curb = vec![false; n];
    let reach = (cfg.curb_width_m / cfg.cell_m).round() as i64;
    for e in &points {
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let p = [e[0] + dx as f64 * cfg.cell_m, e[1] + dy as f64 * cfg.cell_m];
                let d2 = (p[0] - e[0]).powi(2) + (p[1] - e[1]).powi(2);
                if let Some(c) = g.cell_of(p) {
                    if !road[c] && d2 <= cfg.curb_width_m * cfg.curb_width_m {
                        curb[c] = true;
                    }
                }
            }
        }
    }

    // 4. Crosswalks from bright road cells.
    let road_intensity: Vec<f32> = (0..n)
        .filter(|c| road[*c])
        .map(|c| g.intensity[c])
        .collect();
    let crosswalks = match crossw::otsu(&road_intensity) {
        Some((threshold, separation)) if separation >= cfg.min_paint_separation => {
            // Paint lies on the flat carriageway: sloped cells (a ramp's foot, its plate) are
            // left out even where they are bright.
            let slope = g.slope(2);
            let bright: Vec<bool> = (0..n)
                .map(|c| {
                    road[c] && g.intensity[c] > threshold && slope[c] <= cfg.max_paint_slope as f32
                })
                .collect();
            let found = crossw::stripes(&g, &bright, &cfg.stripes);
            crossw::group(&found, &cfg.stripes)
        }
        _ => Vec::new(),
    };
    // 5. Plates: the pavement beyond each crosswalk end that stands out in intensity.
    let slope = g.slope(2);
    let flat_road: Vec<bool> = (0..n)
        .map(|c| road[c] && slope[c] <= cfg.max_paint_slope as f32)
        .collect();
    let plates = plates::plates(&g, &crosswalks, &flat_road);

    // Point labels from the cells, for unlabelled ground points.
    let area = |class, ring: &Vec<[f64; 2]>| crate::annotation::Area {
        id: String::new(),
        class,
        shape: crate::annotation::Shape::Polygon {
            outer_m: ring.clone(),
            holes_m: Vec::new(),
        },
    };
    let areas: Vec<crate::annotation::Area> = crosswalks
        .iter()
        .map(|c| area(ClassId::CROSSWALK, &c.ring_m))
        .chain(
            plates
                .iter()
                .map(|p| area(ClassId::TACTILE_WARNING, &p.ring_m)),
        )
        .collect();
    let index = crate::annotation::AreaIndex::new(&areas);
    let mut classes = cloud
        .classes()
        .unwrap_or_else(|| vec![ClassId::UNLABELED; cloud.len()]);
    let mut counts = [0usize; 5];
    const OUT: [ClassId; 5] = [
        ClassId::ROAD,
        ClassId::SIDEWALK,
        ClassId::CURB,
        ClassId::CROSSWALK,
        ClassId::TACTILE_WARNING,
    ];
    for (i, class) in classes.iter_mut().enumerate() {
        if !seg.is_ground[i] || *class != ClassId::UNLABELED {
            continue;
        }
        let p = cloud.point(i);
        let Some(c) = g.cell_of([p[0], p[1]]) else {
            continue;
        };
        let k = match index.class_at([p[0], p[1]]) {
            Some(ClassId::TACTILE_WARNING) => 4,
            Some(_) if road[c] => 3,
            _ if curb[c] => 2,
            _ if road[c] => 0,
            _ if g.height_m[c].is_nan() => continue,
            _ => 1,
        };
        *class = OUT[k];
        counts[k] += 1;
    }
    cloud.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: classes.iter().map(|c| c.0 as u32).collect(),
    });
    AutoLabels {
        curb_lines_m,
        crosswalks,
        plates,
        labelled: OUT.iter().copied().zip(counts).collect(),
    }
}

/// The findings as proposed annotations (`source=auto`) in WGS84: crosswalk polygons with
/// their bearing and stripe count, tactile plates naming their crosswalk, curb face lines.
pub fn proposals(found: &AutoLabels, georef: &Georef) -> FeatureCollection {
    let pos = |p: &[f64; 2]| {
        let w = georef.to_wgs84([p[0], p[1], 0.0]);
        vec![w.lon_deg, w.lat_deg]
    };
    let feature = |id: String, geometry: Geometry, mut props: serde_json::Value| {
        props["id"] = id.clone().into();
        props["source"] = "auto".into();
        Feature {
            kind: "Feature".into(),
            id: Some(id.into()),
            geometry: Some(geometry),
            properties: props.as_object().cloned().unwrap_or_default(),
        }
    };
    let mut features = Vec::new();
    for (k, c) in found.crosswalks.iter().enumerate() {
        features.push(feature(
            format!("auto_crosswalk_{k}"),
            Geometry::Polygon(vec![c.ring_m.iter().map(pos).collect()]),
            serde_json::json!({"class": "crosswalk", "footway": "crossing",
                "bearing_deg": (c.bearing_deg * 10.0).round() / 10.0, "stripes": c.stripes}),
        ));
    }
    for (k, p) in found.plates.iter().enumerate() {
        features.push(feature(
            format!("auto_plate_{k}"),
            Geometry::Polygon(vec![p.ring_m.iter().map(pos).collect()]),
            serde_json::json!({"class": "tactile_warning", "tactile_paving": "yes",
                "crosswalk": format!("auto_crosswalk_{}", p.crosswalk), "role": p.role}),
        ));
    }
    for (k, line) in found.curb_lines_m.iter().enumerate() {
        features.push(feature(
            format!("auto_curb_{k}"),
            Geometry::LineString(line.iter().map(pos).collect()),
            serde_json::json!({"class": "curb", "barrier": "kerb", "kerb": "raised", "edge": "face"}),
        ));
    }
    FeatureCollection {
        kind: "FeatureCollection".into(),
        features,
    }
}
