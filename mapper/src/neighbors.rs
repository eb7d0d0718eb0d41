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
    /// Squared distance to the nearest other point, m² (0 where there is none).
    pub nearest_other_m2: f32,
}

/// The shape of every point's `k` nearest neighbours (at least 3 are needed; fewer give an
/// isotropic shape). Parallel and deterministic.
pub fn local_shapes(nn: &Neighbors, k: usize) -> Vec<LocalShape> {
    nn.points
        .par_iter()
        .enumerate()
        .map(|(index, &p)| {
            let near = nn.k_nearest(p, k);
            let nearest_other_m2 = near
                .iter()
                .find(|&&(i, _)| i != index)
                .map_or(0.0, |&(_, d2)| d2);
            if near.len() < 3 {
                return LocalShape {
                    covariance: Matrix3::identity() * 1e-4,
                    normal: Vector3::z(),
                    eigenvalues: [1e-4; 3],
                    axes: Matrix3::from_columns(&[Vector3::z(), Vector3::x(), Vector3::y()]),
                    nearest_other_m2,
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
                nearest_other_m2,
            }
        })
        .collect()
}
