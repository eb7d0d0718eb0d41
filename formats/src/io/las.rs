//! LAS 1.2–1.4 and LAZ (COPC files read as LAZ), through the `las` crate.
//!
//! Field mapping: intensity (`u16`, kept when not all zero), RGB (16-bit values scaled to 8 bits
//! when any exceeds 255), classification (labels in [`LabelScheme::Las`]), GPS time (seconds,
//! stored as `stamp_ns`). The CRS (WKT VLR, or the EPSG code of GeoTIFF keys) is kept as text.
//! GPS times that are all zero mean "no stamps", as do all-zero intensities, and classes that
//! are all 0 or 1 (never classified, unclassified) mean "no labels".
//! Writing uses LAS 1.4, point format 6 (7 with colour), millimetre scale and an offset at the cloud's
//! origin; classes are written with [`class_to_las`], so every priormap class survives.

use std::io::Cursor as IoCursor;
use std::path::Path;

use las::{Builder, Color, Point, Reader, Transform, Vector, Writer};

use crate::cloud::{Labels, PointCloud};
use crate::error::{FormatError, Location, Result};
use crate::taxonomy::{class_to_las, ClassId, LabelScheme};

/// Scale of written LAS coordinates, metres per integer step.
pub const LAS_SCALE_M: f64 = 0.001;

fn las_err(path: &Path, e: las::Error) -> FormatError {
    FormatError::invalid(
        path,
        Location::File,
        format!("not a readable LAS/LAZ file: {e}"),
    )
}

/// Checks an uncompressed file's header against its size (the `las` crate would only say
/// "unexpected end of file").
fn check_point_block(
    path: &Path,
    head: &[u8],
    file_len: usize,
    compressed: bool,
    points: u64,
    record_len: u64,
) -> Result<()> {
    if compressed || head.len() < 100 {
        return Ok(());
    }
    let offset = u32::from_le_bytes([head[96], head[97], head[98], head[99]]) as u64;
    let have = (file_len as u64).saturating_sub(offset);
    if have / record_len.max(1) < points {
        return Err(FormatError::invalid(
            path,
            Location::Byte(offset + (have / record_len.max(1)) * record_len),
            format!(
                "header says {points} points of {record_len} bytes from byte {offset}, but the file holds only {} complete points",
                have / record_len.max(1)
            ),
        ));
    }
    Ok(())
}

/// Checks the chunk count of a LAZ chunk table against the file size (the `laz` crate reserves
/// memory for as many chunks as the table claims, before reading them).
fn check_laz_chunk_table(path: &Path, data: &[u8]) -> Result<()> {
    let u32_at = |at: usize| {
        data.get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let i64_at = |at: usize| {
        data.get(at..at + 8)
            .map(|b| i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
    };
    let Some(points_at) = u32_at(96).map(|v| v as usize) else {
        return Ok(());
    };
    let mut table_at = i64_at(points_at).unwrap_or(-1);
    if table_at <= points_at as i64 {
        table_at = data.len().checked_sub(8).and_then(i64_at).unwrap_or(-1);
    }
    if table_at <= points_at as i64 {
        return Ok(());
    }
    if let Some(chunks) = usize::try_from(table_at).ok().and_then(|at| u32_at(at + 4)) {
        if chunks as usize > data.len() {
            return Err(FormatError::invalid(
                path,
                Location::Byte(table_at as u64 + 4),
                format!(
                    "LAZ chunk table claims {chunks} chunks, more than a file of {} bytes can hold",
                    data.len()
                ),
            ));
        }
    }
    Ok(())
}

/// Checks that every extended VLR (LAS 1.4) fits in the file: the `las` crate reserves each
/// record's stated length (a `u64`) before reading it.
fn check_evlrs(path: &Path, data: &[u8]) -> Result<()> {
    if data.len() < 247 || data[24] != 1 || data[25] < 4 {
        return Ok(());
    }
    let u64_at = |at: usize| {
        data.get(at..at + 8)
            .map(|b| u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
    };
    let (Some(start), Some(count)) = (
        u64_at(235),
        data.get(243..247)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
    ) else {
        return Ok(());
    };
    let mut at = start;
    for k in 0..count {
        let here = at;
        let bad = |m: String| FormatError::invalid(path, Location::Byte(here), m);
        let Some(length) = usize::try_from(at).ok().and_then(|a| u64_at(a + 20)) else {
            return Err(bad(format!(
                "extended VLR {k} of {count} starts past the end of the file"
            )));
        };
        at = at.saturating_add(60).saturating_add(length);
        if at > data.len() as u64 {
            return Err(bad(format!(
                "extended VLR {k} claims {length} bytes, more than the file holds"
            )));
        }
    }
    Ok(())
}

/// Largest buffer a LAZ chunk may make the decoder reserve, bytes (beyond 64 × the file size).
const MAX_CHUNK_BUFFER_BYTES: u64 = 16 << 20;

/// Checks the fixed chunk size of the LAZ VLR (the decoder reserves a whole chunk at once).
fn check_laz_chunk_size(path: &Path, header: &las::Header, file_len: usize) -> Result<()> {
    let Some(vlr) = header
        .vlrs()
        .iter()
        .find(|v| v.user_id == "laszip encoded" && v.record_id == 22204)
    else {
        return Ok(());
    };
    let Some(b) = vlr.data.get(12..16) else {
        return Err(FormatError::invalid(
            path,
            Location::File,
            "expected a LAZ VLR of at least 16 bytes",
        ));
    };
    let chunk_points = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    let bytes = chunk_points as u64 * header.point_format().len() as u64;
    if chunk_points != u32::MAX && bytes > MAX_CHUNK_BUFFER_BYTES.max(64 * file_len as u64) {
        return Err(FormatError::invalid(
            path,
            Location::File,
            format!("LAZ chunk size of {chunk_points} points is more than a file of {file_len} bytes can hold"),
        ));
    }
    Ok(())
}

/// Reads a LAS or LAZ file already in memory.
///
/// The LAZ decoder asserts on some malformed streams; such a panic is caught here and
/// returned as an error naming the file, so bad input never takes the process down.
pub fn read(path: &Path, data: Vec<u8>) -> Result<PointCloud> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| read_unguarded(path, data))) {
        Ok(result) => result,
        Err(panic) => {
            let why = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("decoder failure");
            Err(FormatError::invalid(
                path,
                Location::File,
                format!("malformed LAS/LAZ point data: {why}"),
            ))
        }
    }
}

