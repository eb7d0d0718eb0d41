//! The camera's bird's-eye patch: every segmented pixel with a depth becomes a point, turned
//! level by gravity (pitch and roll) with the viewing direction along +x, and votes for the
//! ground cell under it, as the map's raster is voted (points no higher than `max_height_m`
//! above the ground; dynamic and unlabeled pixels dropped). Cells nobody saw are left out: the
//! patch is its valid cells only.

use nalgebra::{Point3, Vector3};
use priormap_formats::ClassId;

use crate::camera::Camera;
use crate::estimate::map_from_camera;
use priormap_formats::map::raster::winner;

/// One observed cell: its centre relative to the camera's ground point (level frame, x along
/// the viewing direction, y to its left), metres, and its class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchCell {
    /// Forward, metres.
    pub x_m: f32,
    /// Left, metres.
    pub y_m: f32,
    /// Class (priormap taxonomy).
    pub class: u8,
}

/// The observed cells around the camera.
#[derive(Debug, Clone, PartialEq)]
pub struct BevPatch {
    /// Cell side, metres.
    pub cell_m: f64,
    /// The cells seen.
    pub cells: Vec<PatchCell>,
}

/// How a patch is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchConfig {
    /// Cell side, metres (the map raster's).
    pub cell_m: f64,
    /// Farthest ground distance kept, metres.
    pub max_range_m: f64,
    /// Points higher than this above the ground are left out, metres.
    pub max_height_m: f64,
}

impl Default for PatchConfig {
    /// 10 cm cells, 23 m (the source system's range), up to 2 m above the ground.
    fn default() -> Self {
        PatchConfig {
            cell_m: 0.1,
            max_range_m: 23.0,
            max_height_m: 2.0,
        }
    }
}

impl BevPatch {
    /// The patch of a segmentation (`classes`, priormap ids) with its depth image (metres
    /// along the optical axis; non-finite or zero for none), seen by `camera` tilted by
    /// `pitch_rad` and `roll_rad` (see [`map_from_camera`]) at `camera_height_m` above flat
    /// ground.
    pub fn from_frame(
        classes: &[u8],
        depth_m: &[f32],
        camera: &Camera,
        pitch_rad: f64,
        roll_rad: f64,
        camera_height_m: f64,
        cfg: &PatchConfig,
    ) -> BevPatch {
        let level_from_camera = map_from_camera(
            &Vector3::new(0.0, 0.0, camera_height_m),
            0.0,
            pitch_rad,
            roll_rad,
        );
        let half = (cfg.max_range_m / cfg.cell_m).ceil() as i64;
        let side = 2 * half + 1;
        // 1. Each pixel's point, level, as (cell, class).
        let mut votes: Vec<(u32, u8)> = Vec::new();
        for v in 0..camera.height {
            for u in 0..camera.width {
                let i = (v * camera.width + u) as usize;
                let (c, d) = (ClassId(classes[i]), depth_m[i]);
                if !c.is_static_labelled() || !d.is_finite() || d <= 0.0 {
                    continue;
                }
                let ray = camera.unproject(u as f64, v as f64);
                let p = level_from_camera * Point3::from(ray * (d as f64 / ray.z));
                if p.z > cfg.max_height_m || p.x * p.x + p.y * p.y > cfg.max_range_m.powi(2) {
                    continue;
                }
                let (ix, iy) = (
                    (p.x / cfg.cell_m).floor() as i64 + half,
                    (p.y / cfg.cell_m).floor() as i64 + half,
                );
                votes.push(((iy * side + ix) as u32, c.0));
            }
        }
        // 2. The majority per cell.
        votes.sort_unstable();
        let mut cells = Vec::new();
        for run in votes.chunk_by(|a, b| a.0 == b.0) {
            let mut counts = [0u16; 32];
            for &(_, c) in run {
                counts[c as usize % 32] = counts[c as usize % 32].saturating_add(1);
            }
            let key = run[0].0 as i64;
            let (ix, iy) = (key % side - half, key / side - half);
            cells.push(PatchCell {
                x_m: ((ix as f64 + 0.5) * cfg.cell_m) as f32,
                y_m: ((iy as f64 + 0.5) * cfg.cell_m) as f32,
                class: winner(&counts),
            });
        }
        BevPatch {
            cell_m: cfg.cell_m,
            cells,
        }
    }
}
