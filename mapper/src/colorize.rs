//! Stereo-to-LiDAR co-registration and colourization: the stereo rig's cloud is aligned to
//! the LiDAR map (global alignment when the rigs did not start together, then coloured ICP:
//! geometry from coarse to fine, and the stereo colours against the LiDAR intensity, which
//! pins what a flat street's geometry leaves loose), and each map point takes the colour of
//! the nearest stereo point.

use nalgebra::{Isometry3, Point3};
use priormap_formats::PointCloud;
use rayon::prelude::*;

use crate::neighbors::Neighbors;
use crate::registration::{
    align_global, register, GlobalConfig, RegistrationConfig, RegistrationResult,
};

/// Aligns `stereo` (its own frame) to `lidar` (map frame): `target_from_source` is
/// `map_from_stereo`. `cfg` is the refinement's ([`Method::Colored`] for stereo colour
/// against LiDAR intensity; it falls back to point-to-plane where either cloud has neither).
///
/// The refinement starts from `start`, where the stereo frame is believed to lie in the map
/// (the first LiDAR scan's pose when the rigs started together: a stereo camera's fused cloud
/// is in its first view's frame). When that does not fit (RMSE over 10 cm or under half the
/// stereo cloud matched), global alignment finds a start among the rotations that keep z
/// within 15° of up (both rigs record level clouds). `None` when neither fits: no colours are
/// better than colours from the wrong place.
///
/// [`Method::Colored`]: crate::registration::Method::Colored
pub fn coregister(
    stereo: &PointCloud,
    lidar: &PointCloud,
    start: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> Option<RegistrationResult> {
    // Stereo depth noise grows with range²: far, scattered points only mislead.
    let stereo = &crate::preprocess::remove_statistical_outliers(stereo, 20, 1.0);
    let together = refine(stereo, lidar, start, cfg);
    if fits(&together, stereo, cfg) {
        return Some(together);
    }
    let global = GlobalConfig {
        max_tilt_rad: Some(15f64.to_radians()),
        ..GlobalConfig::default()
    };
    let guess = align_global(stereo, lidar, &global)?.target_from_source;
    let found = refine(stereo, lidar, &guess, cfg);
    fits(&found, stereo, cfg).then_some(found)
}

/// Whether a co-registration matched most of the stereo cloud closely.
fn fits(r: &RegistrationResult, stereo: &PointCloud, cfg: &RegistrationConfig) -> bool {
    let thinned = crate::preprocess::voxel_downsample(stereo, cfg.voxel_size_m).len();
    r.converged && r.rmse_m <= 0.1 && r.inliers as f64 >= 0.5 * thinned as f64
}

/// Registration from `guess` against the part of the map the stereo cloud covers.
fn refine(
    stereo: &PointCloud,
    lidar: &PointCloud,
    guess: &Isometry3<f64>,
    cfg: &RegistrationConfig,
) -> RegistrationResult {
    // Refine against the part of the map the stereo cloud covers (with a margin for the
    // guess's error): the rest only costs time.
    let mut reach = priormap_formats::Aabb::EMPTY;
    for i in 0..stereo.len() {
        reach.grow((guess * Point3::from(stereo.point(i))).coords.into());
    }
    let margin_m = 3.0;
    let keep: Vec<usize> = (0..lidar.len())
        .filter(|&i| {
            let p = lidar.point(i);
            (0..3).all(|k| (reach.min[k] - margin_m..=reach.max[k] + margin_m).contains(&p[k]))
        })
        .collect();
    register(stereo, &lidar.select(&keep), guess, cfg)
}

/// Colours every point of `map` with the colour of the nearest point of `stereo` (moved by
/// `map_from_stereo`) within `max_distance_m`; points with none nearby keep their colour, or
/// get mid grey if the map had none. Returns how many points were coloured.
pub fn colorize(
    map: &mut PointCloud,
    stereo: &PointCloud,
    map_from_stereo: &Isometry3<f64>,
    max_distance_m: f64,
) -> usize {
    let Some(colors) = stereo.rgb.as_ref() else {
        return 0;
    };
    // Stereo points in the map cloud's own offset frame.
    let to_map = nalgebra::Translation3::from(-nalgebra::Vector3::from(map.origin))
        * map_from_stereo
        * nalgebra::Translation3::from(nalgebra::Vector3::from(stereo.origin));
    let moved: Vec<[f32; 3]> = stereo
        .xyz
        .par_iter()
        .map(|p| {
            let q = to_map * Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    let nn = Neighbors::new(moved);
    let max_d2 = (max_distance_m * max_distance_m) as f32;
    let found: Vec<Option<[u8; 3]>> = map
        .xyz
        .par_iter()
        .map(|p| {
            nn.nearest(*p)
                .filter(|&(_, d2)| d2 <= max_d2)
                .map(|(j, _)| colors[j])
        })
        .collect();
    let rgb = map.rgb.get_or_insert_with(|| vec![[128; 3]; found.len()]);
    let mut coloured = 0;
    for (c, f) in rgb.iter_mut().zip(found) {
        if let Some(f) = f {
            *c = f;
            coloured += 1;
        }
    }
    coloured
}
