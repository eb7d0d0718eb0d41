//! A pose graph over SE(3): nodes are sensor poses, edges are measured relative poses with
//! an information matrix (odometry between consecutive scans, loop closures between
//! revisits). Gauss–Newton with a sparse Cholesky factorization (faer); the first node is held.

use crate::geometry::skew;
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};

/// A measured relative pose `from ← to` between two nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// Index of the node the measurement is relative to.
    pub from: usize,
    /// Index of the node measured.
    pub to: usize,
    /// The measurement: `from_node_from_to_node`.
    pub from_from_to: Isometry3<f64>,
    /// Its information matrix over (translation m, rotation rad).
    pub information: Matrix6<f64>,
}

/// What an optimization did.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseGraphResult {
    /// Gauss–Newton iterations taken.
    pub iterations: usize,
    /// Weighted squared error before, and after.
    pub initial_error: f64,
    /// Weighted squared error after.
    pub final_error: f64,
    /// Whether the last update was below tolerance.
    pub converged: bool,
}

/// The information matrix of independent errors of `sigma_m` per axis in translation and
/// `sigma_rad` per axis in rotation.
pub fn isotropic_information(sigma_m: f64, sigma_rad: f64) -> Matrix6<f64> {
    let t = 1.0 / (sigma_m * sigma_m);
    let r = 1.0 / (sigma_rad * sigma_rad);
    Matrix6::from_diagonal(&Vector6::new(t, t, t, r, r, r))
}

/// The error of an edge: the measurement's disagreement with the nodes, as (translation,
/// rotation vector) of `measured⁻¹ · from⁻¹ · to`.
fn edge_error(e: &Edge, from: &Isometry3<f64>, to: &Isometry3<f64>) -> Vector6<f64> {
    let d = e.from_from_to.inverse() * from.inverse() * to;
    let mut v = Vector6::zeros();
    v.fixed_rows_mut::<3>(0).copy_from(&d.translation.vector);
    v.fixed_rows_mut::<3>(3)
        .copy_from(&d.rotation.scaled_axis());
    v
}

/// The adjoint of `t` acting on (translation, rotation) twists.
fn adjoint(t: &Isometry3<f64>) -> Matrix6<f64> {
    let r = t.rotation.to_rotation_matrix().into_inner();
    let mut a = Matrix6::zeros();
    a.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    a.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    a.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(skew(&t.translation.vector) * r));
    a
}

fn total_error(nodes: &[Isometry3<f64>], edges: &[Edge]) -> f64 {
    edges
        .iter()
        .map(|e| {
            let r = edge_error(e, &nodes[e.from], &nodes[e.to]);
            (r.transpose() * e.information * r)[0]
        })
        .sum()
}

