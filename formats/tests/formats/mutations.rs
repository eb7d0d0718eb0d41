//! Every parser over thousands of seeded mutations of valid files: errors are fine, panics are
//! not. (The cargo-fuzz targets in `fuzz/` search far deeper; this runs on every CI run.)

use std::path::Path;

use priormap_formats::cloud::Labels;
use priormap_formats::io::pcd::{self, PcdEncoding};
use priormap_formats::io::{read_cloud_bytes, write_cloud, ReadOptions};
use priormap_formats::map::{tile, Tile, TileId};
use priormap_formats::{LabelScheme, PointCloud};

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(rng: &mut Rng, valid: &[u8]) -> Vec<u8> {
    let mut b = valid.to_vec();
    for _ in 0..1 + rng.below(4) {
        match rng.below(6) {
            0 if !b.is_empty() => {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
            1 if !b.is_empty() => {
                let i = rng.below(b.len());
                b[i] = [0x00, 0xff, 0x7f, 0x80, b'9', b'-'][rng.below(6)];
            }
            2 => b.truncate(rng.below(b.len() + 1)),
            3 if !b.is_empty() => {
                let i = rng.below(b.len());
                let len = rng.below(64).min(b.len() - i);
                let chunk: Vec<u8> = b[i..i + len].to_vec();
                let at = rng.below(b.len());
                b.splice(at..at, chunk);
            }
            4 if b.len() >= 4 => {
                let i = rng.below(b.len() - 3);
                b[i..i + 4].copy_from_slice(&[0xff, 0xff, 0xff, 0x7f]);
            }
            _ => {
                let at = rng.below(b.len() + 1);
                b.insert(at, (rng.next() & 0xff) as u8);
            }
        }
    }
    b
}

fn sample() -> PointCloud {
    let mut c = PointCloud::from_points(
        [0.0; 3],
        (0..60).map(|i| [i as f64 * 0.1, (i % 7) as f64, 1.5]),
    );
    c.intensity = Some((0..60).map(|i| i as f32).collect());
    c.rgb = Some((0..60).map(|i| [i as u8, 2 * i as u8, 3]).collect());
    c.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: (0..60).map(|i| i % 9).collect(),
    });
    c
}

fn file_bytes(name: &str, cloud: &PointCloud) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    write_cloud(&p, cloud).unwrap();
    std::fs::read(p).unwrap()
}

fn survive(name: &str, valid: &[u8], rounds: usize, parse: impl Fn(&[u8])) {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15 ^ name.len() as u64);
    for round in 0..rounds {
        let input = mutate(&mut rng, valid);
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| parse(&input)));
        assert!(
            outcome.is_ok(),
            "{name}: round {round} panicked on a mutated file of {} bytes",
            input.len()
        );
    }
}

#[test]
fn cloud_readers_never_panic_on_mutated_files() {
    let cloud = sample();
    let mut kitti = cloud.clone();
    kitti.labels = None;
    let mut inputs = vec![
        ("m.pcd", file_bytes("m.pcd", &cloud)),
        ("m.ply", file_bytes("m.ply", &cloud)),
        ("m.las", file_bytes("m.las", &cloud)),
        ("m.laz", file_bytes("m.laz", &cloud)),
        ("m.bin", file_bytes("m.bin", &kitti)),
    ];
    for (name, enc) in [
        ("a.pcd", PcdEncoding::Ascii),
        ("z.pcd", PcdEncoding::BinaryCompressed),
    ] {
        let mut b = Vec::new();
        pcd::write(&cloud, enc, &mut b).unwrap();
        inputs.push((name, b));
    }
    let ply_ascii = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n1 2 3 4\n5 6 7 8\n9 10 11 12\n3 0 1 2\n";
    inputs.push(("a.ply", ply_ascii.as_bytes().to_vec()));
    for (name, valid) in &inputs {
        // The LAZ decoder can take seconds on a corrupt arithmetic-coded stream: fewer rounds.
        let rounds = if name.ends_with(".laz") { 150 } else { 1500 };
        survive(name, valid, rounds, |b| {
            let _ = read_cloud_bytes(Path::new(name), b.to_vec(), &ReadOptions::default());
        });
    }
}

#[test]
fn tile_decoder_never_panics_on_mutated_tiles() {
    let t = Tile {
        id: TileId { x: -2, y: 3 },
        points: sample(),
        rasters: Vec::new(),
    };
    let valid = tile::encode(&t);
    survive("tile", &valid, 3000, |b| {
        let _ = tile::decode(Path::new("t.pmt"), b);
    });
}
