//! `priormap autolabel`, end to end on simulated scenes with no annotation given: every
//! crosswalk found (IoU ≥ 0.8 against the truth) and none invented, curb lines within 10 cm
//! (median) of the true kerb faces, a tactile plate at every crosswalk end, road and sidewalk
//! points told apart, on two presets.

use std::path::Path;

use crate::support::{priormap, simulate};
use priormap_formats::georef::{Georef, Wgs84};
use priormap_formats::map::annotation::Geometry;
use priormap_formats::map::{FeatureCollection, Map};
use priormap_formats::ClassId;

fn collection(path: &Path) -> FeatureCollection {
    FeatureCollection::from_json(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The rings (or lines) of the features of `class` (and `source`, when given), metres.
fn shapes(fc: &FeatureCollection, georef: &Georef, class: &str, auto: bool) -> Vec<Vec<[f64; 2]>> {
    let to_m = |p: &Vec<f64>| {
        let e = georef.to_enu(Wgs84 {
            lat_deg: p[1],
            lon_deg: p[0],
            height_m: georef.origin.height_m,
        });
        [e[0], e[1]]
    };
    fc.features
        .iter()
        .filter(|f| f.properties.get("class").and_then(|c| c.as_str()) == Some(class))
        .filter(|f| (f.properties.get("source").and_then(|c| c.as_str()) == Some("auto")) == auto)
        .filter_map(|f| match &f.geometry {
            Some(Geometry::Polygon(r)) => Some(r[0].iter().map(to_m).collect()),
            Some(Geometry::LineString(l)) => Some(l.iter().map(to_m).collect()),
            _ => None,
        })
        .collect()
}

fn inside(ring: &[[f64; 2]], p: [f64; 2]) -> bool {
    let mut inside = false;
    for w in ring.windows(2) {
        let (a, b) = (w[0], w[1]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0])
        {
            inside = !inside;
        }
    }
    inside
}

/// Intersection over union of two polygons, sampled on a 5 cm grid.
fn iou(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let all: Vec<&[f64; 2]> = a.iter().chain(b).collect();
    let (x0, x1) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
            (l.min(p[0]), h.max(p[0]))
        });
    let (y0, y1) = all
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| {
            (l.min(p[1]), h.max(p[1]))
        });
    let (mut inter, mut union) = (0usize, 0usize);
    let mut y = y0 + 0.025;
    while y < y1 {
        let mut x = x0 + 0.025;
        while x < x1 {
            let (ia, ib) = (inside(a, [x, y]), inside(b, [x, y]));
            inter += usize::from(ia && ib);
            union += usize::from(ia || ib);
            x += 0.05;
        }
        y += 0.05;
    }
    inter as f64 / union.max(1) as f64
}

fn segment_distance(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    ((a[0] + t * dx - p[0]).powi(2) + (a[1] + t * dy - p[1]).powi(2)).sqrt()
}

