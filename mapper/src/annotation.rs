//! The annotation layer as priormap uses it: GeoJSON features (WGS84) read into areas and
//! places in the map frame, checked, with OpenStreetMap's sidewalk vocabulary understood.
//!
//! A feature's class is its `class` property (a taxonomy name, or `destination` for a named
//! point). Without one, OSM tags decide: `footway=crossing` or `highway=crossing` → crosswalk,
//! `tactile_paving=yes` → tactile_warning (tactile_guiding with `tactile_paving=guiding`),
//! `kerb=lowered|flush` → curb_ramp, `barrier=kerb` or `kerb=raised|regular` → curb,
//! `footway=sidewalk` or `highway=footway|pedestrian` → sidewalk, `area:highway` → road,
//! `natural=water` → water, `building` → building, `landuse=grass` → terrain.
//!
//! Polygons (outer ring and holes) and multipolygons paint areas; a curb may also be a
//! LineString, painted `width_m` wide (default 0.3 m). Rings may wind either way on input
//! (RFC 7946 §3.1.6 asks readers not to refuse them); priormap writes outer rings
//! counter-clockwise.

use std::collections::BTreeSet;

use priormap_formats::cloud::Aabb;
use priormap_formats::georef::{Georef, Wgs84};
use priormap_formats::map::annotation::{Feature, Geometry, Position};
use priormap_formats::map::raster::BEV_PRIORITY;
use priormap_formats::map::FeatureCollection;
use priormap_formats::taxonomy::{ClassKind, CLASSES};
use priormap_formats::ClassId;
use serde_json::Value;

/// Default width of a curb drawn as a line, metres.
pub const DEFAULT_CURB_WIDTH_M: f64 = 0.3;

/// The shape of an area, map frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// An outer ring and holes, each closed (first point repeated last).
    Polygon {
        /// The outer ring.
        outer_m: Vec<[f64; 2]>,
        /// Holes.
        holes_m: Vec<Vec<[f64; 2]>>,
    },
    /// A polyline painted `width_m` wide.
    Line {
        /// The vertices.
        points_m: Vec<[f64; 2]>,
        /// Full width, metres.
        width_m: f64,
    },
}

/// An area of one class: what painting and the rasters use.
#[derive(Debug, Clone, PartialEq)]
pub struct Area {
    /// The feature's id.
    pub id: String,
    /// Its class.
    pub class: ClassId,
    /// Its shape.
    pub shape: Shape,
}

/// A named place (a `destination` point).
#[derive(Debug, Clone, PartialEq)]
pub struct Destination {
    /// The feature's id.
    pub id: String,
    /// Its name.
    pub name: String,
    /// Position, map frame, metres.
    pub xy_m: [f64; 2],
}

/// The annotation layer in the map frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Annotations {
    /// Areas, in feature order.
    pub areas: Vec<Area>,
    /// Destinations.
    pub destinations: Vec<Destination>,
}

/// One problem with one feature.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("feature {index} ({id}): {message}")]
pub struct FeatureProblem {
    /// The feature's position in the collection (0-based).
    pub index: usize,
    /// Its id (or `no id`).
    pub id: String,
    /// What is wrong and what was expected.
    pub message: String,
}

/// Every problem found in a collection (at least one).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{} problem(s) in the annotations:\n  {}", .0.len(), .0.iter().map(|p| p.to_string()).collect::<Vec<_>>().join("\n  "))]
pub struct AnnotationErrors(pub Vec<FeatureProblem>);

enum Kind {
    Class(ClassId),
    Destination,
}

