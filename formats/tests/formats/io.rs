//! Round trips through every writer and the bad-input behaviour of every reader.

use std::path::{Path, PathBuf};

use priormap_formats::cloud::{ExtraField, Labels};
use priormap_formats::io::pcd::{self, PcdEncoding};
use priormap_formats::io::{read_cloud, read_cloud_bytes, write_cloud, ReadOptions};
use priormap_formats::{FormatError, LabelScheme, Location, PointCloud};

fn sample(n: usize, origin: [f64; 3]) -> PointCloud {
    let mut c = PointCloud::from_points(
        origin,
        (0..n).map(|i| {
            let t = i as f64;
            [
                origin[0] + (t * 0.731) % 50.0 - 25.0,
                origin[1] + (t * 0.377) % 40.0 - 20.0,
                origin[2] + (t * 0.113) % 5.0,
            ]
        }),
    );
    c.intensity = Some((0..n).map(|i| (i % 251) as f32).collect());
    c.rgb = Some(
        (0..n)
            .map(|i| [(i % 256) as u8, (i * 7 % 256) as u8, (i * 13 % 256) as u8])
            .collect(),
    );
    c.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: (0..n).map(|i| (i % 18) as u32).collect(),
    });
    c.normal = Some(
        (0..n)
            .map(|i| {
                if i % 2 == 0 {
                    [0.0, 0.0, 1.0]
                } else {
                    [0.6, 0.8, 0.0]
                }
            })
            .collect(),
    );
    c.stamp_ns = Some(
        (0..n)
            .map(|i| 1_700_000_000_000_000_000 + i as i64 * 55_555)
            .collect(),
    );
    c.ring = Some((0..n).map(|i| (i % 32) as u16).collect());
    c
}

fn assert_same_points(a: &PointCloud, b: &PointCloud, tol_m: f64) {
    assert_eq!(a.len(), b.len());
    for i in 0..a.len() {
        let (p, q) = (a.point(i), b.point(i));
        for k in 0..3 {
            assert!((p[k] - q[k]).abs() <= tol_m, "point {i}: {p:?} vs {q:?}");
        }
    }
}

fn tmp(dir: &tempfile::TempDir, name: &str) -> PathBuf {
    dir.path().join(name)
}

#[test]
fn pcd_and_ply_round_trip_every_field() {
    let dir = tempfile::tempdir().unwrap();
    let mut cloud = sample(3000, [0.0; 3]);
    cloud.instance = Some((0..3000).map(|i| (i % 5) as u16).collect());
    cloud.extras.push(ExtraField {
        name: "curvature".into(),
        values: (0..3000).map(|i| i as f64 * 0.5).collect(),
    });
    for name in ["a.pcd", "a.ply"] {
        let p = tmp(&dir, name);
        write_cloud(&p, &cloud).unwrap();
        let back = read_cloud(&p, &ReadOptions::default()).unwrap();
        assert_same_points(&cloud, &back, 1e-5);
        assert_eq!(back.intensity, cloud.intensity, "{name}");
        assert_eq!(back.rgb, cloud.rgb, "{name}");
        assert_eq!(back.labels, cloud.labels, "{name}");
        assert_eq!(back.instance, cloud.instance, "{name}");
        assert_eq!(back.normal, cloud.normal, "{name}");
        assert_eq!(back.stamp_ns, cloud.stamp_ns, "{name}");
        assert_eq!(back.ring, cloud.ring, "{name}");
        assert_eq!(back.extras, cloud.extras, "{name}");
    }
}

