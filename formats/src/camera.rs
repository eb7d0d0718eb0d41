//! The wearable's camera: a pinhole with plumb-bob (Brown–Conrady) distortion, as ROS
//! `sensor_msgs/CameraInfo` describes it, in the optical frame (z forward, x right, y down).
//!
//! ```
//! use nalgebra::Vector3;
//! use priormap_formats::camera::Camera;
//!
//! let camera = Camera::pinhole(848, 480, 606.0, 605.8, 423.7, 241.2);
//! // A point 10 m ahead and 1 m to the right lands right of the principal point.
//! let (u, v) = camera.project(&Vector3::new(1.0, 0.0, 10.0)).unwrap();
//! assert!((u - (423.7 + 60.6)).abs() < 1e-9 && (v - 241.2).abs() < 1e-9);
//! // Scoring at a quarter of the resolution scales the intrinsics with it.
//! let quarter = camera.scaled(0.25);
//! assert_eq!((quarter.width, quarter.height), (212, 120));
//! ```

use crate::ros2::CameraInfo;
use nalgebra::Vector3;

/// Intrinsics in pixels and plumb-bob distortion (k1, k2, p1, p2, k3; all zero for none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Image columns.
    pub width: u32,
    /// Image rows.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel centres at integers: the ROS convention).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Radial and tangential distortion: k1, k2, p1, p2, k3.
    pub distortion: [f64; 5],
}

