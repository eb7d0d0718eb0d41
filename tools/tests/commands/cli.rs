//! The `priormap` command line, end to end.

use std::path::Path;
use std::process::{Command, Output};

use priormap_formats::cloud::Labels;
use priormap_formats::crs::Crs;
use priormap_formats::georef::Wgs84;
use priormap_formats::io::write_cloud;
use priormap_formats::{LabelScheme, PointCloud};

fn priormap(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_priormap"))
        .args(args)
        .output()
        .expect("run priormap")
}

fn ok_json(args: &[&str]) -> serde_json::Value {
    let out = priormap(args);
    assert!(
        out.status.success(),
        "priormap {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

fn shared(rel: &str) -> Option<String> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(rel);
    if p.exists() {
        Some(p.display().to_string())
    } else {
        println!("skipped: {} is absent", p.display());
        None
    }
}

#[test]
fn every_subcommand_has_help() {
    for sub in [
        "demo", "info", "convert", "import", "bench", "register", "simulate",
    ] {
        let out = priormap(&[sub, "--help"]);
        assert!(out.status.success(), "{sub} --help");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Usage"),
            "{sub}"
        );
    }
}

#[test]
fn info_reports_autzen_as_110000_points() {
    let Some(autzen) = shared("laspy/tests/data/autzen_trim.laz") else {
        return;
    };
    let v = ok_json(&["info", &autzen, "--json"]);
    assert_eq!(v["points"], 110_000);
    for key in ["bounds_min", "bounds_max", "fields", "classes"] {
        assert!(!v[key].is_null(), "{key}");
    }
    assert_eq!(v["classes"]["terrain"], 26_107);
    assert!(v["fields"].as_array().unwrap().iter().any(|f| f == "rgb"));
}

#[test]
fn bad_input_fails_cleanly_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("broken.pcd");
    std::fs::write(&bad, b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 100\nDATA binary\n\x00\x00").unwrap();
    let out = priormap(&["info", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1), "an error, not a panic");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.pcd") && err.contains("byte"), "{err}");
    let out = priormap(&[
        "convert",
        bad.to_str().unwrap(),
        dir.path().join("x.ply").to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        !dir.path().join("x.ply").exists(),
        "nothing written on failure"
    );
}

#[test]
fn convert_then_import_then_info() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).display().to_string();
    let mut cloud = PointCloud::from_points(
        [0.0; 3],
        (0..2000).map(|i| {
            [
                (i % 50) as f64 * 0.8 - 20.0,
                (i / 50) as f64 * 0.8 - 16.0,
                0.0,
            ]
        }),
    );
    cloud.labels = Some(Labels {
        scheme: LabelScheme::SemanticKitti,
        ids: (0..2000).map(|i| [40u32, 48, 252][i % 3]).collect(),
    });
    write_cloud(Path::new(&d("in.ply")), &cloud).unwrap();
    let out = priormap(&["convert", &d("in.ply"), &d("in.laz")]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = ok_json(&["info", &d("in.laz"), "--json", "--labels", "semantickitti"]);
    assert_eq!(v["points"], 2000);

    let v = ok_json(&[
        "import",
        &d("in.ply"),
        "--out",
        &d("m"),
        "--origin",
        "40.4446,-79.9427,270",
        "--json",
    ]);
    assert_eq!(
        v["points"],
        2000 - 666,
        "cars (SemanticKITTI 252) never enter a map"
    );
    assert_eq!(v["dynamic_points_dropped"], 666);
    assert_eq!(v["georeferenced"], true);
    assert_eq!(v["tiles"], 4);
    let info = ok_json(&["info", &d("m"), "--json"]);
    assert_eq!(info["classes"]["road"], 667);
    assert_eq!(info["classes"]["sidewalk"], 667);
    assert_eq!(info["kind"], "map");
}

#[test]
fn import_georeferences_utm_clouds_and_refuses_unknown_crs() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).display().to_string();
    let utm = Crs::Utm {
        zone: 17,
        north: true,
    };
    let center = utm.from_wgs84(Wgs84 {
        lat_deg: 40.4446,
        lon_deg: -79.9427,
        height_m: 270.0,
    });
    let mut cloud = PointCloud::from_points(
        center.map(f64::round),
        (0..100).map(|i| [center[0] + i as f64 - 49.5, center[1], center[2]]),
    );
    cloud.crs = Some(r#"PROJCS["WGS 84 / UTM zone 17N",AUTHORITY["EPSG","32617"]]"#.into());
    write_cloud(Path::new(&d("utm.las")), &cloud).unwrap();
    let v = ok_json(&["import", &d("utm.las"), "--out", &d("m"), "--json"]);
    let origin = v["origin_wgs84"].as_array().unwrap();
    assert!(
        (origin[0].as_f64().unwrap() - 40.4446).abs() < 1e-6
            && (origin[1].as_f64().unwrap() + 79.9427).abs() < 1e-6,
        "{origin:?}"
    );
    let span = v["bounds_max"][0].as_f64().unwrap() - v["bounds_min"][0].as_f64().unwrap();
    assert!(
        (span - 99.0).abs() < 0.05,
        "100 points 1 m apart span 99 m of ENU, got {span}"
    );

    let Some(autzen) = shared("laspy/tests/data/autzen_trim.laz") else {
        return;
    };
    let out = priormap(&["import", &autzen, "--out", &d("a")]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("autzen_trim.laz") && err.contains("CRS") && err.contains("--ignore-crs"),
        "{err}"
    );
    let v = ok_json(&[
        "import",
        &autzen,
        "--out",
        &d("a"),
        "--ignore-crs",
        "--json",
    ]);
    assert_eq!(v["points"], 110_000);
    assert_eq!(v["georeferenced"], false);
}

#[test]
fn bench_formats_reports_points_per_second() {
    let v = ok_json(&[
        "bench",
        "formats",
        "--points",
        "20000",
        "--repeats",
        "1",
        "--json",
    ]);
    let rows = v["results"].as_array().unwrap();
    assert_eq!(rows.len(), 7);
    for r in rows {
        assert_eq!(r["points"], 20_000, "{r}");
        assert!(r["points_per_s"].as_f64().unwrap() > 0.0);
    }
}

#[test]
fn register_prints_the_transform_as_json() {
    let (Some(src), Some(tgt)) = (
        shared("small_gicp/data/source.ply"),
        shared("small_gicp/data/target.ply"),
    ) else {
        return;
    };
    let v = ok_json(&[
        "register",
        &src,
        &tgt,
        "--method",
        "plane",
        "--guess",
        "0.4,0.1,0,0,0,-1",
        "--json",
    ]);
    let m = v["target_from_source"].as_array().unwrap();
    assert_eq!(m.len(), 4);
    let tx = m[0][3].as_f64().unwrap();
    assert!((tx - 0.4889).abs() < 0.02, "x translation {tx}");
    assert_eq!(v["converged"], true);
    for key in ["iterations", "rmse_m", "elapsed_s"] {
        assert!(v[key].is_number(), "{key}");
    }
}
