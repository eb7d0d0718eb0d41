//! Bird's-eye-view localization (the second source system's method, finer and faster): the
//! segmentation and depth become a ground-plane label patch, matched against the map's label
//! grid by mIoU over x, y and yaw around the prior; the poses scoring near the best give the
//! estimate by their kernel density maximum, a covariance and a status.
//!
//! - [`grid`]: label grids (the map's raster), the shared cell vote and class priority.
//! - [`patch`]: the camera's patch from segmentation, depth and gravity.
//! - [`search`]: exhaustive search and branch and bound over max-pooled grids (`quads`: four
//!   siblings bounded in one pass; `count`: the exact score's counting kernel).
//! - [`track`]: tracking across frames (gyro prediction, complementary filter, relocalization).

mod count;
pub mod grid;
pub mod patch;
mod quads;
pub mod search;
pub mod track;
mod turned;

use nalgebra::Matrix3;

use crate::estimate::{angle_diff, Status};
use patch::BevPatch;
use search::{Match, SearchWindow, Searcher};

/// How the estimate is drawn from the matches.
#[derive(Debug, Clone, PartialEq)]
pub struct BevConfig {
    /// Fewer observed cells than this: `no_signal`.
    pub min_cells: usize,
    /// Fewer observed cells than this are too little ground to be sure: at best `ambiguous`.
    pub min_cells_ok: usize,
    /// Poses scoring within this of the best are plausible: the kernel density, the estimate
    /// and the covariance come from them.
    pub plausible_margin: f64,
    /// At most this many plausible poses are kept (the best).
    pub max_plausible: usize,
    /// Kernel bandwidths: metres, radians.
    pub bandwidth: (f64, f64),
    /// A plausible pose this far from the estimate (metres, or radians of yaw) …
    pub separation: (f64, f64),
    /// … scoring within this of the best makes the answer `ambiguous`.
    pub ambiguity_margin: f64,
    /// A plausible spread wider than this (1σ: metres, radians) is `ambiguous`.
    pub max_ok_sigma: (f64, f64),
    /// A best pose this near the window's side (metres), or a step and a half from the end
    /// of its yaws, is `ambiguous`: a better one may lie just outside.
    pub edge_margin_m: f64,
}

impl Default for BevConfig {
    /// 300 cells at least, 1500 (15 m²) for `ok`; plausible within 0.03 of the best (up to 500 poses); kernels of
    /// 0.3 m and 3°; ambiguous when a pose 1.5 m or 15° away scores within 0.02, when the
    /// plausible poses spread wider than 30 cm or 3°, or when the best lies within 15 cm of
    /// the window's side or at the end of its yaws.
    fn default() -> Self {
        BevConfig {
            min_cells: 300,
            min_cells_ok: 1500,
            plausible_margin: 0.03,
            max_plausible: 500,
            bandwidth: (0.3, 3f64.to_radians()),
            separation: (1.5, 15f64.to_radians()),
            ambiguity_margin: 0.02,
            max_ok_sigma: (0.3, 3f64.to_radians()),
            edge_margin_m: 0.15,
        }
    }
}

/// A bird's-eye estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct BevEstimate {
    /// Camera position, map frame, metres.
    pub xy_m: [f64; 2],
    /// Viewing direction, radians.
    pub yaw_rad: f64,
    /// Covariance of (x, y in metres, yaw in radians) over the plausible poses.
    pub covariance: Matrix3<f64>,
    /// How far to trust it.
    pub status: Status,
    /// The best score.
    pub score: f64,
    /// The best score of a plausible pose well away from the estimate (0 when none).
    pub runner_up_score: f64,
    /// The best pose.
    pub best: Option<Match>,
    /// Plausible poses the estimate was drawn from.
    pub plausible: usize,
    /// Search nodes bounded (both passes).
    pub nodes: usize,
    /// Whether the best pose lies on the window's edge (see [`BevConfig::edge_margin_m`]).
    pub on_edge: bool,
}

