//! ROS 2 messages priormap exchanges, encoded as rosbag2 stores them in MCAP: CDR
//! (little-endian, XCDR1 encapsulation) with `ros2msg` schema text.
//!
//! Only the handful of types priormap needs are here, as plain structs with an `encode` and
//! (in [`decode`]) a `decode`.

pub mod decode;

pub use decode::{decode_tf_message, CdrError, CdrReader};

/// Schema encoding name MCAP uses for ROS 2 message definitions.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// Message encoding name MCAP uses for CDR.
pub const MESSAGE_ENCODING: &str = "cdr";

/// A CDR writer: little-endian, alignment relative to the body after the 4-byte header.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        CdrWriter::new()
    }
}

impl CdrWriter {
    /// A writer holding the CDR_LE encapsulation header.
    pub fn new() -> CdrWriter {
        CdrWriter {
            buf: vec![0x00, 0x01, 0x00, 0x00],
        }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    /// A `uint8` (also `bool`, `int8`).
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// A `uint16`.
    pub fn u16(&mut self, v: u16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `string`: length with the terminating NUL, bytes, NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A `uint8[]` sequence.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }

    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for &x in v {
            self.f64(x);
        }
    }

    /// A fixed `float64[N]` array.
    pub fn f64_array(&mut self, v: &[f64]) {
        for &x in v {
            self.f64(x);
        }
    }

    /// A `std_msgs/Header`.
    pub fn header(&mut self, h: &Header) {
        let (sec, nanosec) = split_stamp(h.stamp_ns);
        self.i32(sec);
        self.u32(nanosec);
        self.string(&h.frame_id);
    }

    /// The encoded message.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// Seconds and nanoseconds of a stamp, as `builtin_interfaces/Time` holds them.
pub fn split_stamp(stamp_ns: i64) -> (i32, u32) {
    (
        stamp_ns.div_euclid(1_000_000_000) as i32,
        stamp_ns.rem_euclid(1_000_000_000) as u32,
    )
}

/// `std_msgs/Header`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Header {
    /// Stamp, nanoseconds since the Unix epoch.
    pub stamp_ns: i64,
    /// Frame the data is in.
    pub frame_id: String,
}

/// `sensor_msgs/Image`.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `mono8`, `16UC1`, `32FC1`, `rgb8`, `bgr8`.
    pub encoding: String,
    /// Bytes per row.
    pub step: u32,
    /// Pixels, row-major.
    pub data: Vec<u8>,
}

impl Image {
    /// CDR bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.header(&self.header);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(0);
        w.u32(self.step);
        w.bytes(&self.data);
        w.finish()
    }
}

/// `sensor_msgs/CompressedImage`: `png` or `jpeg` bytes (rosbag2 writes the format as, for
/// example, `png` or `16UC1; compressedDepth png`).
#[derive(Debug, Clone, PartialEq)]
pub struct CompressedImage {
    /// Header.
    pub header: Header,
    /// The compression and, for depth, the pixel type.
    pub format: String,
    /// The compressed image.
    pub data: Vec<u8>,
}

impl CompressedImage {
    /// CDR bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.header(&self.header);
        w.string(&self.format);
        w.bytes(&self.data);
        w.finish()
    }
}

/// `sensor_msgs/CameraInfo` (plumb_bob).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// Header.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// `plumb_bob`.
    pub distortion_model: String,
    /// Distortion k1 k2 t1 t2 k3.
    pub d: Vec<f64>,
    /// Intrinsics, row-major 3×3.
    pub k: [f64; 9],
    /// Rectification, row-major 3×3.
    pub r: [f64; 9],
    /// Projection, row-major 3×4.
    pub p: [f64; 12],
}

impl CameraInfo {
    /// CDR bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.header(&self.header);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64_seq(&self.d);
        w.f64_array(&self.k);
        w.f64_array(&self.r);
        w.f64_array(&self.p);
        w.u32(0); // binning_x
        w.u32(0); // binning_y
        for _ in 0..4 {
            w.u32(0); // roi x_offset, y_offset, height, width
        }
        w.u8(0); // roi do_rectify
        w.finish()
    }
}

