//! `priormap simulate`, end to end: scene, LiDAR walk and session folders, and the session
//! read back by an independent ROS 2 reader (Python `mcap-ros2-support`, in the tests' Python
//! environment).

use crate::support;

use std::path::{Path, PathBuf};
use std::process::Command;

use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_formats::map::FeatureCollection;
use priormap_formats::trajectory::read_tum;

fn priormap(args: &[&str]) {
    support::priormap(args);
}

/// A Python with `mcap` and `mcap-ros2-support`, or `None` (with the reason printed).
fn ros2_python() -> Option<PathBuf> {
    support::python_with("import mcap_ros2.decoder")
}

#[test]
fn scene_walk_and_session_are_written_and_readable() {
    let dir = tempfile::tempdir().unwrap();
    let d = |n: &str| dir.path().join(n).display().to_string();
    priormap(&[
        "simulate",
        "scene",
        "--preset",
        "t-junction",
        "--out",
        &d("scene"),
    ]);
    let fc = FeatureCollection::from_json(
        &std::fs::read_to_string(dir.path().join("scene/annotations.geojson")).unwrap(),
    )
    .unwrap();
    let plates = fc
        .features
        .iter()
        .filter(|f| f.properties["class"] == "tactile_warning")
        .count();
    assert_eq!(plates, 6, "two plates for each of the three crosswalks");
    let sidecar: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("scene/truth_labels.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(sidecar["resolution_m"], 0.1);

    priormap(&[
        "simulate",
        "lidar-walk",
        "--scene",
        &d("scene"),
        "--out",
        &d("walk"),
        "--max-scans",
        "3",
    ]);
    let poses = read_tum(&dir.path().join("walk/poses.tum")).unwrap();
    assert_eq!(poses.len(), 3);
    let scan = read_cloud(
        &dir.path().join("walk/scans/000002.pcd"),
        &ReadOptions::default(),
    )
    .unwrap();
    assert!(
        scan.len() > 20_000
            && scan.stamp_ns.is_some()
            && scan.ring.is_some()
            && scan.intensity.is_some()
    );
    let stereo = read_cloud(&dir.path().join("walk/stereo.ply"), &ReadOptions::default()).unwrap();
    assert!(stereo.len() > 1000 && stereo.rgb.is_some());

    priormap(&[
        "simulate",
        "session",
        "--scene",
        &d("scene"),
        "--out",
        &d("s.mcap"),
        "--duration-s",
        "2",
        "--fps",
        "5",
    ]);
    let Some(python) = ros2_python() else { return };
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/read_session.py");
    let out = Command::new(python)
        .arg(script)
        .arg(d("s.mcap"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the ROS 2 reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["profile"], "ros2");
    let c = &v["counts"];
    for (topic, ty, n) in [
        (
            "/camera/camera/color/image_raw",
            "sensor_msgs/msg/Image",
            10,
        ),
        (
            "/camera/camera/aligned_depth_to_color/image_raw",
            "sensor_msgs/msg/Image",
            10,
        ),
        ("/segmentation/labels", "sensor_msgs/msg/Image", 10),
        (
            "/camera/camera/color/camera_info",
            "sensor_msgs/msg/CameraInfo",
            10,
        ),
        ("/camera/camera/imu", "sensor_msgs/msg/Imu", 400),
        ("/gps/fix", "sensor_msgs/msg/NavSatFix", 3),
        ("/tf_static", "tf2_msgs/msg/TFMessage", 1),
        ("/ground_truth/pose", "geometry_msgs/msg/PoseStamped", 10),
    ] {
        assert_eq!(c[format!("{topic} {ty}")], n, "{topic} as {ty}: {c}");
    }
    let f = &v["first"];
    assert_eq!(f["/segmentation/labels"]["encoding"], "mono8");
    assert_eq!(
        f["/camera/camera/aligned_depth_to_color/image_raw"]["encoding"],
        "16UC1"
    );
    assert_eq!(f["/camera/camera/color/image_raw"]["bytes"], 848 * 480 * 3);
    let az = f["/camera/camera/imu"]["accel_z"].as_f64().unwrap();
    assert!((az - 9.8).abs() < 1.5, "gravity on the accelerometer: {az}");
    assert!((f["/gps/fix"]["latitude"].as_f64().unwrap() - 40.4446).abs() < 0.001);
}
