//! A perfect labelled map of a scene: the truth mesh sampled evenly, each point taking its
//! triangle's class and its material's reflectivity as intensity. Localizer tests and benchmarks match against it, so their errors are the
//! localizer's alone, not the mapper's.

use priormap_formats::cloud::Labels;
use priormap_formats::{LabelScheme, PointCloud};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::mesh::TriMesh;

/// Standard deviation of the simulated intensity about the surface's reflectivity.
pub const INTENSITY_NOISE: f64 = 0.05;

/// Samples `mesh` with about one point per `spacing_m`² of surface (uniform within each
/// triangle, seeded), labelled in the priormap taxonomy, with the surface's reflectivity
/// (0..1, noise of [`INTENSITY_NOISE`]) as intensity.
pub fn sample_mesh(mesh: &TriMesh, spacing_m: f64, seed: u64) -> PointCloud {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // A stream of its own, so the positions stay those of the seed.
    let mut noise = ChaCha8Rng::seed_from_u64(seed ^ 0x1a7e_5175);
    let mut points: Vec<[f64; 3]> = Vec::new();
    let mut ids: Vec<u32> = Vec::new();
    let mut intensity: Vec<f32> = Vec::new();
    let per_m2 = 1.0 / (spacing_m * spacing_m);
    for t in 0..mesh.len() {
        let [a, b, c] = mesh.corners(t).map(|v| v.map(f64::from));
        let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let ac = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let cross = [
            ab[1] * ac[2] - ab[2] * ac[1],
            ab[2] * ac[0] - ab[0] * ac[2],
            ab[0] * ac[1] - ab[1] * ac[0],
        ];
        let area = 0.5 * cross.iter().map(|v| v * v).sum::<f64>().sqrt();
        // Whole points plus one more with the fractional remainder's probability.
        let expected = area * per_m2;
        let n = expected.floor() as usize + usize::from(rng.random::<f64>() < expected.fract());
        for _ in 0..n {
            let (mut u, mut v): (f64, f64) = (rng.random(), rng.random());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            points.push(std::array::from_fn(|k| a[k] + u * ab[k] + v * ac[k]));
            ids.push(mesh.class[t].0 as u32);
            let noisy =
                mesh.material[t].reflectivity() as f64 + INTENSITY_NOISE * super::gauss(&mut noise);
            intensity.push(noisy.clamp(0.0, 1.0) as f32);
        }
    }
    let mut cloud = PointCloud::from_points([0.0; 3], points);
    cloud.intensity = Some(intensity);
    cloud.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids,
    });
    cloud
}
