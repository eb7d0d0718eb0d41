//! Tracking across frames by bird's-eye matching: the gyro's yaw and the last motion predict
//! the pose; a narrow search around the prediction matches the frame; a complementary filter
//! blends the gyro's yaw with the matched yaw; a wide search around the GPS fix relocalizes
//! when matches keep failing or GPS and the estimate disagree beyond their errors.
//!
//! Wrong poses reported `ok` are the failure to avoid, so: a GPS outlier can throw the wide
//! window off the truth, and its best pose then replaces a sure match near the prediction
//! only when it scores clearly higher; a sure match far from the prediction (one frame's
//! occluded patch can match well elsewhere) is `ok` only once the next match agrees.

use nalgebra::Matrix3;

use super::patch::BevPatch;
use super::search::{SearchWindow, Searcher};
use super::{localize_bev, BevConfig};
use crate::estimate::{angle_diff, Status};

/// How tracking runs.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackConfig {
    /// Weight of the gyro-predicted yaw in the complementary filter (the match gets the rest).
    pub gyro_weight: f64,
    /// Half side of the tracking window around the prediction, metres.
    pub track_half_extent_m: f64,
    /// Yaws searched either side of the predicted one while tracking, radians.
    pub track_yaw_half_range_rad: f64,
    /// Half side of the relocalization window around the GPS fix, metres.
    pub reloc_half_extent_m: f64,
    /// Yaws searched either side of the compass (or last) yaw when relocalizing before any
    /// frame has matched, radians.
    pub reloc_yaw_half_range_rad: f64,
    /// … and once one has: the gyro carries the heading through the misses, so the search
    /// stays within this either side of it (unless a compass says otherwise), radians.
    pub reloc_yaw_half_range_tracked_rad: f64,
    /// Step between yaws, radians.
    pub yaw_step_rad: f64,
    /// Relocalize after this many frames without an `ok` match.
    pub reloc_after_misses: usize,
    /// Relocalize when the estimate is farther from the GPS fix than this many of its σ.
    pub gps_gate_sigmas: f64,
    /// Weight of the newest velocity in the smoothed velocity.
    pub velocity_gain: f64,
    /// Share of the velocity kept for each frame missed when nobody knows whether the user
    /// walks (a pedestrian whose frames fail to match is often turning or waiting at the
    /// kerb).
    pub miss_velocity_keep: f64,
    /// The window near the prediction grows by this for each frame missed: metres of half
    /// side, and radians of yaw either side (up to the relocalization window's).
    pub miss_growth_m: f64,
    /// See `miss_growth_m`.
    pub miss_growth_rad: f64,
    /// A sure match farther than this from the prediction (metres) is `ok` only once the
    /// next match within a second lands within this of it.
    pub jump_m: f64,
    /// When GPS disagreement asks for a relocalization while the track still matches, the
    /// wide search's pose replaces the tracked one only when it scores this much higher
    /// (mIoU); within this either way, the frame is `ambiguous`.
    pub jump_margin: f64,
}

impl Default for TrackConfig {
    /// Gyro weight 0.7; tracking ±1.5 m and ±4° (the gyro carries the heading well within
    /// that between frames); relocalizing ±10 m and ±45° at 1° (±45°
    /// about the gyro-carried heading once tracked); after 5 misses or 4 σ of GPS
    /// disagreement, jumping from a matching track only for 0.05 more mIoU; a jump over
    /// 1 m confirmed by the next match; velocity kept 0.7 per miss when walking is
    /// unknown; the window near the prediction grows 0.5 m and 3° per miss.
    fn default() -> Self {
        TrackConfig {
            gyro_weight: 0.7,
            track_half_extent_m: 1.5,
            track_yaw_half_range_rad: 4f64.to_radians(),
            reloc_half_extent_m: 10.0,
            reloc_yaw_half_range_rad: 45f64.to_radians(),
            reloc_yaw_half_range_tracked_rad: 45f64.to_radians(),
            yaw_step_rad: 1f64.to_radians(),
            reloc_after_misses: 5,
            gps_gate_sigmas: 4.0,
            velocity_gain: 0.3,
            miss_velocity_keep: 0.7,
            miss_growth_m: 0.5,
            miss_growth_rad: 3f64.to_radians(),
            jump_margin: 0.05,
            jump_m: 1.0,
        }
    }
}

/// What the wearable reports between two frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameInput {
    /// The frame's time, seconds.
    pub stamp_s: f64,
    /// The gyro's yaw change since the previous frame, radians (counter-clockwise).
    pub gyro_yaw_delta_rad: f64,
    /// The latest GPS fix (map frame, metres) and its σ, when one is fresh.
    pub gps: Option<([f64; 2], f64)>,
    /// A compass heading (radians), for the first frame and relocalization.
    pub compass_yaw_rad: Option<f64>,
    /// Whether the user walks (from the accelerometer, [`crate::walking`]): a walker keeps
    /// the velocity through missed frames, a standing user is held still; unknown, the
    /// velocity fades with each frame missed.
    pub walking: Option<bool>,
}

