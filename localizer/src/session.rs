//! One pose per frame from a session's sensor events, as they come: the [`Localizer`].
//!
//! Per event: the camera's intrinsics and its extrinsics to the IMU are kept; IMU samples
//! drive an attitude filter (the gyro turns the estimate of "up", the accelerometer pulls it
//! back, time constant `attitude_tau_s`), integrate the yaw turned about "up" and tell
//! walking from standing ([`WalkingDetector`]); GPS fixes
//! are kept in the map frame; a segmentation image is paired with the depth image of the
//! nearest stamp. Each pair becomes a bird's-eye patch levelled by the filter's pitch and roll
//! and is tracked ([`Tracker`]): until a frame has matched, relocalization searches around
//! the GPS fix over all headings (no compass is assumed); after, within ±45° of the heading
//! the gyro carried through the misses. Frames are matched at most every
//! `match_interval_s`; those between are carried from the last match by the walking velocity
//! and the gyro's turn.

use std::collections::VecDeque;
use std::time::Instant;

use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use priormap_formats::camera::Camera;
use priormap_formats::georef::{Georef, Wgs84};
use priormap_formats::session::{DepthImage, Event, LabelImage, Payload};

use priormap_formats::map::Map;
use priormap_formats::FormatError;

use crate::bev::patch::{BevPatch, PatchConfig};
use crate::bev::track::{FrameInput, TrackConfig, Tracker};
use crate::bev::BevConfig;
use crate::estimate::{map_from_camera, Status};
use crate::region::MapRegion;
use crate::walking::WalkingDetector;

/// How the localizer runs, with units in the names.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizerConfig {
    /// The camera's height above the ground, metres.
    pub camera_height_m: f64,
    /// Depth beyond this is not used, metres.
    pub max_depth_m: f32,
    /// Largest stamp difference between a segmentation and its depth image, seconds.
    pub max_depth_lag_s: f64,
    /// A GPS fix older than this is not used, seconds.
    pub max_gps_age_s: f64,
    /// Time constant of the attitude filter's pull toward the accelerometer, seconds.
    pub attitude_tau_s: f64,
    /// Tracking.
    pub track: TrackConfig,
    /// Bird's-eye estimates.
    pub bev: BevConfig,
    /// Bird's-eye patches.
    pub patch: PatchConfig,
    /// Half the side of the square of map held around the user, metres.
    pub region_half_m: f64,
    /// A new square is loaded when the user comes this near the held one's edge, metres
    /// (at least the relocalization window plus the patch's range, so a search never runs
    /// off it).
    pub region_margin_m: f64,
    /// Frames are matched against the map at most this often, seconds; a frame sooner after
    /// the last matched one is carried from it by the walking velocity and the gyro's turn
    /// (method `imu`), so a 15 fps camera costs no more than a 5 fps one. 0 matches every
    /// frame.
    pub match_interval_s: f64,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        LocalizerConfig {
            camera_height_m: 1.6,
            max_depth_m: 20.0,
            max_depth_lag_s: 0.05,
            max_gps_age_s: 1.5,
            attitude_tau_s: 1.0,
            track: TrackConfig {
                reloc_yaw_half_range_rad: std::f64::consts::PI,
                ..TrackConfig::default()
            },
            bev: BevConfig::default(),
            patch: PatchConfig::default(),
            region_half_m: 60.0,
            region_margin_m: 35.0,
            match_interval_s: 0.18,
        }
    }
}

/// One frame's estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseEstimate {
    /// The segmentation image's stamp, nanoseconds.
    pub stamp_ns: i64,
    /// The camera pose (optical frame) in the map frame.
    pub map_from_camera: Isometry3<f64>,
    /// The camera's position in WGS84 (when the map is georeferenced).
    pub wgs84: Option<Wgs84>,
    /// Heading, radians counter-clockwise from the map's +x.
    pub yaw_rad: f64,
    /// Covariance of x (m), y (m) and yaw (rad).
    pub covariance: nalgebra::Matrix3<f64>,
    /// Which method made it: `bev` (matched), or `imu` (carried from the last match by the
    /// walking velocity and the gyro, between matches).
    pub method: &'static str,
    /// `ok`, `ambiguous`, `no_signal` or `lost`.
    pub status: Status,
    /// Whether this frame searched the wide window around GPS.
    pub relocalized: bool,
    /// The match's score.
    pub score: f64,
    /// Time from the frame's arrival to its estimate, milliseconds.
    pub latency_ms: f64,
}

