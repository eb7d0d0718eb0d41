//! The wearable session: a pedestrian with a head-mounted RGB-D camera, an IMU and a GPS waits
//! at a crosswalk's start plate, turns to face it, crosses, and turns to the next. Written as
//! a ROS 2 rosbag2 MCAP (CDR), with the true camera pose on `/ground_truth/pose`.
//!
//! Topics (realsense2_camera names where the camera publishes them):
//!
//! | topic | type | content |
//! |---|---|---|
//! | `/camera/camera/color/image_raw` | sensor_msgs/msg/Image `rgb8` | flat-shaded colour by class |
//! | `/camera/camera/color/camera_info` | sensor_msgs/msg/CameraInfo | D435i-like intrinsics |
//! | `/camera/camera/aligned_depth_to_color/image_raw` | sensor_msgs/msg/Image `16UC1` | depth, mm (0 = none) |
//! | `/camera/camera/aligned_depth_to_color/camera_info` | sensor_msgs/msg/CameraInfo | same intrinsics |
//! | `/segmentation/labels` | sensor_msgs/msg/Image `mono8` | the onboard network's labels, priormap class ids |
//! | `/camera/camera/imu` | sensor_msgs/msg/Imu | 200 Hz gyro + accelerometer (gravity included) |
//! | `/gps/fix` | sensor_msgs/msg/NavSatFix | 1 Hz, a few metres off with a wandering bias |
//! | `/tf_static` | tf2_msgs/msg/TFMessage | `camera_imu_frame` → `camera_color_optical_frame` |
//! | `/ground_truth/pose` | geometry_msgs/msg/PoseStamped | `map_from_camera` (optical frame) per image |

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use super::gauss;
use anyhow::{Context, Result};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use priormap_formats::ros2::{
    self, CameraInfo, Header, Image, Imu, NavSatFix, PoseStamped, TransformStamped,
};
use priormap_formats::ClassId;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::camera::{body_from_camera, render, Intrinsics, Rendering, D435I_848X480};
use super::layout::{Material, Object};
use super::lidar::{crossing_loop, EPOCH_NS};
use super::mesh::TriMesh;
use super::scene::Scene;
use super::walk::{Leg, Walk};

/// How a session is recorded.
#[derive(Debug, Clone)]
pub struct SessionConfig {
    /// Length, seconds.
    pub duration_s: f64,
    /// Camera frames per second.
    pub fps: f64,
    /// Share of pixels the simulated network gets wrong (0..0.5).
    pub seg_error_rate: f64,
    /// Seed of every random choice.
    pub seed: u64,
    /// Pedestrians walking around the user (not in the map).
    pub pedestrians: usize,
    /// Cars driving through (not in the map).
    pub cars: usize,
    /// Depth beyond this is reported as none, metres.
    pub depth_max_m: f64,
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            duration_s: 30.0,
            fps: 15.0,
            seg_error_rate: 0.1,
            seed: 1,
            pedestrians: 3,
            cars: 2,
            depth_max_m: 20.0,
        }
    }
}

/// Gyro white noise (one sigma per sample), rad/s.
pub const GYRO_NOISE_RAD_S: f64 = 0.0015;
/// Accelerometer white noise (one sigma per sample), m/s².
pub const ACCEL_NOISE_M_S2: f64 = 0.02;

/// IMU rate, Hz.
pub const IMU_HZ: f64 = 200.0;
/// Height of the camera above the ground, metres.
pub const CAMERA_HEIGHT_M: f64 = 1.6;
/// Downward pitch of the head-mounted camera, degrees.
pub const CAMERA_PITCH_DEG: f64 = 15.0;

/// The pedestrian's walk: for each crossing of the loop, approach the start plate, stand
/// facing the crossing (waiting for the signal), cross, and turn to the next; the loop
/// repeated until it lasts `duration_s`.
pub fn pedestrian_walk(scene: &Scene, duration_s: f64) -> Walk {
    let one = pedestrian_loop_legs(scene);
    let lap_s = pedestrian_walk_of(scene, &one).duration_s();
    let laps = if lap_s > 0.0 {
        ((duration_s + 10.0) / lap_s).ceil().max(1.0) as usize
    } else {
        1
    };
    let legs: Vec<Leg> = (0..laps).flat_map(|_| one.iter().copied()).collect();
    pedestrian_walk_of(scene, &legs)
}