/// Reads `fc` into the map frame of `georef`, checking every feature; `map_xy` (the map's
/// extent, metres) makes an area that lies wholly outside it an error.
pub fn from_geojson(
    fc: &FeatureCollection,
    georef: &Georef,
    map_xy: Option<&Aabb>,
) -> Result<Annotations, AnnotationErrors> {
    let mut problems = Vec::new();
    let mut out = Annotations::default();
    let mut crosswalks = BTreeSet::new();
    let mut plates: Vec<(usize, String, String)> = Vec::new();
    for (index, f) in fc.features.iter().enumerate() {
        let id = feature_id(f).unwrap_or_else(|| format!("feature_{index}"));
        let mut problem = |message: String| {
            problems.push(FeatureProblem {
                index,
                id: id.clone(),
                message,
            })
        };
        let kind = match kind_of(&f.properties) {
            Ok(k) => k,
            Err(m) => {
                problem(m);
                continue;
            }
        };
        let Some(geometry) = &f.geometry else {
            problem("expected a geometry, found null".into());
            continue;
        };
        let to_m = |p: &Position| {
            let e = georef.to_enu(Wgs84 {
                lat_deg: p[1],
                lon_deg: p[0],
                height_m: georef.origin.height_m,
            });
            [e[0], e[1]]
        };
        match (kind, geometry) {
            (Kind::Destination, Geometry::Point(p)) => {
                match f.properties.get("name").and_then(Value::as_str) {
                    Some(name) if !name.trim().is_empty() => out.destinations.push(Destination {
                        id: id.clone(),
                        name: name.to_string(),
                        xy_m: to_m(p),
                    }),
                    _ => problem("a destination needs a non-empty \"name\" property".into()),
                }
            }
            (Kind::Destination, _) => problem("a destination must be a Point".into()),
            (Kind::Class(class), geometry) => {
                let shapes = match shapes_of(class, geometry, &f.properties, &to_m) {
                    Ok(s) => s,
                    Err(m) => {
                        problem(m);
                        continue;
                    }
                };
                if let Some(bounds) = map_xy {
                    let outside = shapes.iter().all(|s| !overlaps(s, bounds));
                    if outside {
                        problem(format!(
                            "lies outside the map, which covers x {:.1}..{:.1} m, y {:.1}..{:.1} m",
                            bounds.min[0], bounds.max[0], bounds.min[1], bounds.max[1]
                        ));
                        continue;
                    }
                }
                if class == ClassId::CROSSWALK {
                    crosswalks.insert(id.clone());
                    if let Some(v) = f.properties.get("signals") {
                        if !v.is_boolean() {
                            problem(format!("\"signals\" must be true or false, found {v}"));
                        }
                    }
                }
                if class == ClassId::TACTILE_WARNING {
                    let cw = f.properties.get("crosswalk").and_then(Value::as_str);
                    let role = f.properties.get("role").and_then(Value::as_str);
                    if let Some(r) = role.filter(|r| *r != "start" && *r != "end") {
                        problem(format!("a plate's \"role\" is start or end, found {r:?}"));
                    }
                    plates.push((index, id.clone(), cw.unwrap_or_default().to_string()));
                }
                out.areas.extend(shapes.into_iter().map(|shape| Area {
                    id: id.clone(),
                    class,
                    shape,
                }));
            }
        }
    }
    for (index, id, cw) in plates {
        if cw.is_empty() {
            problems.push(FeatureProblem {
                index,
                id,
                message: "a tactile plate needs the id of its crosswalk in \"crosswalk\"".into(),
            });
        } else if !crosswalks.contains(&cw) {
            problems.push(FeatureProblem {
                index,
                id,
                message: format!("the plate's crosswalk {cw:?} is not in the collection"),
            });
        }
    }
    if problems.is_empty() {
        Ok(out)
    } else {
        problems.sort_by_key(|p| p.index);
        Err(AnnotationErrors(problems))
    }
}

fn feature_id(f: &Feature) -> Option<String> {
    let v = f.properties.get("id").or(f.id.as_ref())?;
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        _ => None,
    }
}