/// Frames as they come, one estimate each (see the module text).
pub struct Localizer<'a> {
    /// The map on disk, when regions are loaded from it as the user moves.
    map: Option<&'a Map>,
    region: Option<MapRegion>,
    regions_loaded: usize,
    georef: Option<Georef>,
    cfg: LocalizerConfig,
    camera: Option<Camera>,
    imu_from_camera: UnitQuaternion<f64>,
    up_in_imu: Option<Vector3<f64>>,
    last_imu_ns: Option<i64>,
    yaw_since_frame_rad: f64,
    walking: WalkingDetector,
    gps: Option<(i64, [f64; 2], f64)>,
    depths: VecDeque<DepthImage>,
    pending: Option<LabelImage>,
    tracker: Tracker,
    /// The last matched frame's stamp and estimate, for the frames carried from it.
    last_match: Option<(i64, PoseEstimate)>,
}

impl<'a> Localizer<'a> {
    /// A localizer over a map on disk: it holds the square of `cfg.region_half_m` around the
    /// user (first around the first GPS fix, or the map's centre when there is none) and
    /// loads the next square when the user nears its edge.
    pub fn new(map: &'a Map, cfg: LocalizerConfig) -> Localizer<'a> {
        let mut l = Localizer::over(None, map.manifest().georef, cfg);
        l.map = Some(map);
        l
    }

    /// A localizer over one region held in memory, never reloaded.
    pub fn with_region(
        region: MapRegion,
        georef: Option<Georef>,
        cfg: LocalizerConfig,
    ) -> Localizer<'a> {
        Localizer::over(Some(region), georef, cfg)
    }

    fn over(region: Option<MapRegion>, georef: Option<Georef>, cfg: LocalizerConfig) -> Self {
        Localizer {
            map: None,
            region,
            regions_loaded: 0,
            georef,
            cfg,
            camera: None,
            imu_from_camera: UnitQuaternion::identity(),
            up_in_imu: None,
            last_imu_ns: None,
            yaw_since_frame_rad: 0.0,
            walking: WalkingDetector::default(),
            gps: None,
            depths: VecDeque::new(),
            pending: None,
            tracker: Tracker::new(),
            last_match: None,
        }
    }

    /// Regions loaded from the map so far.
    pub fn regions_loaded(&self) -> usize {
        self.regions_loaded
    }

    /// Holds a region that serves a user at `anchor` (or, with none known, at the map's
    /// centre); loads it when the one held does not. The old region is dropped first, so
    /// at most one is held.
    fn ensure_region(&mut self, anchor: Option<[f64; 2]>) -> Result<(), FormatError> {
        let Some(map) = self.map else {
            return Ok(());
        };
        let centre = anchor.unwrap_or_else(|| {
            let b = map.manifest().bounds();
            [0.5 * (b.min[0] + b.max[0]), 0.5 * (b.min[1] + b.max[1])]
        });
        if self
            .region
            .as_ref()
            .is_some_and(|r| r.covers(centre, self.cfg.region_margin_m))
        {
            return Ok(());
        }
        self.region = None;
        self.region = Some(MapRegion::load(
            map,
            centre,
            self.cfg.region_half_m,
            self.cfg.patch.cell_m,
            self.cfg.patch.max_height_m,
        )?);
        self.regions_loaded += 1;
        Ok(())
    }

