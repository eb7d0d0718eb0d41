//! GPS fixes as a CSV file: one fix per line,
//! `stamp_ns,lat_deg,lon_deg,height_m,sigma_horizontal_m,sigma_vertical_m`, with a header
//! line naming those columns (`#` comments and blank lines are skipped). The fix is of the
//! sensor's origin (no lever arm); the sigmas are one standard deviation, metres.
//!
//! ```
//! use priormap_formats::gps::{parse_fixes, GpsFix};
//! use priormap_formats::georef::Wgs84;
//! let text = "stamp_ns,lat_deg,lon_deg,height_m,sigma_horizontal_m,sigma_vertical_m\n\
//!             1000000000,40.4446,-79.9427,270.0,0.02,0.03\n";
//! let fixes = parse_fixes(text, std::path::Path::new("gps.csv")).unwrap();
//! assert_eq!(fixes[0].stamp_ns, 1_000_000_000);
//! assert_eq!(fixes[0].position.lat_deg, 40.4446);
//! ```

use std::io::Write;
use std::path::Path;

use crate::error::{FormatError, Location, Result};
use crate::fsutil::atomic_write;
use crate::georef::Wgs84;

/// The header line of a fix file.
pub const HEADER: &str = "stamp_ns,lat_deg,lon_deg,height_m,sigma_horizontal_m,sigma_vertical_m";

/// One GPS fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsFix {
    /// Time stamp, nanoseconds (the clock of the scans it goes with).
    pub stamp_ns: i64,
    /// The sensor's position.
    pub position: Wgs84,
    /// One-sigma horizontal error, metres.
    pub sigma_horizontal_m: f64,
    /// One-sigma vertical error, metres.
    pub sigma_vertical_m: f64,
}

/// Reads a fix file; the error names the line and what was expected.
pub fn read_fixes(path: &Path) -> Result<Vec<GpsFix>> {
    let text = std::fs::read_to_string(path).map_err(|e| FormatError::io(path, e))?;
    parse_fixes(&text, path)
}

/// Parses the text of a fix file (`path` names it in errors).
pub fn parse_fixes(text: &str, path: &Path) -> Result<Vec<GpsFix>> {
    let mut out = Vec::new();
    let mut header_seen = false;
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = |m: &str| FormatError::invalid(path, Location::Line(k + 1), m.to_string());
        if !header_seen {
            if line.replace(' ', "") != HEADER {
                return Err(bad(&format!("expected the header line {HEADER:?}")));
            }
            header_seen = true;
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != 6 {
            return Err(bad(&format!(
                "expected 6 comma-separated fields ({HEADER}), found {}",
                fields.len()
            )));
        }
        let stamp_ns: i64 = fields[0]
            .parse()
            .map_err(|_| bad("expected an integer stamp_ns"))?;
        let mut v = [0.0f64; 5];
        for (slot, (text, name)) in v.iter_mut().zip(fields[1..].iter().zip([
            "lat_deg",
            "lon_deg",
            "height_m",
            "sigma_horizontal_m",
            "sigma_vertical_m",
        ])) {
            *slot = text
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(&format!("expected a finite number for {name}")))?;
        }
        if !(-90.0..=90.0).contains(&v[0]) || !(-180.0..=180.0).contains(&v[1]) {
            return Err(bad(
                "expected lat_deg in [-90, 90] and lon_deg in [-180, 180]",
            ));
        }
        if v[3] <= 0.0 || v[4] <= 0.0 {
            return Err(bad("expected positive sigmas"));
        }
        if out.last().is_some_and(|f: &GpsFix| f.stamp_ns >= stamp_ns) {
            return Err(bad("expected stamps in increasing order"));
        }
        out.push(GpsFix {
            stamp_ns,
            position: Wgs84 {
                lat_deg: v[0],
                lon_deg: v[1],
                height_m: v[2],
            },
            sigma_horizontal_m: v[3],
            sigma_vertical_m: v[4],
        });
    }
    if !header_seen {
        return Err(FormatError::invalid(
            path,
            Location::Line(1),
            format!("expected the header line {HEADER:?}; the file is empty"),
        ));
    }
    Ok(out)
}

/// Writes `fixes` as a fix file, atomically.
pub fn write_fixes(path: &Path, fixes: &[GpsFix]) -> Result<()> {
    atomic_write(path, |w| {
        writeln!(w, "{HEADER}")?;
        for f in fixes {
            writeln!(
                w,
                "{},{:.10},{:.10},{:.4},{},{}",
                f.stamp_ns,
                f.position.lat_deg,
                f.position.lon_deg,
                f.position.height_m,
                f.sigma_horizontal_m,
                f.sigma_vertical_m
            )?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fixes_round_trip_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gps.csv");
        let fixes = vec![
            GpsFix {
                stamp_ns: 5,
                position: Wgs84 {
                    lat_deg: 40.0,
                    lon_deg: -79.5,
                    height_m: 270.25,
                },
                sigma_horizontal_m: 0.02,
                sigma_vertical_m: 0.03,
            },
            GpsFix {
                stamp_ns: 7,
                position: Wgs84 {
                    lat_deg: 40.000001,
                    lon_deg: -79.500001,
                    height_m: 270.5,
                },
                sigma_horizontal_m: 3.0,
                sigma_vertical_m: 5.0,
            },
        ];
        write_fixes(&path, &fixes).unwrap();
        assert_eq!(read_fixes(&path).unwrap(), fixes);
        for (text, line, says) in [
            ("", 1, "header"),
            ("a,b\n", 1, "header"),
            (&format!("{HEADER}\n1,2,3\n"), 2, "6 comma-separated"),
            (&format!("{HEADER}\nx,1,1,1,1,1\n"), 2, "integer stamp_ns"),
            (&format!("{HEADER}\n1,91,1,1,1,1\n"), 2, "lat_deg in"),
            (&format!("{HEADER}\n1,1,1,1,0,1\n"), 2, "positive sigmas"),
            (&format!("{HEADER}\n1,1,1,nan,1,1\n"), 2, "height_m"),
            (
                &format!("{HEADER}\n2,1,1,1,1,1\n# c\n2,1,1,1,1,1\n"),
                4,
                "increasing",
            ),
        ] {
            let e = parse_fixes(text, &path).unwrap_err().to_string();
            assert!(
                e.contains(&format!("line {line}")) && e.contains(says),
                "{text:?}: {e}"
            );
        }
    }
}