/// How long one loop of [`pedestrian_walk`] lasts, seconds (its first lap).
pub fn pedestrian_lap_s(scene: &Scene) -> f64 {
    pedestrian_walk_of(scene, &pedestrian_loop_legs(scene)).duration_s()
}

/// The walk along `legs` from the first crossing's start, facing +y.
fn pedestrian_walk_of(scene: &Scene, legs: &[Leg]) -> Walk {
    let start = crossing_loop(scene).first().map_or([0.0, 0.0], |c| c.0);
    Walk::new(
        [start[0], start[1], std::f64::consts::FRAC_PI_2],
        legs,
        1.25,
        CAMERA_HEIGHT_M,
        0.4,
    )
}

/// The legs of one loop of the pedestrian's walk.
fn pedestrian_loop_legs(scene: &Scene) -> Vec<Leg> {
    let hw = scene.plan.half_road_m;
    // Stand on the start plate (its middle), facing the crossing.
    let stand = hw + scene.params.tactile_plate_depth_m / 2.0;
    let mut legs = Vec::new();
    for (from, to) in crossing_loop(scene) {
        let dir = [
            (to[0] - from[0]).signum() * ((to[0] - from[0]).abs() > 1e-9) as i32 as f64,
            (to[1] - from[1]).signum() * ((to[1] - from[1]).abs() > 1e-9) as i32 as f64,
        ];
        let yaw = dir[1].atan2(dir[0]);
        let at_plate = [
            if dir[0] != 0.0 {
                -dir[0] * stand
            } else {
                from[0]
            },
            if dir[1] != 0.0 {
                -dir[1] * stand
            } else {
                from[1]
            },
        ];
        let beyond = [
            if dir[0] != 0.0 { dir[0] * stand } else { to[0] },
            if dir[1] != 0.0 { dir[1] * stand } else { to[1] },
        ];
        legs.push(Leg::To(from));
        legs.push(Leg::To(at_plate));
        legs.push(Leg::Wait {
            face_yaw_rad: yaw,
            duration_s: 4.0,
        });
        legs.push(Leg::To(beyond));
        legs.push(Leg::To(to));
        let c = hw + scene.params.sidewalk_width_m / 2.0;
        legs.push(Leg::To([to[0].signum() * c, to[1].signum() * c]));
    }
    legs
}

/// The dynamic occluders at time `t_s`: pedestrians on the sidewalks and cars on the road.
pub fn occluders(scene: &Scene, cfg: &SessionConfig, t_s: f64) -> TriMesh {
    let mut mesh = TriMesh::default();
    let hw = scene.plan.half_road_m;
    let e = scene.params.extent_m;
    let z = scene.params.curb_height_m;
    let c = hw + scene.params.sidewalk_width_m * 0.35;
    for k in 0..cfg.pedestrians {
        // Each walks up and down one sidewalk near the corner at 1.1 m/s.
        let phase = (t_s * 1.1 + 7.0 * k as f64) % 30.0;
        let u = if phase < 15.0 { phase } else { 30.0 - phase };
        let (sx, sy) = [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)][k % 4];
        let along = hw + 2.0 + u;
        let (x, y) = if k % 2 == 0 {
            (sx * along, sy * c)
        } else {
            (sx * c, sy * along)
        };
        mesh.object(&Object::cylinder(
            [x, y, z],
            0.25,
            1.7,
            ClassId::PERSON,
            Material::Cloth,
        ));
    }
    let lane = scene.params.road_width_m / (2 * scene.params.lanes_per_direction) as f64;
    for k in 0..cfg.cars {
        let dir = if k % 2 == 0 { 1.0 } else { -1.0 };
        let y = -dir * (hw - lane * 0.5);
        let x = ((t_s * 8.0 + 37.0 * k as f64) % (2.0 * e + 20.0) - e - 10.0) * dir;
        mesh.object(&Object::cuboid(
            [x - 2.2, y - 0.9, 0.15],
            [x + 2.2, y + 0.9, 1.55],
            ClassId::CAR,
            Material::CarPaint,
        ));
    }
    mesh
}

