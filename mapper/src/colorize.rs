//! Stereo-to-LiDAR co-registration and colourization: the stereo rig's cloud is aligned to
//! the LiDAR map (global alignment when no guess is given, then GICP from coarse to fine),
//! and each map point takes the colour of the nearest stereo point.

use nalgebra::{Isometry3, Point3};
use priormap_formats::PointCloud;
use rayon::prelude::*;

use crate::neighbors::Neighbors;
use crate::registration::{
    align_global, register, GlobalConfig, RegistrationConfig, RegistrationResult,
};

/// Aligns `stereo` (its own frame) to `lidar` (map frame): `target_from_source` is
/// `map_from_stereo`. Without a guess, global alignment finds one.
pub fn coregister(
    stereo: &PointCloud,
    lidar: &PointCloud,
    guess: Option<Isometry3<f64>>,
    cfg: &RegistrationConfig,
) -> Option<RegistrationResult> {
    let guess = match guess {
        Some(g) => g,
        None => align_global(stereo, lidar, &GlobalConfig::default())?.target_from_source,
    };
    Some(register(stereo, lidar, &guess, cfg))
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
