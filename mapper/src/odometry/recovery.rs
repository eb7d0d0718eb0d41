//! Recovery when the motion model breaks: a stop, a turn on the spot, a long gap between the
//! scans kept. Guesses turn the last known heading at a constant rate, from standing still and
//! from the model's predicted position, over every yaw a walker can turn in the time since;
//! they are ranked by how much of the scan each fits before the best few are registered.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// The fastest turn looked for, degrees per second (a walker turning on the spot).
const MAX_TURN_DEG_PER_S: f64 = 120.0;
/// The yaw looked over at least, either way, degrees.
const MIN_TURN_DEG: f64 = 14.0;
/// The most the yaw at the sweep's end moves between neighbouring guesses, degrees.
const STEP_DEG: f64 = 3.5;
/// Guesses are ranked on every this many points of the scan.
const SAMPLE_STRIDE: usize = 4;
/// Guesses registered, the best-fitting first.
pub(super) const TRIES: usize = 3;

/// Yaws at the sweep's end to try, radians: every `STEP_DEG` or finer over ± the turn a walker
/// can make in `elapsed_s` seconds since the last known pose (at least ± `MIN_TURN_DEG`, at
/// most a half turn), 0 included.
pub(super) fn end_yaws_rad(elapsed_s: f64) -> Vec<f64> {
    let range_deg = (MAX_TURN_DEG_PER_S * elapsed_s.max(0.0)).clamp(MIN_TURN_DEG, 180.0);
    let n = (range_deg / STEP_DEG).ceil() as i32;
    (-n..=n)
        .map(|k| (range_deg * k as f64 / n as f64).to_radians())
        .collect()
}

/// Every `SAMPLE_STRIDE`th point: enough to rank guesses by.
pub(super) fn sample<P: Copy>(points: &[P]) -> Vec<P> {
    points.iter().step_by(SAMPLE_STRIDE).copied().collect()
}

/// `pose` turned by `yaw_rad` about the map's vertical through its position.
pub(super) fn turned(pose: &Isometry3<f64>, yaw_rad: f64) -> Isometry3<f64> {
    let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
    Isometry3::from_parts(pose.translation, turn * pose.rotation)
}

/// A pose at `position`'s translation with `heading`'s rotation.
pub(super) fn moved_to(heading: &Isometry3<f64>, position: &Isometry3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(position.translation.vector),
        heading.rotation,
    )
}

/// The `TRIES` of `guesses` that `fit` scores highest, best first; ties keep their order.
pub(super) fn best<G>(guesses: Vec<G>, fit: impl Fn(&G) -> f64) -> Vec<G> {
    let mut scored: Vec<(f64, G)> = guesses.into_iter().map(|g| (fit(&g), g)).collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    scored.into_iter().take(TRIES).map(|(_, g)| g).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaws_cover_a_walkers_turn_in_the_time_since() {
        let short = end_yaws_rad(0.1);
        assert_eq!(short.len() % 2, 1);
        assert!((short.last().unwrap().to_degrees() - MIN_TURN_DEG).abs() < 1e-9);
        let long = end_yaws_rad(0.5);
        assert!((long.last().unwrap().to_degrees() - 60.0).abs() < 1e-9);
        assert!(long.contains(&0.0));
        assert!((end_yaws_rad(60.0).last().unwrap().to_degrees() - 180.0).abs() < 1e-9);
        for w in long.windows(2) {
            assert!((w[1] - w[0]).to_degrees() <= STEP_DEG + 1e-9);
        }
    }

    #[test]
    fn a_turn_keeps_the_position_and_adds_yaw() {
        let pose = Isometry3::new(Vector3::new(3.0, 4.0, 1.5), Vector3::new(0.0, 0.0, 0.3));
        let t = turned(&pose, 0.2);
        assert_eq!(t.translation, pose.translation);
        assert!((t.rotation.euler_angles().2 - 0.5).abs() < 1e-12);
        let ranked = best(vec![1.0, 5.0, 3.0, 4.0], |g| *g);
        assert_eq!(ranked, vec![5.0, 4.0, 3.0]);
    }
}