/// Optimizes `nodes` (each `map_from_node`) in place to agree best with `edges`; node 0 is
/// held fixed. Edges naming missing nodes are ignored.
pub fn optimize(
    nodes: &mut [Isometry3<f64>],
    edges: &[Edge],
    max_iterations: usize,
) -> PoseGraphResult {
    let edges: Vec<&Edge> = edges
        .iter()
        .filter(|e| e.from < nodes.len() && e.to < nodes.len() && e.from != e.to)
        .collect();
    let owned: Vec<Edge> = edges.iter().map(|e| (*e).clone()).collect();
    let initial_error = total_error(nodes, &owned);
    let n = nodes.len() * 6;
    let mut result = PoseGraphResult {
        iterations: 0,
        initial_error,
        final_error: initial_error,
        converged: false,
    };
    if nodes.len() < 2 || owned.is_empty() {
        result.converged = true;
        return result;
    }
    for _ in 0..max_iterations {
        result.iterations += 1;
        // Normal equations over right-multiplied perturbations of every node: for a small
        // error, ∂e/∂δ_to ≈ I and ∂e/∂δ_from ≈ −Ad(to⁻¹·from).
        let mut triplets: Vec<Triplet<usize, usize, f64>> =
            Vec::with_capacity(owned.len() * 144 + 6);
        let mut b = vec![0.0; n];
        for e in &owned {
            let (from, to) = (&nodes[e.from], &nodes[e.to]);
            let r = edge_error(e, from, to);
            let jf = -adjoint(&(to.inverse() * from));
            let jt = Matrix6::<f64>::identity();
            let blocks = [(e.from, jf), (e.to, jt)];
            for (a, ja) in &blocks {
                let g = ja.transpose() * e.information * r;
                for k in 0..6 {
                    b[a * 6 + k] += g[k];
                }
                for (c, jc) in &blocks {
                    let h = ja.transpose() * e.information * jc;
                    for i in 0..6 {
                        for j in 0..6 {
                            triplets.push(Triplet::new(a * 6 + i, c * 6 + j, h[(i, j)]));
                        }
                    }
                }
            }
        }
        // Hold node 0 with a strong prior, and damp every node a little so a weakly
        // constrained direction cannot make the system singular.
        for i in 0..n {
            let damping = if i < 6 { 1e12 } else { 1e-6 };
            triplets.push(Triplet::new(i, i, damping));
        }
        let Ok(h) = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &triplets) else {
            break;
        };
        let Ok(llt) = h.sp_cholesky(Side::Lower) else {
            break;
        };
        let mut delta = Mat::<f64>::from_fn(n, 1, |i, _| -b[i]);
        llt.solve_in_place(delta.as_mut());
        let mut largest = 0.0f64;
        for (k, node) in nodes.iter_mut().enumerate() {
            let d = Vector6::from_fn(|i, _| delta[(k * 6 + i, 0)]);
            largest = largest.max(d.amax());
            let step = Isometry3::from_parts(
                Translation3::from(Vector3::new(d[0], d[1], d[2])),
                UnitQuaternion::from_scaled_axis(Vector3::new(d[3], d[4], d[5])),
            );
            *node *= step;
        }
        if largest < 1e-7 {
            result.converged = true;
            break;
        }
    }
    result.final_error = total_error(nodes, &owned);
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A square loop of four 10 m legs with odometry that turns 1° too much at each corner:
    /// the loop closure pulls the last node back onto the first.
    #[test]
    fn a_loop_closure_removes_accumulated_drift() {
        let truth: Vec<Isometry3<f64>> = (0..4)
            .map(|k| {
                let yaw = k as f64 * std::f64::consts::FRAC_PI_2;
                let corner = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]][k];
                Isometry3::new(Vector3::new(corner[0], corner[1], 0.0), Vector3::z() * yaw)
            })
            .collect();
        let info = isotropic_information(0.05, 0.02);
        let mut edges: Vec<Edge> = (0..4)
            .map(|k| {
                let (a, b) = (truth[k], truth[(k + 1) % 4]);
                let drift = Isometry3::rotation(Vector3::z() * 1f64.to_radians());
                Edge {
                    from: k,
                    to: (k + 1) % 4,
                    from_from_to: a.inverse() * b * drift,
                    information: info,
                }
            })
            .collect();
        // Odometry alone: chain the measurements.
        let mut nodes = vec![truth[0]];
        for e in &edges[..3] {
            let last = *nodes.last().unwrap();
            nodes.push(last * e.from_from_to);
        }
        let before = (nodes[3].translation.vector - truth[3].translation.vector).norm();
        // The closing edge 3 → 0 is measured by a loop closure, accurately.
        edges[3].from_from_to = truth[3].inverse() * truth[0];
        edges[3].information = info * 100.0;
        let r = optimize(&mut nodes, &edges, 20);
        let after = (nodes[3].translation.vector - truth[3].translation.vector).norm();
        assert!(r.converged && r.final_error < r.initial_error);
        assert!(after < before / 2.0, "{before} → {after}");
    }
}