    /// Takes one event; returns an estimate when it completes a frame. Fails only when a
    /// region of the map cannot be read.
    pub fn push(&mut self, event: &Event) -> Result<Option<PoseEstimate>, FormatError> {
        match &event.payload {
            Payload::CameraInfo(c) => self.camera = Some(Camera::from_camera_info(c)),
            Payload::StaticTransforms(t) => {
                if let Some(t) = t.iter().find(|t| t.child_frame_id.contains("optical")) {
                    let [x, y, z, w] = t.rotation_xyzw;
                    self.imu_from_camera =
                        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
                }
            }
            Payload::Imu(m) => self.imu(m),
            Payload::Gps(fix) => {
                // A negative status is no fix.
                if let Some(g) = self.georef.filter(|_| fix.status >= 0) {
                    let enu = g.to_enu(Wgs84 {
                        lat_deg: fix.latitude_deg,
                        lon_deg: fix.longitude_deg,
                        height_m: fix.altitude_m,
                    });
                    let sigma = fix.position_covariance[0].max(0.01).sqrt();
                    self.gps = Some((fix.header.stamp_ns, [enu[0], enu[1]], sigma));
                }
            }
            Payload::Depth(d) => {
                self.depths.push_back(d.clone());
                while self.depths.len() > 8 {
                    self.depths.pop_front();
                }
                if let Some(seg) = self.pending.take() {
                    return self.frame(seg);
                }
            }
            Payload::Segmentation(s) => return self.frame(s.clone()),
            Payload::GroundTruth(_) => {}
        }
        Ok(None)
    }

    /// The attitude filter and the yaw integral.
    fn imu(&mut self, m: &priormap_formats::ros2::Imu) {
        let accel = Vector3::from(m.linear_acceleration);
        let omega = Vector3::from(m.angular_velocity);
        let dt = self.last_imu_ns.map_or(0.0, |t| {
            ((m.header.stamp_ns - t) as f64 * 1e-9).clamp(0.0, 0.1)
        });
        self.last_imu_ns = Some(m.header.stamp_ns);
        self.walking
            .push(m.header.stamp_ns as f64 * 1e-9, m.linear_acceleration);
        let measured = accel.try_normalize(1e-6);
        let up = match (self.up_in_imu, measured) {
            (None, Some(a)) => a,
            (None, None) => return,
            (Some(up), a) => {
                // The body turned by ω dt: "up", fixed in the world, turns back by it.
                let turned = UnitQuaternion::from_scaled_axis(-omega * dt) * up;
                let alpha = (dt / self.cfg.attitude_tau_s).min(1.0);
                a.map_or(turned, |a| (turned * (1.0 - alpha) + a * alpha).normalize())
            }
        };
        self.up_in_imu = Some(up);
        self.yaw_since_frame_rad += omega.dot(&up) * dt;
    }

    /// One segmentation image with its depth: a patch, tracked.
    fn frame(&mut self, seg: LabelImage) -> Result<Option<PoseEstimate>, FormatError> {
        let arrived = Instant::now();
        let lag_ns = (self.cfg.max_depth_lag_s * 1e9) as i64;
        let Some(depth) = self
            .depths
            .iter()
            .filter(|d| (d.stamp_ns - seg.stamp_ns).abs() <= lag_ns)
            .min_by_key(|d| (d.stamp_ns - seg.stamp_ns).abs())
        else {
            // Its depth may still come.
            self.pending = Some(seg);
            return Ok(None);
        };
        let (Some(camera), Some(up_imu)) = (self.camera, self.up_in_imu) else {
            return Ok(None);
        };
        // Soon after a match: carried from it, not matched.
        let interval_ns = (self.cfg.match_interval_s * 1e9) as i64;
        if let Some((t, last)) = &self.last_match {
            let since_ns = seg.stamp_ns - t;
            if (0..interval_ns).contains(&since_ns) {
                return Ok(Some(self.carried(last, seg.stamp_ns, arrived)));
            }
        }
        if (camera.width, camera.height) != (seg.width, seg.height)
            || depth.depth_m.len() != seg.class.len()
        {
            return Ok(None);
        }
        // Pitch and roll from "up" seen in the camera frame.
        let up = self.imu_from_camera.inverse() * up_imu;
        let pitch = (-up.z).clamp(-1.0, 1.0).asin();
        let roll = (-up.x).atan2(-up.y);
        let depth_m: Vec<f32> = depth
            .depth_m
            .iter()
            .map(|&d| {
                if d.is_finite() && d <= self.cfg.max_depth_m {
                    d
                } else {
                    f32::INFINITY
                }
            })
            .collect();
        let cfg = &self.cfg;
        let patch = BevPatch::from_frame(
            &seg.class,
            &depth_m,
            &camera,
            pitch,
            roll,
            cfg.camera_height_m,
            &cfg.patch,
        );
        let gps = self
            .gps
            .filter(|(t, _, _)| ((seg.stamp_ns - t) as f64 * 1e-9).abs() <= cfg.max_gps_age_s)
            .map(|(_, xy, sigma)| (xy, sigma));
        // The map around the user: where tracking last put them, else (or when that is
        // farther from the fix than the tracker's GPS gate, so it will relocalize there)
        // where GPS says.
        let anchor = match (self.tracker.last_xy_m(), gps) {
            (Some(last), Some((fix, sigma)))
                if (last[0] - fix[0]).hypot(last[1] - fix[1])
                    > cfg.track.gps_gate_sigmas * sigma =>
            {
                Some(fix)
            }
            (last, gps) => last.or(gps.map(|g| g.0)),
        };
        self.ensure_region(anchor)?;
        let Some(region) = self.region.as_ref() else {
            return Ok(None);
        };
        let cfg = &self.cfg;
        let input = FrameInput {
            stamp_s: seg.stamp_ns as f64 * 1e-9,
            gyro_yaw_delta_rad: std::mem::take(&mut self.yaw_since_frame_rad),
            gps,
            compass_yaw_rad: None,
            walking: self.walking.walking(),
        };
        let est = self
            .tracker
            .update(&region.searcher, &patch, &input, &cfg.track, &cfg.bev);
        let z = region.ground.height_at(est.xy_m).unwrap_or(0.0) + cfg.camera_height_m;
        let position = Vector3::new(est.xy_m[0], est.xy_m[1], z);
        let pose = map_from_camera(&position, est.yaw_rad, pitch, roll);
        let estimate = PoseEstimate {
            stamp_ns: seg.stamp_ns,
            map_from_camera: pose,
            wgs84: self
                .georef
                .map(|g| g.to_wgs84([position.x, position.y, position.z])),
            yaw_rad: est.yaw_rad,
            covariance: est.covariance,
            method: "bev",
            status: est.status,
            relocalized: est.relocalized,
            score: est.score,
            latency_ms: arrived.elapsed().as_secs_f64() * 1e3,
        };
        self.last_match = Some((seg.stamp_ns, estimate.clone()));
        Ok(Some(estimate))
    }