/// `sensor_msgs/Imu` (orientation unknown: covariance[0] = -1).
#[derive(Debug, Clone, PartialEq)]
pub struct Imu {
    /// Header.
    pub header: Header,
    /// Angular velocity, rad/s, in the IMU frame.
    pub angular_velocity: [f64; 3],
    /// Specific force (gravity included), m/s², in the IMU frame.
    pub linear_acceleration: [f64; 3],
    /// Gyro noise variance per axis, (rad/s)².
    pub angular_velocity_variance: f64,
    /// Accelerometer noise variance per axis, (m/s²)².
    pub linear_acceleration_variance: f64,
}

fn diag3(v: f64) -> [f64; 9] {
    [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v]
}

impl Imu {
    /// CDR bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.header(&self.header);
        w.f64_array(&[0.0, 0.0, 0.0, 1.0]);
        let mut unknown = [0.0; 9];
        unknown[0] = -1.0;
        w.f64_array(&unknown);
        w.f64_array(&self.angular_velocity);
        w.f64_array(&diag3(self.angular_velocity_variance));
        w.f64_array(&self.linear_acceleration);
        w.f64_array(&diag3(self.linear_acceleration_variance));
        w.finish()
    }
}

/// `sensor_msgs/NavSatFix`.
#[derive(Debug, Clone, PartialEq)]
pub struct NavSatFix {
    /// Header.
    pub header: Header,
    /// `NavSatStatus.status` (0 = fix).
    pub status: i8,
    /// Latitude, degrees.
    pub latitude_deg: f64,
    /// Longitude, degrees.
    pub longitude_deg: f64,
    /// Altitude above the ellipsoid, metres.
    pub altitude_m: f64,
    /// Position covariance (ENU, m²), row-major.
    pub position_covariance: [f64; 9],
}

impl NavSatFix {
    /// CDR bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.header(&self.header);
        w.u8(self.status as u8);
        w.u16(1); // service: GPS
        w.f64(self.latitude_deg);
        w.f64(self.longitude_deg);
        w.f64(self.altitude_m);
        w.f64_array(&self.position_covariance);
        w.u8(2); // COVARIANCE_TYPE_DIAGONAL_KNOWN
        w.finish()
    }
}

/// One `geometry_msgs/TransformStamped`: `parent_from_child`.
#[derive(Debug, Clone, PartialEq)]
pub struct TransformStamped {
    /// Header (frame_id = the parent).
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Translation, metres.
    pub translation: [f64; 3],
    /// Rotation quaternion x, y, z, w.
    pub rotation_xyzw: [f64; 4],
}

/// `tf2_msgs/TFMessage`.
pub fn encode_tf_message(transforms: &[TransformStamped]) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.u32(transforms.len() as u32);
    for t in transforms {
        w.header(&t.header);
        w.string(&t.child_frame_id);
        w.f64_array(&t.translation);
        w.f64_array(&t.rotation_xyzw);
    }
    w.finish()
}

/// `geometry_msgs/PoseStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation quaternion x, y, z, w.
    pub orientation_xyzw: [f64; 4],
}

impl PoseStamped {
    /// CDR bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.header(&self.header);
        w.f64_array(&self.position);
        w.f64_array(&self.orientation_xyzw);
        w.finish()
    }
}

/// `geometry_msgs/PoseWithCovarianceStamped`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseWithCovarianceStamped {
    /// Header.
    pub header: Header,
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation quaternion x, y, z, w.
    pub orientation_xyzw: [f64; 4],
    /// Row-major 6 × 6 covariance of x, y, z (m²) and rotations about x, y, z (rad²).
    pub covariance: [f64; 36],
}

impl PoseWithCovarianceStamped {
    /// CDR bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.header(&self.header);
        w.f64_array(&self.position);
        w.f64_array(&self.orientation_xyzw);
        w.f64_array(&self.covariance);
        w.finish()
    }
}

const SEP: &str =
    "\n================================================================================\n";
const HEADER_DEF: &str = "MSG: std_msgs/Header\n# Standard metadata for higher-level stamped data types.\nbuiltin_interfaces/Time stamp\nstring frame_id";
const TIME_DEF: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec";