fn kind_of(props: &serde_json::Map<String, Value>) -> Result<Kind, String> {
    let tag = |k: &str| props.get(k).and_then(Value::as_str);
    if let Some(name) = tag("class") {
        if name == "destination" {
            return Ok(Kind::Destination);
        }
        return match ClassId::from_name(name) {
            Some(c) if c.info().is_some_and(|i| i.kind == ClassKind::Dynamic) => Err(format!(
                "class {name:?} is a moving class and never part of a map"
            )),
            Some(c) if c != ClassId::UNLABELED => Ok(Kind::Class(c)),
            _ => Err(format!(
                "unknown class {name:?}; expected destination or one of {}",
                CLASSES
                    .iter()
                    .filter(|c| c.kind != ClassKind::Dynamic && c.kind != ClassKind::None)
                    .map(|c| c.name)
                    .collect::<Vec<_>>()
                    .join(", ")
            )),
        };
    }
    let class = match () {
        _ if tag("footway") == Some("crossing") || tag("highway") == Some("crossing") => {
            ClassId::CROSSWALK
        }
        _ if tag("tactile_paving") == Some("guiding") => ClassId::TACTILE_GUIDING,
        _ if tag("tactile_paving") == Some("yes") => ClassId::TACTILE_WARNING,
        _ if matches!(tag("kerb"), Some("lowered" | "flush")) => ClassId::CURB_RAMP,
        _ if tag("barrier") == Some("kerb") || matches!(tag("kerb"), Some("raised" | "regular")) => {
            ClassId::CURB
        }
        _ if tag("footway") == Some("sidewalk")
            || matches!(tag("highway"), Some("footway" | "pedestrian")) =>
        {
            ClassId::SIDEWALK
        }
        _ if props.contains_key("area:highway") => ClassId::ROAD,
        _ if tag("natural") == Some("water") => ClassId::WATER,
        _ if props.contains_key("building") => ClassId::BUILDING,
        _ if tag("landuse") == Some("grass") => ClassId::TERRAIN,
        _ => {
            return Err(
                "has no \"class\" property and no OSM tags priormap knows (footway, tactile_paving, kerb, barrier, highway, area:highway, natural, building, landuse)"
                    .into(),
            )
        }
    };
    Ok(Kind::Class(class))
}

fn shapes_of(
    class: ClassId,
    geometry: &Geometry,
    props: &serde_json::Map<String, Value>,
    to_m: &dyn Fn(&Position) -> [f64; 2],
) -> Result<Vec<Shape>, String> {
    let ring_m = |ring: &Vec<Position>, what: &str| -> Result<Vec<[f64; 2]>, String> {
        let pts: Vec<[f64; 2]> = ring.iter().map(to_m).collect();
        check_ring(&pts).map_err(|m| format!("{what}: {m}"))?;
        Ok(pts)
    };
    let polygon = |rings: &Vec<Vec<Position>>| -> Result<Shape, String> {
        let Some((outer, holes)) = rings.split_first() else {
            return Err("a Polygon needs at least its outer ring".into());
        };
        Ok(Shape::Polygon {
            outer_m: ring_m(outer, "the outer ring")?,
            holes_m: holes
                .iter()
                .enumerate()
                .map(|(k, h)| ring_m(h, &format!("hole {k}")))
                .collect::<Result<_, _>>()?,
        })
    };
    match geometry {
        Geometry::Polygon(rings) => Ok(vec![polygon(rings)?]),
        Geometry::MultiPolygon(ps) => ps.iter().map(polygon).collect(),
        Geometry::LineString(_) | Geometry::MultiLineString(_) if class == ClassId::CURB => {
            let width_m = match props.get("width_m") {
                None => DEFAULT_CURB_WIDTH_M,
                Some(v) => v.as_f64().filter(|w| *w > 0.0 && *w < 5.0).ok_or(format!(
                    "\"width_m\" must be a width in metres (0–5), found {v}"
                ))?,
            };
            let lines: Vec<&Vec<Position>> = match geometry {
                Geometry::LineString(l) => vec![l],
                Geometry::MultiLineString(ls) => ls.iter().collect(),
                _ => Vec::new(),
            };
            lines
                .into_iter()
                .map(|l| {
                    if l.len() < 2 {
                        return Err("a LineString needs two or more positions".into());
                    }
                    Ok(Shape::Line {
                        points_m: l.iter().map(to_m).collect(),
                        width_m,
                    })
                })
                .collect()
        }
        _ => Err(format!(
            "a {} area must be a Polygon or MultiPolygon{}",
            class.name(),
            if class == ClassId::CURB {
                " (or a LineString)"
            } else {
                ""
            }
        )),
    }
}

/// Checks that `ring` is closed, has three or more corners, encloses some area and does not
/// cross itself.
pub fn check_ring(ring: &[[f64; 2]]) -> Result<(), String> {
    if ring.len() < 4 {
        return Err(format!(
            "expected a closed ring of 4 or more positions, found {}",
            ring.len()
        ));
    }
    if ring.first() != ring.last() {
        return Err("expected a closed ring (its last position equal to its first)".into());
    }
    let n = ring.len() - 1;
    for i in 0..n {
        for j in i + 1..n {
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            if !adjacent && segments_cross(ring[i], ring[i + 1], ring[j], ring[j + 1]) {
                return Err(format!(
                    "the ring intersects itself (edge {i} crosses edge {j})"
                ));
            }
        }
    }
    if signed_area(ring).abs() < 1e-6 {
        return Err("the ring encloses no area".into());
    }
    Ok(())
}

