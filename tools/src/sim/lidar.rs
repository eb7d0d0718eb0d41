//! The mapping crew's sensors: a 32-beam spinning LiDAR carried along a walk that crosses
//! every crosswalk, and a stereo camera whose coloured cloud lies in its own frame.

use std::path::Path;

use anyhow::Result;
use nalgebra::{Isometry3, Point3, Vector3};
use priormap_formats::cloud::Labels;
use priormap_formats::io::write_cloud;
use priormap_formats::trajectory::{write_tum, StampedPose};
use priormap_formats::{LabelScheme, PointCloud};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::gauss;
use rayon::prelude::*;

use super::layout::Material;
use super::raycast::Caster;
use super::scene::Scene;
use super::walk::{Leg, Walk};

/// How the mapping walk is recorded.
#[derive(Debug, Clone)]
pub struct LidarConfig {
    /// Beams (rings), spread evenly over the elevation range.
    pub beams: usize,
    /// Lowest beam elevation, degrees.
    pub elevation_min_deg: f64,
    /// Highest beam elevation, degrees.
    pub elevation_max_deg: f64,
    /// Azimuth steps per sweep (beams × steps rays per sweep).
    pub azimuth_steps: usize,
    /// Sweeps per second.
    pub rate_hz: f64,
    /// Longest range, metres.
    pub max_range_m: f64,
    /// Range noise (one sigma), metres.
    pub range_noise_m: f64,
    /// Keep every n-th sweep as a scan file.
    pub keep_every: usize,
    /// Walking speed, metres per second.
    pub speed_m_s: f64,
    /// At most this many scans (0: the whole walk).
    pub max_scans: usize,
    /// Times round the loop (the walk ends where it starts, so laps cover the same streets).
    pub laps: usize,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            beams: 32,
            elevation_min_deg: -30.0,
            elevation_max_deg: 10.0,
            azimuth_steps: 1875,
            rate_hz: 10.0,
            max_range_m: 100.0,
            range_noise_m: 0.02,
            keep_every: 10,
            speed_m_s: 1.2,
            max_scans: 0,
            laps: 1,
            seed: 1,
        }
    }
}

/// Stamps of simulated recordings start here (2026-01-01T00:00:00Z), nanoseconds.
pub const EPOCH_NS: i64 = 1_767_225_600_000_000_000;

/// The crossings of a loop around the junction, each as (from, to) on the sidewalks:
/// east arm south→north, north arm east→west, west arm north→south, south arm west→east.
pub fn crossing_loop(scene: &Scene) -> Vec<([f64; 2], [f64; 2])> {
    let c = scene.plan.half_road_m + scene.params.sidewalk_width_m / 2.0;
    let mut out = Vec::new();
    for id in ["cw_e", "cw_n", "cw_w", "cw_s"] {
        let Some(cw) = scene.plan.crosswalks.iter().find(|k| k.id == id) else {
            continue;
        };
        let m = cw.band.center();
        out.push(match id {
            "cw_e" => ([m[0], -c], [m[0], c]),
            "cw_n" => ([c, m[1]], [-c, m[1]]),
            "cw_w" => ([m[0], c], [m[0], -c]),
            _ => ([-c, m[1]], [c, m[1]]),
        });
    }
    out
}

/// The mapping walk: `laps` loops around the junction on the sidewalks, across every
/// crosswalk, turning at the corners.
pub fn mapping_walk(scene: &Scene, speed_m_s: f64, laps: usize) -> Walk {
    let c = scene.plan.half_road_m + scene.params.sidewalk_width_m / 2.0;
    let crossings = crossing_loop(scene);
    let mut legs = Vec::new();
    for _ in 0..laps.max(1) {
        for (k, &(_, to)) in crossings.iter().enumerate() {
            legs.push(Leg::To(to));
            let next = crossings[(k + 1) % crossings.len()].0;
            legs.push(Leg::To([to[0].signum() * c, to[1].signum() * c]));
            legs.push(Leg::To(next));
        }
    }
    let [x, y] = crossings.first().map_or([c, c], |k| k.0);
    Walk::new(
        [x, y, std::f64::consts::FRAC_PI_2],
        &legs,
        speed_m_s,
        1.3,
        1.0,
    )
}

