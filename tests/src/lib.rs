//! Helpers of priormap's end-to-end tests.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion};
use priormap_formats::cloud::Labels;
use priormap_formats::io::{read_cloud, ReadOptions};
use priormap_formats::{FormatError, LabelScheme, PointCloud};

/// The shared real-data folder (`../shared/data` beside the repository root).
pub fn shared_data_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data")
}

/// The path of `relative` inside the shared data, or `None` (after printing that the calling
/// test is skipped, and why) when it is absent.
pub fn shared_data(relative: &str) -> Option<PathBuf> {
    let path = shared_data_dir().join(relative);
    if path.exists() {
        Some(path)
    } else {
        println!(
            "skipped: {} is absent (the shared real data is not beside this checkout)",
            path.display()
        );
        None
    }
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The numbers of a whitespace-separated line (words that are not numbers skipped).
pub fn numbers(line: &str) -> Vec<f64> {
    line.split_whitespace()
        .filter_map(|t| t.parse().ok())
        .collect()
}

/// A row-major 3 × 4 matrix (KITTI's pose and calibration layout; at least 12 numbers) as an
/// isometry.
pub fn isometry_3x4(values: &[f64]) -> Isometry3<f64> {
    let v = |i: usize| values.get(i).copied().unwrap_or(0.0);
    let m = Matrix4::new(
        v(0),
        v(1),
        v(2),
        v(3),
        v(4),
        v(5),
        v(6),
        v(7),
        v(8),
        v(9),
        v(10),
        v(11),
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rotation)
}

/// A labelled scan's points in the world frame, its SemanticKITTI labels kept.
pub fn scan_in_world(
    path: &Path,
    world_from_velo: &Isometry3<f64>,
) -> Result<PointCloud, FormatError> {
    let scan = read_cloud(path, &ReadOptions::default())?;
    let mut cloud = PointCloud::from_points(
        [0.0; 3],
        (0..scan.len()).map(|i| {
            let p = world_from_velo * Point3::from(scan.point(i));
            [p.x, p.y, p.z]
        }),
    );
    cloud.labels = scan.labels.map(|l| Labels {
        scheme: LabelScheme::SemanticKitti,
        ids: l.ids,
    });
    Ok(cloud)
}

/// SemanticKITTI sequence 00's first two scans as the real-data tests and benches use them.
pub struct KittiPair {
    /// Scan 000000 in the world frame (z up), its labels kept.
    pub map: PointCloud,
    /// Scan 000001 in the world frame.
    pub seen: PointCloud,
    /// Camera 0 (optical frame: z forward, y down) at scan 000001, in the world frame.
    pub world_from_camera: Isometry3<f64>,
    /// Camera 0's intrinsics from `P0`: fx, fy, cx, cy (pixels; its images are 1241 × 376).
    pub fx_fy_cx_cy: [f64; 4],
}

/// Reads [`KittiPair`] from `root` (the `semantickitti_seq00` folder): its calibration,
/// true poses and first two scans; an error names the file and what it lacked.
pub fn kitti_pair(root: &Path) -> Result<KittiPair, String> {
    let read = |path: PathBuf| {
        std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))
    };
    let calib_path = root.join("sequences/00/calib.txt");
    let calib = read(calib_path.clone())?;
    let line = |key: &str| {
        let values = calib
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .map(numbers)
            .filter(|v| v.len() >= 12);
        values.ok_or_else(|| format!("{}: no {key} line of 12 numbers", calib_path.display()))
    };
    let p0 = line("P0:")?;
    let cam_from_velo = isometry_3x4(&line("Tr:")?);
    let poses_path = root.join("poses_kitti_gt/00.txt");
    let poses: Vec<Isometry3<f64>> = read(poses_path.clone())?
        .lines()
        .take(2)
        .map(|l| isometry_3x4(&numbers(l)))
        .collect();
    if poses.len() < 2 {
        return Err(format!("{}: fewer than two poses", poses_path.display()));
    }
    // KITTI's camera frame is optical (z forward, y down); the world's z is up.
    let up_from_cam = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&Matrix3::new(
            0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
        ))),
    );
    let scan = |k: usize| {
        let path = root.join(format!("sequences/00/velodyne/{k:06}.bin"));
        scan_in_world(&path, &(up_from_cam * poses[k] * cam_from_velo)).map_err(|e| e.to_string())
    };
    Ok(KittiPair {
        map: scan(0)?,
        seen: scan(1)?,
        world_from_camera: up_from_cam * poses[1],
        fx_fy_cx_cy: [p0[0], p0[5], p0[2], p0[6]],
    })
}
