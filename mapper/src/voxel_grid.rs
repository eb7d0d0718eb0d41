//! The grid a map is merged into: a running average per voxel (centroid, mean intensity,
//! majority class), held in shards so that its memory grows smoothly with the voxels, and
//! filled shard by shard in parallel.

use std::collections::HashMap;

use foldhash::fast::FixedState;
use nalgebra::Vector3;
use priormap_formats::cloud::Labels;
use priormap_formats::{ClassId, LabelScheme, PointCloud};
use rayon::prelude::*;

use crate::geometry::{floor_i32, VoxelKey};

/// Shards of the grid. A hash table doubles its memory while it grows, and holds the old
/// table and the new one at once: one table of all the voxels would peak at about three
/// times its size, 256 shards each grow on their own, so the peak stays near the grid's size.
const SHARDS: usize = 256;

// A point's shard travels as a byte.
const _: () = assert!(SHARDS <= 256);

/// Voxels per side of the blocks a shard is chosen by: neighbouring voxels share a shard,
/// and so share cache lines as a scan's points arrive.
const BLOCK_SHIFT: u32 = 4;

/// A running average per voxel: centroid, mean intensity, and the majority class (by the
/// Boyer–Moore vote, exact whenever one class holds most of a voxel's points). 44 bytes a
/// voxel: the key, and positions summed as `f32` offsets from the voxel's corner (exact to
/// well under a millimetre).
pub(crate) struct VoxelGrid {
    voxel_m: f64,
    shards: Vec<HashMap<VoxelKey<i32>, Cell, FixedState>>,
}

struct Cell {
    offset_sum_m: [f32; 3],
    count: u32,
    intensity_sum: f32,
    intensity_count: u32,
    class: Option<ClassId>,
    votes: u32,
}

impl VoxelGrid {
    /// An empty grid of `voxel_m` voxels, metres.
    pub(crate) fn new(voxel_m: f64) -> VoxelGrid {
        VoxelGrid {
            voxel_m,
            shards: (0..SHARDS).map(|_| HashMap::default()).collect(),
        }
    }

    /// Voxels held.
    pub(crate) fn len(&self) -> usize {
        self.shards.iter().map(HashMap::len).sum()
    }

    fn corner_m(&self, key: &[i32; 3]) -> [f64; 3] {
        key.map(|k| k as f64 * self.voxel_m)
    }

    /// Adds a point (metres) with its intensity and class, where it has them.
    #[cfg(test)]
    pub(crate) fn add(&mut self, p: &Vector3<f64>, intensity: Option<f32>, class: Option<ClassId>) {
        let point = self.grid_point(p, intensity, class);
        add_to(&mut self.shards[shard(&point.key)], &point);
    }

    /// A point (metres) as the grid takes it: its voxel, and its offset from the voxel's
    /// corner.
    fn grid_point(
        &self,
        p: &Vector3<f64>,
        intensity: Option<f32>,
        class: Option<ClassId>,
    ) -> GridPoint {
        // Saturating casts: a wild coordinate lands in an edge voxel, it cannot wrap.
        let key = [p.x, p.y, p.z].map(|v| floor_i32(v / self.voxel_m));
        let corner = self.corner_m(&key);
        GridPoint {
            key,
            offset_m: [0, 1, 2].map(|k| (p[k] - corner[k]) as f32),
            intensity,
            class,
        }
    }

    /// Points (metres, with their intensity and class where they have them) made ready to
    /// add: each one's voxel worked out and the points sorted by shard, in their order within
    /// each. This is the part of adding that may run apart from the grid, in parallel.
    pub(crate) fn prepare(
        &self,
        points: impl Iterator<Item = (Vector3<f64>, Option<f32>, Option<ClassId>)>,
    ) -> ShardedPoints {
        let unsorted: Vec<(u8, GridPoint)> = points
            .map(|(p, intensity, class)| {
                let point = self.grid_point(&p, intensity, class);
                (shard(&point.key) as u8, point)
            })
            .collect();
        // A counting sort by shard, stable.
        let mut starts = vec![0u32; SHARDS + 1];
        for (s, _) in &unsorted {
            starts[*s as usize + 1] += 1;
        }
        for k in 0..SHARDS {
            starts[k + 1] += starts[k];
        }
        let mut next = starts.clone();
        let mut sorted = vec![GridPoint::default(); unsorted.len()];
        for (s, point) in unsorted {
            let at = &mut next[s as usize];
            sorted[*at as usize] = point;
            *at += 1;
        }
        ShardedPoints {
            points: sorted,
            starts,
        }
    }