fn read_unguarded(path: &Path, data: Vec<u8>) -> Result<PointCloud> {
    if !data.starts_with(b"LASF") {
        return Err(FormatError::invalid(
            path,
            Location::Byte(0),
            "expected the LAS signature 'LASF'",
        ));
    }
    let snapshot_len = data.len();
    check_evlrs(path, &data)?;
    if data.len() > 107 && data[104] & 0xc0 != 0 {
        // Bits 6 and 7 of the point format byte mark LAZ compression.
        check_laz_chunk_table(path, &data)?;
    }
    let head = data[..data.len().min(128)].to_vec();
    let options = las::ReaderOptions::default().with_laz_parallelism(las::LazParallelism::Yes);
    let mut reader =
        Reader::with_options(IoCursor::new(data), options).map_err(|e| las_err(path, e))?;
    let header = reader.header().clone();
    let format = *header.point_format();
    let n = header.number_of_points();
    check_point_block(
        path,
        &head,
        snapshot_len,
        format.is_compressed,
        n,
        format.len() as u64,
    )?;
    // LAZ packs a record into a few bytes at best; refuse counts no file of this size can hold
    // before anything is reserved for them.
    let max_points =
        (snapshot_len as u64).saturating_mul(if format.is_compressed { 64 } else { 1 })
            / (format.len() as u64).max(1);
    if n > max_points.max(1) {
        return Err(FormatError::invalid(
            path,
            Location::Byte(0),
            format!("header says {n} points, more than a file of {snapshot_len} bytes can hold"),
        ));
    }
    check_laz_chunk_size(path, &header, snapshot_len)?;
    let pd = reader.read_all().map_err(|e| las_err(path, e))?;
    if (pd.len() as u64) < n {
        return Err(FormatError::invalid(
            path,
            Location::File,
            format!(
                "header says {n} points, but only {} could be read",
                pd.len()
            ),
        ));
    }

    let b = header.bounds();
    let far = [b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z]
        .iter()
        .any(|v| v.abs() > 10_000.0);
    let origin = if far {
        [
            ((b.min.x + b.max.x) * 0.5).round(),
            ((b.min.y + b.max.y) * 0.5).round(),
            ((b.min.z + b.max.z) * 0.5).round(),
        ]
    } else {
        [0.0; 3]
    };
    let xyz = pd
        .x()
        .zip(pd.y())
        .zip(pd.z())
        .map(|((x, y), z)| {
            [
                (x - origin[0]) as f32,
                (y - origin[1]) as f32,
                (z - origin[2]) as f32,
            ]
        })
        .collect();
    let intensity: Vec<f32> = pd.intensity().map(|v| v as f32).collect();
    let rgb = pd.rgb().map(|it| {
        let raw: Vec<(u16, u16, u16)> = it.collect();
        let wide = raw.iter().any(|c| c.0 > 255 || c.1 > 255 || c.2 > 255);
        let to8 = |v: u16| if wide { (v >> 8) as u8 } else { v as u8 };
        raw.iter().map(|c| [to8(c.0), to8(c.1), to8(c.2)]).collect()
    });
    let crs = header
        .get_wkt_crs_bytes()
        .map(|b| {
            String::from_utf8_lossy(b)
                .trim_end_matches('\0')
                .to_string()
        })
        .or_else(|| {
            let g = header.get_geotiff_crs().ok().flatten()?;
            g.get_projected_crs_geo_key_value()
                .or_else(|| g.get_geodetic_crs_geo_key_value())
                .map(|code| format!("EPSG:{code}"))
        });
    Ok(PointCloud {
        origin,
        xyz,
        intensity: intensity.iter().any(|&v| v != 0.0).then_some(intensity),
        rgb,
        labels: Some(Labels {
            scheme: LabelScheme::Las,
            ids: pd.classification().map(u32::from).collect::<Vec<_>>(),
        })
        .filter(|l| l.ids.iter().any(|&c| c > 1)),
        stamp_ns: pd
            .gps_time()
            .map(|it| it.map(|t| (t * 1e9).round() as i64).collect::<Vec<_>>())
            .filter(|s| s.iter().any(|&t| t != 0)),
        crs,
        ..Default::default()
    })
}

