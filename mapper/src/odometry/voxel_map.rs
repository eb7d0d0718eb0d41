//! The local map of scan-to-map odometry: a voxel hash map holding a few points per voxel
//! (KISS-ICP's structure). Nearest-neighbour queries look at the 27 voxels around a point, so
//! they are exact up to one voxel of distance.
//!
//! Each point also keeps the normal a scan fitted to its nearest neighbours, until a point
//! is added or removed within the farthest of them: the next scan, matched to mostly the
//! same points, then fits only those whose neighbourhood changed.

use std::collections::HashMap;

use foldhash::fast::FixedState;
use nalgebra::Vector3;

use crate::geometry::{floor_i32, VoxelKey};

/// Points of the map frame (metres), a bounded number per voxel.
pub struct VoxelMap {
    voxel_size_m: f64,
    max_points_per_voxel: usize,
    /// A fixed hasher: the same scans give the same iteration order, so the same map.
    voxels: HashMap<VoxelKey<i32>, Vec<Slot>, FixedState>,
}

/// A map point and the normal fitted around it, while that still holds.
struct Slot {
    point: Vector3<f64>,
    normal: Option<FittedNormal>,
}

/// A unit normal fitted to a map point's nearest neighbours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FittedNormal {
    /// The unit normal.
    pub normal: Vector3<f64>,
    /// Distance from the point to the farthest neighbour fitted, metres (infinite when the
    /// map held fewer than were asked for): any point added or removed within it changes
    /// the neighbours, so the normal.
    pub reach_m: f64,
}

/// A normal is kept only if its reach spans at most this many voxels (so the voxels around
/// an added or removed point say which normals it changes); on the simulated walk's 1 m
/// voxels, 97% of the fitted normals reach less than 2 m.
const NORMAL_REACH_VOXELS: i32 = 2;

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

    /// Adds points (map frame, metres); full voxels keep the points they have. The normals
    /// the added points change are forgotten.
    pub fn add(&mut self, points: &[Vector3<f64>]) {
        let mut added = Vec::new();
        for p in points {
            let key = self.key(p);
            let voxel = self.voxels.entry(VoxelKey(key)).or_default();
            if voxel.len() < self.max_points_per_voxel {
                voxel.push(Slot {
                    point: *p,
                    normal: None,
                });
                added.push(*p);
            }
        }
        self.forget_normals_near(&added);
    }

    /// Drops voxels whose first point is farther than `range_m` from `center`. The normals
    /// the dropped points change are forgotten.
    pub fn remove_far(&mut self, center: &Vector3<f64>, range_m: f64) {
        let r2 = range_m * range_m;
        let mut removed = Vec::new();
        self.voxels.retain(|_, slots| {
            let keep = slots
                .first()
                .is_some_and(|s| (s.point - center).norm_squared() <= r2);
            if !keep {
                removed.extend(slots.iter().map(|s| s.point));
            }
            keep
        });
        self.forget_normals_near(&removed);
    }

    /// Forgets each kept normal that reaches one of `points` (map frame, metres).
    fn forget_normals_near(&mut self, points: &[Vector3<f64>]) {
        // A reach a little long (the normals were fitted in f32) forgets on the safe side.
        let reach_m = |n: &FittedNormal| n.reach_m * (1.0 + 1e-5) + 1e-5;
        let r = NORMAL_REACH_VOXELS;
        for q in points {
            let [kx, ky, kz] = self.key(q);
            for dx in -r..=r {
                for dy in -r..=r {
                    for dz in -r..=r {
                        let key = VoxelKey([kx + dx, ky + dy, kz + dz]);
                        let Some(slots) = self.voxels.get_mut(&key) else {
                            continue;
                        };
                        for slot in slots.iter_mut() {
                            if slot.normal.is_some_and(|n| {
                                (slot.point - q).norm_squared() <= reach_m(&n).powi(2)
                            }) {
                                slot.normal = None;
                            }
                        }
                    }
                }
            }
        }
    }

    /// Every point held with its kept normal, in the order of [`VoxelMap::points`].
    pub fn points_and_normals(
        &self,
    ) -> impl Iterator<Item = (&Vector3<f64>, Option<&FittedNormal>)> {
        self.voxels
            .values()
            .flatten()
            .map(|s| (&s.point, s.normal.as_ref()))
    }

    /// Keeps the normals fitted (one for each point, in the order of [`VoxelMap::points`]
    /// with the map unchanged since; `None`: none fitted) that reach few enough voxels to be
    /// forgotten when they change.
    pub fn keep_normals(&mut self, normals: impl IntoIterator<Item = Option<FittedNormal>>) {
        let longest_m = NORMAL_REACH_VOXELS as f64 * self.voxel_size_m;
        for (slot, normal) in self.voxels.values_mut().flatten().zip(normals) {
            if let Some(n) = normal.filter(|n| n.reach_m <= longest_m) {
                slot.normal = Some(n);
            }
        }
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
                    for s in pts {
                        let d2 = (s.point - q).norm_squared();
                        if best.is_none_or(|b| d2 < b.1) {
                            best = Some((s.point, d2));
                        }
                    }
                }
            }
        }
        best
    }

    /// Every point held, in no particular order.
    pub fn points(&self) -> impl Iterator<Item = &Vector3<f64>> {
        self.voxels.values().flatten().map(|s| &s.point)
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

    /// The map's kept normals, in its order.
    fn kept(map: &VoxelMap) -> Vec<Option<FittedNormal>> {
        map.points_and_normals().map(|(_, n)| n.copied()).collect()
    }

    #[test]
    fn a_kept_normal_is_forgotten_once_a_point_lands_or_leaves_within_its_reach() {
        let mut map = VoxelMap::new(1.0, 4);
        map.add(&[Vector3::new(0.5, 0.5, 0.5), Vector3::new(3.5, 0.5, 0.5)]);
        let fitted = |reach_m: f64| {
            Some(FittedNormal {
                normal: Vector3::z(),
                reach_m,
            })
        };
        // One normal reaches 1 m, the other too far to be told when it changes.
        let far = NORMAL_REACH_VOXELS as f64 + 0.5;
        let reaches: Vec<f64> = map
            .points()
            .map(|p| if p.x < 1.0 { 1.0 } else { far })
            .collect();
        map.keep_normals(reaches.iter().map(|&r| fitted(r)));
        let near_kept = |map: &VoxelMap| {
            map.points_and_normals()
                .find(|(p, _)| **p == Vector3::new(0.5, 0.5, 0.5))
                .and_then(|(_, n)| n.copied())
        };
        assert_eq!(near_kept(&map), fitted(1.0));
        assert_eq!(kept(&map).iter().flatten().count(), 1);
        // A point 1.5 m away leaves it; one 0.9 m away changes it.
        map.add(&[Vector3::new(0.5, 2.0, 0.5)]);
        assert_eq!(near_kept(&map), fitted(1.0));
        map.add(&[Vector3::new(0.5, 0.5, 1.4)]);
        assert_eq!(near_kept(&map), None);
        // So does a neighbour dropped from the map: (0.5, 2, 0.5) stays, 1.5 m from one that
        // goes.
        map.keep_normals(map.points().map(|_| fitted(1.6)).collect::<Vec<_>>());
        map.remove_far(&Vector3::new(0.5, 2.5, 0.5), 0.6);
        assert_eq!(map.len(), 1);
        assert_eq!(kept(&map), vec![None]);
    }
}