/// Localizes `patch` within `window` of the map `searcher` holds.
pub fn localize_bev(
    searcher: &Searcher,
    patch: &BevPatch,
    window: &SearchWindow,
    cfg: &BevConfig,
) -> BevEstimate {
    let no_signal = BevEstimate {
        xy_m: window.center_xy_m,
        yaw_rad: window.yaw_center_rad,
        covariance: Matrix3::identity() * f64::INFINITY,
        status: Status::NoSignal,
        score: 0.0,
        runner_up_score: 0.0,
        best: None,
        plausible: 0,
        nodes: 0,
        on_edge: false,
    };
    if patch.cells.len() < cfg.min_cells {
        return no_signal;
    }
    // 1. The best pose, then 2. every pose scoring nearly as well.
    let prepared = searcher.prepare(patch, window);
    let first = searcher.fast_prepared(&prepared, None);
    let Some(best) = first.matches.first().copied() else {
        return no_signal;
    };
    if best.score <= 0.0 {
        return BevEstimate {
            nodes: first.nodes,
            ..no_signal
        };
    }
    let second = searcher.fast_prepared(&prepared, Some(best.score - cfg.plausible_margin));
    let mut plausible = second.matches;
    plausible.truncate(cfg.max_plausible.max(1));
    // 3. The kernel density maximum over the plausible poses, weighted by score.
    let (h_xy, h_yaw) = cfg.bandwidth;
    let density = |m: &Match| -> f64 {
        plausible
            .iter()
            .map(|n| {
                let d2 = (m.xy_m[0] - n.xy_m[0]).powi(2) + (m.xy_m[1] - n.xy_m[1]).powi(2);
                let a = angle_diff(m.yaw_rad, n.yaw_rad);
                n.score * (-0.5 * (d2 / (h_xy * h_xy) + a * a / (h_yaw * h_yaw))).exp()
            })
            .sum()
    };
    let mode = plausible
        .iter()
        .map(|m| (density(m), *m))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map_or(best, |(_, m)| m);
    // 4. The estimate: the kernel-weighted mean around the mode; the covariance of all
    //    plausible poses about it.
    let (mut sx, mut sy, mut ss, mut sc, mut sw) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for n in &plausible {
        let d2 = (mode.xy_m[0] - n.xy_m[0]).powi(2) + (mode.xy_m[1] - n.xy_m[1]).powi(2);
        let a = angle_diff(mode.yaw_rad, n.yaw_rad);
        let w = n.score * (-0.5 * (d2 / (h_xy * h_xy) + a * a / (h_yaw * h_yaw))).exp();
        sx += w * n.xy_m[0];
        sy += w * n.xy_m[1];
        ss += w * n.yaw_rad.sin();
        sc += w * n.yaw_rad.cos();
        sw += w;
    }
    let xy_m = [sx / sw, sy / sw];
    let yaw_rad = ss.atan2(sc);
    let mut covariance = Matrix3::zeros();
    for n in &plausible {
        let d = nalgebra::Vector3::new(
            n.xy_m[0] - xy_m[0],
            n.xy_m[1] - xy_m[1],
            angle_diff(n.yaw_rad, yaw_rad),
        );
        covariance += d * d.transpose() / plausible.len() as f64;
    }
    let apart = |m: &Match| {
        ((m.xy_m[0] - xy_m[0]).powi(2) + (m.xy_m[1] - xy_m[1]).powi(2)).sqrt() > cfg.separation.0
            || angle_diff(m.yaw_rad, yaw_rad).abs() > cfg.separation.1
    };
    let runner_up_score = plausible.iter().find(|m| apart(m)).map_or(0.0, |m| m.score);
    let sigma_xy = covariance
        .fixed_view::<2, 2>(0, 0)
        .symmetric_eigenvalues()
        .max()
        .max(0.0)
        .sqrt();
    let on_edge = window.on_edge(&best, cfg.edge_margin_m);
    let status = if runner_up_score > 0.0 && runner_up_score >= best.score - cfg.ambiguity_margin
        || sigma_xy > cfg.max_ok_sigma.0
        || patch.cells.len() < cfg.min_cells_ok
        || covariance[(2, 2)].max(0.0).sqrt() > cfg.max_ok_sigma.1
        || on_edge
    {
        Status::Ambiguous
    } else {
        Status::Ok
    };
    BevEstimate {
        xy_m,
        yaw_rad,
        covariance,
        status,
        score: best.score,
        runner_up_score,
        best: Some(best),
        plausible: plausible.len(),
        nodes: first.nodes + second.nodes,
        on_edge,
    }
}