/// The signed area, square units of the input: positive when `ring` winds counter-clockwise.
pub fn signed_area(ring: &[[f64; 2]]) -> f64 {
    ring.windows(2)
        .map(|w| w[0][0] * w[1][1] - w[1][0] * w[0][1])
        .sum::<f64>()
        / 2.0
}

fn segments_cross(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let orient = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        let v = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]);
        if v.abs() < 1e-12 {
            0
        } else {
            v.signum() as i32
        }
    };
    let on = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        r[0] >= p[0].min(q[0])
            && r[0] <= p[0].max(q[0])
            && r[1] >= p[1].min(q[1])
            && r[1] <= p[1].max(q[1])
    };
    let (o1, o2, o3, o4) = (
        orient(a, b, c),
        orient(a, b, d),
        orient(c, d, a),
        orient(c, d, b),
    );
    if o1 != o2 && o3 != o4 && o1 * o2 <= 0 && o3 * o4 <= 0 && !(o1 == 0 && o2 == 0) {
        return true;
    }
    (o1 == 0 && on(a, b, c))
        || (o2 == 0 && on(a, b, d))
        || (o3 == 0 && on(c, d, a))
        || (o4 == 0 && on(c, d, b))
}

impl Shape {
    /// The bounding box (min x, min y, max x, max y), metres.
    pub fn bounds_m(&self) -> [f64; 4] {
        let (pts, pad) = match self {
            Shape::Polygon { outer_m, .. } => (outer_m, 0.0),
            Shape::Line { points_m, width_m } => (points_m, width_m / 2.0),
        };
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for p in pts {
            b = [
                b[0].min(p[0]),
                b[1].min(p[1]),
                b[2].max(p[0]),
                b[3].max(p[1]),
            ];
        }
        [b[0] - pad, b[1] - pad, b[2] + pad, b[3] + pad]
    }

    /// True when the point `xy_m` lies inside (even-odd rule; on the line's strip for lines).
    pub fn contains(&self, xy_m: [f64; 2]) -> bool {
        match self {
            Shape::Polygon { outer_m, holes_m } => {
                inside_ring(outer_m, xy_m) && !holes_m.iter().any(|h| inside_ring(h, xy_m))
            }
            Shape::Line { points_m, width_m } => points_m
                .windows(2)
                .any(|w| segment_distance(w[0], w[1], xy_m) <= width_m / 2.0),
        }
    }
}