/// One LiDAR return: position (sensor frame), intensity, ring, stamp (ns), true class id.
type Return = ([f32; 3], f32, u16, i64, u32);

/// One sweep: points in the sensor frame at each point's time, with intensity, ring, stamps,
/// and the true class of what each ray hit.
pub fn sweep(
    scene: &Scene,
    caster: &Caster,
    walk: &Walk,
    cfg: &LidarConfig,
    t0_s: f64,
    rng_seed: u64,
) -> PointCloud {
    let steps = cfg.azimuth_steps;
    let dt = 1.0 / (cfg.rate_hz * steps as f64);
    let columns: Vec<Vec<Return>> = (0..steps)
        .into_par_iter()
        .map(|k| {
            let mut rng =
                ChaCha8Rng::seed_from_u64(rng_seed ^ (k as u64).wrapping_mul(0x9e37_79b9));
            let t = t0_s + k as f64 * dt;
            let (gx, gy, _, _) = walk.ground_at(t);
            let pose = walk.pose_at(t, scene.plan.surface_at(gx, gy).z_m);
            let az = k as f64 / steps as f64 * std::f64::consts::TAU;
            let mut out = Vec::with_capacity(cfg.beams);
            for ring in 0..cfg.beams {
                let el = (cfg.elevation_min_deg
                    + (cfg.elevation_max_deg - cfg.elevation_min_deg) * ring as f64
                        / (cfg.beams - 1).max(1) as f64)
                    .to_radians();
                let d_sensor = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let d = pose.rotation * d_sensor;
                let o = pose.translation.vector;
                let Some(hit) = caster.cast(
                    [o.x as f32, o.y as f32, o.z as f32],
                    [d.x as f32, d.y as f32, d.z as f32],
                    cfg.max_range_m as f32,
                ) else {
                    continue;
                };
                let material = scene.mesh.material[hit.triangle];
                if material == Material::Water && rand::RngExt::random_bool(&mut rng, 0.7) {
                    continue; // specular: most returns are lost
                }
                let range = hit.range_m as f64 + cfg.range_noise_m * gauss(&mut rng);
                let p = d_sensor * range;
                let intensity =
                    (material.reflectivity() * (0.35 + 0.65 * hit.cos_incidence)).clamp(0.0, 1.0);
                let stamp = EPOCH_NS + (t * 1e9).round() as i64;
                out.push((
                    [p.x as f32, p.y as f32, p.z as f32],
                    intensity,
                    ring as u16,
                    stamp,
                    scene.mesh.class[hit.triangle].0 as u32,
                ));
            }
            out
        })
        .collect();
    let pts: Vec<_> = columns.into_iter().flatten().collect();
    let mut cloud = PointCloud {
        xyz: pts.iter().map(|p| p.0).collect(),
        ..Default::default()
    };
    cloud.intensity = Some(pts.iter().map(|p| p.1).collect());
    cloud.ring = Some(pts.iter().map(|p| p.2).collect());
    cloud.stamp_ns = Some(pts.iter().map(|p| p.3).collect());
    cloud.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: pts.iter().map(|p| p.4).collect(),
    });
    cloud
}

/// What `record_walk` wrote.
#[derive(Debug, Clone)]
pub struct WalkSummary {
    /// Scan files written.
    pub scans: usize,
    /// Points over all scans.
    pub points: usize,
    /// Walk duration, seconds.
    pub duration_s: f64,
}

/// The known transform of the stereo rig's cloud frame: the frame of the walk's first LiDAR
/// scan (a build's map frame) from it. Both rigs start level-ish on one carrier, so it is
/// small: the stereo camera started a step away and turned a little.
pub fn map_from_stereo() -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(0.8, -0.5, 0.3),
        Vector3::new(0.01, -0.008, 0.035),
    )
}