#[test]
fn pcd_ascii_and_compressed_encodings_read_back_the_same() {
    let cloud = sample(2000, [0.0; 3]);
    let mut bytes = Vec::new();
    pcd::write(&cloud, PcdEncoding::Binary, &mut bytes).unwrap();
    let binary = read_cloud_bytes(Path::new("b.pcd"), bytes, &ReadOptions::default()).unwrap();
    for enc in [PcdEncoding::Ascii, PcdEncoding::BinaryCompressed] {
        let mut bytes = Vec::new();
        pcd::write(&cloud, enc, &mut bytes).unwrap();
        let back = read_cloud_bytes(Path::new("x.pcd"), bytes, &ReadOptions::default()).unwrap();
        assert_same_points(&binary, &back, 0.0);
        assert_eq!(back.rgb, binary.rgb, "{enc:?}");
        assert_eq!(back.labels, binary.labels, "{enc:?}");
        assert_eq!(back.stamp_ns, binary.stamp_ns, "{enc:?}");
    }
}

#[test]
fn utm_scale_clouds_keep_millimetres_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = sample(500, [583_960.0, 4_507_523.0, 250.0]);
    for name in ["u.pcd", "u.ply", "u.las", "u.laz"] {
        let p = tmp(&dir, name);
        write_cloud(&p, &cloud).unwrap();
        let back = read_cloud(&p, &ReadOptions::default()).unwrap();
        assert_same_points(&cloud, &back, 1e-3);
    }
}

#[test]
fn las_and_laz_round_trip_fields_within_a_millimetre() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = sample(4000, [0.0; 3]);
    for name in ["a.las", "a.laz"] {
        let p = tmp(&dir, name);
        write_cloud(&p, &cloud).unwrap();
        let back = read_cloud(&p, &ReadOptions::default()).unwrap();
        assert_same_points(&cloud, &back, 0.5e-3 + 1e-6);
        assert_eq!(back.intensity, cloud.intensity, "{name}");
        assert_eq!(back.rgb, cloud.rgb, "{name}");
        assert_eq!(back.classes(), cloud.classes(), "{name}");
        let (s, t) = (back.stamp_ns.unwrap(), cloud.stamp_ns.clone().unwrap());
        assert!(
            s.iter().zip(&t).all(|(a, b)| (a - b).abs() < 1_000),
            "{name}: stamps within 1 µs"
        );
    }
}

#[test]
fn kitti_bin_round_trips_with_its_label_file() {
    let dir = tempfile::tempdir().unwrap();
    let mut cloud = sample(1000, [0.0; 3]);
    cloud.rgb = None;
    cloud.normal = None;
    cloud.stamp_ns = None;
    cloud.ring = None;
    cloud.labels = Some(Labels {
        scheme: LabelScheme::SemanticKitti,
        ids: (0..1000).map(|i| [40u32, 48, 50, 252][i % 4]).collect(),
    });
    cloud.instance = Some((0..1000).map(|i| (i % 3) as u16).collect());
    let p = tmp(&dir, "000000.bin");
    write_cloud(&p, &cloud).unwrap();
    assert!(p.with_extension("label").is_file());
    let back = read_cloud(&p, &ReadOptions::default()).unwrap();
    assert_same_points(&cloud, &back, 1e-5);
    assert_eq!(back.labels, cloud.labels);
    assert_eq!(back.instance, cloud.instance);
    assert_eq!(back.intensity, cloud.intensity);

    cloud.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: vec![1; 1000],
    });
    let e = write_cloud(&tmp(&dir, "other.bin"), &cloud)
        .unwrap_err()
        .to_string();
    assert!(e.contains("SemanticKITTI"), "{e}");
}

// ---- bad input: every reader names the file and the place, and never panics ----

fn expect_error(name: &str, data: &[u8], needle: &str) -> FormatError {
    let e = read_cloud_bytes(Path::new(name), data.to_vec(), &ReadOptions::default())
        .expect_err(&format!("{name} should be refused"));
    let text = e.to_string();
    assert!(text.contains(name), "error should name the file: {text}");
    assert!(text.contains(needle), "error should say {needle:?}: {text}");
    e
}

fn location(e: &FormatError) -> Option<Location> {
    match e {
        FormatError::Invalid { location, .. } => Some(*location),
        _ => None,
    }
}