/// The network's mistakes: boundary erosion, missed thin classes, blobs of a wrong class.
pub fn add_segmentation_errors(
    labels: &mut [u8],
    width: usize,
    height: usize,
    rate: f64,
    rng: &mut ChaCha8Rng,
) {
    if rate <= 0.0 {
        return;
    }
    // Boundary erosion: pixels at class edges become unlabeled.
    let original = labels.to_vec();
    let p_edge = (3.0 * rate).min(1.0);
    for y in 1..height - 1 {
        for x in 1..width - 1 {
            let i = y * width + x;
            let c = original[i];
            if (original[i - 1] != c
                || original[i + 1] != c
                || original[i - width] != c
                || original[i + width] != c)
                && rng.random_bool(p_edge)
            {
                labels[i] = 0;
            }
        }
    }
    // Thin classes missed: poles, signs and signal heads take the class left of them.
    if rng.random_bool((2.0 * rate).min(1.0)) {
        let thin = |c: u8| {
            c == ClassId::POLE.0 || c == ClassId::TRAFFIC_SIGN.0 || c == ClassId::TRAFFIC_SIGNAL.0
        };
        for y in 0..height {
            let mut left = 0u8;
            for x in 0..width {
                let i = y * width + x;
                if thin(labels[i]) {
                    labels[i] = left;
                } else {
                    left = labels[i];
                }
            }
        }
    }
    // Blobs of a wrong class, covering about `rate` of the image in all.
    let wrong = [
        ClassId::ROAD,
        ClassId::SIDEWALK,
        ClassId::CROSSWALK,
        ClassId::BUILDING,
        ClassId::VEGETATION,
        ClassId::TERRAIN,
    ];
    let mut covered = 0.0;
    let target = rate * 0.6 * (width * height) as f64;
    while covered < target {
        let (cx, cy) = (
            rng.random_range(0..width) as f64,
            rng.random_range(0..height) as f64,
        );
        let (rx, ry) = (rng.random_range(6.0..40.0), rng.random_range(4.0..25.0));
        let class = wrong[rng.random_range(0..wrong.len())];
        for y in (cy - ry).max(0.0) as usize..((cy + ry) as usize).min(height) {
            for x in (cx - rx).max(0.0) as usize..((cx + rx) as usize).min(width) {
                let (dx, dy) = ((x as f64 - cx) / rx, (y as f64 - cy) / ry);
                if dx * dx + dy * dy <= 1.0 && labels[y * width + x] != 0 {
                    labels[y * width + x] = class.0;
                }
            }
        }
        covered += std::f64::consts::PI * rx * ry;
    }
}

/// What `record_session` wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSummary {
    /// Camera frames.
    pub frames: usize,
    /// IMU samples.
    pub imu: usize,
    /// GPS fixes.
    pub gps: usize,
    /// Duration, seconds.
    pub duration_s: f64,
}

struct Frame {
    stamp_ns: i64,
    map_from_camera: Isometry3<f64>,
    colour: Vec<u8>,
    depth_mm: Vec<u8>,
    labels: Vec<u8>,
}

fn quat_xyzw(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.i, q.j, q.k, q.w]
}

/// The true camera pose at `t_s` on `walk`.
pub fn camera_pose(scene: &Scene, walk: &Walk, t_s: f64) -> Isometry3<f64> {
    let (gx, gy, _, _) = walk.ground_at(t_s);
    walk.pose_at(t_s, scene.plan.surface_at(gx, gy).z_m)
        * body_from_camera(CAMERA_PITCH_DEG.to_radians(), [0.05, 0.0, 0.0])
}

