//! Writes `maps/sample/corner.ply`, the small labelled street corner the demo imports.
//!
//! A 40 m × 40 m corner in a local frame (x east, y north, metres): asphalt road, a sidewalk
//! raised 15 cm behind a curb, a zebra crosswalk of painted stripes, a tactile warning plate at
//! its sidewalk end, a building façade and a pole. Deterministic: the same file every run.
//!
//! Run with `cargo run -p priormap --example make_sample`.

use priormap_formats::cloud::Labels;
use priormap_formats::io::write_cloud;
use priormap_formats::{ClassId, LabelScheme, PointCloud};

/// A deterministic jitter in [-1, 1) from an integer.
fn noise(i: u64) -> f64 {
    let mut x = i.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    x ^= x >> 31;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 29;
    (x >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn surface_class(x: f64, y: f64) -> (ClassId, f64, f32) {
    let on_sidewalk = x > 2.15 && y > 2.15;
    let in_curb = (x > 2.0 && y > 2.0) && !on_sidewalk;
    let crosswalk = (4.0..8.0).contains(&x) && (-10.0..2.0).contains(&y);
    if in_curb {
        (ClassId::CURB, 0.15, 40.0)
    } else if on_sidewalk && (4.0..8.0).contains(&x) && y < 2.75 {
        (ClassId::TACTILE_WARNING, 0.16, 55.0)
    } else if on_sidewalk {
        (ClassId::SIDEWALK, 0.15, 30.0)
    } else if crosswalk && ((y + 10.0) / 0.5).floor() as i64 % 2 == 0 {
        (ClassId::CROSSWALK, 0.0, 85.0)
    } else {
        (ClassId::ROAD, 0.0, 10.0)
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let spacing_m = 0.3;
    let mut pts = Vec::new();
    let mut classes = Vec::new();
    let mut intensity = Vec::new();
    let mut k = 0u64;
    let mut push = |p: [f64; 3], c: ClassId, i: f32| {
        k += 1;
        pts.push([
            p[0] + 0.05 * noise(3 * k),
            p[1] + 0.05 * noise(3 * k + 1),
            p[2] + 0.01 * noise(3 * k + 2),
        ]);
        classes.push(c);
        intensity.push(i);
    };
    // Ground: road, curb, sidewalk, crosswalk stripes, tactile plate.
    let steps = (40.0 / spacing_m) as i64;
    for a in 0..steps {
        for b in 0..steps {
            let (x, y) = (-18.0 + a as f64 * spacing_m, -18.0 + b as f64 * spacing_m);
            if y > 16.0 && x > 2.0 {
                continue; // inside the building
            }
            let (c, z, i) = surface_class(x, y);
            push([x, y, z], c, i);
        }
    }
    // Curb faces: vertical 15 cm steps along x = 2 and y = 2.
    for a in 0..((20.0 / 0.1) as i64) {
        let t = 2.0 + a as f64 * 0.1;
        for h in [0.05, 0.1] {
            push([2.0, t, h], ClassId::CURB, 40.0);
            push([t, 2.0, h], ClassId::CURB, 40.0);
        }
    }
    // Building façade along y = 16 from x = 2 to 22, 8 m tall.
    for a in 0..((20.0 / spacing_m) as i64) {
        for b in 0..((8.0 / spacing_m) as i64) {
            push(
                [
                    2.0 + a as f64 * spacing_m,
                    16.0,
                    0.15 + b as f64 * spacing_m,
                ],
                ClassId::BUILDING,
                20.0,
            );
        }
    }
    // A pole at (10, 4): 4 m tall, 10 cm radius.
    for b in 0..40 {
        for s in 0..8 {
            let ang = s as f64 * std::f64::consts::TAU / 8.0;
            push(
                [
                    10.0 + 0.1 * ang.cos(),
                    4.0 + 0.1 * ang.sin(),
                    0.15 + b as f64 * 0.1,
                ],
                ClassId::POLE,
                25.0,
            );
        }
    }
    let mut cloud = PointCloud::from_points([0.0; 3], pts);
    cloud.rgb = Some(
        classes
            .iter()
            .map(|c| c.info().map_or([0, 0, 0], |i| i.rgb))
            .collect(),
    );
    cloud.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: classes.iter().map(|c| c.0 as u32).collect(),
    });
    cloud.intensity = Some(intensity);
    let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/sample/corner.ply");
    std::fs::create_dir_all(out.parent().ok_or("no parent")?)?;
    write_cloud(&out, &cloud)?;
    println!("wrote {} points to {}", cloud.len(), out.display());
    Ok(())
}
