//! The binary tile file (`.pmt`): a tile's points, column by column, and its raster layers.
//! The layout is documented byte by byte in `docs/map-format.md`.

use std::path::Path;

use super::manifest::TileId;
use super::raster::{Raster, RasterData};
use crate::cloud::{Labels, PointCloud};
use crate::error::{FormatError, Location, Result};
use crate::io::scalar::Cursor;
use crate::taxonomy::{LabelScheme, CLASSES};

/// The first 8 bytes of every tile file.
pub const TILE_MAGIC: &[u8; 8] = b"PMTILE\r\n";
/// The tile layout version.
pub const TILE_LAYOUT_VERSION: u32 = 1;
const HEADER_BYTES: usize = 64;

const F_INTENSITY: u32 = 1 << 0;
const F_RGB: u32 = 1 << 1;
const F_CLASS: u32 = 1 << 2;
const F_INSTANCE: u32 = 1 << 3;
const F_NORMAL: u32 = 1 << 4;
const F_STAMP: u32 = 1 << 5;
const F_RING: u32 = 1 << 6;
const KNOWN_FLAGS: u32 = (1 << 7) - 1;

/// A tile: its points (labels in the priormap taxonomy) and raster layers.
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    /// Grid position.
    pub id: TileId,
    /// Points, with `origin` in the map frame.
    pub points: PointCloud,
    /// Raster layers.
    pub rasters: Vec<Raster>,
}

