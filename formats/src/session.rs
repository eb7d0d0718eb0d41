//! Recorded and live wearable sessions: rosbag2 MCAP files (ROS 2 CDR, `ros2msg` schemas)
//! read as a stream of typed sensor events in file order, from a file, a pipe or standard
//! input, with memory that does not grow with the session.
//!
//! Topics are mapped by a [`SessionConfig`] (TOML); the defaults follow the realsense2_camera
//! driver's names (`/camera/camera/…`) plus `/segmentation/labels`, `/gps/fix`, `/tf_static`
//! and `/ground_truth/pose`. Messages that cannot be decoded, arrive out of order or belong to
//! no mapped topic are counted in [`SessionStats`], never fatal; a broken MCAP structure ends
//! the stream with an error naming the file.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{FormatError, Location};
use crate::ros2::{
    decode_tf_message, CameraInfo, CdrError, CompressedImage, Image, Imu, NavSatFix, PoseStamped,
    TransformStamped,
};
use crate::taxonomy::LabelScheme;

/// The topics of a session (each may be empty to ignore it).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Topics {
    /// Segmentation images (class ids: `mono8`/`16UC1` Image, or a PNG CompressedImage).
    pub segmentation: String,
    /// The segmentation's camera (`sensor_msgs/CameraInfo`).
    pub camera_info: String,
    /// Depth aligned to the segmentation (`16UC1` mm or `32FC1` m; or compressedDepth PNG).
    pub depth: String,
    /// The IMU (`sensor_msgs/Imu`).
    pub imu: String,
    /// GPS fixes (`sensor_msgs/NavSatFix`).
    pub gps: String,
    /// Static extrinsics (`tf2_msgs/TFMessage`).
    pub tf_static: String,
    /// Ground truth, when present (`geometry_msgs/PoseStamped`, map frame).
    pub ground_truth: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            segmentation: "/segmentation/labels".into(),
            camera_info: "/camera/camera/color/camera_info".into(),
            depth: "/camera/camera/aligned_depth_to_color/image_raw".into(),
            imu: "/camera/camera/imu".into(),
            gps: "/gps/fix".into(),
            tf_static: "/tf_static".into(),
            ground_truth: "/ground_truth/pose".into(),
        }
    }
}

/// How to read a session: topics and the segmentation's label scheme.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SessionConfig {
    /// Topic names.
    pub topics: Topics,
    /// The scheme of the segmentation's class ids (`priormap`, `cityscapes`, …).
    pub segmentation_labels: String,
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            topics: Topics::default(),
            segmentation_labels: "priormap".into(),
        }
    }
}

impl SessionConfig {
    /// Parses a TOML session config; missing keys take their defaults.
    ///
    /// ```
    /// use priormap_formats::session::SessionConfig;
    /// let cfg = SessionConfig::from_toml("segmentation_labels = \"cityscapes\"\n[topics]\ngps = \"/fix\"\n").unwrap();
    /// assert_eq!(cfg.topics.gps, "/fix");
    /// assert_eq!(cfg.topics.imu, "/camera/camera/imu");
    /// ```
    pub fn from_toml(text: &str) -> Result<SessionConfig, String> {
        let cfg: SessionConfig = toml::from_str(text).map_err(|e| e.to_string())?;
        cfg.scheme()?;
        Ok(cfg)
    }

    /// The segmentation's label scheme.
    pub fn scheme(&self) -> Result<LabelScheme, String> {
        LabelScheme::from_name(&self.segmentation_labels)
            .ok_or_else(|| format!("unknown segmentation_labels {:?}", self.segmentation_labels))
    }
}

/// A segmentation image in the priormap taxonomy.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelImage {
    /// Header stamp, nanoseconds.
    pub stamp_ns: i64,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Class per pixel, row-major.
    pub class: Vec<u8>,
}

/// A depth image, metres along the optical axis (NaN where none).
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Header stamp, nanoseconds.
    pub stamp_ns: i64,
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Depth per pixel, row-major, metres.
    pub depth_m: Vec<f32>,
}

