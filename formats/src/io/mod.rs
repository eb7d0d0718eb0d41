//! Point-cloud files: PCD, PLY, LAS/LAZ (and COPC), KITTI/nuScenes `.bin`, chosen by extension.
//!
//! ```no_run
//! use priormap_formats::io::{read_cloud, write_cloud, ReadOptions};
//! let cloud = read_cloud("scan.pcd".as_ref(), &ReadOptions::default())?;
//! write_cloud("scan.laz".as_ref(), &cloud)?; // atomic: a failed write leaves no partial file
//! # Ok::<(), priormap_formats::FormatError>(())
//! ```

pub mod camera_info;
pub mod fields;
pub mod kitti;
pub mod las;
pub mod lzf;
pub mod pcd;
pub mod ply;
pub mod scalar;

use std::path::Path;

use crate::cloud::PointCloud;
use crate::error::{FormatError, Location, Result};
use crate::fsutil::atomic_write;

/// Options for reading a cloud.
#[derive(Debug, Clone, Copy, Default)]
pub struct ReadOptions {
    /// Drop points with NaN or infinite coordinates instead of failing (organized clouds
    /// mark missing returns that way).
    pub drop_non_finite: bool,
}

/// The cloud formats priormap reads and writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloudFormat {
    /// PCL's PCD.
    Pcd,
    /// Stanford PLY.
    Ply,
    /// ASPRS LAS.
    Las,
    /// Compressed LAS (also COPC).
    Laz,
    /// KITTI Velodyne `.bin` (or nuScenes `.pcd.bin`).
    KittiBin,
}

impl CloudFormat {
    /// The format of `path` by its extension.
    pub fn from_path(path: &Path) -> Option<CloudFormat> {
        let ext = path.extension()?.to_string_lossy().to_ascii_lowercase();
        Some(match ext.as_str() {
            "pcd" => CloudFormat::Pcd,
            "ply" => CloudFormat::Ply,
            "las" => CloudFormat::Las,
            "laz" => CloudFormat::Laz,
            "bin" => CloudFormat::KittiBin,
            _ => return None,
        })
    }

    /// The format a file's first bytes announce (KITTI has no magic).
    pub fn sniff(head: &[u8]) -> Option<CloudFormat> {
        if head.starts_with(b"ply") {
            Some(CloudFormat::Ply)
        } else if head.starts_with(b"LASF") {
            Some(CloudFormat::Las)
        } else if head.starts_with(b"# .PCD")
            || head.starts_with(b"VERSION")
            || head.starts_with(b"FIELDS")
        {
            Some(CloudFormat::Pcd)
        } else {
            None
        }
    }
}

/// Reads the cloud at `path`; the format comes from the extension, checked against the file's
/// magic bytes.
pub fn read_cloud(path: &Path, options: &ReadOptions) -> Result<PointCloud> {
    let data = std::fs::read(path).map_err(|e| FormatError::io(path, e))?;
    read_cloud_bytes(path, data, options)
}

/// Decodes a cloud from the bytes of a file named `path` (the name picks the format and
/// appears in errors; SemanticKITTI labels are looked up beside it).
pub fn read_cloud_bytes(path: &Path, data: Vec<u8>, options: &ReadOptions) -> Result<PointCloud> {
    if data.is_empty() {
        return Err(FormatError::invalid(
            path,
            Location::Byte(0),
            "expected a point cloud, found an empty file",
        ));
    }
    let format = match (CloudFormat::from_path(path), CloudFormat::sniff(&data)) {
        (Some(CloudFormat::Laz), Some(CloudFormat::Las)) => CloudFormat::Laz,
        (Some(by_name), Some(by_magic)) if by_name != by_magic => {
            return Err(FormatError::invalid(
                path,
                Location::Byte(0),
                format!(
                    "the extension says {by_name:?}, but the first bytes are those of {by_magic:?}"
                ),
            ))
        }
        (Some(f), _) | (None, Some(f)) => f,
        (None, None) => {
            return Err(FormatError::unsupported(
                path,
                "unknown cloud format: expected a .pcd, .ply, .las, .laz or .bin file",
            ))
        }
    };
    let cloud = match format {
        CloudFormat::Pcd => pcd::read(path, &data, options)?,
        CloudFormat::Ply => ply::read(path, &data, options)?,
        CloudFormat::Las | CloudFormat::Laz => las::read(path, data)?,
        CloudFormat::KittiBin => kitti::read(path, &data, options)?,
    };
    debug_assert!(cloud.check().is_ok());
    Ok(cloud)
}

/// Writes `cloud` to `path` in the format of its extension: PCD binary, PLY binary, LAS, LAZ
/// or KITTI `.bin` (with the `.label` beside it). Atomic: written beside, then renamed.
pub fn write_cloud(path: &Path, cloud: &PointCloud) -> Result<()> {
    if let Err(e) = cloud.check() {
        return Err(FormatError::unsupported(path, e));
    }
    let format = CloudFormat::from_path(path).ok_or_else(|| {
        FormatError::unsupported(
            path,
            "unknown cloud format: expected a .pcd, .ply, .las, .laz or .bin file",
        )
    })?;
    match format {
        CloudFormat::Pcd => atomic_write(path, |w| pcd::write(cloud, pcd::PcdEncoding::Binary, w)),
        CloudFormat::Ply => atomic_write(path, |w| ply::write(cloud, w)),
        CloudFormat::Las | CloudFormat::Laz => {
            let bytes = las::write(path, cloud, format == CloudFormat::Laz)?;
            atomic_write(path, |w| std::io::Write::write_all(w, &bytes))
        }
        CloudFormat::KittiBin => {
            let (bin, labels) = kitti::write(path, cloud)?;
            if let Some(labels) = labels {
                let label_path = path.with_extension("label");
                atomic_write(&label_path, |w| std::io::Write::write_all(w, &labels))?;
            }
            atomic_write(path, |w| std::io::Write::write_all(w, &bin))
        }
    }
}