/// One frame's tracked pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackEstimate {
    /// Camera position, map frame, metres.
    pub xy_m: [f64; 2],
    /// Viewing direction, radians.
    pub yaw_rad: f64,
    /// `ok` when this frame's match was sure; `lost` while dead-reckoning past the limit.
    pub status: Status,
    /// Whether this frame searched the wide window.
    pub relocalized: bool,
    /// The match's score (0 when there was none).
    pub score: f64,
    /// Covariance of x (m), y (m) and yaw (rad): the match's when it was used, else the last
    /// good one grown by `miss_growth` for each frame dead-reckoned since.
    pub covariance: Matrix3<f64>,
}

/// How much the covariance grows for each frame dead-reckoned: (30 cm)² in x and y, (3°)²
/// in yaw.
fn miss_growth() -> Matrix3<f64> {
    Matrix3::from_diagonal(&nalgebra::Vector3::new(
        0.09,
        0.09,
        3f64.to_radians().powi(2),
    ))
}

/// The tracking search: when its best pose lies on the window's edge (the prediction fell
/// short, as when the user starts walking), once more around that pose.
fn track_search(
    searcher: &Searcher,
    patch: &BevPatch,
    window: &SearchWindow,
    bev: &BevConfig,
) -> super::BevEstimate {
    let est = localize_bev(searcher, patch, window, bev);
    match est.best.filter(|_| est.on_edge) {
        Some(best) => {
            let moved = SearchWindow {
                center_xy_m: best.xy_m,
                yaw_center_rad: best.yaw_rad,
                ..*window
            };
            localize_bev(searcher, patch, &moved, bev)
        }
        None => est,
    }
}

/// The tracker's state between frames.
#[derive(Debug, Clone, Default)]
pub struct Tracker {
    last: Option<(f64, [f64; 2], f64)>,
    last_covariance: Matrix3<f64>,
    velocity: [f64; 2],
    misses: usize,
    /// Whether any frame has matched `ok` (the heading is then the gyro's to carry).
    ever_ok: bool,
    /// A sure match that jumped from the prediction, not yet confirmed: its time and place.
    jump: Option<(f64, [f64; 2])>,
}

impl Tracker {
    /// A tracker that has seen no frame yet.
    pub fn new() -> Tracker {
        Tracker::default()
    }

    /// Where the last frame put the camera (map frame, metres), once any frame has.
    pub fn last_xy_m(&self) -> Option<[f64; 2]> {
        self.last.map(|l| l.1)
    }

    /// The smoothed walking velocity, map frame, metres per second.
    pub fn velocity_m_s(&self) -> [f64; 2] {
        self.velocity
    }

    /// The relocalization window: around the GPS fix (else the prediction), over the compass
    /// heading's range, or all around until a frame has matched, or about the gyro-carried
    /// heading after.
    fn wide_window(
        &self,
        input: &FrameInput,
        predicted: Option<([f64; 2], f64)>,
        cfg: &TrackConfig,
    ) -> SearchWindow {
        let yaw_half_range_rad = if input.compass_yaw_rad.is_none() && self.ever_ok {
            cfg.reloc_yaw_half_range_tracked_rad
        } else {
            cfg.reloc_yaw_half_range_rad
        };
        SearchWindow {
            center_xy_m: input
                .gps
                .map(|g| g.0)
                .or(predicted.map(|p| p.0))
                .unwrap_or([0.0, 0.0]),
            half_extent_m: cfg.reloc_half_extent_m,
            yaw_center_rad: input
                .compass_yaw_rad
                .or(predicted.map(|p| p.1))
                .unwrap_or(0.0),
            yaw_half_range_rad,
            yaw_step_rad: cfg.yaw_step_rad,
        }
    }

