//! Nearest-neighbour queries over a cloud's points (a kiddo k-d tree), and the local shape
//! around each point: covariance, normal and planarity from its k nearest neighbours.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::geometry::symmetric_eigen3;

/// A k-d tree over points (metres, in one frame).
pub struct Neighbors {
    tree: Option<ImmutableKdTree<f32, 3>>,
    /// The points, in the order the tree's items refer to.
    pub points: Vec<[f32; 3]>,
}

impl Neighbors {
    /// Builds the tree. Points must be finite.
    pub fn new(points: Vec<[f32; 3]>) -> Neighbors {
        let tree = if points.is_empty() {
            None
        } else {
            ImmutableKdTree::new_from_slice(&points).ok()
        };
        Neighbors { tree, points }
    }

    /// The nearest point to `p` and its squared distance (m²), if the tree is not empty.
    pub fn nearest(&self, p: [f32; 3]) -> Option<(usize, f32)> {
        let r = self
            .tree
            .as_ref()?
            .query(&p)
            .nearest_one::<SquaredEuclidean<f32>>()
            .execute();
        Some((r.item as usize, r.distance))
    }

    /// The `k` nearest points to `p`, nearest first: (index, squared distance m²).
    pub fn k_nearest(&self, p: [f32; 3], k: usize) -> Vec<(usize, f32)> {
        let (Some(k), Some(tree)) = (NonZero::new(k.min(self.points.len())), self.tree.as_ref())
        else {
            return Vec::new();
        };
        tree.query(&p)
            .nearest_n::<SquaredEuclidean<f32>>(k)
            .execute()
            .into_iter()
            .map(|r| (r.item as usize, r.distance))
            .collect()
    }
}

/// A point's last nearest neighbour, kept so that a query from close by needs no search
/// ([`Neighbors::nearest_kept`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeptNearest {
    /// The neighbour (`u32::MAX`: none yet).
    index: u32,
    /// Where it was found from, metres.
    at: [f32; 3],
    /// A query within this distance of `at` has the same nearest neighbour, metres (0: none
    /// is sure to).
    slack_m: f32,
}

impl Default for KeptNearest {
    fn default() -> Self {
        KeptNearest {
            index: u32::MAX,
            at: [0.0; 3],
            slack_m: 0.0,
        }
    }
}

impl Neighbors {
    /// [`Neighbors::nearest`] from `p`, where `kept` holds the answer of an earlier query from
    /// near `p` (or the default), updated. If `p` moved less than half the gap between that
    /// query's nearest and second-nearest distances, the nearest is the same (no other point
    /// can have come closer), and no search is made.
    pub fn nearest_kept(&self, p: [f32; 3], kept: &mut KeptNearest) -> Option<(usize, f32)> {
        if kept.index != u32::MAX && squared_m2(&p, &kept.at) < kept.slack_m * kept.slack_m {
            let j = kept.index as usize;
            return Some((j, squared_m2(&p, &self.points[j])));
        }
        let near = self.k_nearest(p, 2);
        let &(j, d2) = near.first()?;
        let gap_m = near
            .get(1)
            .map_or(f32::INFINITY, |n| n.1.sqrt() - d2.sqrt());
        // A margin for the rounding of f32 distances: 0.1 mm and 10⁻⁴ of the gap.
        let slack_m = 0.5 * gap_m * (1.0 - 1e-4) - 1e-4;
        *kept = KeptNearest {
            index: j as u32,
            at: p,
            slack_m: slack_m.max(0.0),
        };
        Some((j, d2))
    }
}

/// Squared distance between `a` and `b`, m² (as the k-d tree computes it).
pub fn squared_m2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// The local shape around a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalShape {
    /// Covariance of the neighbourhood, m².
    pub covariance: Matrix3<f64>,
    /// Unit normal (eigenvector of the smallest eigenvalue).
    pub normal: Vector3<f64>,
    /// Eigenvalues, smallest first, m².
    pub eigenvalues: [f64; 3],
    /// The unit eigenvectors as columns, in the order of `eigenvalues` (the first is
    /// `normal`).
    pub axes: Matrix3<f64>,
}

/// The shape of every point's `k` nearest neighbours (at least 3 are needed; fewer give an
/// isotropic shape). Parallel and deterministic.
pub fn local_shapes(nn: &Neighbors, k: usize) -> Vec<LocalShape> {
    local_shapes_map(nn, k, |s| *s)
}

/// What `f` makes of every point's [`local_shapes`] shape, without holding the shapes
/// (192 bytes a point) when only a part is needed, a normal say.
pub fn local_shapes_map<T: Send>(
    nn: &Neighbors,
    k: usize,
    f: impl Fn(&LocalShape) -> T + Sync,
) -> Vec<T> {
    nn.points
        .par_iter()
        .map(|&p| f(&local_shape(nn, p, k)))
        .collect()
}

/// The shape of the `k` nearest neighbours of `p`.
fn local_shape(nn: &Neighbors, p: [f32; 3], k: usize) -> LocalShape {
    let near = nn.k_nearest(p, k);
    if near.len() < 3 {
        return LocalShape {
            covariance: Matrix3::identity() * 1e-4,
            normal: Vector3::z(),
            eigenvalues: [1e-4; 3],
            axes: Matrix3::from_columns(&[Vector3::z(), Vector3::x(), Vector3::y()]),
        };
    }
    let at = |i: usize| {
        let q = nn.points[i];
        Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64)
    };
    let n = near.len() as f64;
    let mean = near.iter().map(|&(i, _)| at(i)).sum::<Vector3<f64>>() / n;
    let cov = near
        .iter()
        .map(|&(i, _)| {
            let d = at(i) - mean;
            d * d.transpose()
        })
        .sum::<Matrix3<f64>>()
        / n;
    let (eigenvalues, axes) = symmetric_eigen3(&cov);
    LocalShape {
        covariance: cov,
        normal: axes.column(0).into_owned(),
        eigenvalues: eigenvalues.map(|v| v.max(0.0)),
        axes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn a_kept_nearest_neighbour_is_the_one_a_search_finds() {
        // Points on a jittered 10 cm lattice; a query point drifting in steps of 0.1 mm to
        // 5 cm (as a registration's iterations move a point), and jumping now and then.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut next = move || rng.random_range(-0.5f32..0.5);
        let points: Vec<[f32; 3]> = (0..1000)
            .map(|i| {
                let (x, y, z) = ((i % 10) as f32, ((i / 10) % 10) as f32, (i / 100) as f32);
                [0.1 * x + 0.02 * next(), 0.1 * y + 0.02 * next(), 0.1 * z]
            })
            .collect();
        let nn = Neighbors::new(points);
        let mut kept = KeptNearest::default();
        let mut p = [0.3f32, 0.4, 0.2];
        let (mut searches, mut queries) = (0, 0);
        for step in 0..5000 {
            let size = [1e-4, 1e-3, 1e-2, 5e-2][step % 4];
            let jump = if step % 500 == 0 { 0.3 } else { 0.0 };
            p = std::array::from_fn(|k| (p[k] + (size + jump) * next()).clamp(0.0, 0.9));
            let before = kept;
            let found = nn.nearest_kept(p, &mut kept).unwrap();
            searches += usize::from(kept != before);
            queries += 1;
            let (j, d2) = nn.nearest(p).unwrap();
            assert_eq!(found.0, j, "step {step}");
            assert!(
                (found.1 - d2).abs() <= 1e-6,
                "step {step}: {} vs {d2}",
                found.1
            );
        }
        assert!(
            searches < queries * 3 / 4,
            "{searches} searches of {queries}"
        );
    }
}