fn render_frame(
    scene: &Scene,
    cfg: &SessionConfig,
    walk: &Walk,
    k: &Intrinsics,
    index: usize,
) -> Frame {
    let t = index as f64 / cfg.fps;
    let mut rng = ChaCha8Rng::seed_from_u64(
        cfg.seed
            .wrapping_mul(0x2545_f491_4f6c_dd1d)
            .wrapping_add(index as u64),
    );
    let SegmentedFrame {
        map_from_camera,
        rendering: r,
        labels,
    } = segmented_frame(scene, cfg, walk, k, t, &mut rng);
    let mut depth_mm = Vec::with_capacity(r.depth_m.len() * 2);
    for &d in &r.depth_m {
        let d = d as f64;
        let keep = d.is_finite() && d <= cfg.depth_max_m && !rng.random_bool(0.02);
        let noisy = d + 0.0015 * d * d * gauss(&mut rng);
        let mm = if keep {
            (noisy * 1000.0).round().clamp(1.0, 65535.0) as u16
        } else {
            0
        };
        depth_mm.extend_from_slice(&mm.to_le_bytes());
    }
    let mut colour = Vec::with_capacity(r.class.len() * 3);
    for (c, s) in r.class.iter().zip(&r.shade) {
        let rgb = if *c == 0 {
            [135, 190, 235]
        } else {
            ClassId(*c)
                .info()
                .map_or([0, 0, 0], |i| i.rgb)
                .map(|v| (v as f32 * s) as u8)
        };
        colour.extend_from_slice(&rgb);
    }
    Frame {
        stamp_ns: EPOCH_NS + (t * 1e9).round() as i64,
        map_from_camera,
        colour,
        depth_mm,
        labels,
    }
}

/// One camera frame as the wearable's network sees it.
pub struct SegmentedFrame {
    /// The true camera pose (optical frame).
    pub map_from_camera: Isometry3<f64>,
    /// The true rendering (class, depth, shade), occluders included.
    pub rendering: Rendering,
    /// The segmentation: the true classes with the network's mistakes.
    pub labels: Vec<u8>,
}

/// Renders the camera at `t_s` on `walk`, pedestrians and cars included, and segments it with
/// `cfg.seg_error_rate` of mistakes drawn from `rng`.
pub fn segmented_frame(
    scene: &Scene,
    cfg: &SessionConfig,
    walk: &Walk,
    k: &Intrinsics,
    t_s: f64,
    rng: &mut ChaCha8Rng,
) -> SegmentedFrame {
    let map_from_camera = camera_pose(scene, walk, t_s);
    let dynamic = occluders(scene, cfg, t_s);
    let rendering = render(&[&scene.mesh, &dynamic], &map_from_camera, k, 60.0);
    let mut labels = rendering.class.clone();
    add_segmentation_errors(
        &mut labels,
        k.width as usize,
        k.height as usize,
        cfg.seg_error_rate,
        rng,
    );
    SegmentedFrame {
        map_from_camera,
        rendering,
        labels,
    }
}

struct Channels {
    ids: BTreeMap<&'static str, u16>,
    seq: u32,
}