/// Records the mapping walk into `out`: `scans/NNNNNN.pcd` (sensor frame, true class as
/// label), `poses.tum` (map_from_lidar at each scan's first point), `stereo.ply` (coloured, in
/// the stereo frame), `map_from_stereo.txt` (row-major 4×4: the first scan's frame from the
/// stereo frame) and `gps.csv` (survey-grade RTK fixes of the LiDAR's origin at 1 Hz over the
/// recorded stretch: 2 cm horizontal and 3 cm vertical noise).
pub fn record_walk(
    scene: &Scene,
    cfg: &LidarConfig,
    out: &Path,
    on_scan: &mut dyn FnMut(usize, usize),
) -> Result<WalkSummary> {
    let caster = Caster::new(&scene.mesh);
    let walk = mapping_walk(scene, cfg.speed_m_s, cfg.laps);
    let sweeps = (walk.duration_s() * cfg.rate_hz).floor() as usize;
    let mut kept: Vec<usize> = (0..sweeps).step_by(cfg.keep_every.max(1)).collect();
    if cfg.max_scans > 0 {
        kept.truncate(cfg.max_scans);
    }
    std::fs::create_dir_all(out.join("scans"))?;
    let mut poses = Vec::new();
    let mut points = 0;
    for (n, &k) in kept.iter().enumerate() {
        let t0 = k as f64 / cfg.rate_hz;
        let cloud = sweep(
            scene,
            &caster,
            &walk,
            cfg,
            t0,
            cfg.seed.wrapping_mul(1_000_003).wrapping_add(k as u64),
        );
        points += cloud.len();
        write_cloud(&out.join("scans").join(format!("{n:06}.pcd")), &cloud)?;
        let (gx, gy, _, _) = walk.ground_at(t0);
        poses.push(StampedPose {
            stamp_ns: EPOCH_NS + (t0 * 1e9).round() as i64,
            map_from_body: walk.pose_at(t0, scene.plan.surface_at(gx, gy).z_m),
        });
        on_scan(n + 1, kept.len());
    }
    write_tum(&out.join("poses.tum"), &poses)?;
    // The stereo rig and the RTK receiver record alongside the LiDAR: over the same stretch.
    let recorded_s = kept.last().map_or(0.0, |&k| (k + 1) as f64 / cfg.rate_hz);
    let fixes = rtk_fixes(scene, &walk, recorded_s, cfg.seed);
    priormap_formats::gps::write_fixes(&out.join("gps.csv"), &fixes)?;
    let world_from_stereo = poses
        .first()
        .map_or_else(Isometry3::identity, |p| p.map_from_body)
        * map_from_stereo();
    let stereo = stereo_cloud(
        scene,
        &caster,
        &walk,
        recorded_s,
        &world_from_stereo,
        cfg.seed,
    );
    write_cloud(&out.join("stereo.ply"), &stereo)?;
    let rows = priormap_formats::transform::to_rows(&map_from_stereo());
    let text: String = rows
        .iter()
        .map(|r| format!("{:.9} {:.9} {:.9} {:.9}\n", r[0], r[1], r[2], r[3]))
        .collect();
    priormap_formats::fsutil::atomic_write(&out.join("map_from_stereo.txt"), |w| {
        std::io::Write::write_all(w, text.as_bytes())
    })?;
    Ok(WalkSummary {
        scans: kept.len(),
        points,
        duration_s: walk.duration_s(),
    })
}

