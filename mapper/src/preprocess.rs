//! Preprocessing: voxel-grid downsampling, statistical and radius outlier removal, normals,
//! range and box crops, and removal of dynamic classes. Deterministic; parallel where it pays.

use std::collections::HashMap;

use foldhash::fast::FixedState;
use priormap_formats::{Aabb, PointCloud};
use rayon::prelude::*;

use crate::geometry::{floor_i64, VoxelKey};
use crate::neighbors::{local_shapes, Neighbors};

/// One point per occupied voxel of `voxel_m`: the centroid of the voxel's points, with their
/// mean intensity and mean colour, carrying the other fields (labels, rings, stamps, normals)
/// of the voxel's first point. Output order follows first occurrence.
pub fn voxel_downsample(cloud: &PointCloud, voxel_m: f64) -> PointCloud {
    voxel_downsample_weighted(cloud, None, voxel_m).cloud
}

/// A downsampled cloud, and how many input points each of its points stands for.
#[derive(Debug, Clone, PartialEq)]
pub struct Downsampled {
    /// One point per occupied voxel.
    pub cloud: PointCloud,
    /// The input points each stands for.
    pub counts: Vec<u32>,
}

/// [`voxel_downsample`] of a cloud whose points stand for `counts` points each (`None`: one
/// each), the means weighted by them. A finer downsampling's output, with its counts, gives
/// the same centroids as the points it came from where the voxels nest (a voxel side a whole
/// multiple of the finer one's, on the same grid), reading far fewer points.
pub fn voxel_downsample_weighted(
    cloud: &PointCloud,
    counts: Option<&[u32]>,
    voxel_m: f64,
) -> Downsampled {
    let count_of = |i: usize| counts.and_then(|c| c.get(i).copied()).unwrap_or(1);
    if voxel_m <= 0.0 || cloud.is_empty() {
        return Downsampled {
            cloud: cloud.clone(),
            counts: (0..cloud.len()).map(count_of).collect(),
        };
    }
    let inv = 1.0 / voxel_m;
    let mut slot: HashMap<VoxelKey<i64>, usize, FixedState> =
        HashMap::with_capacity_and_hasher(cloud.len() / 4, FixedState::default());
    let mut firsts: Vec<usize> = Vec::new();
    // Per voxel: weighted sums of x, y, z, intensity, r, g, b, and the points it stands for.
    let mut sums: Vec<([f64; 7], u32)> = Vec::new();
    for (i, p) in cloud.xyz.iter().enumerate() {
        // Voxels on the offsets, shifted by the origin's own voxel phase, so the grid is the
        // same for any choice of origin.
        let world: [f64; 3] = std::array::from_fn(|k| cloud.origin[k] + p[k] as f64);
        let key = VoxelKey(world.map(|v| floor_i64(v * inv)));
        let s = *slot.entry(key).or_insert_with(|| {
            firsts.push(i);
            sums.push(([0.0; 7], 0));
            firsts.len() - 1
        });
        let n = count_of(i);
        let w = n as f64;
        let sum = &mut sums[s];
        for (acc, v) in sum.0.iter_mut().zip(p) {
            *acc += w * *v as f64;
        }
        if let Some(intensity) = &cloud.intensity {
            sum.0[3] += w * intensity[i] as f64;
        }
        if let Some(rgb) = &cloud.rgb {
            for (acc, c) in sum.0[4..].iter_mut().zip(rgb[i]) {
                *acc += w * c as f64;
            }
        }
        sum.1 += n;
    }
    let mut out = cloud.select(&firsts);
    for (k, (sum, n)) in sums.iter().enumerate() {
        let n = (*n).max(1) as f64;
        out.xyz[k] = std::array::from_fn(|a| (sum[a] / n) as f32);
        if let Some(intensity) = out.intensity.as_mut() {
            intensity[k] = (sum[3] / n) as f32;
        }
        if let Some(rgb) = out.rgb.as_mut() {
            rgb[k] = std::array::from_fn(|a| (sum[4 + a] / n).round() as u8);
        }
    }
    Downsampled {
        cloud: out,
        counts: sums.iter().map(|s| s.1).collect(),
    }
}

/// Drops points whose mean distance to their `k` nearest neighbours exceeds the cloud's mean
/// of that by more than `std_ratio` standard deviations.
pub fn remove_statistical_outliers(cloud: &PointCloud, k: usize, std_ratio: f64) -> PointCloud {
    let nn = Neighbors::new(cloud.xyz.clone());
    let mean_d: Vec<f64> = cloud
        .xyz
        .par_iter()
        .map(|&p| {
            let near = nn.k_nearest(p, k + 1);
            let d: f64 = near.iter().skip(1).map(|&(_, d2)| (d2 as f64).sqrt()).sum();
            d / near.len().saturating_sub(1).max(1) as f64
        })
        .collect();
    let n = mean_d.len().max(1) as f64;
    let mu = mean_d.iter().sum::<f64>() / n;
    let sd = (mean_d.iter().map(|d| (d - mu).powi(2)).sum::<f64>() / n).sqrt();
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| mean_d[i] <= mu + std_ratio * sd)
        .collect();
    cloud.select(&keep)
}

/// Drops points with fewer than `min_neighbors` other points within `radius_m`.
pub fn remove_radius_outliers(
    cloud: &PointCloud,
    radius_m: f64,
    min_neighbors: usize,
) -> PointCloud {
    let nn = Neighbors::new(cloud.xyz.clone());
    let r2 = (radius_m * radius_m) as f32;
    let keep: Vec<usize> = (0..cloud.len())
        .into_par_iter()
        .filter(|&i| {
            nn.k_nearest(cloud.xyz[i], min_neighbors + 1)
                .iter()
                .filter(|&&(_, d2)| d2 <= r2)
                .count()
                > min_neighbors
        })
        .collect();
    cloud.select(&keep)
}