    /// A frame between matches: the last match moved by the tracker's walking velocity and
    /// turned by the gyro's yaw since (the turn keeps accumulating for the next match).
    fn carried(&self, last: &PoseEstimate, stamp_ns: i64, arrived: Instant) -> PoseEstimate {
        let dt_s = (stamp_ns - last.stamp_ns) as f64 * 1e-9;
        let v = self.tracker.velocity_m_s();
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.yaw_since_frame_rad);
        let mut pose = last.map_from_camera;
        pose.translation.vector += Vector3::new(v[0] * dt_s, v[1] * dt_s, 0.0);
        pose.rotation = turn * pose.rotation;
        let p = pose.translation.vector;
        PoseEstimate {
            stamp_ns,
            map_from_camera: pose,
            wgs84: self.georef.map(|g| g.to_wgs84([p.x, p.y, p.z])),
            yaw_rad: crate::estimate::angle_diff(last.yaw_rad + self.yaw_since_frame_rad, 0.0),
            method: "imu",
            relocalized: false,
            latency_ms: arrived.elapsed().as_secs_f64() * 1e3,
            ..last.clone()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::yaw_pitch_roll;

    /// The pitch and roll the frame step reads from "up" in the camera frame are those of the
    /// pose that made it.
    #[test]
    fn pitch_and_roll_follow_from_up() {
        for (pitch_deg, roll_deg) in [(10.0, 0.0), (15.0, 5.0), (-5.0, -8.0), (30.0, 12.0)] {
            let (p, r) = (f64::to_radians(pitch_deg), f64::to_radians(roll_deg));
            let pose = map_from_camera(&Vector3::zeros(), 0.7, p, r);
            let up = pose.rotation.inverse() * Vector3::z();
            let pitch = (-up.z).clamp(-1.0, 1.0).asin();
            let roll = (-up.x).atan2(-up.y);
            let (_, p2, r2) = yaw_pitch_roll(&pose);
            assert!(
                (pitch - p).abs() < 1e-9 && (p2 - p).abs() < 1e-9,
                "{pitch_deg}"
            );
            assert!(
                (roll - r).abs() < 1e-9 && (r2 - r).abs() < 1e-9,
                "{roll_deg}: {roll} vs {r}"
            );
        }
    }
}
