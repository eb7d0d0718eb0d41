//! Reading the CDR of the messages in [`super`]: a bounds-checked reader with CDR's alignment
//! (relative to the body after the 4-byte encapsulation header, either byte order), and a
//! `decode` per type. Fields priormap does not use are read and dropped.

use super::{
    CameraInfo, CompressedImage, Header, Image, Imu, NavSatFix, PoseStamped, TransformStamped,
};

/// Why CDR bytes could not be read: where, and what was expected there.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("CDR byte {offset}: expected {expected}")]
pub struct CdrError {
    /// Offset into the message bytes.
    pub offset: usize,
    /// What the reader needed there.
    pub expected: String,
}

/// A CDR reader over one message's bytes.
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Reads the encapsulation header (CDR_BE, CDR_LE, or their PL_ forms' byte order).
    pub fn new(buf: &'a [u8]) -> Result<CdrReader<'a>, CdrError> {
        if buf.len() < 4 || buf[0] != 0 || buf[1] > 3 {
            return Err(CdrError {
                offset: 0,
                expected: "a CDR encapsulation header (00 00 or 00 01, then 2 option bytes)".into(),
            });
        }
        Ok(CdrReader {
            buf,
            pos: 4,
            little_endian: buf[1] & 1 == 1,
        })
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], CdrError> {
        if self.buf.len() - self.pos < n {
            return Err(CdrError {
                offset: self.pos,
                expected: format!("{what} ({n} bytes), found the end of the message"),
            });
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn align(&mut self, n: usize) {
        let body = self.pos - 4;
        self.pos += (n - body % n) % n;
        self.pos = self.pos.min(self.buf.len());
    }

    fn fixed<const N: usize>(&mut self, what: &str) -> Result<[u8; N], CdrError> {
        self.align(N);
        let mut b = [0u8; N];
        b.copy_from_slice(self.take(N, what)?);
        if !self.little_endian {
            b.reverse();
        }
        Ok(b)
    }

    /// A `uint8` (also `bool`, `byte`).
    pub fn u8(&mut self, what: &str) -> Result<u8, CdrError> {
        Ok(self.take(1, what)?[0])
    }

    /// A `uint16`.
    pub fn u16(&mut self, what: &str) -> Result<u16, CdrError> {
        Ok(u16::from_le_bytes(self.fixed(what)?))
    }

    /// A `uint32`.
    pub fn u32(&mut self, what: &str) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.fixed(what)?))
    }

    /// An `int32`.
    pub fn i32(&mut self, what: &str) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.fixed(what)?))
    }

    /// A `float64`.
    pub fn f64(&mut self, what: &str) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.fixed(what)?))
    }

    /// A fixed `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self, what: &str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(what)?;
        }
        Ok(out)
    }

    /// A `float64[]`.
    pub fn f64_seq(&mut self, what: &str) -> Result<Vec<f64>, CdrError> {
        let n = self.len(8, what)?;
        (0..n).map(|_| self.f64(what)).collect()
    }

    /// A sequence length, checked against what is left (`element_bytes` each at least).
    fn len(&mut self, element_bytes: usize, what: &str) -> Result<usize, CdrError> {
        let at = self.pos;
        let n = self.u32(what)? as usize;
        if n.saturating_mul(element_bytes) > self.buf.len() - self.pos {
            return Err(CdrError {
                offset: at,
                expected: format!("{what}: a length that fits the message, found {n}"),
            });
        }
        Ok(n)
    }

    /// A `uint8[]`.
    pub fn bytes(&mut self, what: &str) -> Result<&'a [u8], CdrError> {
        let n = self.len(1, what)?;
        self.take(n, what)
    }

    /// A `string` (length with its NUL, bytes, NUL).
    pub fn string(&mut self, what: &str) -> Result<String, CdrError> {
        let at = self.pos;
        let raw = self.bytes(what)?;
        let text = raw.strip_suffix(&[0]).unwrap_or(raw);
        String::from_utf8(text.to_vec()).map_err(|_| CdrError {
            offset: at,
            expected: format!("{what}: UTF-8 text"),
        })
    }

    /// A `std_msgs/Header`.
    pub fn header(&mut self) -> Result<Header, CdrError> {
        let sec = self.i32("header.stamp.sec")?;
        let nanosec = self.u32("header.stamp.nanosec")?;
        Ok(Header {
            stamp_ns: sec as i64 * 1_000_000_000 + nanosec as i64,
            frame_id: self.string("header.frame_id")?,
        })
    }
}

