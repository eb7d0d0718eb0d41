//! A person walking a polyline: position, heading and the sway of a hand or head, as a
//! smooth function of time. Body frame: x forward, y left, z up.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// One leg of a walk: go to `to_xy_m`, or stand still turned to `face_yaw_rad` for a while.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Leg {
    /// Walk in a straight line to this point.
    To([f64; 2]),
    /// Stand, turning in place to this heading (radians, counter-clockwise from +x), then wait.
    Wait {
        /// Heading to face.
        face_yaw_rad: f64,
        /// Time standing, seconds.
        duration_s: f64,
    },
}

/// A timed walk along legs.
#[derive(Debug, Clone)]
pub struct Walk {
    /// (time s, x, y, heading rad) knots, one per leg end.
    knots: Vec<(f64, f64, f64, f64)>,
    /// Height of the carried sensor above the ground, metres.
    pub height_m: f64,
    /// Sway amplitude scale (1 = a hand-held scanner; 0 = none).
    pub sway: f64,
}

/// Turning speed while standing, radians per second.
const TURN_RATE_RAD_S: f64 = 1.2;

impl Walk {
    /// A walk from `start` (x, y, heading) along `legs` at `speed_m_s`.
    pub fn new(start: [f64; 3], legs: &[Leg], speed_m_s: f64, height_m: f64, sway: f64) -> Walk {
        let mut knots = vec![(0.0, start[0], start[1], start[2])];
        for leg in legs {
            let &(t, x, y, yaw) = knots.last().unwrap_or(&(0.0, 0.0, 0.0, 0.0));
            match *leg {
                Leg::To([nx, ny]) => {
                    let d = ((nx - x).powi(2) + (ny - y).powi(2)).sqrt();
                    let heading = (ny - y).atan2(nx - x);
                    // Turn toward the new direction first, then walk.
                    let turn = wrap(heading - yaw).abs() / TURN_RATE_RAD_S;
                    knots.push((t + turn, x, y, yaw + wrap(heading - yaw)));
                    knots.push((t + turn + d / speed_m_s, nx, ny, yaw + wrap(heading - yaw)));
                }
                Leg::Wait {
                    face_yaw_rad,
                    duration_s,
                } => {
                    let turn = wrap(face_yaw_rad - yaw).abs() / TURN_RATE_RAD_S;
                    knots.push((t + turn, x, y, yaw + wrap(face_yaw_rad - yaw)));
                    knots.push((t + turn + duration_s, x, y, yaw + wrap(face_yaw_rad - yaw)));
                }
            }
        }
        Walk {
            knots,
            height_m,
            sway,
        }
    }

    /// Total duration, seconds.
    pub fn duration_s(&self) -> f64 {
        self.knots.last().map_or(0.0, |k| k.0)
    }

    /// Ground position and heading at time `t_s` (clamped to the walk).
    pub fn ground_at(&self, t_s: f64) -> (f64, f64, f64, bool) {
        let t = t_s.clamp(0.0, self.duration_s());
        let k = self
            .knots
            .partition_point(|k| k.0 <= t)
            .clamp(1, self.knots.len().max(2) - 1);
        let (a, b) = (self.knots[k - 1], self.knots[k.min(self.knots.len() - 1)]);
        let u = if b.0 > a.0 {
            (t - a.0) / (b.0 - a.0)
        } else {
            1.0
        };
        let moving = (b.1 - a.1).abs() + (b.2 - a.2).abs() > 1e-9;
        (
            a.1 + u * (b.1 - a.1),
            a.2 + u * (b.2 - a.2),
            a.3 + u * (b.3 - a.3),
            moving,
        )
    }

    /// The carried sensor's pose `map_from_body` at `t_s`, `ground_z_m` under it.
    pub fn pose_at(&self, t_s: f64, ground_z_m: f64) -> Isometry3<f64> {
        let (x, y, yaw, moving) = self.ground_at(t_s);
        let w = if moving { self.sway } else { 0.2 * self.sway };
        let step = std::f64::consts::TAU * 0.9 * t_s;
        let lateral = 0.03 * w * step.sin();
        let bob = 0.02 * w * (2.0 * step).sin();
        let roll = 0.03 * w * step.sin();
        let pitch = 0.02 * w * (2.0 * step + 0.7).sin() + 0.01 * w * (0.31 * t_s).sin();
        let yaw_sway = 0.015 * w * (step + 1.1).sin();
        let (s, c) = yaw.sin_cos();
        let position = Vector3::new(
            x - s * lateral,
            y + c * lateral,
            ground_z_m + self.height_m + bob,
        );
        let rotation = UnitQuaternion::from_euler_angles(roll, pitch, yaw + yaw_sway);
        Isometry3::from_parts(Translation3::from(position), rotation)
    }
}

/// An angle wrapped into (-π, π].
pub fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r - t
    } else {
        r
    }
}