/// Points every 5 cm along a polyline.
fn samples(line: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for w in line.windows(2) {
        let len = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
        let n = (len / 0.05).ceil().max(1.0) as usize;
        for k in 0..n {
            let t = k as f64 / n as f64;
            out.push([
                w[0][0] + t * (w[1][0] - w[0][0]),
                w[0][1] + t * (w[1][1] - w[0][1]),
            ]);
        }
    }
    out
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn crosswalks_curbs_road_and_sidewalk_are_found_on_two_presets() {
    for preset in ["plain", "t-junction"] {
        let dir = tempfile::tempdir().unwrap();
        let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
        simulate(
            dir.path(),
            preset,
            &[("map", &["--unlabelled"]), ("truth_map", &[])],
        );
        priormap(&["autolabel", &d("map"), "--proposals", &d("auto.geojson")]);
        let map = Map::open(Path::new(&d("map"))).unwrap();
        let georef = map.manifest().georef.unwrap();
        let truth = collection(&Path::new(&d("scene")).join("annotations.geojson"));
        let found = collection(Path::new(&d("auto.geojson")));
        // The map's layer holds the proposals too.
        assert_eq!(
            map.annotations().unwrap().features.len(),
            found.features.len()
        );

        // Crosswalks: each truth band matched by one proposal, nothing else proposed.
        let true_cw = shapes(&truth, &georef, "crosswalk", false);
        let auto_cw = shapes(&found, &georef, "crosswalk", true);
        println!(
            "{preset}: {} crosswalks found, {} true",
            auto_cw.len(),
            true_cw.len()
        );
        for (k, t) in true_cw.iter().enumerate() {
            let best = auto_cw.iter().map(|a| iou(t, a)).fold(0.0, f64::max);
            println!("{preset}: crosswalk {k} IoU {best:.3}");
            assert!(best >= 0.8, "{preset}: crosswalk {k} best IoU {best:.3}");
        }
        for (k, a) in auto_cw.iter().enumerate() {
            let best = true_cw.iter().map(|t| iou(t, a)).fold(0.0, f64::max);
            assert!(
                best >= 0.5,
                "{preset}: proposal {k} matches no crosswalk (IoU {best:.3})"
            );
        }
        assert_eq!(auto_cw.len(), true_cw.len(), "{preset}");

        // Tactile plates: one at each crosswalk end, each on a true plate.
        let true_plates = shapes(&truth, &georef, "tactile_warning", false);
        let auto_plates = shapes(&found, &georef, "tactile_warning", true);
        for (k, a) in auto_plates.iter().enumerate() {
            let n = (a.len() - 1) as f64;
            let c = a[..a.len() - 1]
                .iter()
                .fold([0.0, 0.0], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n]);
            assert!(
                true_plates.iter().any(|t| inside(t, c)),
                "{preset}: plate {k} at {c:?} lies on no true plate"
            );
        }
        println!(
            "{preset}: {} plates found, {} true",
            auto_plates.len(),
            true_plates.len()
        );
        assert_eq!(auto_plates.len(), true_plates.len(), "{preset}");

        // Curbs: the true faces are the road outline's edges inside the scene.
        let e = 40.0f64.max(
            shapes(&truth, &georef, "road", false)[0]
                .iter()
                .map(|p| p[0].abs().max(p[1].abs()))
                .fold(0.0, f64::max),
        ) - 0.01;
        let road = &shapes(&truth, &georef, "road", false)[0];
        let faces: Vec<[[f64; 2]; 2]> = road
            .windows(2)
            .map(|w| [w[0], w[1]])
            .filter(|[a, b]| {
                // Edges along the scene's border are where the map ends, not kerbs.
                let on_border = |k: usize| a[k].abs() >= e && b[k].abs() >= e && a[k] * b[k] > 0.0;
                !(on_border(0) || on_border(1))
            })
            .collect();
        let auto_curbs = shapes(&found, &georef, "curb", true);
        let along: Vec<[f64; 2]> = auto_curbs.iter().flat_map(|l| samples(l)).collect();
        let dist = |p: [f64; 2], segs: &[[[f64; 2]; 2]]| {
            segs.iter()
                .map(|[a, b]| segment_distance(*a, *b, p))
                .fold(f64::INFINITY, f64::min)
        };
        let errors: Vec<f64> = along.iter().map(|p| dist(*p, &faces)).collect();
        let med = median(errors.clone());
        let within = errors.iter().filter(|e| **e <= 0.2).count() as f64 / errors.len() as f64;
        let auto_segs: Vec<[[f64; 2]; 2]> = auto_curbs
            .iter()
            .flat_map(|l| l.windows(2).map(|w| [w[0], w[1]]).collect::<Vec<_>>())
            .collect();
        let face_samples: Vec<[f64; 2]> = faces.iter().flat_map(|f| samples(f)).collect();
        let covered = face_samples
            .iter()
            .filter(|p| dist(**p, &auto_segs) <= 0.2)
            .count() as f64
            / face_samples.len() as f64;
        println!(
            "{preset}: {} curb lines, {:.1} m; median distance to the true face {:.3} m, {:.1}% within 20 cm; {:.1}% of the faces covered",
            auto_curbs.len(),
            along.len() as f64 * 0.05,
            med,
            100.0 * within,
            100.0 * covered
        );
        assert!(med <= 0.10, "{preset}: median curb error {med:.3} m");
        assert!(
            within >= 0.9,
            "{preset}: {within:.3} of the curb lines within 20 cm"
        );
        assert!(
            covered >= 0.8,
            "{preset}: {covered:.3} of the true faces found"
        );

        // Road and sidewalk points against the labelled twin map (same seed, same points).
        let truth_map = Map::open(Path::new(&d("truth_map"))).unwrap();
        let (mut n, mut right) = ([0usize; 2], [0usize; 2]);
        for t in &map.manifest().tiles {
            let est = map.load_tile(t.id).unwrap().points.classes().unwrap();
            let tru = truth_map.load_tile(t.id).unwrap().points.classes().unwrap();
            assert_eq!(est.len(), tru.len());
            for (e, t) in est.iter().zip(&tru) {
                for (k, c) in [ClassId::ROAD, ClassId::SIDEWALK].into_iter().enumerate() {
                    if *t == c {
                        n[k] += 1;
                        right[k] += usize::from(e == t);
                    }
                }
            }
        }
        for (k, name) in ["road", "sidewalk"].iter().enumerate() {
            let share = right[k] as f64 / n[k] as f64;
            println!(
                "{preset}: {:.2}% of the {name} points labelled {name}",
                100.0 * share
            );
            assert!(share >= 0.9, "{preset}: {name} {share:.3}");
        }
        // A person can take the proposals as they are: they pass annotate's checks.
        priormap(&["annotate", &d("map"), "--geojson", &d("auto.geojson")]);
    }
}