fn inside_ring(ring: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    for w in ring.windows(2) {
        let (a, b) = (w[0], w[1]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Distance from `p` to the segment `a`–`b`, metres.
pub(crate) fn segment_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}

fn overlaps(s: &Shape, map: &Aabb) -> bool {
    let b = s.bounds_m();
    b[0] <= map.max[0] && b[2] >= map.min[0] && b[1] <= map.max[1] && b[3] >= map.min[1]
}

/// `fc` with every polygon's outer ring counter-clockwise and holes clockwise (RFC 7946
/// §3.1.6), the form priormap writes.
pub fn right_hand_rule(fc: &FeatureCollection) -> FeatureCollection {
    let mut out = fc.clone();
    let orient = |rings: &mut Vec<Vec<Position>>| {
        for (k, ring) in rings.iter_mut().enumerate() {
            let pts: Vec<[f64; 2]> = ring.iter().map(|p| [p[0], p[1]]).collect();
            let ccw = signed_area(&pts) > 0.0;
            if ccw != (k == 0) {
                ring.reverse();
            }
        }
    };
    for f in &mut out.features {
        match &mut f.geometry {
            Some(Geometry::Polygon(rings)) => orient(rings),
            Some(Geometry::MultiPolygon(ps)) => ps.iter_mut().for_each(orient),
            _ => {}
        }
    }
    out
}

/// Smallest side of the cells of the area index, metres.
const INDEX_CELL_M: f64 = 2.0;
/// Most cells along each side of the area index (a huge drawn area widens the cells instead of
/// allocating without bound).
const INDEX_MAX_CELLS: f64 = 2048.0;

/// Areas listed under the square cells their bounds touch, to find the class at a point.
pub struct AreaIndex<'a> {
    areas: &'a [Area],
    min_xy_m: [f64; 2],
    cell_m: f64,
    width: usize,
    height: usize,
    cells: Vec<Vec<usize>>,
}

impl<'a> AreaIndex<'a> {
    /// Indexes `areas`.
    pub fn new(areas: &'a [Area]) -> AreaIndex<'a> {
        let bounds: Vec<[f64; 4]> = areas.iter().map(|a| a.shape.bounds_m()).collect();
        let fold =
            |k: usize, f: fn(f64, f64) -> f64, init: f64| bounds.iter().map(|b| b[k]).fold(init, f);
        if areas.is_empty() {
            return AreaIndex {
                areas,
                min_xy_m: [0.0; 2],
                cell_m: INDEX_CELL_M,
                width: 0,
                height: 0,
                cells: Vec::new(),
            };
        }
        let min_xy_m = [
            fold(0, f64::min, f64::INFINITY),
            fold(1, f64::min, f64::INFINITY),
        ];
        let max = [
            fold(2, f64::max, f64::NEG_INFINITY),
            fold(3, f64::max, f64::NEG_INFINITY),
        ];
        let span = (max[0] - min_xy_m[0]).max(max[1] - min_xy_m[1]);
        let cell_m = INDEX_CELL_M.max(span / INDEX_MAX_CELLS);
        let width = ((max[0] - min_xy_m[0]) / cell_m) as usize + 1;
        let height = ((max[1] - min_xy_m[1]) / cell_m) as usize + 1;
        let mut cells = vec![Vec::new(); width * height];
        for (a, b) in bounds.iter().enumerate() {
            let c0 = ((b[0] - min_xy_m[0]) / cell_m) as usize;
            let c1 = ((b[2] - min_xy_m[0]) / cell_m) as usize;
            let r0 = ((b[1] - min_xy_m[1]) / cell_m) as usize;
            let r1 = ((b[3] - min_xy_m[1]) / cell_m) as usize;
            for r in r0..=r1.min(height - 1) {
                for c in c0..=c1.min(width - 1) {
                    cells[r * width + c].push(a);
                }
            }
        }
        AreaIndex {
            areas,
            min_xy_m,
            cell_m,
            width,
            height,
            cells,
        }
    }

    /// The class of the highest-priority area containing `xy_m` (map frame, metres), in
    /// [`BEV_PRIORITY`] order.
    pub fn class_at(&self, xy_m: [f64; 2]) -> Option<ClassId> {
        let rank = |c: ClassId| {
            BEV_PRIORITY
                .iter()
                .position(|p| *p == c)
                .unwrap_or(usize::MAX)
        };
        self.candidates(xy_m)
            .iter()
            .map(|&a| &self.areas[a])
            .filter(|a| a.shape.contains(xy_m))
            .map(|a| a.class)
            .min_by_key(|c| rank(*c))
    }

    fn candidates(&self, xy_m: [f64; 2]) -> &[usize] {
        let fx = (xy_m[0] - self.min_xy_m[0]) / self.cell_m;
        let fy = (xy_m[1] - self.min_xy_m[1]) / self.cell_m;
        if fx < 0.0 || fy < 0.0 || fx >= self.width as f64 || fy >= self.height as f64 {
            return &[];
        }
        &self.cells[fy as usize * self.width + fx as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn georef() -> Georef {
        Georef {
            origin: Wgs84 {
                lat_deg: 40.44,
                lon_deg: -79.94,
                height_m: 250.0,
            },
        }
    }

    /// A square of `half_m` around (x, y) metres as a WGS84 ring, clockwise when `cw`.
    fn square(g: &Georef, x: f64, y: f64, half_m: f64, cw: bool) -> Vec<Position> {
        let mut c = vec![[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]];
        if cw {
            c.reverse();
        }
        c.push(c[0]);
        c.iter()
            .map(|d| {
                let w = g.to_wgs84([x + d[0] * half_m, y + d[1] * half_m, 0.0]);
                vec![w.lon_deg, w.lat_deg]
            })
            .collect()
    }

    fn feature(props: Value, geometry: Geometry) -> Feature {
        Feature {
            kind: "Feature".into(),
            id: None,
            geometry: Some(geometry),
            properties: props.as_object().cloned().unwrap_or_default(),
        }
    }

    fn collection(features: Vec<Feature>) -> FeatureCollection {
        FeatureCollection {
            kind: "FeatureCollection".into(),
            features,
        }
    }

    #[test]
    fn reads_classes_osm_tags_and_plates() {
        let g = georef();
        let fc = collection(vec![
            feature(
                serde_json::json!({"id": "cw1", "footway": "crossing", "signals": true}),
                Geometry::Polygon(vec![square(&g, 0.0, 0.0, 3.0, true)]),
            ),
            feature(
                serde_json::json!({"id": "p1", "class": "tactile_warning", "crosswalk": "cw1", "role": "start"}),
                Geometry::Polygon(vec![square(&g, 0.0, 3.5, 0.5, false)]),
            ),
            feature(
                serde_json::json!({"class": "curb"}),
                Geometry::LineString(square(&g, 0.0, 0.0, 5.0, false)),
            ),
        ]);
        let a = from_geojson(&fc, &g, None).unwrap();
        assert_eq!(a.areas.len(), 3);
        assert_eq!(a.areas[0].class, ClassId::CROSSWALK);
        assert!(a.areas[0].shape.contains([2.9, -2.9]));
        assert!(!a.areas[0].shape.contains([3.1, 0.0]));
        assert!(a.areas[2].shape.contains([5.1, 0.0]));
        assert!(!a.areas[2].shape.contains([4.5, 0.0]));
        let rhr = right_hand_rule(&fc);
        let Some(Geometry::Polygon(r)) = &rhr.features[0].geometry else {
            panic!()
        };
        let pts: Vec<[f64; 2]> = r[0].iter().map(|p| [p[0], p[1]]).collect();
        assert!(signed_area(&pts) > 0.0);
    }

    #[test]
    fn a_continent_sized_area_indexes_in_bounded_memory() {
        let square = |half: f64, class| Area {
            id: String::new(),
            class,
            shape: Shape::Polygon {
                outer_m: vec![
                    [-half, -half],
                    [half, -half],
                    [half, half],
                    [-half, half],
                    [-half, -half],
                ],
                holes_m: Vec::new(),
            },
        };
        let areas = [
            square(2.0e6, ClassId::ROAD),
            square(1.0, ClassId::CROSSWALK),
        ];
        let index = AreaIndex::new(&areas);
        assert!(index.width <= 2049 && index.height <= 2049);
        assert_eq!(index.class_at([0.5, 0.5]), Some(ClassId::CROSSWALK));
        assert_eq!(index.class_at([1.0e6, 0.0]), Some(ClassId::ROAD));
    }

    #[test]
    fn names_every_problem() {
        let g = georef();
        let mut bow = square(&g, 0.0, 0.0, 1.0, false);
        bow.swap(1, 2);
        let fc = collection(vec![
            feature(
                serde_json::json!({"id": "a", "class": "crosswlk"}),
                Geometry::Polygon(vec![square(&g, 0.0, 0.0, 1.0, false)]),
            ),
            feature(
                serde_json::json!({"id": "b", "class": "sidewalk"}),
                Geometry::Polygon(vec![bow]),
            ),
            feature(
                serde_json::json!({"id": "c", "class": "road"}),
                Geometry::Polygon(vec![square(&g, 500.0, 0.0, 1.0, false)]),
            ),
            feature(
                serde_json::json!({"id": "d", "class": "tactile_warning"}),
                Geometry::Polygon(vec![square(&g, 0.0, 0.0, 1.0, false)]),
            ),
            feature(
                serde_json::json!({"id": "e", "class": "tactile_warning", "crosswalk": "zz"}),
                Geometry::Polygon(vec![square(&g, 0.0, 0.0, 1.0, false)]),
            ),
        ]);
        let map = Aabb {
            min: [-50.0, -50.0, -5.0],
            max: [50.0, 50.0, 5.0],
        };
        let err = from_geojson(&fc, &g, Some(&map)).unwrap_err();
        let text = err.to_string();
        assert_eq!(err.0.len(), 5, "{text}");
        for needle in [
            "feature 0 (a): unknown class \"crosswlk\"",
            "feature 1 (b): the outer ring: the ring intersects itself",
            "feature 2 (c): lies outside the map",
            "feature 3 (d): a tactile plate needs the id of its crosswalk",
            "feature 4 (e): the plate's crosswalk \"zz\" is not in the collection",
        ] {
            assert!(text.contains(needle), "{needle} not in {text}");
        }
    }
}