impl Camera {
    /// A camera with no distortion.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Camera {
        Camera {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion: [0.0; 5],
        }
    }

    /// The camera a ROS `CameraInfo` describes (its `K` and plumb-bob `D`; missing
    /// coefficients are zero, a fifth-order rational model's extra terms are not modelled).
    pub fn from_camera_info(info: &CameraInfo) -> Camera {
        let mut distortion = [0.0; 5];
        for (d, v) in distortion.iter_mut().zip(&info.d) {
            *d = *v;
        }
        Camera {
            width: info.width,
            height: info.height,
            fx: info.k[0],
            fy: info.k[4],
            cx: info.k[2],
            cy: info.k[5],
            distortion,
        }
    }

    /// The `CameraInfo` of this camera (no rectification; projection = intrinsics).
    pub fn to_camera_info(&self) -> CameraInfo {
        let (fx, fy, cx, cy) = (self.fx, self.fy, self.cx, self.cy);
        CameraInfo {
            header: Default::default(),
            height: self.height,
            width: self.width,
            distortion_model: "plumb_bob".into(),
            d: self.distortion.to_vec(),
            k: [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        }
    }

    /// The same camera imaging at `factor` times the resolution (0.25: a quarter per side).
    pub fn scaled(&self, factor: f64) -> Camera {
        let side = |n: u32| ((n as f64 * factor).round() as u32).max(1);
        let (width, height) = (side(self.width), side(self.height));
        let (sx, sy) = (
            width as f64 / self.width as f64,
            height as f64 / self.height as f64,
        );
        Camera {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            // Scale the principal point about the image corner (pixel edges, not centres).
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            distortion: self.distortion,
        }
    }

    /// Whether the camera has distortion.
    pub fn is_distorted(&self) -> bool {
        self.distortion.iter().any(|&d| d != 0.0)
    }

    /// The pixel (u right, v down; may lie outside the image) of a point in the camera's
    /// optical frame, metres; `None` behind the camera. (A point wider off the axis than
    /// [`Camera::unfolded_r2`] gets the pixel the model folds it to, which no lens images:
    /// callers leave such points out.)
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        if p.z <= 0.0 {
            return None;
        }
        let (x, y) = self.distort(p.x / p.z, p.y / p.z);
        Some((self.fx * x + self.cx, self.fy * y + self.cy))
    }

    /// Normalized image coordinates after distortion.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        if !self.is_distorted() {
            return (x, y);
        }
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The squared radius (at depth 1: x² + y² of a ray (x, y, 1)) up to which the radial
    /// distortion still grows with the radius, where 1 + 3k₁r² + 5k₂r⁴ + 7k₃r⁶ first falls to
    /// 0; infinite where it does not below 10⁴ (no distortion, or pincushion). A barrel
    /// model folds a wider ray back towards the image's middle, where no real lens images
    /// it, so a point beyond belongs to no pixel.
    ///
    /// ```
    /// use priormap_formats::camera::Camera;
    /// let mut camera = Camera::pinhole(848, 480, 606.0, 606.0, 423.5, 239.5);
    /// assert_eq!(camera.unfolded_r2(), f64::INFINITY);
    /// camera.distortion = [-0.1, 0.0, 0.0, 0.0, 0.0];
    /// assert!((camera.unfolded_r2() - 1.0 / 0.3).abs() < 1e-9);
    /// ```
    pub fn unfolded_r2(&self) -> f64 {
        let [k1, k2, _, _, k3] = self.distortion;
        let growth = |q: f64| 1.0 + q * (3.0 * k1 + q * (5.0 * k2 + q * 7.0 * k3));
        // Squared radii a percent apart from 10⁻⁴ to 10⁴, then bisection.
        let at = |k: i32| 1e-4 * 1.01f64.powi(k);
        let Some(first) = (0..=1852).find(|&k| growth(at(k)) <= 0.0) else {
            return f64::INFINITY;
        };
        let (mut lo, mut hi) = (if first == 0 { 0.0 } else { at(first - 1) }, at(first));
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if growth(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// The unit ray (optical frame) through pixel (u, v): distortion undone by Newton's method
    /// on the distortion and its Jacobian, from the distorted coordinates (a few steps;
    /// iterating the distortion on its own diverged for strong pincushion). Where the model
    /// reaches no ray, as past the largest radius a strong barrel distortion gives, the
    /// result is some ray that [`Camera::project`] does not take back to (u, v).
    pub fn unproject(&self, u: f64, v: f64) -> Vector3<f64> {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        let (mut x, mut y) = (xd, yd);
        if self.is_distorted() {
            let [k1, k2, p1, p2, k3] = self.distortion;
            for _ in 0..50 {
                let (dx, dy) = self.distort(x, y);
                let (ex, ey) = (dx - xd, dy - yd);
                if ex.abs().max(ey.abs()) < 1e-14 {
                    break;
                }
                let r2 = x * x + y * y;
                let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
                // d radial / d(r²), twice: d radial / dx = 2x · slope.
                let slope = k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3);
                let j = [
                    [
                        radial + 2.0 * x * x * slope + 2.0 * p1 * y + 6.0 * p2 * x,
                        2.0 * x * y * slope + 2.0 * p1 * x + 2.0 * p2 * y,
                    ],
                    [
                        2.0 * x * y * slope + 2.0 * p1 * x + 2.0 * p2 * y,
                        radial + 2.0 * y * y * slope + 6.0 * p1 * y + 2.0 * p2 * x,
                    ],
                ];
                let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
                if !det.is_finite() || det.abs() <= 1e-12 {
                    break;
                }
                x -= (j[1][1] * ex - j[0][1] * ey) / det;
                y -= (j[0][0] * ey - j[1][0] * ex) / det;
            }
        }
        Vector3::new(x, y, 1.0).normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unprojecting_a_projected_point_gives_its_ray_back_under_distortion() {
        let mut camera = Camera::pinhole(848, 480, 606.0, 605.8, 423.7, 241.2);
        camera.distortion = [-0.05, 0.03, 0.001, -0.0005, -0.01];
        for p in [
            Vector3::new(0.0, 0.0, 5.0),
            Vector3::new(3.0, -1.5, 6.0),
            Vector3::new(-2.0, 1.0, 3.0),
        ] {
            let (u, v) = camera.project(&p).unwrap();
            let ray = camera.unproject(u, v);
            assert!(
                (ray - p.normalize()).norm() < 1e-9,
                "{p} → ({u}, {v}) → {ray}"
            );
        }
        assert!(camera.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        // Strong pincushion and barrel lenses too, out to the corners of a wide image (43° and
        // 49° off the axis): for the pincushion, iterating the distortion on its own diverged.
        for distortion in [[0.5, 0.1, 0.0, 0.0, 0.0], [-0.1, 0.0, 0.002, 0.001, 0.0]] {
            let camera = Camera {
                distortion,
                ..Camera::pinhole(212, 120, 106.0, 106.0, 105.5, 59.5)
            };
            for p in [Vector3::new(1.0, 0.6, 1.0), Vector3::new(-0.8, 0.5, 1.0)] {
                let (u, v) = camera.project(&p).unwrap();
                let ray = camera.unproject(u, v);
                assert!(
                    (ray - p.normalize()).norm() < 1e-9,
                    "{distortion:?}: {p} → ({u}, {v}) → {ray}"
                );
            }
        }
    }

    #[test]
    fn a_scaled_camera_sees_a_point_at_the_scaled_pixel() {
        let camera = Camera::pinhole(848, 480, 606.0, 605.8, 423.7, 241.2);
        let quarter = camera.scaled(0.25);
        let p = Vector3::new(1.2, -0.4, 7.0);
        let (u, v) = camera.project(&p).unwrap();
        let (uq, vq) = quarter.project(&p).unwrap();
        // Pixel edges scale: (u + 0.5) · s − 0.5.
        assert!(((u + 0.5) * 0.25 - 0.5 - uq).abs() < 1e-9);
        assert!(((v + 0.5) * 0.25 - 0.5 - vq).abs() < 1e-9);
    }
}
