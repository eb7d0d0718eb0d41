//! Sessions read back: a session written by the independent ROS 2 writer (`rosbags`, rosbag2
//! MCAP storage) decodes to exactly the values it wrote, and the simulator's session reads
//! with every message decoded and counted; broken input is counted or named, never a panic.

use std::path::Path;
use std::process::Command;

use crate::support::{priormap, python_with};
use priormap_formats::session::{Payload, SessionConfig, SessionReader};

#[test]
fn a_session_written_by_rosbags_reads_back_exactly() {
    let Some(python) = python_with("import rosbags, numpy") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/write_session.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(&bag)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mcap = std::fs::read_dir(&bag)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .expect("rosbags wrote an .mcap file");
    let mut reader = SessionReader::open(&mcap, &SessionConfig::default()).unwrap();
    let events: Vec<_> = reader.by_ref().map(|e| e.unwrap()).collect();
    let stamp = |k: i64| (100 + k) * 1_000_000_000 + 250_000_000;
    let (mut seg, mut depth, mut imu, mut gps, mut truth, mut tf, mut info) = (0, 0, 0, 0, 0, 0, 0);
    for e in &events {
        match &e.payload {
            Payload::Segmentation(s) => {
                let k = (s.stamp_ns - stamp(0)) / 1_000_000_000;
                assert_eq!((s.width, s.height), (4, 3));
                let want: Vec<u8> = (0..12).map(|i| ((i + k) % 4) as u8).collect();
                assert_eq!(s.class, want, "priormap ids 0–3 map to themselves");
                seg += 1;
            }
            Payload::Depth(d) => {
                let k = ((d.stamp_ns - stamp(0)) / 1_000_000_000) as f32;
                assert!((d.depth_m[5] - (0.5 + k)).abs() < 1e-6, "{}", d.depth_m[5]);
                assert!(d.depth_m[0].is_nan() == (k == 0.0), "0 mm is no depth");
                depth += 1;
            }
            Payload::Imu(m) => {
                assert_eq!(m.linear_acceleration, [0.0, 0.1, 9.81]);
                assert!((m.angular_velocity_variance - 1e-4).abs() < 1e-12);
                imu += 1;
            }
            Payload::Gps(m) => {
                assert_eq!(
                    (m.longitude_deg, m.altitude_m, m.status),
                    (-79.94, 250.0, 0)
                );
                gps += 1;
            }
            Payload::GroundTruth(p) => {
                assert_eq!(p.position[1..], [2.0, 1.5]);
                assert_eq!(p.header.frame_id, "map");
                truth += 1;
            }
            Payload::StaticTransforms(t) => {
                assert_eq!(t[0].child_frame_id, "camera_imu_optical_frame");
                assert_eq!(t[0].translation, [0.01, 0.02, 0.03]);
                tf += 1;
            }
            Payload::CameraInfo(c) => {
                assert_eq!((c.width, c.height, c.k[0], c.d[1]), (4, 3, 3.0, -0.2));
                info += 1;
            }
        }
    }
    assert_eq!(
        (seg, depth, imu, gps, truth, tf, info),
        (3, 3, 3, 3, 3, 1, 1)
    );
    assert!(reader
        .stats()
        .values()
        .all(|s| s.undecodable == 0 && s.out_of_order == 0));
}

#[test]
fn the_simulated_session_reads_with_every_message_decoded() {
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    priormap(&["simulate", "scene", "--out", &d("scene")]);
    priormap(&[
        "simulate",
        "session",
        "--scene",
        &d("scene"),
        "--out",
        &d("s.mcap"),
        "--duration-s",
        "3",
    ]);
    let mut reader =
        SessionReader::open(Path::new(&d("s.mcap")), &SessionConfig::default()).unwrap();
    let mut segs = 0;
    let mut last = 0;
    for e in reader.by_ref() {
        let e = e.unwrap();
        assert!(e.log_time_ns >= last, "events come in file order");
        last = e.log_time_ns;
        if let Payload::Segmentation(s) = e.payload {
            assert_eq!(s.class.len(), (s.width * s.height) as usize);
            segs += 1;
        }
    }
    let stats = reader.stats();
    assert!(segs >= 3 * 10, "{segs} segmentation frames in 3 s");
    for (topic, s) in stats {
        assert_eq!(s.undecodable, 0, "{topic}: {:?}", s.last_problem);
    }
    assert!(
        stats.contains_key("/camera/camera/color/image_raw"),
        "unmapped topics are counted"
    );

    // `priormap info` tells the same per topic.
    let info: serde_json::Value =
        serde_json::from_slice(&priormap(&["info", &d("s.mcap"), "--json"]).stdout).unwrap();
    assert_eq!(info["kind"], "session");
    assert_eq!(
        info["topics"]["/segmentation/labels"]["decoded"]
            .as_u64()
            .unwrap(),
        segs as u64
    );
    assert!(info["duration_s"].as_f64().unwrap() > 2.5);

    // A truncated file: every whole message before the cut is delivered, then an error that
    // names the file.
    let bytes = std::fs::read(d("s.mcap")).unwrap();
    std::fs::write(d("cut.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    let results: Vec<_> = SessionReader::open(Path::new(&d("cut.mcap")), &SessionConfig::default())
        .unwrap()
        .collect();
    assert!(results.iter().filter(|r| r.is_ok()).count() > 10);
    let err = results.last().unwrap().as_ref().unwrap_err().to_string();
    assert!(err.contains("cut.mcap"), "{err}");
}

#[test]
fn lz4_chunks_from_an_independent_writer_read_as_the_original() {
    let Some(python) = python_with("import mcap, lz4") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = |name: &str| dir.path().join(name).to_str().unwrap().to_string();
    priormap(&["simulate", "scene", "--out", &d("scene")]);
    priormap(&[
        "simulate",
        "session",
        "--scene",
        &d("scene"),
        "--out",
        &d("zstd.mcap"),
        "--duration-s",
        "2",
    ]);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/rechunk_session.py");
    let out = Command::new(&python)
        .arg(&script)
        .args([&d("zstd.mcap"), &d("lz4.mcap"), "lz4"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(d("lz4.mcap")).unwrap();
    assert!(
        bytes.windows(3).filter(|w| w == b"lz4").count() > 5,
        "the chunks say lz4"
    );
    let read = |path: &str| -> Vec<_> {
        SessionReader::open(Path::new(path), &SessionConfig::default())
            .unwrap()
            .map(|e| e.unwrap())
            .collect()
    };
    let (original, lz4) = (read(&d("zstd.mcap")), read(&d("lz4.mcap")));
    assert!(original.len() > 100, "{} events", original.len());
    assert_eq!(original.len(), lz4.len());
    // Compared as text: depth images hold NaN where there is no depth, and NaN ≠ NaN.
    for (a, b) in original.iter().zip(&lz4) {
        assert!(
            format!("{a:?}") == format!("{b:?}"),
            "the same events, decoded alike"
        );
    }
}