    /// Adds prepared points, `batch` in order: the shards in parallel, each taking its points
    /// in the batch's order, so the grid is the same as from adding them one by one.
    pub(crate) fn add_prepared(&mut self, batch: &[ShardedPoints]) {
        self.shards
            .par_iter_mut()
            .enumerate()
            .for_each(|(s, cells)| {
                for part in batch {
                    let (from, to) = (part.starts[s] as usize, part.starts[s + 1] as usize);
                    for point in &part.points[from..to] {
                        add_to(cells, point);
                    }
                }
            });
    }

    /// The voxels as a cloud about the whole metres below the lowest voxel corner, shard by
    /// shard in each one's own order (the fixed hasher makes it the same for the same points
    /// added in the same order). Each shard is freed once its voxels are in the cloud.
    pub(crate) fn into_cloud(self) -> PointCloud {
        let voxels = || self.shards.iter().flat_map(|s| s.iter());
        let origin = voxels()
            .map(|(k, _)| k.0)
            .reduce(|a, b| std::array::from_fn(|k| a[k].min(b[k])))
            .map_or([0.0; 3], |k| self.corner_m(&k).map(f64::floor));
        let with_intensity = voxels().any(|(_, c)| c.intensity_count > 0);
        let with_class = voxels().any(|(_, c)| c.class.is_some());
        let n = self.shards.iter().map(HashMap::len).sum();
        let mut cloud = PointCloud {
            origin,
            xyz: Vec::with_capacity(n),
            intensity: with_intensity.then(|| Vec::with_capacity(n)),
            labels: with_class.then(|| Labels {
                scheme: LabelScheme::Priormap,
                ids: Vec::with_capacity(n),
            }),
            ..Default::default()
        };
        let voxel_m = self.voxel_m;
        for shard in self.shards {
            for (key, c) in shard {
                let corner = key.0.map(|k| k as f64 * voxel_m);
                cloud.xyz.push(std::array::from_fn(|k| {
                    (corner[k] - origin[k] + c.offset_sum_m[k] as f64 / c.count as f64) as f32
                }));
                if let Some(v) = cloud.intensity.as_mut() {
                    v.push(c.intensity_sum / c.intensity_count.max(1) as f32);
                }
                if let Some(l) = cloud.labels.as_mut() {
                    l.ids.push(c.class.map_or(0, |k| k.0 as u32));
                }
            }
        }
        cloud
    }
}

/// A point made ready for the grid ([`VoxelGrid::prepare`]).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct GridPoint {
    key: [i32; 3],
    /// Offset from the voxel's corner, metres.
    offset_m: [f32; 3],
    intensity: Option<f32>,
    class: Option<ClassId>,
}

/// Points made ready for the grid, sorted by shard.
pub(crate) struct ShardedPoints {
    points: Vec<GridPoint>,
    /// Where each shard's points begin in `points` (and, last, their count).
    starts: Vec<u32>,
}