    /// Tracks one frame's `patch`.
    pub fn update(
        &mut self,
        searcher: &Searcher,
        patch: &BevPatch,
        input: &FrameInput,
        cfg: &TrackConfig,
        bev: &BevConfig,
    ) -> TrackEstimate {
        // 1. The prediction: the last pose moved by the smoothed velocity, turned by the gyro
        //    (a pedestrian walks where they face: the velocity turns with the heading).
        let (sin, cos) = input.gyro_yaw_delta_rad.sin_cos();
        let [vx, vy] = self.velocity;
        self.velocity = [cos * vx - sin * vy, sin * vx + cos * vy];
        if input.walking == Some(false) {
            self.velocity = [0.0, 0.0];
        }
        let predicted = self.last.map(|(t, xy, yaw)| {
            let dt = (input.stamp_s - t).max(0.0);
            (
                [xy[0] + self.velocity[0] * dt, xy[1] + self.velocity[1] * dt],
                yaw + input.gyro_yaw_delta_rad,
            )
        });
        // 2. Track near the prediction, or relocalize around the GPS fix.
        let gps_disagrees = match (predicted, input.gps) {
            (Some((xy, _)), Some((fix, sigma))) => {
                ((xy[0] - fix[0]).powi(2) + (xy[1] - fix[1]).powi(2)).sqrt()
                    > cfg.gps_gate_sigmas * sigma
            }
            _ => false,
        };
        let relocalize =
            predicted.is_none() || self.misses >= cfg.reloc_after_misses || gps_disagrees;
        // Near the prediction, in a window that grows with each frame missed.
        let misses = self.misses as f64;
        let near_window = predicted.map(|(xy, yaw)| SearchWindow {
            center_xy_m: xy,
            half_extent_m: (cfg.track_half_extent_m + cfg.miss_growth_m * misses)
                .min(cfg.reloc_half_extent_m),
            yaw_center_rad: yaw,
            yaw_half_range_rad: (cfg.track_yaw_half_range_rad + cfg.miss_growth_rad * misses)
                .min(cfg.reloc_yaw_half_range_tracked_rad),
            yaw_step_rad: cfg.yaw_step_rad,
        });
        let near = near_window.map(|w| track_search(searcher, patch, &w, bev));
        let (est, near_prediction) = match near {
            Some(near) if !relocalize => (near, true),
            _ => {
                let wide = localize_bev(
                    searcher,
                    patch,
                    &self.wide_window(input, predicted, cfg),
                    bev,
                );
                // A wide window around a GPS outlier can leave the truth outside it: its pose
                // replaces a sure one near the prediction only when it scores clearly higher.
                match near {
                    Some(mut near)
                        if near.status == Status::Ok
                            && wide.score < near.score + cfg.jump_margin =>
                    {
                        let apart = (wide.xy_m[0] - near.xy_m[0])
                            .hypot(wide.xy_m[1] - near.xy_m[1])
                            > bev.separation.0
                            || angle_diff(wide.yaw_rad, near.yaw_rad).abs() > bev.separation.1;
                        if apart && wide.score > near.score - cfg.jump_margin {
                            near.status = Status::Ambiguous;
                        }
                        (near, true)
                    }
                    _ => (wide, false),
                }
            }
        };
        // 3. A sure match far from the prediction is a jump: `ok` only once a match within
        //     a second agrees with it (one frame's occluded patch can match well elsewhere).
        let mut unconfirmed = false;
        if let (Status::Ok, Some((p_xy, _))) = (est.status, predicted) {
            let far = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]) > cfg.jump_m;
            let confirmed = self
                .jump
                .is_some_and(|(t, xy)| input.stamp_s - t <= 1.0 && !far(xy, est.xy_m));
            self.jump = None;
            if far(est.xy_m, p_xy) && !confirmed {
                self.jump = Some((input.stamp_s, est.xy_m));
                unconfirmed = true;
            }
        }
        // 4. Fuse: the matched position; the gyro's yaw blended with the matched one. A miss
        //    that makes `reloc_after_misses` in a row is `lost`.
        let missed = |s: Status| {
            if self.misses + 1 >= cfg.reloc_after_misses {
                Status::Lost
            } else {
                s
            }
        };
        let (xy, yaw, status) = match (est.status, predicted) {
            (Status::Ok, Some((_, p_yaw))) if near_prediction => {
                let d = angle_diff(est.yaw_rad, p_yaw);
                (est.xy_m, p_yaw + (1.0 - cfg.gyro_weight) * d, Status::Ok)
            }
            (Status::Ok, _) => (est.xy_m, est.yaw_rad, Status::Ok),
            (s, Some((p_xy, p_yaw))) => (p_xy, p_yaw, missed(s)),
            (s, None) => (est.xy_m, est.yaw_rad, s),
        };
        // An unconfirmed jump is followed (the next frame searches around it and confirms it
        // or moves on) but counts as a miss.
        let status = if unconfirmed && status == Status::Ok {
            missed(Status::Ambiguous)
        } else {
            status
        };
        if status == Status::Ok {
            // The velocity from two matches in a row near the prediction only: a jump out of
            // dead reckoning is a correction, not a walk.
            let consecutive = self.misses == 0 && near_prediction;
            if let Some((t, last_xy, _)) = self.last.filter(|_| consecutive) {
                let dt = input.stamp_s - t;
                if dt > 1e-6 {
                    let g = cfg.velocity_gain;
                    for k in 0..2 {
                        let v = (xy[k] - last_xy[k]) / dt;
                        self.velocity[k] = (1.0 - g) * self.velocity[k] + g * v;
                    }
                }
            }
            self.misses = 0;
            self.ever_ok = true;
        } else {
            self.misses += 1;
            if input.walking.is_none() {
                self.velocity = self.velocity.map(|v| v * cfg.miss_velocity_keep);
            }
        }
        if status == Status::Ok || self.last.is_some() {
            self.last = Some((input.stamp_s, xy, yaw));
        }
        let covariance = if status == Status::Ok {
            est.covariance
        } else if self.last_covariance == Matrix3::zeros() {
            // Never matched yet: the failed match's own spread.
            est.covariance + miss_growth() * self.misses as f64
        } else {
            self.last_covariance + miss_growth() * self.misses as f64
        };
        if status == Status::Ok {
            self.last_covariance = est.covariance;
        }
        TrackEstimate {
            xy_m: xy,
            yaw_rad: angle_diff(yaw, 0.0),
            status,
            relocalized: relocalize,
            score: est.score,
            covariance,
        }
    }
}
