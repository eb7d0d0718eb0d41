//! Whether the user is walking, from the accelerometer: each step shakes the magnitude of the
//! specific force (a standard deviation of 0.7–3 m/s² by pace and mounting), standing still barely
//! does. The tracker keeps a walker's velocity through frames that fail to match and holds a
//! standing user still.

use std::collections::VecDeque;

/// The accelerometer's recent magnitudes and the walking test on them.
#[derive(Debug, Clone)]
pub struct WalkingDetector {
    /// (stamp in seconds, |specific force| in m/s²), oldest first, spanning `window_s`.
    samples: VecDeque<(f64, f64)>,
    window_s: f64,
    threshold_m_s2: f64,
}

impl Default for WalkingDetector {
    /// A one-second window; walking above 0.4 m/s² of standard deviation (a slow, smooth
    /// gait gives about 0.7; standing, under 0.2).
    fn default() -> Self {
        WalkingDetector::new(1.0, 0.4)
    }
}

impl WalkingDetector {
    /// A detector over the last `window_s` seconds that calls a standard deviation of the
    /// magnitude above `threshold_m_s2` walking.
    pub fn new(window_s: f64, threshold_m_s2: f64) -> WalkingDetector {
        WalkingDetector {
            samples: VecDeque::new(),
            window_s,
            threshold_m_s2,
        }
    }

    /// Takes one accelerometer sample (m/s², any frame) taken at `stamp_s`.
    pub fn push(&mut self, stamp_s: f64, accel_m_s2: [f64; 3]) {
        let [x, y, z] = accel_m_s2;
        let magnitude = (x * x + y * y + z * z).sqrt();
        if !magnitude.is_finite() {
            return;
        }
        // A sample from before the newest (a reordered message) restarts the window.
        if self.samples.back().is_some_and(|&(t, _)| stamp_s < t) {
            self.samples.clear();
        }
        self.samples.push_back((stamp_s, magnitude));
        while self
            .samples
            .front()
            .is_some_and(|&(t, _)| t < stamp_s - self.window_s)
        {
            self.samples.pop_front();
        }
    }

    /// Whether the user walks: `None` until the window holds at least ten samples over
    /// half its span.
    pub fn walking(&self) -> Option<bool> {
        let (first, last) = (self.samples.front()?, self.samples.back()?);
        if self.samples.len() < 10 || last.0 - first.0 < 0.5 * self.window_s {
            return None;
        }
        let n = self.samples.len() as f64;
        let mean = self.samples.iter().map(|s| s.1).sum::<f64>() / n;
        let var = self
            .samples
            .iter()
            .map(|s| (s.1 - mean).powi(2))
            .sum::<f64>()
            / n;
        Some(var.sqrt() > self.threshold_m_s2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps at 1.8 Hz shaking gravity by ±2.5 m/s² are walking; ±0.3 m/s² of sway is not;
    /// too few samples say nothing.
    #[test]
    fn steps_are_walking_and_sway_is_not() {
        let run = |amplitude: f64| {
            let mut d = WalkingDetector::default();
            for i in 0..400 {
                let t = i as f64 / 200.0;
                let bob = amplitude * (std::f64::consts::TAU * 1.8 * t).sin();
                d.push(t, [0.1, 9.81 + bob, 0.2]);
            }
            d.walking()
        };
        assert_eq!(run(2.5), Some(true));
        assert_eq!(run(0.3), Some(false));
        let mut d = WalkingDetector::default();
        d.push(0.0, [0.0, 9.81, 0.0]);
        assert_eq!(d.walking(), None);
    }
}