/// What one message carried.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// The camera.
    CameraInfo(CameraInfo),
    /// A segmentation image.
    Segmentation(LabelImage),
    /// A depth image.
    Depth(DepthImage),
    /// An IMU sample.
    Imu(Imu),
    /// A GPS fix.
    Gps(NavSatFix),
    /// Static transforms (`parent_from_child`).
    StaticTransforms(Vec<TransformStamped>),
    /// A true pose.
    GroundTruth(PoseStamped),
}

/// One decoded message.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// When it was logged, nanoseconds.
    pub log_time_ns: u64,
    /// What it carried.
    pub payload: Payload,
}

/// Counts per topic of what a session held.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicStats {
    /// Messages read.
    pub messages: u64,
    /// Messages decoded and delivered.
    pub decoded: u64,
    /// Messages that could not be decoded (the last reason is kept).
    pub undecodable: u64,
    /// Messages whose header stamp was older than the topic's previous one.
    pub out_of_order: u64,
    /// The last decoding problem.
    pub last_problem: Option<String>,
}

/// What a session held, per topic (unmapped topics under their own names, messages only).
pub type SessionStats = BTreeMap<String, TopicStats>;

enum Kind {
    Segmentation,
    CameraInfo,
    Depth,
    Imu,
    Gps,
    TfStatic,
    GroundTruth,
}

/// A session read as a stream of [`Event`]s.
pub struct SessionReader<R: Read> {
    source: PathBuf,
    messages: mcap::io::MessageReader<R>,
    topics: Vec<(String, Kind)>,
    scheme: LabelScheme,
    stats: SessionStats,
    last_stamp: BTreeMap<String, i64>,
}

impl SessionReader<std::io::BufReader<std::fs::File>> {
    /// Opens a session file.
    pub fn open(path: &Path, cfg: &SessionConfig) -> Result<Self, FormatError> {
        let file = std::fs::File::open(path).map_err(|e| FormatError::io(path, e))?;
        SessionReader::new(std::io::BufReader::new(file), path, cfg)
    }
}

impl<R: Read> SessionReader<R> {
    /// Reads a session from `source` (a file, a pipe, standard input), named `name` in errors.
    pub fn new(source: R, name: &Path, cfg: &SessionConfig) -> Result<Self, FormatError> {
        let scheme = cfg
            .scheme()
            .map_err(|m| FormatError::invalid(name, Location::File, m))?;
        let t = &cfg.topics;
        let topics = [
            (&t.segmentation, Kind::Segmentation),
            (&t.camera_info, Kind::CameraInfo),
            (&t.depth, Kind::Depth),
            (&t.imu, Kind::Imu),
            (&t.gps, Kind::Gps),
            (&t.tf_static, Kind::TfStatic),
            (&t.ground_truth, Kind::GroundTruth),
        ]
        .into_iter()
        .filter(|(name, _)| !name.is_empty())
        .map(|(name, kind)| (name.clone(), kind))
        .collect();
        let mut messages = mcap::io::MessageReader::new(source);
        messages
            .add_decompressor(crate::lz4_chunks::Lz4Decoder::new())
            .map_err(|e| FormatError::invalid(name, Location::File, e.to_string()))?;
        Ok(SessionReader {
            source: name.to_path_buf(),
            messages,
            topics,
            scheme,
            stats: SessionStats::new(),
            last_stamp: BTreeMap::new(),
        })
    }

    /// The counts so far.
    pub fn stats(&self) -> &SessionStats {
        &self.stats
    }

