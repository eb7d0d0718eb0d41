//! `priormap localize`, end to end: simulated sessions (4 frames a second, 10% segmentation
//! mistakes, people and cars, the IMU and a wandering GPS) localized against the scene's map
//! on two presets; the same session streamed through standard input with `--live`; and the
//! session re-written by the independent ROS 2 writer `rosbags`, localized alike.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

use crate::support::{priormap, python_with, simulate};

fn summary(args: &[&str]) -> serde_json::Value {
    serde_json::from_slice(&priormap(args).stdout).unwrap()
}

fn check(name: &str, s: &serde_json::Value) {
    let t = &s["truth"];
    println!(
        "{name}: {} frames, {:.1}% under 65 cm, median {:.3} m, 95th {:.3} m, max {:.3} m; status {}; {:.2}× real time, latency median {:.0} ms",
        s["frames"],
        100.0 * t["share_under_65_cm"].as_f64().unwrap(),
        t["median_m"].as_f64().unwrap(),
        t["p95_m"].as_f64().unwrap(),
        t["max_m"].as_f64().unwrap(),
        s["status"],
        s["real_time_factor"].as_f64().unwrap(),
        s["latency_ms_median"].as_f64().unwrap()
    );
    assert!(s["frames"].as_u64().unwrap() >= 70, "{name}");
    assert!(t["share_under_65_cm"].as_f64().unwrap() >= 0.95, "{name}");
    assert_eq!(t["ok_over_1_m"], 0, "{name}: an ok estimate over 1 m off");
}

