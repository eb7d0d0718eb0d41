//! The estimates of `priormap localize` as an MCAP file Foxglove shows on its 3-D and map
//! panels: `geometry_msgs/msg/PoseStamped` and `PoseWithCovarianceStamped` (ROS 2 CDR, frame
//! `map`) and `foxglove.LocationFix` (JSON, WGS84).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use nalgebra::{Matrix3, UnitQuaternion};
use priormap_formats::fsutil::atomic_write;
use priormap_formats::ros2::{self, Header, PoseStamped, PoseWithCovarianceStamped};
use priormap_localizer::session::PoseEstimate;

/// The JSON schema of `foxglove.LocationFix` (the fields priormap fills).
const LOCATION_FIX_SCHEMA: &str = r#"{"title":"foxglove.LocationFix","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"latitude":{"type":"number"},"longitude":{"type":"number"},"altitude":{"type":"number"},"position_covariance":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"position_covariance_type":{"type":"integer"}}}"#;

/// The 6 × 6 pose covariance (x, y, z, roll, pitch, yaw) from x, y and yaw's.
fn covariance_6(c: &Matrix3<f64>) -> [f64; 36] {
    let mut out = [0.0; 36];
    let map = [0usize, 1, 5];
    for (i, &a) in map.iter().enumerate() {
        for (j, &b) in map.iter().enumerate() {
            out[a * 6 + b] = c[(i, j)];
        }
    }
    // Height and tilt come from the ground and the IMU: a few centimetres and a degree.
    out[2 * 6 + 2] = 0.05f64.powi(2);
    out[3 * 6 + 3] = 1f64.to_radians().powi(2);
    out[4 * 6 + 4] = 1f64.to_radians().powi(2);
    out
}

/// Writes `estimates` to `path` (atomically).
pub fn write(path: &Path, estimates: &[PoseEstimate]) -> Result<()> {
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .library("priormap localize")
        .create(std::io::Cursor::new(Vec::new()))?;
    let mut channels = BTreeMap::new();
    for (topic, ty) in [
        ("/priormap/pose", "geometry_msgs/msg/PoseStamped"),
        (
            "/priormap/pose_with_covariance",
            "geometry_msgs/msg/PoseWithCovarianceStamped",
        ),
    ] {
        let schema = ros2::schema_text(ty).context("schema")?;
        let sid = w.add_schema(ty, ros2::SCHEMA_ENCODING, schema.as_bytes())?;
        channels.insert(
            topic,
            w.add_channel(sid, topic, ros2::MESSAGE_ENCODING, &BTreeMap::new())?,
        );
    }
    let sid = w.add_schema(
        "foxglove.LocationFix",
        "jsonschema",
        LOCATION_FIX_SCHEMA.as_bytes(),
    )?;
    channels.insert(
        "/priormap/location",
        w.add_channel(sid, "/priormap/location", "json", &BTreeMap::new())?,
    );
    for (seq, e) in estimates.iter().enumerate() {
        let header = Header {
            stamp_ns: e.stamp_ns,
            frame_id: "map".into(),
        };
        let p = e.map_from_camera.translation.vector;
        let q: UnitQuaternion<f64> = e.map_from_camera.rotation;
        let xyzw = [q.i, q.j, q.k, q.w];
        let pose = PoseStamped {
            header: header.clone(),
            position: [p.x, p.y, p.z],
            orientation_xyzw: xyzw,
        };
        let with_cov = PoseWithCovarianceStamped {
            header,
            position: [p.x, p.y, p.z],
            orientation_xyzw: xyzw,
            covariance: covariance_6(&e.covariance),
        };
        let mut put = |topic: &str, data: &[u8]| -> Result<()> {
            let header = mcap::records::MessageHeader {
                channel_id: *channels.get(topic).context("channel")?,
                sequence: seq as u32,
                log_time: e.stamp_ns.max(0) as u64,
                publish_time: e.stamp_ns.max(0) as u64,
            };
            w.write_to_known_channel(&header, data)?;
            Ok(())
        };
        put("/priormap/pose", &pose.encode())?;
        put("/priormap/pose_with_covariance", &with_cov.encode())?;
        if let Some(g) = e.wgs84 {
            let (sec, nsec) = ros2::split_stamp(e.stamp_ns);
            let var = e.covariance[(0, 0)].max(e.covariance[(1, 1)]);
            let fix = serde_json::json!({
                "timestamp": {"sec": sec, "nsec": nsec}, "frame_id": "map",
                "latitude": g.lat_deg, "longitude": g.lon_deg, "altitude": g.height_m,
                "position_covariance": [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 0.0025],
                "position_covariance_type": 2,
            });
            put("/priormap/location", fix.to_string().as_bytes())?;
        }
    }
    w.finish()?;
    let bytes = w.into_inner().into_inner();
    atomic_write(path, |f| f.write_all(&bytes))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