impl Image {
    /// Reads `sensor_msgs/Image` CDR bytes.
    pub fn decode(bytes: &[u8]) -> Result<Image, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        let header = r.header()?;
        let height = r.u32("height")?;
        let width = r.u32("width")?;
        let encoding = r.string("encoding")?;
        let big_endian = r.u8("is_bigendian")? != 0;
        let step = r.u32("step")?;
        let mut data = r.bytes("data")?.to_vec();
        // Multi-byte pixels of a big-endian camera are turned little-endian, as priormap
        // reads them.
        let bytes_per_pixel = match encoding.as_str() {
            "mono16" | "16UC1" => 2,
            "32FC1" => 4,
            _ => 1,
        };
        if big_endian && bytes_per_pixel > 1 {
            data.chunks_exact_mut(bytes_per_pixel)
                .for_each(<[u8]>::reverse);
        }
        Ok(Image {
            header,
            height,
            width,
            encoding,
            step,
            data,
        })
    }
}

impl CompressedImage {
    /// Reads `sensor_msgs/CompressedImage` CDR bytes.
    pub fn decode(bytes: &[u8]) -> Result<CompressedImage, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Ok(CompressedImage {
            header: r.header()?,
            format: r.string("format")?,
            data: r.bytes("data")?.to_vec(),
        })
    }
}

impl CameraInfo {
    /// Reads `sensor_msgs/CameraInfo` CDR bytes.
    pub fn decode(bytes: &[u8]) -> Result<CameraInfo, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Ok(CameraInfo {
            header: r.header()?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_seq("d")?,
            k: r.f64_array("k")?,
            r: r.f64_array("r")?,
            p: r.f64_array("p")?,
        })
    }
}

impl Imu {
    /// Reads `sensor_msgs/Imu` CDR bytes (the orientation is not used).
    pub fn decode(bytes: &[u8]) -> Result<Imu, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        let header = r.header()?;
        let _orientation: [f64; 4] = r.f64_array("orientation")?;
        let _orientation_covariance: [f64; 9] = r.f64_array("orientation_covariance")?;
        let angular_velocity = r.f64_array("angular_velocity")?;
        let gyro_cov: [f64; 9] = r.f64_array("angular_velocity_covariance")?;
        let linear_acceleration = r.f64_array("linear_acceleration")?;
        let accel_cov: [f64; 9] = r.f64_array("linear_acceleration_covariance")?;
        Ok(Imu {
            header,
            angular_velocity,
            linear_acceleration,
            angular_velocity_variance: gyro_cov[0],
            linear_acceleration_variance: accel_cov[0],
        })
    }
}

impl NavSatFix {
    /// Reads `sensor_msgs/NavSatFix` CDR bytes.
    pub fn decode(bytes: &[u8]) -> Result<NavSatFix, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        let header = r.header()?;
        let status = r.u8("status.status")? as i8;
        let _service = r.u16("status.service")?;
        Ok(NavSatFix {
            header,
            status,
            latitude_deg: r.f64("latitude")?,
            longitude_deg: r.f64("longitude")?,
            altitude_m: r.f64("altitude")?,
            position_covariance: r.f64_array("position_covariance")?,
        })
    }
}

/// Reads `tf2_msgs/TFMessage` CDR bytes.
pub fn decode_tf_message(bytes: &[u8]) -> Result<Vec<TransformStamped>, CdrError> {
    let mut r = CdrReader::new(bytes)?;
    let n = r.len(4, "transforms")?;
    (0..n)
        .map(|_| {
            Ok(TransformStamped {
                header: r.header()?,
                child_frame_id: r.string("child_frame_id")?,
                translation: r.f64_array("transform.translation")?,
                rotation_xyzw: r.f64_array("transform.rotation")?,
            })
        })
        .collect()
}

