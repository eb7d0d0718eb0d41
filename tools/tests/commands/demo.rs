//! `priormap demo`, end to end: simulate, map with the mapper, annotate, record, localize,
//! evaluate. Its figures are checked against the truth.

use crate::support;

#[test]
fn the_demo_builds_a_map_and_localizes_the_crossing_safely() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let run = support::priormap(&["demo", "--out", out.to_str().unwrap()]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("outputs in"), "{stdout}");
    for file in [
        "report.md",
        "report.json",
        "trajectory.png",
        "errors.png",
        "session.mcap",
        "estimate.mcap",
        "estimate.tum",
        "map/manifest.json",
    ] {
        assert!(out.join(file).is_file(), "{file} written");
    }
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    println!("{}", serde_json::to_string_pretty(&figures).unwrap());
    // The map: georeferenced by RTK fixes, within centimetres of the true walk.
    let build_ate = figures["build"]["ate_rmse_m"].as_f64().unwrap();
    assert!(build_ate <= 0.08, "map-building ATE {build_ate} m");
    // The crossing: safe nearly everywhere, never confidently wrong, far better than GPS.
    let truth = &figures["localize"]["truth"];
    let safe = truth["share_under_65_cm"].as_f64().unwrap();
    assert!(safe >= 0.95, "{truth}");
    assert_eq!(truth["ok_over_1_m"], 0, "{truth}");
    let gps_median = truth["gps_alone"]["median_m"].as_f64().unwrap();
    let median = truth["median_m"].as_f64().unwrap();
    assert!(median * 5.0 < gps_median, "{truth}");
}