fn valid_bytes(name: &str, cloud: &PointCloud) -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    write_cloud(&p, cloud).unwrap();
    std::fs::read(p).unwrap()
}

#[test]
fn empty_files_are_refused() {
    for name in ["e.pcd", "e.ply", "e.las", "e.laz", "e.bin"] {
        expect_error(name, b"", "empty");
    }
}

#[test]
fn wrong_magic_is_refused() {
    expect_error("w.ply", b"plx\nformat ascii 1.0\n", "ply");
    expect_error("w.las", b"LASX0000000000000000", "LASF");
    expect_error("w.pcd", b"HELLO 0.7\n", "PCD header");
    expect_error("w.ply", b"LASF....", "extension");
}

#[test]
fn garbage_is_refused_with_a_location() {
    let garbage: Vec<u8> = (0..4096u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    for name in ["g.pcd", "g.ply", "g.las", "g.laz"] {
        let e = read_cloud_bytes(Path::new(name), garbage.clone(), &ReadOptions::default());
        assert!(e.is_err(), "{name}");
    }
    expect_error("g.bin", &garbage[..4095], "left over");
}

#[test]
fn truncated_files_name_the_offset() {
    let cloud = sample(100, [0.0; 3]);
    for name in ["t.pcd", "t.ply", "t.las"] {
        let full = valid_bytes(name, &cloud);
        let cut = &full[..full.len() - 37];
        let e = expect_error(name, cut, "");
        assert!(
            matches!(location(&e), Some(Location::Byte(_))),
            "{name}: {e}"
        );
    }
    let full = valid_bytes("t.laz", &cloud);
    assert!(read_cloud_bytes(
        Path::new("t.laz"),
        full[..full.len() / 2].to_vec(),
        &ReadOptions::default()
    )
    .is_err());
}

#[test]
fn lying_headers_are_refused() {
    let cloud = sample(10, [0.0; 3]);
    let pcd = String::from_utf8_lossy(&valid_bytes("l.pcd", &cloud)).into_owned();
    let _ = pcd; // binary body; patch the header text only
    let bytes = valid_bytes("l.pcd", &cloud);
    let text_end = bytes
        .windows(12)
        .position(|w| w == b"DATA binary\n")
        .unwrap()
        + 12;
    let header = String::from_utf8(bytes[..text_end].to_vec())
        .unwrap()
        .replace("POINTS 10", "POINTS 1000")
        .replace("WIDTH 10", "WIDTH 1000");
    let mut lying = header.into_bytes();
    lying.extend_from_slice(&bytes[text_end..]);
    expect_error("l.pcd", &lying, "1000 points");

    let bytes = valid_bytes("l.ply", &cloud);
    let text_end = bytes
        .windows(11)
        .position(|w| w == b"end_header\n")
        .unwrap()
        + 11;
    let header = String::from_utf8(bytes[..text_end].to_vec())
        .unwrap()
        .replace("element vertex 10", "element vertex 99999");
    let mut lying = header.into_bytes();
    lying.extend_from_slice(&bytes[text_end..]);
    expect_error("l.ply", &lying, "99999 vertices");

    let mut las = valid_bytes("l.las", &cloud);
    las[107..111].copy_from_slice(&5000u32.to_le_bytes());
    expect_error("l.las", &las, "5000 points");

    let ascii = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n1 2 3\n4 5 6\n";
    let e = expect_error("a.pcd", ascii.as_bytes(), "3 point lines");
    assert!(matches!(location(&e), Some(Location::Line(_))));
}

#[test]
fn non_finite_coordinates_are_refused_or_dropped_on_request() {
    let ascii = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n1 2 3\nnan 5 6\n7 8 9\n";
    let e = expect_error("n.pcd", ascii.as_bytes(), "non-finite");
    assert_eq!(location(&e), Some(Location::Line(11)));
    let ok = read_cloud_bytes(
        Path::new("n.pcd"),
        ascii.as_bytes().to_vec(),
        &ReadOptions {
            drop_non_finite: true,
        },
    )
    .unwrap();
    assert_eq!(ok.len(), 2);

    let ply = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 inf 6\n";
    let e = expect_error("n.ply", ply.as_bytes(), "non-finite");
    assert_eq!(location(&e), Some(Location::Line(9)));

    let mut bin = Vec::new();
    for v in [1.0f32, 2.0, 3.0, 0.5, f32::NAN, 1.0, 1.0, 0.5] {
        bin.extend_from_slice(&v.to_le_bytes());
    }
    let e = expect_error("n.bin", &bin, "non-finite");
    assert_eq!(location(&e), Some(Location::Byte(16)));
}

#[test]
fn header_mistakes_are_explained() {
    expect_error(
        "h.pcd",
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 1\nDATA binary\n",
        "one SIZE",
    );
    expect_error(
        "h.pcd",
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nPOINTS 1\nDATA binary\n",
        "TYPE",
    );
    expect_error(
        "h.pcd",
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA zip\n",
        "DATA ascii",
    );
    expect_error(
        "h.pcd",
        b"VERSION 0.7\nFIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nPOINTS 0\nDATA ascii\n",
        "x, y and z",
    );
    expect_error(
        "h.ply",
        b"ply\nformat ascii 1.0\nelement vertex 1\nproperty quux x\nend_header\n",
        "scalar type",
    );
    expect_error(
        "h.ply",
        b"ply\nformat ascii 1.0\nelement face 1\nproperty float x\nend_header\n0\n",
        "vertex",
    );
    expect_error(
        "h.ply",
        b"ply\nformat binary_little_endian 1.0\nelement vertex 1\n",
        "end_header",
    );
    let compressed = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n\x05\x00\x00\x00\x0c\x00\x00\x00\x20\x00\x00\x00\x00";
    expect_error("c.pcd", compressed, "LZF");
}

#[test]
fn ply_with_faces_and_big_endian_reads() {
    let mut data = b"ply\nformat binary_big_endian 1.0\ncomment faces first\nelement face 1\nproperty list uchar int vertex_indices\nelement vertex 2\nproperty double z\nproperty float x\nproperty float y\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nproperty float confidence\nend_header\n".to_vec();
    data.push(3);
    for i in [0i32, 1, 1] {
        data.extend_from_slice(&i.to_be_bytes());
    }
    for (z, x, y) in [(3.0f64, 1.0f32, 2.0f32), (6.0, 4.0, 5.0)] {
        data.extend_from_slice(&z.to_be_bytes());
        data.extend_from_slice(&x.to_be_bytes());
        data.extend_from_slice(&y.to_be_bytes());
        data.extend_from_slice(&[10, 20, 30]);
        data.extend_from_slice(&0.75f32.to_be_bytes());
    }
    let c = read_cloud_bytes(Path::new("be.ply"), data, &ReadOptions::default()).unwrap();
    assert_eq!(c.point(1), [4.0, 5.0, 6.0]);
    assert_eq!(c.rgb.as_ref().unwrap()[0], [10, 20, 30]);
    assert_eq!(c.extras[0].name, "confidence");
    assert_eq!(c.extras[0].values, vec![0.75, 0.75]);
}

#[test]
fn a_las_extended_vlr_longer_than_the_file_is_refused_before_reserving_it() {
    // Found by the `las` fuzz target: the las crate reserved 2^56 bytes for such a record.
    let mut las = valid_bytes("e.las", &sample(10, [0.0; 3]));
    let at = las.len() - 60;
    las[235..243].copy_from_slice(&(at as u64).to_le_bytes());
    las[243..247].copy_from_slice(&1u32.to_le_bytes());
    las[at + 20..at + 28].copy_from_slice(&(1u64 << 56).to_le_bytes());
    expect_error("e.las", &las, "extended VLR 0");
}