impl PoseStamped {
    /// Reads `geometry_msgs/PoseStamped` CDR bytes.
    pub fn decode(bytes: &[u8]) -> Result<PoseStamped, CdrError> {
        let mut r = CdrReader::new(bytes)?;
        Ok(PoseStamped {
            header: r.header()?,
            position: r.f64_array("pose.position")?,
            orientation_xyzw: r.f64_array("pose.orientation")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::*;

    fn header() -> Header {
        Header {
            stamp_ns: 1_700_000_000_123_456_789,
            frame_id: "camera_color_optical_frame".into(),
        }
    }

    #[test]
    fn every_message_reads_back_what_was_written() {
        let image = Image {
            header: header(),
            height: 2,
            width: 3,
            encoding: "16UC1".into(),
            step: 6,
            data: (0..12).collect(),
        };
        assert_eq!(Image::decode(&image.encode()).unwrap(), image);
        let png = CompressedImage {
            header: header(),
            format: "png".into(),
            data: vec![137, 80, 78, 71],
        };
        assert_eq!(CompressedImage::decode(&png.encode()).unwrap(), png);
        let info = CameraInfo {
            header: header(),
            height: 480,
            width: 848,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.0, 0.0, 0.01],
            k: [606.0, 0.0, 423.7, 0.0, 605.8, 241.2, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [
                606.0, 0.0, 423.7, 0.0, 0.0, 605.8, 241.2, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        };
        assert_eq!(CameraInfo::decode(&info.encode()).unwrap(), info);
        let imu = Imu {
            header: header(),
            angular_velocity: [0.1, 0.2, 0.3],
            linear_acceleration: [0.0, 0.1, 9.81],
            angular_velocity_variance: 1e-4,
            linear_acceleration_variance: 1e-2,
        };
        assert_eq!(Imu::decode(&imu.encode()).unwrap(), imu);
        let fix = NavSatFix {
            header: header(),
            status: 0,
            latitude_deg: 40.44,
            longitude_deg: -79.94,
            altitude_m: 250.0,
            position_covariance: [4.0, 0.0, 0.0, 0.0, 4.0, 0.0, 0.0, 0.0, 16.0],
        };
        assert_eq!(NavSatFix::decode(&fix.encode()).unwrap(), fix);
        let tf = vec![TransformStamped {
            header: header(),
            child_frame_id: "imu".into(),
            translation: [0.01, 0.02, 0.03],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }];
        assert_eq!(decode_tf_message(&encode_tf_message(&tf)).unwrap(), tf);
        let pose = PoseStamped {
            header: header(),
            position: [1.0, 2.0, 3.0],
            orientation_xyzw: [0.0, 0.0, 0.38268343, 0.92387953],
        };
        assert_eq!(PoseStamped::decode(&pose.encode()).unwrap(), pose);
    }

    #[test]
    fn big_endian_pixels_read_little_endian() {
        let mut w = CdrWriter::new();
        w.header(&header());
        w.u32(1);
        w.u32(2);
        w.string("16UC1");
        w.u8(1); // is_bigendian
        w.u32(4);
        w.bytes(&[0x01, 0x02, 0x03, 0x04]);
        let bytes = w.finish();
        assert_eq!(
            Image::decode(&bytes).unwrap().data,
            [0x02, 0x01, 0x04, 0x03]
        );
    }

    #[test]
    fn truncated_and_corrupt_bytes_say_where() {
        let pose = PoseStamped {
            header: header(),
            position: [1.0, 2.0, 3.0],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
        .encode();
        let err = PoseStamped::decode(&pose[..pose.len() - 3]).unwrap_err();
        assert!(err.expected.contains("pose.orientation"), "{err}");
        assert!(PoseStamped::decode(&[1, 2]).is_err());
        let mut huge = Image {
            header: header(),
            height: 1,
            width: 1,
            encoding: "mono8".into(),
            step: 1,
            data: vec![7],
        }
        .encode();
        let n = huge.len();
        huge[n - 5..n - 1].copy_from_slice(&u32::MAX.to_le_bytes());
        let err = Image::decode(&huge).unwrap_err();
        assert!(
            err.to_string().contains("data: a length that fits"),
            "{err}"
        );
    }
}