/// Encodes `cloud` as LAS (or LAZ when `compressed`).
pub fn write(path: &Path, cloud: &PointCloud, compressed: bool) -> Result<Vec<u8>> {
    // LAS 1.4 extended formats: 8-bit classes, so priormap's 64 + id codes fit.
    let mut builder = Builder::from((1, 4));
    let format_id = if cloud.rgb.is_some() { 7 } else { 6 };
    builder.point_format = las::point::Format::new(format_id).map_err(|e| las_err(path, e))?;
    builder.point_format.is_compressed = compressed;
    builder.generating_software = "priormap".into();
    let offset = cloud.origin.map(f64::round);
    builder.transforms = Vector {
        x: Transform {
            scale: LAS_SCALE_M,
            offset: offset[0],
        },
        y: Transform {
            scale: LAS_SCALE_M,
            offset: offset[1],
        },
        z: Transform {
            scale: LAS_SCALE_M,
            offset: offset[2],
        },
    };
    if let Some(crs) = &cloud.crs {
        if !crs.starts_with("EPSG:") {
            builder.vlrs.push(wkt_vlr(crs));
        }
    }
    let header = builder.into_header().map_err(|e| las_err(path, e))?;
    let mut writer =
        Writer::new(IoCursor::new(Vec::new()), header).map_err(|e| las_err(path, e))?;
    let classes = cloud.classes();
    for i in 0..cloud.len() {
        let p = cloud.point(i);
        let code = match (&cloud.labels, &classes) {
            (Some(l), _) if l.scheme == LabelScheme::Las => l.ids[i].min(255) as u8,
            (_, Some(c)) => class_to_las(c[i]),
            _ => class_to_las(ClassId::UNLABELED),
        };
        let point = Point {
            x: p[0],
            y: p[1],
            z: p[2],
            intensity: cloud
                .intensity
                .as_ref()
                .map_or(0, |v| v[i].round().clamp(0.0, 65535.0) as u16),
            classification: las::point::Classification::new(code).map_err(|e| las_err(path, e))?,
            color: cloud.rgb.as_ref().map(|v| {
                Color::new(
                    v[i][0] as u16 * 257,
                    v[i][1] as u16 * 257,
                    v[i][2] as u16 * 257,
                )
            }),
            gps_time: Some(cloud.stamp_ns.as_ref().map_or(0.0, |v| v[i] as f64 * 1e-9)),
            ..Default::default()
        };
        writer.write_point(point).map_err(|e| las_err(path, e))?;
    }
    let cursor = writer.into_inner().map_err(|e| las_err(path, e))?;
    Ok(cursor.into_inner())
}

fn wkt_vlr(wkt: &str) -> las::Vlr {
    let mut data = wkt.as_bytes().to_vec();
    data.push(0);
    las::Vlr {
        user_id: "LASF_Projection".into(),
        record_id: 2112,
        description: "OGC WKT".into(),
        data,
    }
}