    fn decode(&self, kind: &Kind, schema: &str, data: &[u8]) -> Result<(i64, Payload), String> {
        let cdr = |e: CdrError| e.to_string();
        Ok(match kind {
            Kind::Segmentation => {
                let img = image_pixels(schema, data)?;
                let class = match &img.pixels {
                    Pixels::U8(v) => v
                        .iter()
                        .map(|&id| self.scheme.to_class(id as u32).0)
                        .collect(),
                    Pixels::U16(v) => v
                        .iter()
                        .map(|&id| self.scheme.to_class(id as u32).0)
                        .collect(),
                    Pixels::F32(_) => {
                        return Err("expected class ids (8 or 16 bit), found 32FC1".into())
                    }
                };
                (
                    img.stamp_ns,
                    Payload::Segmentation(LabelImage {
                        stamp_ns: img.stamp_ns,
                        width: img.width,
                        height: img.height,
                        class,
                    }),
                )
            }
            Kind::Depth => {
                let img = image_pixels(schema, data)?;
                let depth_m = match &img.pixels {
                    Pixels::U16(v) => v
                        .iter()
                        .map(|&mm| {
                            if mm == 0 {
                                f32::NAN
                            } else {
                                mm as f32 / 1000.0
                            }
                        })
                        .collect(),
                    Pixels::F32(v) => v
                        .iter()
                        .map(|&m| {
                            if m > 0.0 && m.is_finite() {
                                m
                            } else {
                                f32::NAN
                            }
                        })
                        .collect(),
                    Pixels::U8(_) => {
                        return Err(
                            "expected depth (16UC1 mm or 32FC1 m), found 8-bit pixels".into()
                        )
                    }
                };
                (
                    img.stamp_ns,
                    Payload::Depth(DepthImage {
                        stamp_ns: img.stamp_ns,
                        width: img.width,
                        height: img.height,
                        depth_m,
                    }),
                )
            }
            Kind::CameraInfo => {
                let m = CameraInfo::decode(data).map_err(cdr)?;
                (m.header.stamp_ns, Payload::CameraInfo(m))
            }
            Kind::Imu => {
                let m = Imu::decode(data).map_err(cdr)?;
                (m.header.stamp_ns, Payload::Imu(m))
            }
            Kind::Gps => {
                let m = NavSatFix::decode(data).map_err(cdr)?;
                (m.header.stamp_ns, Payload::Gps(m))
            }
            Kind::TfStatic => {
                let m = decode_tf_message(data).map_err(cdr)?;
                (
                    m.first().map_or(0, |t| t.header.stamp_ns),
                    Payload::StaticTransforms(m),
                )
            }
            Kind::GroundTruth => {
                let m = PoseStamped::decode(data).map_err(cdr)?;
                (m.header.stamp_ns, Payload::GroundTruth(m))
            }
        })
    }
}

impl<R: Read> Iterator for SessionReader<R> {
    type Item = Result<Event, FormatError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let message = match self.messages.next()? {
                Ok(m) => m,
                Err(e) => {
                    return Some(Err(FormatError::invalid(
                        &self.source,
                        Location::File,
                        format!("expected an MCAP file (rosbag2): {e}"),
                    )))
                }
            };
            let topic = message.channel.topic.clone();
            let stats = self.stats.entry(topic.clone()).or_default();
            stats.messages += 1;
            let Some(kind) = self
                .topics
                .iter()
                .find(|(t, _)| *t == topic)
                .map(|(_, k)| k)
            else {
                continue;
            };
            let schema = message
                .channel
                .schema
                .as_ref()
                .map_or("", |s| s.name.as_str())
                .to_string();
            match self.decode(kind, &schema, &message.data) {
                Ok((stamp_ns, payload)) => {
                    let stats = self.stats.entry(topic.clone()).or_default();
                    stats.decoded += 1;
                    let last = self.last_stamp.entry(topic).or_insert(i64::MIN);
                    if stamp_ns < *last {
                        stats.out_of_order += 1;
                    }
                    *last = (*last).max(stamp_ns);
                    return Some(Ok(Event {
                        log_time_ns: message.log_time,
                        payload,
                    }));
                }
                Err(problem) => {
                    let stats = self.stats.entry(topic).or_default();
                    stats.undecodable += 1;
                    stats.last_problem = Some(format!("message {}: {problem}", stats.messages));
                }
            }
        }
    }
}

enum Pixels {
    U8(Vec<u8>),
    U16(Vec<u16>),
    F32(Vec<f32>),
}

struct Pixmap {
    stamp_ns: i64,
    width: u32,
    height: u32,
    pixels: Pixels,
}