/// Adds `point` to the cells of its shard: its voxel's running sums and class vote.
#[inline]
fn add_to(cells: &mut HashMap<VoxelKey<i32>, Cell, FixedState>, point: &GridPoint) {
    let c = cells.entry(VoxelKey(point.key)).or_insert(Cell {
        offset_sum_m: [0.0; 3],
        count: 0,
        intensity_sum: 0.0,
        intensity_count: 0,
        class: None,
        votes: 0,
    });
    for (s, o) in c.offset_sum_m.iter_mut().zip(point.offset_m) {
        *s += o;
    }
    c.count += 1;
    if let Some(i) = point.intensity {
        c.intensity_sum += i;
        c.intensity_count += 1;
    }
    if let Some(class) = point.class {
        if c.votes == 0 {
            c.class = Some(class);
            c.votes = 1;
        } else if c.class == Some(class) {
            c.votes += 1;
        } else {
            c.votes -= 1;
        }
    }
}

/// The shard of a voxel: by the block of voxels it lies in.
fn shard(key: &[i32; 3]) -> usize {
    let [x, y, z] = key.map(|k| (k >> BLOCK_SHIFT) as u32);
    let h = x.wrapping_mul(0x9E37_79B1) ^ y.wrapping_mul(0x85EB_CA77) ^ z.wrapping_mul(0xC2B2_AE3D);
    (h >> 24) as usize % SHARDS
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_voxel_keeps_the_centroid_mean_intensity_and_majority_class() {
        let mut grid = VoxelGrid::new(0.05);
        let (road, curb) = (Some(ClassId(1)), Some(ClassId(2)));
        // Far from the origin, where an f64 sum of f32-rounded positions would lose the
        // millimetres.
        let base = Vector3::new(12_345.6, -7_654.3, 21.0);
        for (k, class) in [road, curb, road].into_iter().enumerate() {
            let p = base + Vector3::new(0.001 * k as f64, 0.002, 0.003 * k as f64);
            grid.add(&p, Some(10.0 * k as f32), class);
        }
        grid.add(&(base + Vector3::new(1.0, 0.0, 0.0)), None, curb);
        let cloud = grid.into_cloud();
        assert_eq!(cloud.len(), 2);
        assert!(cloud.origin.iter().all(|o| o.fract() == 0.0));
        let classes = cloud.classes().unwrap();
        let i = (0..2).find(|&i| classes[i] == ClassId(1)).unwrap();
        let centroid = Vector3::from(cloud.point(i));
        let expected = base + Vector3::new(0.001, 0.002, 0.003);
        assert!(
            (centroid - expected).norm() < 1e-4,
            "{centroid} vs {expected}"
        );
        assert_eq!(cloud.intensity.as_ref().unwrap()[i], 10.0);
        assert_eq!(classes[1 - i], ClassId(2));
    }

    #[test]
    fn a_grid_filled_shard_by_shard_in_parallel_is_the_grid_filled_point_by_point() {
        // Three batches of points over a few hundred voxels of many shards, voxels shared
        // between batches, with intensities and classes whose votes depend on the order.
        let point = |k: usize| {
            let t = k as f64 * 0.618_034;
            let p = Vector3::new(
                (t * 7.3).sin() * 9.0,
                (t * 3.1).cos() * 9.0,
                (t * 1.7).sin() * 2.0,
            );
            (p, Some(k as f32 * 0.5), Some(ClassId((k % 3) as u8 + 1)))
        };
        let batches: Vec<Vec<_>> = (0..3)
            .map(|b| (0..2000).map(|k| point(b * 2000 + k)).collect())
            .collect();
        let mut one_by_one = VoxelGrid::new(0.5);
        for (p, i, c) in batches.iter().flatten() {
            one_by_one.add(p, *i, *c);
        }
        let mut parallel = VoxelGrid::new(0.5);
        let prepared: Vec<ShardedPoints> = batches
            .iter()
            .map(|b| parallel.prepare(b.iter().copied()))
            .collect();
        parallel.add_prepared(&prepared[..2]);
        parallel.add_prepared(&prepared[2..]);
        let (a, b) = (one_by_one.into_cloud(), parallel.into_cloud());
        assert!(a.len() > 300, "{} voxels", a.len());
        assert_eq!(a.origin, b.origin);
        assert_eq!(a.xyz, b.xyz);
        assert_eq!(a.intensity, b.intensity);
        assert_eq!(a.labels, b.labels);
    }
}