/// Sets unit normals from the `k` nearest neighbours (PCA), turned toward the sensor at the
/// cloud frame's zero.
pub fn estimate_normals(cloud: &mut PointCloud, k: usize) {
    let nn = Neighbors::new(cloud.xyz.clone());
    let shapes = local_shapes(&nn, k);
    let normals = cloud
        .xyz
        .iter()
        .zip(&shapes)
        .map(|(p, s)| {
            let world: [f64; 3] = std::array::from_fn(|i| cloud.origin[i] + p[i] as f64);
            let toward_sensor =
                -(world[0] * s.normal.x + world[1] * s.normal.y + world[2] * s.normal.z);
            let n = if toward_sensor < 0.0 {
                -s.normal
            } else {
                s.normal
            };
            [n.x as f32, n.y as f32, n.z as f32]
        })
        .collect();
    cloud.normal = Some(normals);
}

/// Keeps points whose distance from the cloud frame's zero lies in `[min_m, max_m]`.
pub fn crop_range(cloud: &PointCloud, min_m: f64, max_m: f64) -> PointCloud {
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| {
            let p = cloud.point(i);
            let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
            r >= min_m && r <= max_m
        })
        .collect();
    cloud.select(&keep)
}

/// Keeps points inside `region` (edges included).
pub fn crop_box(cloud: &PointCloud, region: &Aabb) -> PointCloud {
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| {
            let p = cloud.point(i);
            (0..3).all(|k| p[k] >= region.min[k] && p[k] <= region.max[k])
        })
        .collect();
    cloud.select(&keep)
}

/// Drops points of dynamic classes (person, rider, car, truck/bus, bicycle); clouds without
/// labels are returned as they are.
pub fn remove_dynamic(cloud: &PointCloud) -> PointCloud {
    let Some(classes) = cloud.classes() else {
        return cloud.clone();
    };
    let keep: Vec<usize> = (0..cloud.len())
        .filter(|&i| !classes[i].is_dynamic())
        .collect();
    cloud.select(&keep)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, spacing: f64) -> PointCloud {
        PointCloud::from_points(
            [0.0; 3],
            (0..n * n).map(|i| [(i % n) as f64 * spacing, (i / n) as f64 * spacing, 0.0]),
        )
    }

    #[test]
    fn a_finer_downsampling_with_its_counts_gives_the_coarse_centroids() {
        // An uneven cloud (a spiral, denser towards its centre), 0.25 m then 1 m voxels.
        let c = PointCloud::from_points(
            [0.3, -0.7, 0.1],
            (0..4000).map(|i| {
                let t = i as f64 * 0.618_034;
                let r = (i as f64 / 4000.0).powi(2) * 3.0;
                [r * t.cos(), r * t.sin(), 0.2 * (t * 0.37).sin()]
            }),
        );
        let fine = voxel_downsample_weighted(&c, None, 0.25);
        assert_eq!(fine.counts.iter().sum::<u32>(), 4000);
        let coarse = voxel_downsample_weighted(&fine.cloud, Some(&fine.counts), 1.0);
        let direct = voxel_downsample_weighted(&c, None, 1.0);
        assert_eq!(coarse.counts, direct.counts);
        for (a, b) in coarse.cloud.xyz.iter().zip(&direct.cloud.xyz) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-5, "{a:?} against {b:?}");
            }
        }
    }

    #[test]
    fn voxels_average_and_keep_one_point_each() {
        let c = grid(20, 0.1);
        let d = voxel_downsample(&c, 0.5);
        assert_eq!(d.len(), 16);
        let p = d.point(0);
        assert!(
            (p[0] - 0.2).abs() < 1e-6 && (p[1] - 0.2).abs() < 1e-6,
            "{p:?}"
        );
        // Intensity and colour are the voxel's means: x runs 0..0.4 m in the first voxel.
        let mut c = grid(20, 0.1);
        c.intensity = Some(c.xyz.iter().map(|p| p[0]).collect());
        c.rgb = Some(
            c.xyz
                .iter()
                .map(|p| [(p[0] * 100.0).round() as u8, 7, 0])
                .collect(),
        );
        let d = voxel_downsample(&c, 0.5);
        assert!((d.intensity.as_ref().unwrap()[0] - 0.2).abs() < 1e-6);
        assert_eq!(d.rgb.as_ref().unwrap()[0], [20, 7, 0]);
    }

    #[test]
    fn outliers_are_removed_and_inliers_kept() {
        let mut c = grid(30, 0.1);
        c.append(&PointCloud::from_points(
            [0.0; 3],
            [[10.0, 10.0, 10.0], [-5.0, 3.0, 2.0]],
        ));
        assert_eq!(remove_statistical_outliers(&c, 8, 2.0).len(), 900);
        assert_eq!(remove_radius_outliers(&c, 0.25, 3).len(), 900);
    }

    #[test]
    fn plane_normals_point_to_the_sensor() {
        let mut c = grid(20, 0.1);
        c.set_origin([0.0, 0.0, 0.0]);
        for p in &mut c.xyz {
            p[2] = -1.5;
        }
        estimate_normals(&mut c, 10);
        for n in c.normal.as_ref().unwrap() {
            assert!((n[2] - 1.0).abs() < 1e-4, "{n:?}");
        }
    }
}
