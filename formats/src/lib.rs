//! priormap's shared data types and every file format.
//!
//! - [`camera`]: the pinhole + plumb-bob camera model (ROS CameraInfo).
//! - [`cloud`]: the point cloud type ([`PointCloud`]), exact at UTM scale.
//! - [`taxonomy`]: the label table of pedestrian maps and mappings from other schemes.
//! - [`georef`]: WGS84 ↔ local ENU.
//! - [`gps`]: GPS fix files (CSV).
//! - [`growing`]: following a file another program is still writing.
//! - [`transform`]: rigid transforms named `target_from_source`.
//! - [`io`]: PCD, PLY, LAS/LAZ, KITTI readers and writers.
//! - [`map`]: map format v1 (manifest, tiles, rasters, annotations).
//! - [`fsutil`]: atomic writes.
//! - [`ros2`]: the ROS 2 messages priormap reads and writes (CDR).
//! - [`session`]: wearable sessions (rosbag2 MCAP) read as a stream of sensor events.
//! - [`lz4_chunks`]: LZ4-compressed MCAP chunks, in pure Rust.

pub mod camera;
pub mod cloud;
pub mod crs;
pub mod error;
pub mod fsutil;
pub mod georef;
pub mod gps;
pub mod growing;
pub mod io;
pub mod lz4_chunks;
pub mod map;
pub mod ros2;
pub mod session;
pub mod taxonomy;
pub mod trajectory;
pub mod transform;

pub use cloud::{Aabb, PointCloud};
pub use error::{FormatError, Location};
pub use taxonomy::{ClassId, LabelScheme};
