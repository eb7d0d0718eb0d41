//! Named per-point columns, as record formats (PCD, PLY) store them, to and from [`PointCloud`].
//!
//! Reading recognizes these names (case-insensitive); every other column is kept as an extra:
//!
//! | cloud field | column names |
//! |---|---|
//! | position | `x`, `y`, `z` |
//! | intensity | `intensity`, `scalar_intensity`, `reflectance`, `remission`, `i` |
//! | rgb | `red`/`green`/`blue` (`r`/`g`/`b`, `diffuse_*`), or packed `rgb`/`rgba` (PCL) |
//! | labels | `label`, `class`, `classification`, `scalar_label`, `semantic` |
//! | instance | `instance`, `scalar_instance` |
//! | normal | `nx`/`ny`/`nz`, `normal_x`/`normal_y`/`normal_z` |
//! | stamp_ns | `stamp_ns` (integer ns); `t`, `time`, `timestamp`, `gps_time`, `scalar_time` (seconds when floating point, ns when integer) |
//! | ring | `ring`, `scalar_ring`, `laser_id` |

use std::path::Path;

use super::scalar::Scalar;
use super::ReadOptions;
use crate::cloud::{ExtraField, Labels, PointCloud};
use crate::error::{FormatError, Location, Result};
use crate::taxonomy::LabelScheme;

/// One column of values, one per point, with the type the file stored it in.
#[derive(Debug, Clone)]
pub struct Column {
    /// The column's name in the file.
    pub name: String,
    /// The stored type.
    pub ty: Scalar,
    /// The values (packed colours as their integer bit pattern).
    pub values: Vec<f64>,
}

/// Metadata a header may carry beside the columns (priormap's own comment lines).
#[derive(Debug, Clone, Copy, Default)]
pub struct HeaderMeta {
    /// The scheme of the label column, when the file says.
    pub label_scheme: Option<LabelScheme>,
    /// Added to every per-point stamp, nanoseconds.
    pub stamp_base_ns: i64,
}

impl HeaderMeta {
    /// Parses a priormap comment (`priormap label_scheme X` or `priormap stamp_base_ns N`).
    pub fn parse_comment(&mut self, comment: &str) {
        let mut words = comment.split_whitespace();
        if words.next() != Some("priormap") {
            return;
        }
        match (words.next(), words.next()) {
            (Some("label_scheme"), Some(s)) => self.label_scheme = LabelScheme::from_name(s),
            (Some("stamp_base_ns"), Some(n)) => self.stamp_base_ns = n.parse().unwrap_or(0),
            _ => {}
        }
    }
}

/// True for names of packed PCL colour columns, which are read as raw bits.
pub fn is_packed_rgb(name: &str) -> bool {
    matches!(name.to_ascii_lowercase().as_str(), "rgb" | "rgba")
}

/// Coordinates beyond this many metres move the cloud's origin off zero, to keep millimetres.
const BIG_COORDINATE_M: f64 = 10_000.0;

