//! The photometric half of coloured ICP (Park, Zhou and Koltun, 2017): each point's shade (its
//! colour's luminance, or its LiDAR intensity when it has no colour) and, on the target, the
//! shade's gradient along the local surface, so a moved source point can be compared with the
//! shade the target surface has just where it lands.
//!
//! A stereo camera's colour and a LiDAR's intensity are on different scales, so each cloud's
//! shades are normalized (zero mean, unit variance) and the registration fits an affine map
//! from source shades to target shades over its correspondences as it goes.

use nalgebra::{Matrix3, Vector3};
use priormap_formats::PointCloud;
use rayon::prelude::*;

use crate::neighbors::{LocalShape, Neighbors};

/// Each point's shade, normalized to zero mean and unit variance over the cloud: the
/// luminance of its colour (Rec. 709 weights of the sRGB values) or else its intensity.
/// `None` when the cloud has neither, or all its shades are equal.
pub fn shades(cloud: &PointCloud) -> Option<Vec<f64>> {
    let raw: Vec<f64> = match (&cloud.rgb, &cloud.intensity) {
        (Some(rgb), _) => rgb
            .iter()
            .map(|c| 0.2126 * c[0] as f64 + 0.7152 * c[1] as f64 + 0.0722 * c[2] as f64)
            .collect(),
        (None, Some(intensity)) => intensity.iter().map(|&v| v as f64).collect(),
        (None, None) => return None,
    };
    let n = raw.len() as f64;
    let mean = raw.iter().sum::<f64>() / n;
    let sd = (raw.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    (sd > 1e-9).then(|| raw.iter().map(|v| (v - mean) / sd).collect())
}

/// The gradient of `shades` at every point, per metre, within the plane of its `k` nearest
/// neighbours (`shapes` gives each plane's normal): the least-squares fit of the neighbours'
/// shade differences to their offsets projected onto the plane. Zero where the neighbours
/// span no plane.
pub fn gradients(
    nn: &Neighbors,
    shapes: &[LocalShape],
    shades: &[f64],
    k: usize,
) -> Vec<Vector3<f64>> {
    nn.points
        .par_iter()
        .zip(shapes)
        .enumerate()
        .map(|(i, (&p, shape))| {
            let at = |j: usize| {
                let q = nn.points[j];
                Vector3::new(
                    (q[0] - p[0]) as f64,
                    (q[1] - p[1]) as f64,
                    (q[2] - p[2]) as f64,
                )
            };
            let n = shape.normal;
            let mut a = Matrix3::zeros();
            let mut b = Vector3::zeros();
            for (j, _) in nn.k_nearest(p, k) {
                let offset = at(j);
                let u = offset - n * n.dot(&offset);
                a += u * u.transpose();
                b += u * (shades[j] - shades[i]);
            }
            // The normal's own row pins the gradient to the plane (b has no normal part).
            let scale = a.trace().max(1e-12);
            (a + n * n.transpose() * scale)
                .try_inverse()
                .map_or_else(Vector3::zeros, |inv| inv * b)
        })
        .collect()
}

/// The affine map from source shades to target shades that best fits the pairs whose moments
/// were summed: `target ≈ gain · source + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShadeMap {
    /// Slope, target shade per source shade.
    pub gain: f64,
    /// Target shade of a source shade of zero.
    pub offset: f64,
}

/// Sums of a set of (source shade s, target shade t) pairs: count, Σs, Σt, Σs², Σst.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ShadeMoments(pub [f64; 5]);

impl ShadeMoments {
    /// Adds one pair.
    pub fn add(&mut self, s: f64, t: f64) {
        let m = &mut self.0;
        m[0] += 1.0;
        m[1] += s;
        m[2] += t;
        m[3] += s * s;
        m[4] += s * t;
    }

    /// Both sets of pairs.
    pub fn merged(self, o: &ShadeMoments) -> ShadeMoments {
        ShadeMoments(std::array::from_fn(|k| self.0[k] + o.0[k]))
    }

    /// The least-squares map, if the pairs are enough and their source shades vary.
    pub fn fit(&self) -> Option<ShadeMap> {
        let [n, s, t, ss, st] = self.0;
        if n < 10.0 {
            return None;
        }
        let var = ss / n - (s / n).powi(2);
        if var <= 1e-9 {
            return None;
        }
        let gain = (st / n - s / n * t / n) / var;
        Some(ShadeMap {
            gain,
            offset: t / n - gain * s / n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::neighbors::local_shapes;

    #[test]
    fn a_shade_ramp_on_a_tilted_plane_has_its_slope_along_the_plane() {
        // A plane z = 0.5 x with the shade rising 2 per metre along the plane's own x.
        let mut xyz = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let x = i as f32 * 0.1;
                xyz.push([x, j as f32 * 0.1, 0.5 * x]);
            }
        }
        let along = (1.0f64 + 0.25).sqrt();
        let shade: Vec<f64> = xyz.iter().map(|p| 2.0 * p[0] as f64 * along).collect();
        let nn = Neighbors::new(xyz);
        let shapes = local_shapes(&nn, 10);
        let g = gradients(&nn, &shapes, &shade, 10);
        let expected = Vector3::new(1.0, 0.0, 0.5).normalize() * 2.0;
        assert!((g[210] - expected).norm() < 1e-6, "{:?}", g[210]);
    }

    #[test]
    fn the_affine_map_between_shades_is_recovered() {
        let mut m = ShadeMoments::default();
        for k in 0..50 {
            let s = k as f64 * 0.1 - 2.0;
            m.add(s, -0.5 * s + 0.25);
        }
        let fit = m.fit().unwrap();
        assert!((fit.gain + 0.5).abs() < 1e-9 && (fit.offset - 0.25).abs() < 1e-9);
        assert!(ShadeMoments::default().fit().is_none());
    }
}