/// RTK fixes of the LiDAR's origin at 1 Hz (half a second in) over the first `duration_s` of
/// the walk: σ 2 cm horizontal, 3 cm vertical.
fn rtk_fixes(
    scene: &Scene,
    walk: &Walk,
    duration_s: f64,
    seed: u64,
) -> Vec<priormap_formats::gps::GpsFix> {
    const SIGMA_H_M: f64 = 0.02;
    const SIGMA_V_M: f64 = 0.03;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6e55);
    (0..)
        .map(|k| k as f64 + 0.5)
        .take_while(|&t| t < duration_s.min(walk.duration_s()))
        .map(|t| {
            let (gx, gy, _, _) = walk.ground_at(t);
            let p = walk
                .pose_at(t, scene.plan.surface_at(gx, gy).z_m)
                .translation
                .vector;
            let enu = [
                p.x + SIGMA_H_M * gauss(&mut rng),
                p.y + SIGMA_H_M * gauss(&mut rng),
                p.z + SIGMA_V_M * gauss(&mut rng),
            ];
            priormap_formats::gps::GpsFix {
                stamp_ns: EPOCH_NS + (t * 1e9).round() as i64,
                position: scene.georef.to_wgs84(enu),
                sigma_horizontal_m: SIGMA_H_M,
                sigma_vertical_m: SIGMA_V_M,
            }
        })
        .collect()
}

/// The stereo rig's cloud: depth from viewpoints every 2 m of the walk's first `duration_s`,
/// noise growing with range², range up to 15 m, in the stereo frame (placed in the scene by
/// `world_from_stereo`). Each point has the colour of its material with camera noise (σ 3
/// of 255 per channel) and its true class as label.
pub fn stereo_cloud(
    scene: &Scene,
    caster: &Caster,
    walk: &Walk,
    duration_s: f64,
    world_from_stereo: &Isometry3<f64>,
    seed: u64,
) -> PointCloud {
    const MAX_RANGE_M: f64 = 15.0;
    const SIGMA_AT_1M: f64 = 0.004;
    let stereo_from_map = world_from_stereo.inverse();
    let views: Vec<f64> = (0..)
        .map(|k| k as f64 * 2.0 / 1.2)
        .take_while(|&t| t < walk.duration_s().min(duration_s))
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5151);
    let mut grid = std::collections::BTreeMap::new();
    for t in views {
        let (gx, gy, _, _) = walk.ground_at(t);
        let pose = walk.pose_at(t, scene.plan.surface_at(gx, gy).z_m);
        for v in 0..60 {
            for u in 0..90 {
                // 90° × 60° field of view, one ray per degree, looking forward and down a little.
                let az = (45.0 - u as f64).to_radians();
                let el = (10.0 - v as f64).to_radians();
                let d = pose.rotation
                    * Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let o = pose.translation.vector;
                let Some(hit) = caster.cast(
                    [o.x as f32, o.y as f32, o.z as f32],
                    [d.x as f32, d.y as f32, d.z as f32],
                    MAX_RANGE_M as f32,
                ) else {
                    continue;
                };
                let r = hit.range_m as f64;
                let r_noisy = r + SIGMA_AT_1M * r * r * gauss(&mut rng);
                let p = o + d * r_noisy;
                let key = (
                    (p.x / 0.05).floor() as i64,
                    (p.y / 0.05).floor() as i64,
                    (p.z / 0.05).floor() as i64,
                );
                let triangle = hit.triangle;
                let noise = [0; 3].map(|_| 3.0 * gauss(&mut rng));
                grid.entry(key).or_insert((p, triangle, noise));
            }
        }
    }
    let mut cloud = PointCloud::default();
    let mut rgb = Vec::new();
    let mut ids = Vec::new();
    for (_, (p, triangle, noise)) in grid {
        let q = stereo_from_map * Point3::from(p);
        cloud.xyz.push([q.x as f32, q.y as f32, q.z as f32]);
        let albedo = scene.mesh.material[triangle].albedo();
        rgb.push(std::array::from_fn(|k| {
            (albedo[k] as f64 + noise[k]).round().clamp(0.0, 255.0) as u8
        }));
        ids.push(scene.mesh.class[triangle].0 as u32);
    }
    cloud.rgb = Some(rgb);
    cloud.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids,
    });
    cloud
}