/// The `ros2msg` schema text of a message type, with its dependencies, as rosbag2 writes it.
pub fn schema_text(type_name: &str) -> Option<String> {
    let deps = |main: &str, extra: &[&str]| {
        let mut s = main.to_string();
        for d in extra {
            s.push_str(SEP);
            s.push_str(d);
        }
        s
    };
    let vector3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z";
    let quaternion =
        "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1";
    let point = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z";
    Some(match type_name {
        "sensor_msgs/msg/Image" => deps(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data",
            &[HEADER_DEF, TIME_DEF],
        ),
        "sensor_msgs/msg/CompressedImage" => deps(
            "std_msgs/Header header\nstring format\nuint8[] data",
            &[HEADER_DEF, TIME_DEF],
        ),
        "sensor_msgs/msg/CameraInfo" => deps(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi",
            &[HEADER_DEF, TIME_DEF, "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify"],
        ),
        "sensor_msgs/msg/Imu" => deps(
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance",
            &[HEADER_DEF, TIME_DEF, quaternion, vector3],
        ),
        "sensor_msgs/msg/NavSatFix" => deps(
            "uint8 COVARIANCE_TYPE_UNKNOWN = 0\nuint8 COVARIANCE_TYPE_APPROXIMATED = 1\nuint8 COVARIANCE_TYPE_DIAGONAL_KNOWN = 2\nuint8 COVARIANCE_TYPE_KNOWN = 3\nstd_msgs/Header header\nNavSatStatus status\nfloat64 latitude\nfloat64 longitude\nfloat64 altitude\nfloat64[9] position_covariance\nuint8 position_covariance_type",
            &[HEADER_DEF, TIME_DEF, "MSG: sensor_msgs/NavSatStatus\nint8 STATUS_NO_FIX = -1\nint8 STATUS_FIX = 0\nint8 STATUS_SBAS_FIX = 1\nint8 STATUS_GBAS_FIX = 2\nint8 status\nuint16 SERVICE_GPS = 1\nuint16 SERVICE_GLONASS = 2\nuint16 SERVICE_COMPASS = 4\nuint16 SERVICE_GALILEO = 8\nuint16 service"],
        ),
        "tf2_msgs/msg/TFMessage" => deps(
            "geometry_msgs/TransformStamped[] transforms",
            &[
                "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\nTransform transform",
                HEADER_DEF,
                TIME_DEF,
                "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation",
                vector3,
                quaternion,
            ],
        ),
        "geometry_msgs/msg/PoseWithCovarianceStamped" => deps(
            "std_msgs/Header header\nPoseWithCovariance pose",
            &[HEADER_DEF, TIME_DEF, "MSG: geometry_msgs/PoseWithCovariance\nPose pose\nfloat64[36] covariance", "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation", point, quaternion],
        ),
        "geometry_msgs/msg/PoseStamped" => deps(
            "std_msgs/Header header\nPose pose",
            &[HEADER_DEF, TIME_DEF, "MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation", point, quaternion],
        ),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_aligns_after_the_encapsulation_header() {
        let img = Image {
            header: Header {
                stamp_ns: 1_500_000_000_250_000_000,
                frame_id: "cam".into(),
            },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            step: 2,
            data: vec![7, 9],
        };
        let b = img.encode();
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(i32::from_le_bytes([b[4], b[5], b[6], b[7]]), 1_500_000_000);
        assert_eq!(u32::from_le_bytes([b[8], b[9], b[10], b[11]]), 250_000_000);
        assert_eq!(
            u32::from_le_bytes([b[12], b[13], b[14], b[15]]),
            4,
            "\"cam\" + NUL"
        );
        assert_eq!(&b[16..20], b"cam\0");
        assert_eq!(&b[b.len() - 2..], &[7, 9]);
        for t in [
            "sensor_msgs/msg/Image",
            "sensor_msgs/msg/CompressedImage",
            "sensor_msgs/msg/CameraInfo",
            "sensor_msgs/msg/Imu",
            "sensor_msgs/msg/NavSatFix",
            "tf2_msgs/msg/TFMessage",
            "geometry_msgs/msg/PoseStamped",
            "geometry_msgs/msg/PoseWithCovarianceStamped",
        ] {
            assert!(schema_text(t).is_some(), "{t}");
        }
    }
}
