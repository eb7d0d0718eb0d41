//! `priormap annotate` and `priormap export`, end to end on simulated scenes: an unlabelled map
//! (geometry and intensity only) painted from the scene's GeoJSON truth, its bird's-eye label
//! raster against the truth raster, the GeoJSON round trip, the glTF model, and a failed
//! annotation that leaves the map as it was.

use std::path::Path;
use std::process::Command;

use crate::support::{node_with, priormap, simulate};

/// Class ids of the taxonomy the test checks (see `priormap_formats::taxonomy`).
const CHECKED: [(u8, &str); 5] = [
    (1, "road"),
    (2, "sidewalk"),
    (3, "crosswalk"),
    (4, "tactile_warning"),
    (5, "tactile_guiding"),
];

fn gray(path: &Path) -> image::GrayImage {
    image::open(path).unwrap().into_luma8()
}

#[test]
fn painted_maps_match_the_truth_raster_on_two_presets() {
    for preset in ["plain", "t-junction"] {
        let dir = tempfile::tempdir().unwrap();
        let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
        simulate(dir.path(), preset, &[("map", &["--unlabelled"])]);
        let geojson = Path::new(&d("scene")).join("annotations.geojson");
        priormap(&[
            "annotate",
            &d("map"),
            "--geojson",
            geojson.to_str().unwrap(),
        ]);
        priormap(&[
            "export",
            &d("map"),
            "--bev-labels",
            &d("labels.png"),
            "--bev-png",
            &d("bev.png"),
            "--height-png",
            &d("height.png"),
            "--intensity-png",
            &d("intensity.png"),
        ]);
        let truth = gray(&Path::new(&d("scene")).join("truth_labels.png"));
        let est = gray(Path::new(&d("labels.png")));
        let sidecar: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d("labels.json")).unwrap()).unwrap();
        let truth_sidecar: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(Path::new(&d("scene")).join("truth_labels.json")).unwrap(),
        )
        .unwrap();
        // The same grid: same origin, resolution and size.
        for key in [
            "origin_xy_m",
            "resolution_m",
            "width",
            "height",
            "row_order",
        ] {
            assert_eq!(sidecar[key], truth_sidecar[key], "{preset}: {key}");
        }
        for (id, name) in CHECKED {
            let (mut inter, mut union) = (0usize, 0usize);
            for (t, e) in truth.pixels().zip(est.pixels()) {
                let (a, b) = (t.0[0] == id, e.0[0] == id);
                inter += usize::from(a && b);
                union += usize::from(a || b);
            }
            let iou = inter as f64 / union.max(1) as f64;
            println!("{preset}: {name} IoU {iou:.4} over {union} cells");
            assert!(union > 0, "{preset}: no {name} anywhere");
            assert!(iou >= 0.95, "{preset}: {name} IoU {iou:.4} < 0.95");
        }
        for name in ["bev.png", "height.png", "intensity.png"] {
            let picture = image::open(d(name)).unwrap();
            assert!(
                picture.width() > truth.width(),
                "{name} has a legend beside the raster"
            );
        }
    }
}

/// Checks what RFC 7946 asks of a written collection: closed rings of four or more positions,
/// outer rings counter-clockwise and holes clockwise, positions in range, no `crs` member.
fn check_rfc7946(fc: &serde_json::Value) {
    assert_eq!(fc["type"], "FeatureCollection");
    assert!(fc.get("crs").is_none());
    let area = |ring: &[serde_json::Value]| {
        ring.windows(2)
            .map(|w| {
                let (a, b) = (&w[0], &w[1]);
                a[0].as_f64().unwrap() * b[1].as_f64().unwrap()
                    - b[0].as_f64().unwrap() * a[1].as_f64().unwrap()
            })
            .sum::<f64>()
    };
    for f in fc["features"].as_array().unwrap() {
        assert_eq!(f["type"], "Feature");
        let g = &f["geometry"];
        let polygons: Vec<&serde_json::Value> = match g["type"].as_str().unwrap() {
            "Polygon" => vec![&g["coordinates"]],
            "MultiPolygon" => g["coordinates"].as_array().unwrap().iter().collect(),
            _ => Vec::new(),
        };
        for p in polygons {
            for (k, ring) in p.as_array().unwrap().iter().enumerate() {
                let ring = ring.as_array().unwrap();
                assert!(
                    ring.len() >= 4 && ring.first() == ring.last(),
                    "{}",
                    f["id"]
                );
                for pos in ring {
                    let (lon, lat) = (pos[0].as_f64().unwrap(), pos[1].as_f64().unwrap());
                    assert!((-180.0..=180.0).contains(&lon) && (-90.0..=90.0).contains(&lat));
                }
                assert_eq!(
                    area(ring) > 0.0,
                    k == 0,
                    "{}: ring {k} winds wrongly",
                    f["id"]
                );
            }
        }
    }
}