/// Encodes a tile. Labels must already be in the priormap taxonomy; extras are not stored.
pub fn encode(tile: &Tile) -> Vec<u8> {
    let c = &tile.points;
    let n = c.len();
    let mut flags = 0;
    let classes = c.classes();
    for (present, bit) in [
        (c.intensity.is_some(), F_INTENSITY),
        (c.rgb.is_some(), F_RGB),
        (classes.is_some(), F_CLASS),
        (c.instance.is_some(), F_INSTANCE),
        (c.normal.is_some(), F_NORMAL),
        (c.stamp_ns.is_some(), F_STAMP),
        (c.ring.is_some(), F_RING),
    ] {
        if present {
            flags |= bit;
        }
    }
    let mut out = Vec::with_capacity(HEADER_BYTES + n * 20);
    out.extend_from_slice(TILE_MAGIC);
    out.extend_from_slice(&TILE_LAYOUT_VERSION.to_le_bytes());
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&tile.id.x.to_le_bytes());
    out.extend_from_slice(&tile.id.y.to_le_bytes());
    out.extend_from_slice(&(n as u64).to_le_bytes());
    for o in c.origin {
        out.extend_from_slice(&o.to_le_bytes());
    }
    out.extend_from_slice(&(tile.rasters.len() as u32).to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    debug_assert_eq!(out.len(), HEADER_BYTES);
    for p in &c.xyz {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    if let Some(v) = &c.intensity {
        v.iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
    }
    if let Some(v) = &c.rgb {
        v.iter().for_each(|x| out.extend_from_slice(x));
    }
    if let Some(v) = &classes {
        out.extend(v.iter().map(|c| c.0));
    }
    if let Some(v) = &c.instance {
        v.iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
    }
    if let Some(v) = &c.normal {
        v.iter()
            .flatten()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
    }
    if let Some(v) = &c.stamp_ns {
        v.iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
    }
    if let Some(v) = &c.ring {
        v.iter()
            .for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
    }
    for r in &tile.rasters {
        out.extend_from_slice(&(r.name.len() as u32).to_le_bytes());
        out.extend_from_slice(r.name.as_bytes());
        out.push(match r.data {
            RasterData::U8(_) => 0,
            RasterData::F32(_) => 1,
        });
        out.extend_from_slice(&r.width.to_le_bytes());
        out.extend_from_slice(&r.height.to_le_bytes());
        out.extend_from_slice(&r.resolution_m.to_le_bytes());
        out.extend_from_slice(&r.origin_xy_m[0].to_le_bytes());
        out.extend_from_slice(&r.origin_xy_m[1].to_le_bytes());
        match &r.data {
            RasterData::U8(v) => out.extend_from_slice(v),
            RasterData::F32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
        }
    }
    out
}

fn f32s(cur: &mut Cursor, n: usize, what: &str) -> Result<Vec<f32>> {
    let b = cur.take(n.saturating_mul(4), what)?;
    Ok(b.chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

fn u16s(cur: &mut Cursor, n: usize, what: &str) -> Result<Vec<u16>> {
    let b = cur.take(n.saturating_mul(2), what)?;
    Ok(b.chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect())
}

fn f64_at(cur: &mut Cursor, what: &str) -> Result<f64> {
    let b = cur.take(8, what)?;
    let mut a = [0u8; 8];
    a.copy_from_slice(b);
    Ok(f64::from_le_bytes(a))
}

/// Decodes a tile file (`path` names it in errors).
pub fn decode(path: &Path, data: &[u8]) -> Result<Tile> {
    let bad = |at: usize, msg: String| FormatError::invalid(path, Location::Byte(at as u64), msg);
    let mut cur = Cursor::new(path, data, 0);
    if cur.take(8, "the tile magic")? != TILE_MAGIC {
        return Err(bad(0, "expected the tile magic \"PMTILE\\r\\n\"".into()));
    }
    let version = cur.u32_le("the layout version")?;
    if version != TILE_LAYOUT_VERSION {
        return Err(bad(
            8,
            format!("expected tile layout version {TILE_LAYOUT_VERSION}, found {version}"),
        ));
    }
    let flags = cur.u32_le("the field flags")?;
    if flags & !KNOWN_FLAGS != 0 {
        return Err(bad(12, format!("unknown field flags {flags:#x}")));
    }
    let x = cur.u32_le("the tile x")? as i32;
    let y = cur.u32_le("the tile y")? as i32;
    let nb = cur.take(8, "the point count")?;
    let n64 = u64::from_le_bytes([nb[0], nb[1], nb[2], nb[3], nb[4], nb[5], nb[6], nb[7]]);
    // Each point takes at least 12 bytes: refuse counts the file cannot hold before allocating.
    if n64 > (data.len() as u64) / 12 {
        return Err(bad(
            24,
            format!(
                "point count {n64} is more than the {} bytes of the file can hold",
                data.len()
            ),
        ));
    }
    let n = n64 as usize;
    let origin = [
        f64_at(&mut cur, "the origin")?,
        f64_at(&mut cur, "the origin")?,
        f64_at(&mut cur, "the origin")?,
    ];
    if !origin.iter().all(|v| v.is_finite()) {
        return Err(bad(32, "expected a finite tile origin".into()));
    }
    let raster_count = cur.u32_le("the raster count")?;
    cur.u32_le("the reserved word")?;

    let at = cur.pos;
    let flat = f32s(&mut cur, n * 3, "the positions")?;
    let xyz: Vec<[f32; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    if let Some(i) = xyz.iter().position(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(bad(
            at + 12 * i,
            format!("point {i} has a non-finite position"),
        ));
    }
    let mut points = PointCloud {
        origin,
        xyz,
        ..Default::default()
    };
    if flags & F_INTENSITY != 0 {
        points.intensity = Some(f32s(&mut cur, n, "the intensities")?);
    }
    if flags & F_RGB != 0 {
        let b = cur.take(n * 3, "the colours")?;
        points.rgb = Some(b.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect());
    }
    if flags & F_CLASS != 0 {
        let at = cur.pos;
        let b = cur.take(n, "the classes")?;
        if let Some(i) = b.iter().position(|&c| c as usize >= CLASSES.len()) {
            return Err(bad(
                at + i,
                format!(
                    "point {i} has class id {}, which the label table does not hold",
                    b[i]
                ),
            ));
        }
        points.labels = Some(Labels {
            scheme: LabelScheme::Priormap,
            ids: b.iter().map(|&c| c as u32).collect(),
        });
    }
    if flags & F_INSTANCE != 0 {
        points.instance = Some(u16s(&mut cur, n, "the instances")?);
    }
    if flags & F_NORMAL != 0 {
        let flat = f32s(&mut cur, n * 3, "the normals")?;
        points.normal = Some(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect());
    }
    if flags & F_STAMP != 0 {
        let b = cur.take(n * 8, "the stamps")?;
        points.stamp_ns = Some(
            b.chunks_exact(8)
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect(),
        );
    }
    if flags & F_RING != 0 {
        points.ring = Some(u16s(&mut cur, n, "the rings")?);
    }
    let mut rasters = Vec::new();
    for r in 0..raster_count {
        let at = cur.pos;
        let name_len = cur.u32_le("a raster name length")? as usize;
        let name = std::str::from_utf8(cur.take(name_len, "a raster name")?)
            .map_err(|_| bad(at + 4, format!("raster {r}: expected a UTF-8 name")))?
            .to_string();
        let dtype = cur.take(1, "a raster type")?[0];
        let width = cur.u32_le("a raster width")?;
        let height = cur.u32_le("a raster height")?;
        let resolution_m = f64_at(&mut cur, "a raster resolution")?;
        let origin_xy_m = [
            f64_at(&mut cur, "a raster origin")?,
            f64_at(&mut cur, "a raster origin")?,
        ];
        if !(resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(bad(
                at,
                format!("raster {name}: expected a positive resolution, found {resolution_m}"),
            ));
        }
        let cells = (width as usize).saturating_mul(height as usize);
        let data = match dtype {
            0 => RasterData::U8(
                cur.take(cells, &format!("the cells of raster {name}"))?
                    .to_vec(),
            ),
            1 => RasterData::F32(f32s(
                &mut cur,
                cells,
                &format!("the cells of raster {name}"),
            )?),
            other => {
                return Err(bad(
                    at,
                    format!("raster {name}: expected type 0 (u8) or 1 (f32), found {other}"),
                ))
            }
        };
        rasters.push(Raster {
            name,
            width,
            height,
            resolution_m,
            origin_xy_m,
            data,
        });
    }
    if cur.remaining() != 0 {
        return Err(bad(
            cur.pos,
            format!(
                "expected the end of the tile, found {} more bytes",
                cur.remaining()
            ),
        ));
    }
    Ok(Tile {
        id: TileId { x, y },
        points,
        rasters,
    })
}
