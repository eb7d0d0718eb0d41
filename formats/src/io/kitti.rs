//! KITTI Velodyne scans (`.bin`: `f32` x, y, z, reflectance per point) with the SemanticKITTI
//! `.label` beside them (`u32` per point: low 16 bits class, high 16 bits instance), and
//! nuScenes `.pcd.bin` scans (`f32` x, y, z, intensity, ring).
//!
//! The label file is looked up as `NAME.label` next to the scan, then as
//! `../labels/NAME.label` (the SemanticKITTI `sequences/XX/velodyne` layout).

use std::path::{Path, PathBuf};

use super::ReadOptions;
use crate::cloud::{Labels, PointCloud};
use crate::error::{FormatError, Location, Result};
use crate::taxonomy::LabelScheme;

/// Floats per point: 4 for KITTI, 5 for nuScenes (`.pcd.bin`).
pub fn floats_per_point(path: &Path) -> usize {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if name.ends_with(".pcd.bin") {
        5
    } else {
        4
    }
}

/// Where the SemanticKITTI labels of `scan` would be, if they exist.
pub fn label_path(scan: &Path) -> Option<PathBuf> {
    let stem = scan.file_stem()?;
    let beside = scan.with_extension("label");
    if beside.is_file() {
        return Some(beside);
    }
    let sibling = scan
        .parent()?
        .parent()?
        .join("labels")
        .join(stem)
        .with_extension("label");
    sibling.is_file().then_some(sibling)
}

/// Reads a scan already in memory, and its label file when one exists.
pub fn read(path: &Path, data: &[u8], options: &ReadOptions) -> Result<PointCloud> {
    let k = floats_per_point(path);
    let record = 4 * k;
    if !data.len().is_multiple_of(record) {
        return Err(FormatError::invalid(
            path,
            Location::Byte((data.len() - data.len() % record) as u64),
            format!(
                "expected whole points of {record} bytes ({k} floats), but {} bytes are left over",
                data.len() % record
            ),
        ));
    }
    let n = data.len() / record;
    let f = |b: &[u8], j: usize| {
        f32::from_le_bytes([b[4 * j], b[4 * j + 1], b[4 * j + 2], b[4 * j + 3]])
    };
    let mut cloud = PointCloud {
        xyz: Vec::with_capacity(n),
        ..Default::default()
    };
    let mut intensity = Vec::with_capacity(n);
    let mut ring = Vec::new();
    let mut keep = Vec::with_capacity(n);
    for (i, rec) in data.chunks_exact(record).enumerate() {
        let p = [f(rec, 0), f(rec, 1), f(rec, 2)];
        if !p.iter().all(|v| v.is_finite()) {
            if options.drop_non_finite {
                continue;
            }
            return Err(FormatError::invalid(
                path,
                Location::Byte((i * record) as u64),
                format!("point {i} has a non-finite coordinate ({}, {}, {}); expected finite metres (drop such points with --drop-non-finite)", p[0], p[1], p[2]),
            ));
        }
        keep.push(i);
        cloud.xyz.push(p);
        intensity.push(f(rec, 3));
        if k == 5 {
            ring.push(f(rec, 4) as u16);
        }
    }
    cloud.intensity = Some(intensity);
    if k == 5 {
        cloud.ring = Some(ring);
    }
    if let Some(label_file) = label_path(path) {
        let raw = std::fs::read(&label_file).map_err(|e| FormatError::io(&label_file, e))?;
        if raw.len() != n * 4 {
            return Err(FormatError::invalid(
                &label_file,
                Location::Byte(raw.len().min(n * 4) as u64),
                format!(
                    "expected {} bytes (one u32 label for each of the {n} points of {}), found {}",
                    n * 4,
                    path.display(),
                    raw.len()
                ),
            ));
        }
        let all: Vec<u32> = raw
            .chunks_exact(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        cloud.labels = Some(Labels {
            scheme: LabelScheme::SemanticKitti,
            ids: keep.iter().map(|&i| all[i] & 0xffff).collect(),
        });
        cloud.instance = Some(keep.iter().map(|&i| (all[i] >> 16) as u16).collect());
    }
    Ok(cloud)
}

/// Encodes `cloud` as a KITTI scan, and its SemanticKITTI labels when it has any.
pub fn write(path: &Path, cloud: &PointCloud) -> Result<(Vec<u8>, Option<Vec<u8>>)> {
    let k = floats_per_point(path);
    let mut bin = Vec::with_capacity(cloud.len() * 4 * k);
    for i in 0..cloud.len() {
        let p = cloud.point(i);
        let mut vals = vec![
            p[0] as f32,
            p[1] as f32,
            p[2] as f32,
            cloud.intensity.as_ref().map_or(0.0, |v| v[i]),
        ];
        if k == 5 {
            vals.push(cloud.ring.as_ref().map_or(0.0, |v| v[i] as f32));
        }
        for v in vals {
            bin.extend_from_slice(&v.to_le_bytes());
        }
    }
    let labels = match &cloud.labels {
        None => None,
        Some(l) if l.scheme == LabelScheme::SemanticKitti => Some(
            l.ids
                .iter()
                .enumerate()
                .flat_map(|(i, &id)| {
                    let inst = cloud.instance.as_ref().map_or(0, |v| v[i]) as u32;
                    ((inst << 16) | (id & 0xffff)).to_le_bytes()
                })
                .collect(),
        ),
        Some(l) => {
            return Err(FormatError::unsupported(
                path,
                format!("SemanticKITTI .label files hold SemanticKITTI ids, but these labels are {} ids; write PCD, PLY or LAS instead", l.scheme.name()),
            ))
        }
    };
    Ok((bin, labels))
}