#[test]
fn geojson_round_trips_gltf_validates_and_a_failed_annotation_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    simulate(
        dir.path(),
        "plain",
        &[("map", &["--unlabelled", "--spacing-m", "0.15"])],
    );
    // Draw the truth with clockwise outer rings, as some editors do: priormap reads either
    // winding and writes counter-clockwise.
    let text = std::fs::read_to_string(Path::new(&d("scene")).join("annotations.geojson")).unwrap();
    let mut fc: serde_json::Value = serde_json::from_str(&text).unwrap();
    for f in fc["features"].as_array_mut().unwrap() {
        if f["geometry"]["type"] == "Polygon" {
            for ring in f["geometry"]["coordinates"].as_array_mut().unwrap() {
                ring.as_array_mut().unwrap().reverse();
            }
        }
    }
    std::fs::write(d("cw.geojson"), serde_json::to_string(&fc).unwrap()).unwrap();
    priormap(&["annotate", &d("map"), "--geojson", &d("cw.geojson")]);
    priormap(&[
        "export",
        &d("map"),
        "--geojson",
        &d("a.geojson"),
        "--gltf",
        &d("map.glb"),
    ]);
    let a: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("a.geojson")).unwrap()).unwrap();
    check_rfc7946(&a);
    assert_eq!(
        a["features"].as_array().unwrap().len(),
        fc["features"].as_array().unwrap().len()
    );
    // Read back identically: annotating with the export and exporting again changes nothing.
    priormap(&["annotate", &d("map"), "--geojson", &d("a.geojson")]);
    priormap(&["export", &d("map"), "--geojson", &d("b.geojson")]);
    assert_eq!(
        std::fs::read(d("a.geojson")).unwrap(),
        std::fs::read(d("b.geojson")).unwrap()
    );

    // The model opens with the gltf crate's validating reader, and with Khronos's validator.
    let glb = std::fs::read(d("map.glb")).unwrap();
    let model = gltf::Gltf::from_slice(&glb).unwrap();
    let names: Vec<&str> = model.nodes().filter_map(|n| n.name()).collect();
    assert_eq!(names, ["ground", "points", "annotations"]);
    if let Some(node_dir) = node_with("gltf-validator", "gltf-validator") {
        let script = format!(
            "const v = require('gltf-validator'); const fs = require('fs');
             v.validateBytes(new Uint8Array(fs.readFileSync({:?})))
              .then(r => {{ console.log(JSON.stringify(r.issues)); process.exit(r.issues.numErrors > 0 ? 1 : 0); }})
              .catch(e => {{ console.error(e); process.exit(2); }});",
            d("map.glb")
        );
        let out = Command::new("node")
            .current_dir(&node_dir)
            .args(["-e", &script])
            .output()
            .unwrap();
        let report = String::from_utf8_lossy(&out.stdout);
        println!("gltf-validator: {report}");
        assert!(
            out.status.success(),
            "gltf-validator: {report} {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    // A collection with a mistake is refused with the file, the feature and the reason, and
    // the map stays exactly as it was.
    let manifest = Path::new(&d("map")).join("manifest.json");
    let before = std::fs::read(&manifest).unwrap();
    let bad = std::fs::read_to_string(d("a.geojson")).unwrap().replacen(
        "\"class\": \"crosswalk\"",
        "\"class\": \"crosswlk\"",
        1,
    );
    std::fs::write(d("bad.geojson"), bad).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_priormap"))
        .args(["annotate", &d("map"), "--geojson", &d("bad.geojson")])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("bad.geojson") && err.contains("unknown class \"crosswlk\""),
        "{err}"
    );
    assert!(
        err.contains("is not in the collection"),
        "its plates lost their crosswalk: {err}"
    );
    assert_eq!(std::fs::read(&manifest).unwrap(), before);
}
