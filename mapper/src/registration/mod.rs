//! Pairwise registration: point-to-point ICP, point-to-plane ICP and GICP in one Gauss–Newton
//! loop, with a Huber kernel and a shrinking correspondence distance. The result names the
//! transform `target_from_source`; not converging is a field of the result, not an error.

mod align;
mod global;
pub mod shade;

pub use align::{
    prepare, prepare_pair, prepare_source, register, register_prepared, Level, Prepared,
};
pub use global::{
    align_features, align_global, features, kabsch, Features, GlobalConfig, GlobalResult, FPFH_DIM,
};

use nalgebra::{Isometry3, Matrix6};

/// The error a registration minimizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Point-to-point distances.
    Icp,
    /// Distances along the target's normals.
    PointToPlane,
    /// Generalized ICP: Mahalanobis distances under both clouds' local covariances.
    Gicp,
    /// Coloured ICP: distances along the target's normals plus the difference between each
    /// source point's shade and the target surface's shade where it lands ([`shade`]), for
    /// clouds whose geometry alone leaves a direction loose (a flat street whose zebra
    /// stripes and tactile plates show only in colour or intensity). Clouds without colour
    /// or intensity register as point-to-plane.
    Colored,
}

impl Method {
    /// Parses `icp`, `plane` or `gicp`.
    pub fn from_name(name: &str) -> Option<Method> {
        Some(match name {
            "icp" => Method::Icp,
            "plane" => Method::PointToPlane,
            "gicp" => Method::Gicp,
            "colored" => Method::Colored,
            _ => return None,
        })
    }
}

/// How a registration runs. Lengths in metres, angles in radians.
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationConfig {
    /// The error to minimize.
    pub method: Method,
    /// Voxel size of the downsampling both clouds get first, metres.
    pub voxel_size_m: f64,
    /// Neighbours for normals and covariances.
    pub neighbors: usize,
    /// Largest correspondence distance of each stage, coarse to fine, metres.
    pub correspondence_schedule_m: Vec<f64>,
    /// Huber kernel width, metres (infinity: plain least squares).
    pub huber_m: f64,
    /// Weight of the photometric error against the geometric one ([`Method::Colored`]), per
    /// squared normalized shade (a shade's standard deviation over its cloud is 1) against
    /// per squared metre.
    pub photometric_weight: f64,
    /// Coarse levels run first, each as (voxel size, correspondence schedule), metres: a
    /// coarse cloud smooths the error so a far guess does not stop in a local minimum.
    pub coarse_levels: Vec<(f64, Vec<f64>)>,
    /// The error the coarse levels minimize (point-to-plane by default: on coarse voxels it
    /// has the widest basin of the three).
    pub coarse_method: Method,
    /// Which levels also pair every target point with its nearest source point in each
    /// iteration, so registering A to B and B to A minimize the same error.
    pub symmetry: Symmetry,
    /// Most Gauss–Newton iterations in each stage.
    pub max_iterations_per_stage: usize,
    /// A stage has converged when an update moves less than this, metres.
    pub translation_tolerance_m: f64,
    /// … and turns less than this, radians.
    pub rotation_tolerance_rad: f64,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        RegistrationConfig::for_method(Method::Gicp)
    }
}

impl RegistrationConfig {
    /// The defaults of each method, tuned on the real Velodyne pair: 10 cm voxels and 10
    /// neighbours; GICP with correspondences out to 1 m and no robust kernel (the settings of
    /// small_gicp's reference; the coarse level has already brought the clouds that close);
    /// the ICPs shrink to 30 cm with a 2 cm Huber kernel. All start with point-to-plane on
    /// 1 m voxels (correspondences 4 m, then 2 m); ICP also
    /// on 40 cm voxels. The coarse levels' error is symmetric (both clouds' nearest
    /// neighbours), and so is the fine level's for the ICPs ([`Symmetry`]). Coloured ICP
    /// shrinks to 30 cm like the ICPs, its fine level one way (the shade gradients are the
    /// target's), with a 5 cm Huber kernel and the photometric error weighted 10⁻² m² per
    /// squared shade: one standard deviation of shade counts as 10 cm off the plane. A stage
    /// has converged when an update moves less than 1 mm and turns less than 0.1°
    /// (small_gicp's criteria: Gauss–Newton's steps shrink fast, so it is then well within
    /// that of its minimum); point-to-point ICP, whose steps shrink slowly, goes on to
    /// 0.1 mm and 0.0006°.
    pub fn for_method(method: Method) -> RegistrationConfig {
        let (neighbors, schedule, huber_m, iterations) = match method {
            Method::Gicp => (10, vec![1.0], f64::INFINITY, 30),
            Method::Colored => (10, vec![1.0, 0.5, 0.3], 0.05, 50),
            Method::PointToPlane => (10, vec![2.0, 1.0, 0.3], 0.02, 30),
            // Point-to-point converges linearly: more, smaller steps.
            Method::Icp => (10, vec![2.0, 1.0, 0.3], 0.02, 100),
        };
        RegistrationConfig {
            method,
            voxel_size_m: 0.1,
            neighbors,
            correspondence_schedule_m: schedule,
            huber_m,
            photometric_weight: 1e-2,
            coarse_levels: if method == Method::Icp {
                vec![(1.0, vec![4.0, 2.0]), (0.4, vec![1.5, 0.8])]
            } else {
                vec![(1.0, vec![4.0, 2.0])]
            },
            coarse_method: Method::PointToPlane,
            symmetry: match method {
                Method::Gicp | Method::Colored => Symmetry::CoarseLevels,
                Method::Icp | Method::PointToPlane => Symmetry::AllLevels,
            },
            max_iterations_per_stage: iterations,
            translation_tolerance_m: if method == Method::Icp { 1e-4 } else { 1e-3 },
            rotation_tolerance_rad: if method == Method::Icp {
                1e-5
            } else {
                0.1f64.to_radians()
            },
        }
    }
}

/// Which levels of a registration pair both ways ([`RegistrationConfig::symmetry`]).
///
/// One-way errors can have their minima a degree apart on scans of unequal coverage, which
/// the coarse levels must not fall into. GICP's fine level needs no second pairing: its
/// error already weighs both clouds' local covariances, and one way it lands where
/// small_gicp does (within 0.7 cm / 0.06° of the Velodyne pair's reference from 40 starts
/// both ways) with one nearest-neighbour search per point instead of two.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Symmetry {
    /// Every level pairs source to target only.
    None,
    /// The coarse levels pair both ways, the fine level one way.
    CoarseLevels,
    /// Every level pairs both ways.
    AllLevels,
}

/// What a registration found.
#[derive(Debug, Clone, PartialEq)]
pub struct RegistrationResult {
    /// The transform taking source coordinates to target coordinates.
    pub target_from_source: Isometry3<f64>,
    /// Whether the last stage converged within its iterations.
    pub converged: bool,
    /// Gauss–Newton iterations over all stages.
    pub iterations: usize,
    /// Source points with a correspondence in the last iteration.
    pub inliers: usize,
    /// Root mean square distance of those correspondences, metres.
    pub rmse_m: f64,
    /// The 6×6 information matrix (Gauss–Newton Hessian) of the last iteration, over
    /// (translation, rotation) about the target cloud's origin.
    pub information: Matrix6<f64>,
}
