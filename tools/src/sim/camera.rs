//! The wearable's camera: pinhole intrinsics like a RealSense D435i colour stream, and a
//! z-buffer rasterizer that renders class, depth and shading of a triangle mesh.

use nalgebra::{Isometry3, Point3, Vector3};
use priormap_formats::ClassId;
use priormap_localizer::camera::Camera;

use super::mesh::TriMesh;

/// Pinhole intrinsics, pixels: the localizer's camera model (the simulator's has no
/// distortion).
pub type Intrinsics = Camera;

/// A D435i colour stream at 848 × 480.
pub const D435I_848X480: Intrinsics = Camera {
    width: 848,
    height: 480,
    fx: 606.0,
    fy: 605.8,
    cx: 423.7,
    cy: 241.2,
    distortion: [0.0; 5],
};

/// What a frame shows at each pixel.
pub struct Rendering {
    /// Class per pixel (unlabeled where nothing was hit).
    pub class: Vec<u8>,
    /// Depth along the optical axis, metres (infinity where nothing was hit).
    pub depth_m: Vec<f32>,
    /// Lambert shade per pixel, 0..1.
    pub shade: Vec<f32>,
}

/// Distance of the near clipping plane, metres.
const NEAR_M: f64 = 0.05;

/// Renders `meshes` seen by a camera at `map_from_camera` (optical frame: z forward, x right,
/// y down), nearest surface winning.
pub fn render(
    meshes: &[&TriMesh],
    map_from_camera: &Isometry3<f64>,
    k: &Intrinsics,
    max_range_m: f64,
) -> Rendering {
    let n = (k.width * k.height) as usize;
    let mut out = Rendering {
        class: vec![0; n],
        depth_m: vec![f32::INFINITY; n],
        shade: vec![0.0; n],
    };
    let camera_from_map = map_from_camera.inverse();
    let light = Vector3::new(0.3, 0.2, 0.93).normalize();
    for mesh in meshes.iter().filter(|m| !m.is_empty()) {
        for t in 0..mesh.len() {
            let corners = mesh.corners(t);
            let world: Vec<Vector3<f64>> = corners
                .iter()
                .map(|c| Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64))
                .collect();
            let normal = (world[1] - world[0]).cross(&(world[2] - world[0]));
            let shade = if normal.norm() > 0.0 {
                (0.45 + 0.55 * normal.normalize().dot(&light).abs()) as f32
            } else {
                0.5
            };
            let cam: Vec<Vector3<f64>> = world
                .iter()
                .map(|p| (camera_from_map * Point3::from(*p)).coords)
                .collect();
            if cam.iter().all(|p| p.z < NEAR_M) || cam.iter().all(|p| p.z > max_range_m) {
                continue;
            }
            let poly = clip_near(&cam);
            for i in 1..poly.len().saturating_sub(1) {
                raster(
                    &mut out,
                    [poly[0], poly[i], poly[i + 1]],
                    k,
                    mesh.class[t],
                    shade,
                );
            }
        }
    }
    out
}

/// Clips a triangle to z ≥ near (Sutherland–Hodgman); returns the polygon's vertices.
fn clip_near(tri: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    let mut out = Vec::with_capacity(4);
    for i in 0..3 {
        let (a, b) = (tri[i], tri[(i + 1) % 3]);
        let (ina, inb) = (a.z >= NEAR_M, b.z >= NEAR_M);
        if ina {
            out.push(a);
        }
        if ina != inb {
            let u = (NEAR_M - a.z) / (b.z - a.z);
            out.push(a + (b - a) * u);
        }
    }
    out
}

fn raster(out: &mut Rendering, tri: [Vector3<f64>; 3], k: &Intrinsics, class: ClassId, shade: f32) {
    let proj = tri.map(|p| [k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy, 1.0 / p.z]);
    let area = (proj[1][0] - proj[0][0]) * (proj[2][1] - proj[0][1])
        - (proj[2][0] - proj[0][0]) * (proj[1][1] - proj[0][1]);
    if area.abs() < 1e-12 {
        return;
    }
    let (w, h) = (k.width as f64, k.height as f64);
    let x0 = proj
        .iter()
        .map(|p| p[0])
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0);
    let x1 = proj
        .iter()
        .map(|p| p[0])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .min(w - 1.0);
    let y0 = proj
        .iter()
        .map(|p| p[1])
        .fold(f64::INFINITY, f64::min)
        .floor()
        .max(0.0);
    let y1 = proj
        .iter()
        .map(|p| p[1])
        .fold(f64::NEG_INFINITY, f64::max)
        .ceil()
        .min(h - 1.0);
    if x0 > x1 || y0 > y1 {
        return;
    }
    let edge = |a: [f64; 3], b: [f64; 3], x: f64, y: f64| {
        (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
    };
    // Each pixel samples the ray through its centre, which lies at integer image coordinates
    // (as ROS's CameraInfo has it, and the localizer's camera model): pixel (u, v) sees
    // u = fx·x/z + cx.
    for py in y0 as u32..=y1 as u32 {
        let y = py as f64;
        for px in x0 as u32..=x1 as u32 {
            let x = px as f64;
            let w0 = edge(proj[1], proj[2], x, y) / area;
            let w1 = edge(proj[2], proj[0], x, y) / area;
            let w2 = 1.0 - w0 - w1;
            // Top-left-free inclusive test: shared edges may be drawn twice, never missed.
            if w0 < -1e-9 || w1 < -1e-9 || w2 < -1e-9 {
                continue;
            }
            let inv_z = w0 * proj[0][2] + w1 * proj[1][2] + w2 * proj[2][2];
            let z = (1.0 / inv_z) as f32;
            let i = (py * k.width + px) as usize;
            if z < out.depth_m[i] {
                out.depth_m[i] = z;
                out.class[i] = class.0;
                out.shade[i] = shade;
            }
        }
    }
}

/// The optical frame from the body frame (x forward, y left, z up) of a camera pitched down
/// by `pitch_down_rad`, mounted at `offset_m` in the body frame.
pub fn body_from_camera(pitch_down_rad: f64, offset_m: [f64; 3]) -> Isometry3<f64> {
    // Optical axes in body coordinates: z forward (x), x right (-y), y down (-z).
    let base = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
    ));
    let pitch = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), pitch_down_rad);
    let r = nalgebra::UnitQuaternion::from_rotation_matrix(&(pitch * base));
    Isometry3::from_parts(
        nalgebra::Translation3::new(offset_m[0], offset_m[1], offset_m[2]),
        r,
    )
}