/// Records a session in `scene` to the MCAP file `out` (atomically). `on_frame(done, total)`
/// reports progress.
pub fn record_session(
    scene: &Scene,
    cfg: &SessionConfig,
    out: &Path,
    on_frame: &mut dyn FnMut(usize, usize),
) -> Result<SessionSummary> {
    let k = D435I_848X480;
    let walk = pedestrian_walk(scene, cfg.duration_s);
    let frames = (cfg.duration_s * cfg.fps).floor() as usize;
    let tmp = priormap_formats::fsutil::temp_path_beside(out);
    let file =
        std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let result = (|| -> Result<SessionSummary> {
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .library("priormap simulate")
            .compression(Some(mcap::Compression::Zstd))
            .compression_threads(0)
            .create(BufWriter::new(file))?;
        let topics: [(&str, &str); 9] = [
            ("/camera/camera/color/image_raw", "sensor_msgs/msg/Image"),
            (
                "/camera/camera/color/camera_info",
                "sensor_msgs/msg/CameraInfo",
            ),
            (
                "/camera/camera/aligned_depth_to_color/image_raw",
                "sensor_msgs/msg/Image",
            ),
            (
                "/camera/camera/aligned_depth_to_color/camera_info",
                "sensor_msgs/msg/CameraInfo",
            ),
            ("/segmentation/labels", "sensor_msgs/msg/Image"),
            ("/camera/camera/imu", "sensor_msgs/msg/Imu"),
            ("/gps/fix", "sensor_msgs/msg/NavSatFix"),
            ("/tf_static", "tf2_msgs/msg/TFMessage"),
            ("/ground_truth/pose", "geometry_msgs/msg/PoseStamped"),
        ];
        let mut ch = Channels {
            ids: BTreeMap::new(),
            seq: 0,
        };
        for (topic, ty) in topics {
            let schema = ros2::schema_text(ty).context("schema")?;
            let sid = w.add_schema(ty, ros2::SCHEMA_ENCODING, schema.as_bytes())?;
            let mut meta = BTreeMap::new();
            let qos = if topic == "/tf_static" {
                "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
            } else {
                "- history: 1\n  depth: 10\n  reliability: 1\n  durability: 2\n"
            };
            meta.insert("offered_qos_profiles".to_string(), qos.to_string());
            ch.ids.insert(
                topic,
                w.add_channel(sid, topic, ros2::MESSAGE_ENCODING, &meta)?,
            );
        }
        let put = |w: &mut mcap::Writer<BufWriter<std::fs::File>>,
                   ch: &mut Channels,
                   topic: &str,
                   stamp_ns: i64,
                   data: &[u8]|
         -> Result<()> {
            let channel_id = *ch.ids.get(topic).context("channel")?;
            ch.seq += 1;
            let header = mcap::records::MessageHeader {
                channel_id,
                sequence: ch.seq,
                log_time: stamp_ns as u64,
                publish_time: stamp_ns as u64,
            };
            w.write_to_known_channel(&header, data)?;
            Ok(())
        };
        // Static extrinsics.
        let bfc = body_from_camera(CAMERA_PITCH_DEG.to_radians(), [0.05, 0.0, 0.0]);
        let tf = TransformStamped {
            header: Header {
                stamp_ns: EPOCH_NS,
                frame_id: "camera_imu_frame".into(),
            },
            child_frame_id: "camera_color_optical_frame".into(),
            translation: bfc.translation.vector.into(),
            rotation_xyzw: quat_xyzw(&bfc.rotation),
        };
        put(
            &mut w,
            &mut ch,
            "/tf_static",
            EPOCH_NS,
            &ros2::encode_tf_message(&[tf]),
        )?;

        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0xabcd_ef01);
        let imu_samples = (cfg.duration_s * IMU_HZ).floor() as usize;
        // IMU and GPS messages, encoded once and merged in time order, go out between frames.
        let imu = imu_stream(scene, &walk, imu_samples, &mut rng);
        let gps = gps_stream(scene, &walk, cfg.duration_s, &mut rng);
        let gps_count = gps.len();
        let mut side: Vec<(i64, &str, Vec<u8>)> = imu
            .iter()
            .map(|m| (m.header.stamp_ns, "/camera/camera/imu", m.encode()))
            .chain(
                gps.iter()
                    .map(|m| (m.header.stamp_ns, "/gps/fix", m.encode())),
            )
            .collect();
        side.sort_by_key(|m| m.0);
        let mut side_next = 0;
        let info = camera_info(&k);
        let batch = 8;
        let mut done = 0;
        for start in (0..frames).step_by(batch) {
            let rendered: Vec<Frame> = (start..(start + batch).min(frames))
                .into_par_iter()
                .map(|i| render_frame(scene, cfg, &walk, &k, i))
                .collect();
            for f in rendered {
                while side_next < side.len() && side[side_next].0 <= f.stamp_ns {
                    let (stamp_ns, topic, bytes) = &side[side_next];
                    put(&mut w, &mut ch, topic, *stamp_ns, bytes)?;
                    side_next += 1;
                }
                let header = |frame: &str| Header {
                    stamp_ns: f.stamp_ns,
                    frame_id: frame.into(),
                };
                let image = |enc: &str, step: u32, data: Vec<u8>| Image {
                    header: header("camera_color_optical_frame"),
                    height: k.height,
                    width: k.width,
                    encoding: enc.into(),
                    step,
                    data,
                };
                let mut ci = info.clone();
                ci.header = header("camera_color_optical_frame");
                put(
                    &mut w,
                    &mut ch,
                    "/camera/camera/color/camera_info",
                    f.stamp_ns,
                    &ci.encode(),
                )?;
                put(
                    &mut w,
                    &mut ch,
                    "/camera/camera/aligned_depth_to_color/camera_info",
                    f.stamp_ns,
                    &ci.encode(),
                )?;
                put(
                    &mut w,
                    &mut ch,
                    "/camera/camera/color/image_raw",
                    f.stamp_ns,
                    &image("rgb8", k.width * 3, f.colour).encode(),
                )?;
                put(
                    &mut w,
                    &mut ch,
                    "/camera/camera/aligned_depth_to_color/image_raw",
                    f.stamp_ns,
                    &image("16UC1", k.width * 2, f.depth_mm).encode(),
                )?;
                put(
                    &mut w,
                    &mut ch,
                    "/segmentation/labels",
                    f.stamp_ns,
                    &image("mono8", k.width, f.labels).encode(),
                )?;
                let truth = PoseStamped {
                    header: header("map"),
                    position: f.map_from_camera.translation.vector.into(),
                    orientation_xyzw: quat_xyzw(&f.map_from_camera.rotation),
                };
                put(
                    &mut w,
                    &mut ch,
                    "/ground_truth/pose",
                    f.stamp_ns,
                    &truth.encode(),
                )?;
                done += 1;
                on_frame(done, frames);
            }
        }
        for (stamp_ns, topic, bytes) in &side[side_next..] {
            put(&mut w, &mut ch, topic, *stamp_ns, bytes)?;
        }
        w.finish()?;
        drop(w);
        Ok(SessionSummary {
            frames,
            imu: imu_samples,
            gps: gps_count,
            duration_s: cfg.duration_s,
        })
    })();
    match result {
        Ok(s) => {
            let f = std::fs::File::open(&tmp)?;
            f.sync_all()?;
            std::fs::rename(&tmp, out)
                .with_context(|| format!("renaming onto {}", out.display()))?;
            Ok(s)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn camera_info(k: &Intrinsics) -> CameraInfo {
    CameraInfo {
        header: Header {
            stamp_ns: 0,
            frame_id: String::new(),
        },
        height: k.height,
        width: k.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

/// IMU samples in the body frame: angular velocity from the orientation's change, specific
/// force from the position's second difference plus gravity; constant biases and white noise.
/// IMU samples at [`IMU_HZ`] from time 0 along `walk`: gyro and accelerometer in the body
/// frame, with bias and white noise.
pub fn imu_stream(scene: &Scene, walk: &Walk, samples: usize, rng: &mut ChaCha8Rng) -> Vec<Imu> {
    let dt = 1.0 / IMU_HZ;
    let pose = |t: f64| {
        let (gx, gy, _, _) = walk.ground_at(t);
        walk.pose_at(t, scene.plan.surface_at(gx, gy).z_m)
    };
    let gyro_bias = Vector3::new(
        rng.random_range(-0.003..0.003),
        rng.random_range(-0.003..0.003),
        rng.random_range(-0.003..0.003),
    );
    let accel_bias = Vector3::new(
        rng.random_range(-0.05..0.05),
        rng.random_range(-0.05..0.05),
        rng.random_range(-0.05..0.05),
    );
    (0..samples)
        .map(|i| {
            let t = i as f64 * dt;
            let (p0, p1, p2) = (pose(t - dt), pose(t), pose(t + dt));
            let delta = p1.rotation.inverse() * p2.rotation;
            let omega = delta.scaled_axis() / dt;
            let accel_world = (p2.translation.vector - 2.0 * p1.translation.vector
                + p0.translation.vector)
                / (dt * dt);
            let specific = p1.rotation.inverse() * (accel_world + Vector3::new(0.0, 0.0, 9.806_65));
            let n =
                |sigma: f64, r: &mut ChaCha8Rng| Vector3::new(gauss(r), gauss(r), gauss(r)) * sigma;
            let g = omega + gyro_bias + n(GYRO_NOISE_RAD_S, rng);
            let a = specific + accel_bias + n(ACCEL_NOISE_M_S2, rng);
            Imu {
                header: Header {
                    stamp_ns: EPOCH_NS + (t * 1e9).round() as i64,
                    frame_id: "camera_imu_frame".into(),
                },
                angular_velocity: g.into(),
                linear_acceleration: a.into(),
                angular_velocity_variance: GYRO_NOISE_RAD_S.powi(2),
                linear_acceleration_variance: ACCEL_NOISE_M_S2.powi(2),
            }
        })
        .collect()
}

/// GPS fixes at 1 Hz: truth plus a slowly wandering bias (Gauss–Markov, 2.5 m, 60 s), white
/// noise (0.5 m) and occasional jumps (6 m for 3 s).
pub fn gps_stream(
    scene: &Scene,
    walk: &Walk,
    duration_s: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<NavSatFix> {
    let (sigma_bias, tau_s, sigma_white): (f64, f64, f64) = (2.5, 60.0, 0.5);
    let mut bias = Vector3::new(sigma_bias * gauss(rng), sigma_bias * gauss(rng), 0.0);
    let mut jump_left = 0;
    let mut jump = Vector3::zeros();
    let phi: f64 = (-1.0 / tau_s).exp();
    (0..=duration_s.floor() as usize)
        .map(|s| {
            let t = s as f64;
            let (gx, gy, _, _) = walk.ground_at(t);
            let truth = walk
                .pose_at(t, scene.plan.surface_at(gx, gy).z_m)
                .translation
                .vector;
            bias = bias * phi
                + Vector3::new(gauss(rng), gauss(rng), 0.0) * sigma_bias * (1.0 - phi * phi).sqrt();
            if jump_left == 0 && rng.random_bool(0.03) {
                let a = rng.random_range(0.0..std::f64::consts::TAU);
                jump = Vector3::new(6.0 * a.cos(), 6.0 * a.sin(), 0.0);
                jump_left = 3;
            }
            let extra = if jump_left > 0 {
                jump_left -= 1;
                jump
            } else {
                Vector3::zeros()
            };
            let p = truth
                + bias
                + extra
                + Vector3::new(
                    sigma_white * gauss(rng),
                    sigma_white * gauss(rng),
                    1.5 * gauss(rng),
                );
            let w = scene.georef.to_wgs84([p.x, p.y, p.z]);
            let var = (sigma_bias * sigma_bias + sigma_white * sigma_white).max(1.0);
            NavSatFix {
                header: Header {
                    stamp_ns: EPOCH_NS + (t * 1e9).round() as i64,
                    frame_id: "gps".into(),
                },
                status: 0,
                latitude_deg: w.lat_deg,
                longitude_deg: w.lon_deg,
                altitude_m: w.height_m,
                position_covariance: [var, 0.0, 0.0, 0.0, var, 0.0, 0.0, 0.0, 4.0 * var],
            }
        })
        .collect()
}

/// Renders the class image of the camera at `t_s` without segmentation errors (for tests).
#[cfg(test)]
pub fn true_labels(
    scene: &Scene,
    cfg: &SessionConfig,
    walk: &Walk,
    t_s: f64,
) -> (Isometry3<f64>, Rendering) {
    let k = D435I_848X480;
    let map_from_camera = camera_pose(scene, walk, t_s);
    let dynamic = occluders(scene, cfg, t_s);
    (
        map_from_camera,
        render(&[&scene.mesh, &dynamic], &map_from_camera, &k, 60.0),
    )
}