/// Builds a cloud from decoded columns. `locate(i)` says where point `i` starts, for errors.
pub fn assemble(
    path: &Path,
    columns: Vec<Column>,
    meta: HeaderMeta,
    locate: &dyn Fn(usize) -> Location,
    options: &ReadOptions,
) -> Result<PointCloud> {
    let mut columns: Vec<Option<Column>> = columns.into_iter().map(Some).collect();
    let mut take = |names: &[&str]| -> Option<Column> {
        columns
            .iter_mut()
            .find(|c| {
                c.as_ref()
                    .is_some_and(|c| names.contains(&c.name.to_ascii_lowercase().as_str()))
            })
            .and_then(Option::take)
    };
    let (Some(x), Some(y), Some(z)) = (take(&["x"]), take(&["y"]), take(&["z"])) else {
        return Err(FormatError::invalid(
            path,
            Location::File,
            "expected position fields x, y and z",
        ));
    };
    let n = x.values.len();

    // Positions: refuse (or drop) non-finite points, then pick an origin that keeps millimetres.
    let mut keep: Option<Vec<usize>> = None;
    for i in 0..n {
        let p = [x.values[i], y.values[i], z.values[i]];
        if p.iter().all(|v| v.is_finite()) {
            if let Some(k) = &mut keep {
                k.push(i);
            }
        } else if options.drop_non_finite {
            keep.get_or_insert_with(|| (0..i).collect());
        } else {
            return Err(FormatError::invalid(
                path,
                locate(i),
                format!(
                    "point {i} has a non-finite coordinate ({}, {}, {}); expected finite metres \
                     (drop such points with --drop-non-finite)",
                    p[0], p[1], p[2]
                ),
            ));
        }
    }
    let origin = pick_origin(&x.values, &y.values, &z.values, keep.as_deref());
    let xyz = (0..n)
        .map(|i| {
            [
                (x.values[i] - origin[0]) as f32,
                (y.values[i] - origin[1]) as f32,
                (z.values[i] - origin[2]) as f32,
            ]
        })
        .collect();
    let mut cloud = PointCloud {
        origin,
        xyz,
        ..Default::default()
    };

    // Named fields.
    cloud.intensity = take(&[
        "intensity",
        "scalar_intensity",
        "reflectance",
        "remission",
        "i",
    ])
    .map(|c| c.values.iter().map(|&v| v as f32).collect());
    cloud.rgb = take_rgb(&mut take);
    cloud.labels = take(&[
        "label",
        "class",
        "classification",
        "scalar_label",
        "semantic",
    ])
    .map(|c| Labels {
        scheme: meta.label_scheme.unwrap_or(LabelScheme::Priormap),
        ids: c.values.iter().map(|&v| v.max(0.0) as u32).collect(),
    });
    cloud.instance = take(&["instance", "scalar_instance"])
        .map(|c| c.values.iter().map(|&v| v as u16).collect());
    cloud.normal = match (
        take(&["nx", "normal_x"]),
        take(&["ny", "normal_y"]),
        take(&["nz", "normal_z"]),
    ) {
        (Some(a), Some(b), Some(c)) => Some(
            (0..n)
                .map(|i| [a.values[i] as f32, b.values[i] as f32, c.values[i] as f32])
                .collect(),
        ),
        _ => None,
    };
    cloud.stamp_ns = take(&[
        "stamp_ns",
        "t",
        "time",
        "timestamp",
        "gps_time",
        "scalar_time",
    ])
    .map(|c| {
        let in_seconds = c.ty.is_float();
        c.values
            .iter()
            .map(|&v| {
                let ns = if in_seconds { (v * 1e9).round() } else { v };
                meta.stamp_base_ns.saturating_add(ns as i64)
            })
            .collect()
    });
    cloud.ring = take(&["ring", "scalar_ring", "laser_id"])
        .map(|c| c.values.iter().map(|&v| v as u16).collect());
    cloud.extras = columns
        .into_iter()
        .flatten()
        .map(|c| ExtraField {
            name: c.name,
            values: c.values,
        })
        .collect();

    Ok(match keep {
        Some(indices) => cloud.select(&indices),
        None => cloud,
    })
}

fn take_rgb(take: &mut impl FnMut(&[&str]) -> Option<Column>) -> Option<Vec<[u8; 3]>> {
    if let Some(packed) = take(&["rgb", "rgba"]) {
        return Some(
            packed
                .values
                .iter()
                .map(|&v| {
                    let bits = v as u32;
                    [(bits >> 16) as u8, (bits >> 8) as u8, bits as u8]
                })
                .collect(),
        );
    }
    let (r, g, b) = (
        take(&["red", "r", "diffuse_red"])?,
        take(&["green", "g", "diffuse_green"])?,
        take(&["blue", "b", "diffuse_blue"])?,
    );
    let to_u8 = |c: &Column| -> Vec<u8> {
        let max = c.values.iter().fold(0.0f64, |m, &v| m.max(v));
        let scale = match c.ty {
            Scalar::U8 | Scalar::I8 => 1.0,
            t if t.is_float() && max <= 1.0 => 255.0,
            t if t.is_float() => 1.0,
            _ if max > 255.0 => 1.0 / 257.0,
            _ => 1.0,
        };
        c.values
            .iter()
            .map(|&v| (v * scale).round().clamp(0.0, 255.0) as u8)
            .collect()
    };
    let (r, g, b) = (to_u8(&r), to_u8(&g), to_u8(&b));
    Some((0..r.len()).map(|i| [r[i], g[i], b[i]]).collect())
}

fn pick_origin(x: &[f64], y: &[f64], z: &[f64], keep: Option<&[usize]>) -> [f64; 3] {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut visit = |i: usize| {
        for (k, v) in [x[i], y[i], z[i]].into_iter().enumerate() {
            lo[k] = lo[k].min(v);
            hi[k] = hi[k].max(v);
        }
    };
    match keep {
        Some(idx) => idx.iter().for_each(|&i| visit(i)),
        None => (0..x.len()).for_each(&mut visit),
    }
    if lo[0] > hi[0] {
        return [0.0; 3];
    }
    let far = (0..3).any(|k| lo[k].abs().max(hi[k].abs()) > BIG_COORDINATE_M);
    if far {
        std::array::from_fn(|k| ((lo[k] + hi[k]) * 0.5).round())
    } else {
        [0.0; 3]
    }
}

/// True when `cloud`'s positions need doubles in a file (beyond 10 km from zero).
pub fn needs_double_positions(cloud: &PointCloud) -> bool {
    let b = cloud.bounds();
    !b.is_empty() && (0..3).any(|k| b.min[k].abs().max(b.max[k].abs()) > BIG_COORDINATE_M)
}

/// The earliest stamp, which text formats store apart so relative stamps stay exact.
pub fn stamp_base_ns(cloud: &PointCloud) -> i64 {
    cloud
        .stamp_ns
        .as_ref()
        .and_then(|s| s.iter().min().copied())
        .unwrap_or(0)
}