#[test]
fn sessions_are_localized_within_a_canes_reach_on_two_presets() {
    for preset in ["plain", "t-junction"] {
        let dir = tempfile::tempdir().unwrap();
        let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
        let scene = simulate(dir.path(), preset, &[("map", &[])]);
        priormap(&[
            "simulate",
            "session",
            "--scene",
            &scene,
            "--out",
            &d("s.mcap"),
            "--duration-s",
            "20",
            "--fps",
            "4",
        ]);
        let s = summary(&[
            "localize",
            &d("s.mcap"),
            "--map",
            &d("map"),
            "--out",
            &d("est.tum"),
            "--png",
            &d("trajectory.png"),
            "--mcap-out",
            &d("est.mcap"),
            "--json",
        ]);
        check(preset, &s);
        // The MCAP for Foxglove: one of each message per frame, readable back.
        let bytes = std::fs::read(d("est.mcap")).unwrap();
        let mut counts = std::collections::BTreeMap::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            *counts.entry(m.channel.topic.clone()).or_insert(0u64) += 1;
            match m.channel.topic.as_str() {
                "/priormap/pose" => {
                    let p = priormap_formats::ros2::PoseStamped::decode(&m.data).unwrap();
                    assert_eq!(p.header.frame_id, "map");
                }
                "/priormap/location" => {
                    let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                    assert!(v["latitude"].as_f64().unwrap().abs() <= 90.0);
                }
                _ => {}
            }
        }
        let frames = s["frames"].as_u64().unwrap();
        assert_eq!(counts.get("/priormap/pose"), Some(&frames));
        assert_eq!(counts.get("/priormap/pose_with_covariance"), Some(&frames));
        assert_eq!(counts.get("/priormap/location"), Some(&frames));
        let picture = image::open(d("trajectory.png")).unwrap();
        assert!(picture.width() > 800, "the raster and its legend");
        let tum = std::fs::read_to_string(d("est.tum")).unwrap();
        assert_eq!(
            tum.lines().filter(|l| !l.starts_with('#')).count() as u64,
            s["frames"].as_u64().unwrap()
        );

        if preset == "plain" {
            // Live: the session streamed through standard input, one JSON line per estimate.
            let mut child = Command::new(env!("CARGO_BIN_EXE_priormap"))
                .args(["localize", "-", "--map", &d("map"), "--live"])
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let bytes = std::fs::read(d("s.mcap")).unwrap();
            let mut stdin = child.stdin.take().unwrap();
            let feeder = std::thread::spawn(move || {
                for chunk in bytes.chunks(64 * 1024) {
                    stdin.write_all(chunk).unwrap();
                }
            });
            let out = child.wait_with_output().unwrap();
            feeder.join().unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
            assert_eq!(lines.len() as u64, s["frames"].as_u64().unwrap());
            assert!(lines
                .iter()
                .all(|l| l["latency_ms"].as_f64().unwrap() > 0.0 && l["wgs84"].is_array()));

            // Live from a file a recorder is still writing: its first 2 MB are there; the rest
            // of the first 3 MB is written only once an estimate has come out, and then the
            // recorder stops without finishing the file; the localizer ends once it has not
            // grown for a second.
            let growing = dir.path().join("growing.mcap");
            let mut file = std::fs::File::create(&growing).unwrap();
            let bytes = std::fs::read(d("s.mcap")).unwrap();
            file.write_all(&bytes[..2 << 20]).unwrap();
            file.flush().unwrap();
            let (estimate_seen, wait_for_estimate) = std::sync::mpsc::channel::<()>();
            let writer = std::thread::spawn(move || {
                let seen = wait_for_estimate
                    .recv_timeout(std::time::Duration::from_secs(300))
                    .is_ok();
                for chunk in bytes[2 << 20..3 << 20].chunks(64 * 1024) {
                    file.write_all(chunk).unwrap();
                    file.flush().unwrap();
                    std::thread::sleep(std::time::Duration::from_millis(20));
                }
                seen
            });
            let mut child = Command::new(env!("CARGO_BIN_EXE_priormap"))
                .args(["localize", growing.to_str().unwrap(), "--map", &d("map")])
                .args(["--live", "--idle-timeout-s", "1"])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let mut lines =
                std::io::BufRead::lines(std::io::BufReader::new(child.stdout.take().unwrap()));
            let first = lines.next().unwrap().unwrap();
            estimate_seen.send(()).unwrap();
            let rest = lines.count();
            assert!(
                writer.join().unwrap(),
                "the first estimate came while the file still grew"
            );
            assert!(child.wait().unwrap().success());
            assert!(serde_json::from_str::<serde_json::Value>(&first).is_ok());
            assert!(
                rest >= 1,
                "{} estimates from the first 3 MB, some from bytes written after the first",
                rest + 1
            );

            // The same session as rosbags writes it.
            let Some(python) = python_with("import rosbags, mcap") else {
                continue;
            };
            let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/rewrite_session.py");
            let bag = dir.path().join("bag");
            let w = Command::new(&python)
                .arg(&script)
                .arg(d("s.mcap"))
                .arg(&bag)
                .output()
                .unwrap();
            assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
            let mcap = std::fs::read_dir(&bag)
                .unwrap()
                .map(|e| e.unwrap().path())
                .find(|p| p.extension().is_some_and(|e| e == "mcap"))
                .unwrap();
            let r = summary(&[
                "localize",
                mcap.to_str().unwrap(),
                "--map",
                &d("map"),
                "--json",
            ]);
            check("plain, written by rosbags", &r);
            assert_eq!(r["frames"], s["frames"]);
        }
    }
}

#[test]
fn a_city_of_blocks_is_localized_region_by_region() {
    // Nine intersections side by side (240 m square); the localizer holds ±40 m around the
    // user and loads the next square as the walk nears its edge.
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    let scene = simulate(
        dir.path(),
        "plain",
        &[("city", &["--repeat", "3", "--spacing-m", "0.1"])],
    );
    priormap(&[
        "simulate",
        "session",
        "--scene",
        &scene,
        "--out",
        &d("s.mcap"),
        "--duration-s",
        "20",
        "--fps",
        "4",
    ]);
    let s = summary(&[
        "localize",
        &d("s.mcap"),
        "--map",
        &d("city"),
        "--region-half-m",
        "40",
        "--json",
    ]);
    check("a city of nine blocks, ±40 m regions", &s);
    let regions = s["regions_loaded"].as_u64().unwrap();
    assert!(regions >= 2, "{regions} regions loaded along the walk");
    // Too small a region is refused, not run off the edge of.
    let refused = Command::new(env!("CARGO_BIN_EXE_priormap"))
        .args(["localize", &d("s.mcap"), "--map", &d("city")])
        .args(["--region-half-m", "20"])
        .output()
        .unwrap();
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("at least 40"));
}