/// The pixels of a one-channel `sensor_msgs/Image` or `CompressedImage` (PNG, JPEG).
fn image_pixels(schema: &str, data: &[u8]) -> Result<Pixmap, String> {
    if schema == "sensor_msgs/msg/CompressedImage" {
        let m = CompressedImage::decode(data).map_err(|e| e.to_string())?;
        // compressed_depth_image_transport puts a 12-byte header before the PNG.
        let bytes = if m.format.contains("compressedDepth") && m.data.len() > 12 {
            &m.data[12..]
        } else {
            &m.data[..]
        };
        let img = image::load_from_memory(bytes).map_err(|e| format!("{} image: {e}", m.format))?;
        let (width, height) = (img.width(), img.height());
        let pixels = match img {
            image::DynamicImage::ImageLuma8(g) => Pixels::U8(g.into_raw()),
            image::DynamicImage::ImageLuma16(g) => Pixels::U16(g.into_raw()),
            other => {
                return Err(format!(
                    "expected a one-channel image, found {:?}",
                    other.color()
                ))
            }
        };
        return Ok(Pixmap {
            stamp_ns: m.header.stamp_ns,
            width,
            height,
            pixels,
        });
    }
    if schema != "sensor_msgs/msg/Image" {
        return Err(format!(
            "expected sensor_msgs/msg/Image or CompressedImage, found {schema:?}"
        ));
    }
    let m = Image::decode(data).map_err(|e| e.to_string())?;
    let n = m.width as usize * m.height as usize;
    let bpp = match m.encoding.as_str() {
        "mono8" | "8UC1" => 1,
        "mono16" | "16UC1" => 2,
        "32FC1" => 4,
        other => {
            return Err(format!(
                "expected a one-channel encoding (mono8, 16UC1, 32FC1), found {other:?}"
            ))
        }
    };
    let row = m.width as usize * bpp;
    if n == 0 {
        return Err(format!(
            "expected an image, found {} × {} pixels",
            m.width, m.height
        ));
    }
    if (m.step as usize) < row || m.data.len() < m.step as usize * m.height as usize {
        return Err(format!(
            "{} × {} {} pixels need {} bytes a row over {} rows, found step {} and {} bytes",
            m.width,
            m.height,
            m.encoding,
            row,
            m.height,
            m.step,
            m.data.len()
        ));
    }
    let rows = m
        .data
        .chunks(m.step as usize)
        .take(m.height as usize)
        .map(|r| &r[..row]);
    let pixels = match bpp {
        1 => Pixels::U8(rows.flatten().copied().collect()),
        2 => Pixels::U16(
            rows.flat_map(|r| r.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])))
                .collect(),
        ),
        _ => Pixels::F32(
            rows.flat_map(|r| {
                r.chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            })
            .collect(),
        ),
    };
    debug_assert!(
        match &pixels {
            Pixels::U8(v) => v.len(),
            Pixels::U16(v) => v.len(),
            Pixels::F32(v) => v.len(),
        } == n
    );
    Ok(Pixmap {
        stamp_ns: m.header.stamp_ns,
        width: m.width,
        height: m.height,
        pixels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::Header;

    fn image(width: u32, height: u32, encoding: &str, step: u32, data: Vec<u8>) -> Vec<u8> {
        Image {
            header: Header::default(),
            height,
            width,
            encoding: encoding.into(),
            step,
            data,
        }
        .encode()
    }

    #[test]
    fn odd_images_are_refused_not_panicked_on() {
        let schema = "sensor_msgs/msg/Image";
        assert!(image_pixels(schema, &image(0, 5, "mono8", 0, Vec::new())).is_err());
        assert!(image_pixels(schema, &image(4, 2, "mono8", 2, vec![0; 8])).is_err());
        assert!(image_pixels(schema, &image(4, 2, "mono8", 4, vec![0; 7])).is_err());
        assert!(image_pixels(schema, &image(2, 1, "rgb8", 6, vec![0; 6])).is_err());
        assert!(image_pixels("std_msgs/msg/String", &[0, 1, 0, 0]).is_err());
        // Rows padded beyond their pixels keep only the pixels.
        let img = image_pixels(schema, &image(2, 2, "mono8", 3, vec![1, 2, 9, 3, 4, 9])).unwrap();
        assert!(matches!(img.pixels, Pixels::U8(v) if v == [1, 2, 3, 4]));
    }
}
