//! Trajectories: timestamped poses `map_from_body`, in the TUM text format
//! (`stamp_s tx ty tz qx qy qz qw` per line, `#` comments).

use std::io::Write;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::error::{FormatError, Location, Result};
use crate::fsutil::atomic_write;
use crate::transform::Isometry;

/// One pose of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    /// Time stamp, nanoseconds.
    pub stamp_ns: i64,
    /// The pose: the map (or world) frame from the body frame.
    pub map_from_body: Isometry,
}

/// Writes `poses` as a TUM file (stamps in seconds with nanosecond digits).
pub fn write_tum(path: &Path, poses: &[StampedPose]) -> Result<()> {
    atomic_write(path, |w| {
        writeln!(w, "# timestamp tx ty tz qx qy qz qw")?;
        for p in poses {
            let t = p.map_from_body.translation.vector;
            let q = p.map_from_body.rotation.coords;
            let secs = p.stamp_ns.div_euclid(1_000_000_000);
            let nanos = p.stamp_ns.rem_euclid(1_000_000_000);
            writeln!(
                w,
                "{secs}.{nanos:09} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
                t.x, t.y, t.z, q.x, q.y, q.z, q.w
            )?;
        }
        Ok(())
    })
}

/// Reads a TUM file; the error names the line and what was expected.
pub fn read_tum(path: &Path) -> Result<Vec<StampedPose>> {
    let text = std::fs::read_to_string(path).map_err(|e| FormatError::io(path, e))?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |m: &str| FormatError::invalid(path, Location::Line(k + 1), m.to_string());
        let v = numbers(line, &bad)?;
        if v.len() != 8 || v.iter().any(|x| !x.is_finite()) {
            return Err(bad(
                "expected 8 finite numbers: timestamp tx ty tz qx qy qz qw",
            ));
        }
        let stamp_ns = parse_stamp_ns(line.split_whitespace().next().unwrap_or("0"))
            .ok_or_else(|| bad("expected a timestamp in seconds"))?;
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        if (q.norm() - 1.0).abs() > 1e-3 {
            return Err(bad("expected a unit quaternion"));
        }
        out.push(StampedPose {
            stamp_ns,
            map_from_body: Isometry3::from_parts(
                Translation3::new(v[1], v[2], v[3]),
                UnitQuaternion::from_quaternion(q),
            ),
        });
    }
    Ok(out)
}

/// The whitespace-separated numbers of a line; `bad` makes the error of a word that is not one.
fn numbers(line: &str, bad: &dyn Fn(&str) -> FormatError) -> Result<Vec<f64>> {
    line.split_whitespace()
        .map(|s| {
            s.parse::<f64>()
                .map_err(|_| bad(&format!("expected a number, found {s:?}")))
        })
        .collect()
}

/// Parses seconds with up to nine decimals exactly into nanoseconds.
fn parse_stamp_ns(s: &str) -> Option<i64> {
    let (int, frac) = s.split_once('.').unwrap_or((s, ""));
    let negative = int.starts_with('-');
    let secs: i64 = int.parse().ok()?;
    let mut digits: String = frac.chars().take(9).collect();
    if !digits.chars().all(|c| c.is_ascii_digit()) {
        return Some((s.parse::<f64>().ok()? * 1e9).round() as i64);
    }
    while digits.len() < 9 {
        digits.push('0');
    }
    let nanos: i64 = digits.parse().ok()?;
    Some(secs * 1_000_000_000 + if negative { -nanos } else { nanos })
}

/// Reads a KITTI pose file: per line the 12 numbers of a row-major 3 × 4 matrix
/// `world_from_camera`, one line per frame, as 4 × 4 matrices kept exactly as written (not
/// re-orthonormalized). The error names the line and what was expected.
pub fn read_kitti(path: &Path) -> Result<Vec<nalgebra::Matrix4<f64>>> {
    let text = std::fs::read_to_string(path).map_err(|e| FormatError::io(path, e))?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |m: &str| FormatError::invalid(path, Location::Line(k + 1), m.to_string());
        let v = numbers(line, &bad)?;
        if v.len() != 12 || v.iter().any(|x| !x.is_finite()) {
            return Err(bad(
                "expected 12 finite numbers: a row-major 3 × 4 pose matrix",
            ));
        }
        let mut m = nalgebra::Matrix4::identity();
        for r in 0..3 {
            for c in 0..4 {
                m[(r, c)] = v[r * 4 + c];
            }
        }
        out.push(m);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn tum_round_trips_to_the_nanosecond() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.tum");
        let poses: Vec<StampedPose> = (0..5)
            .map(|i| StampedPose {
                stamp_ns: 1_700_000_000_123_456_789 + i * 100_000_001,
                map_from_body: Isometry3::new(
                    Vector3::new(i as f64, -2.0, 0.5),
                    Vector3::new(0.0, 0.1, 0.3 * i as f64),
                ),
            })
            .collect();
        write_tum(&p, &poses).unwrap();
        let back = read_tum(&p).unwrap();
        for (a, b) in poses.iter().zip(&back) {
            assert_eq!(a.stamp_ns, b.stamp_ns);
            assert!(
                (a.map_from_body.translation.vector - b.map_from_body.translation.vector).norm()
                    < 1e-6
            );
            assert!(a.map_from_body.rotation.angle_to(&b.map_from_body.rotation) < 1e-8);
        }
        std::fs::write(&p, "1.0 2 3\n").unwrap();
        assert!(read_tum(&p).unwrap_err().to_string().contains("line 1"));
    }
}
