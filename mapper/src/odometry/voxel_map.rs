//! The local map of scan-to-map odometry: a voxel hash map holding a few points per voxel
//! (KISS-ICP's structure). Nearest-neighbour queries look at the 27 voxels around a point, so
//! they are exact up to one voxel of distance.

use std::collections::HashMap;

use foldhash::fast::FixedState;
use nalgebra::Vector3;

use crate::geometry::{floor_i32, VoxelKey};

/// Points of the map frame (metres), a bounded number per voxel.
pub struct VoxelMap {
    voxel_size_m: f64,
    max_points_per_voxel: usize,
    /// A fixed hasher: the same scans give the same iteration order, so the same map.
    voxels: HashMap<VoxelKey<i32>, Vec<Vector3<f64>>, FixedState>,
}

impl VoxelMap {
    /// An empty map of `voxel_size_m` voxels holding at most `max_points_per_voxel` each.
    pub fn new(voxel_size_m: f64, max_points_per_voxel: usize) -> VoxelMap {
        VoxelMap {
            voxel_size_m,
            max_points_per_voxel: max_points_per_voxel.max(1),
            voxels: HashMap::default(),
        }
    }

    fn key(&self, p: &Vector3<f64>) -> [i32; 3] {
        [p.x, p.y, p.z].map(|v| floor_i32(v / self.voxel_size_m))
    }

    /// Whether the map holds no points.
    pub fn is_empty(&self) -> bool {
        self.voxels.is_empty()
    }

    /// Points held.
    pub fn len(&self) -> usize {
        self.voxels.values().map(Vec::len).sum()
    }

    /// Adds points (map frame, metres); full voxels keep the points they have.
    pub fn add(&mut self, points: &[Vector3<f64>]) {
        for p in points {
            let key = self.key(p);
            let voxel = self.voxels.entry(VoxelKey(key)).or_default();
            if voxel.len() < self.max_points_per_voxel {
                voxel.push(*p);
            }
        }
    }

    /// Drops voxels whose first point is farther than `range_m` from `center`.
    pub fn remove_far(&mut self, center: &Vector3<f64>, range_m: f64) {
        let r2 = range_m * range_m;
        self.voxels.retain(|_, pts| {
            pts.first()
                .is_some_and(|p| (p - center).norm_squared() <= r2)
        });
    }

    /// The nearest map point to `q` and its squared distance (m²), looking one voxel around.
    pub fn nearest(&self, q: &Vector3<f64>) -> Option<(Vector3<f64>, f64)> {
        let [kx, ky, kz] = self.key(q);
        let mut best: Option<(Vector3<f64>, f64)> = None;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(pts) = self.voxels.get(&VoxelKey([kx + dx, ky + dy, kz + dz])) else {
                        continue;
                    };
                    for p in pts {
                        let d2 = (p - q).norm_squared();
                        if best.is_none_or(|b| d2 < b.1) {
                            best = Some((*p, d2));
                        }
                    }
                }
            }
        }
        best
    }

    /// Every point held, in no particular order.
    pub fn points(&self) -> impl Iterator<Item = &Vector3<f64>> {
        self.voxels.values().flatten()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_finds_the_closest_point_within_a_voxel() {
        let mut map = VoxelMap::new(1.0, 2);
        map.add(&[
            Vector3::new(0.1, 0.1, 0.1),
            Vector3::new(0.9, 0.9, 0.9),
            Vector3::new(0.5, 0.5, 0.5), // the voxel is full: dropped
            Vector3::new(1.2, 0.1, 0.1),
        ]);
        assert_eq!(map.len(), 3);
        let (p, d2) = map.nearest(&Vector3::new(1.05, 0.1, 0.1)).unwrap();
        assert_eq!(p, Vector3::new(1.2, 0.1, 0.1));
        assert!((d2 - 0.0225).abs() < 1e-12);
        map.remove_far(&Vector3::zeros(), 1.0);
        assert_eq!(map.len(), 2);
        assert!(map.nearest(&Vector3::new(10.0, 0.0, 0.0)).is_none());
    }
}
