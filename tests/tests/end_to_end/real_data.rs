//! Every reader against the real files of `../shared/data` (see its MANIFEST.md).

use priormap_formats::io::{read_cloud, write_cloud, ReadOptions};
use priormap_formats::{ClassId, LabelScheme, PointCloud};
use priormap_tests::shared_data;

fn read(path: &std::path::Path) -> PointCloud {
    read_cloud(path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn count(cloud: &PointCloud, class: ClassId) -> usize {
    cloud
        .class_counts()
        .into_iter()
        .find(|(c, _)| *c == class)
        .map_or(0, |(_, n)| n)
}

#[test]
fn laspy_files_read_with_their_counts_and_fields() {
    let Some(dir) = shared_data("laspy/tests/data") else {
        return;
    };
    for (name, points) in [
        ("simple.las", 1065),
        ("simple.laz", 1065),
        ("simple.copc.laz", 1065),
        ("extrabytes.las", 1065),
        ("1_4_w_evlr.las", 1000),
        ("autzen_trim.laz", 110_000),
        ("file_with_both_wkt_and_geotiff_vlrs.las", 25_408),
        ("plane.laz", 28_185),
        ("simple1_4.las", 22_600),
        ("vegetation_1_3.las", 10_683),
    ] {
        let c = read(&dir.join(name));
        assert_eq!(c.len(), points, "{name}");
        if let Some(l) = &c.labels {
            assert_eq!(l.scheme, LabelScheme::Las, "{name}");
        }
    }
    let autzen = read(&dir.join("autzen_trim.laz"));
    assert!(autzen.rgb.is_some() && autzen.intensity.is_some());
    assert!(autzen.crs.as_deref().is_some_and(|c| c.contains("Lambert")));
    let simple = read(&dir.join("simple.las"));
    assert_eq!(count(&simple, ClassId::TERRAIN), 276);
    assert_eq!(count(&simple, ClassId::UNLABELED), 789);
    assert!(simple.stamp_ns.is_some() && simple.rgb.is_some());
    // ASPRS classes of a real classified tile map into the taxonomy.
    let tile = read(&dir.join("file_with_both_wkt_and_geotiff_vlrs.las"));
    assert_eq!(count(&tile, ClassId::TERRAIN), 9808);
    assert_eq!(count(&tile, ClassId::BUILDING), 3737);
    assert_eq!(count(&tile, ClassId::VEGETATION), 158 + 724 + 10_956);
    assert_eq!(
        count(&read(&dir.join("vegetation_1_3.las")), ClassId::ROAD),
        10_683
    );
}

#[test]
fn las_laz_and_copc_of_the_same_points_agree() {
    let Some(dir) = shared_data("laspy/tests/data") else {
        return;
    };
    let las = read(&dir.join("simple.las"));
    let laz = read(&dir.join("simple.laz"));
    assert!(las == laz, "LAS and LAZ of the same points differ");
    let copc = read(&dir.join("simple.copc.laz"));
    // COPC reorders points into its octree: compare as sorted sets.
    let key = |c: &PointCloud| {
        let mut v: Vec<[i64; 3]> = (0..c.len())
            .map(|i| c.point(i).map(|x| (x * 100.0).round() as i64))
            .collect();
        v.sort();
        v
    };
    assert!(key(&las) == key(&copc), "COPC holds other points than LAS");
}

#[test]
fn the_velodyne_pair_reads_identically_as_ply_and_pcd() {
    let (Some(ply_t), Some(pcd_t)) = (
        shared_data("small_gicp/data/target.ply"),
        shared_data("fast_gicp/data/251370668.pcd"),
    ) else {
        return;
    };
    let (Some(ply_s), Some(pcd_s)) = (
        shared_data("small_gicp/data/source.ply"),
        shared_data("fast_gicp/data/251371071.pcd"),
    ) else {
        return;
    };
    for (ply, pcd, n) in [(ply_t, pcd_t, 69_088), (ply_s, pcd_s, 69_792)] {
        let (a, b) = (read(&ply), read(&pcd));
        assert_eq!(a.len(), n);
        assert!(a.xyz == b.xyz, "identical coordinates, bit for bit");
        assert_eq!(a.origin, b.origin);
        assert!(
            a.intensity == b.intensity,
            "scalar_intensity (PLY) and intensity (PCD)"
        );
    }
}

#[test]
fn kitti_scans_read_with_semantickitti_labels() {
    let Some(dir) = shared_data("patchwork_plusplus/data") else {
        return;
    };
    for k in 0..4 {
        let p = dir.join(format!("00000{k}.bin"));
        let c = read(&p);
        assert_eq!(c.len() as u64 * 16, std::fs::metadata(&p).unwrap().len());
        assert!(c.intensity.is_some() && c.labels.is_none());
    }
    let Some(seq) = shared_data("semantickitti_seq00/sequences/00") else {
        return;
    };
    let scan = read(&seq.join("velodyne/000000.bin"));
    let labels = scan.labels.as_ref().expect("labels found in ../labels");
    assert_eq!(labels.scheme, LabelScheme::SemanticKitti);
    assert_eq!(labels.ids.len(), scan.len());
    // A KITTI street scan is mostly road, sidewalk, building, vegetation and cars.
    let road = count(&scan, ClassId::ROAD) as f64 / scan.len() as f64;
    assert!(road > 0.05, "road share {road}");
    assert!(count(&scan, ClassId::CAR) > 0);
    let Some(sample) =
        shared_data("mmdetection3d/tests/data/semantickitti/sequences/00/velodyne/000000.bin")
    else {
        return;
    };
    let c = read(&sample);
    assert_eq!(c.labels.as_ref().map(|l| l.ids.len()), Some(c.len()));
}

#[test]
fn nuscenes_lidar_scans_have_five_floats() {
    let Some(dir) = shared_data("mmdetection3d/demo/data/nuscenes") else {
        return;
    };
    let Some(file) = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with(".pcd.bin"))
    else {
        println!("skipped: no nuScenes .pcd.bin");
        return;
    };
    let c = read(&file);
    assert_eq!(c.len() as u64 * 20, std::fs::metadata(&file).unwrap().len());
    let rings = c.ring.as_ref().unwrap();
    assert!(
        rings.iter().all(|&r| r < 32),
        "nuScenes LIDAR_TOP has 32 rings"
    );
}

#[test]
fn real_clouds_survive_every_writer() {
    let (Some(autzen), Some(pcd)) = (
        shared_data("laspy/tests/data/autzen_trim.laz"),
        shared_data("fast_gicp/data/251370668.pcd"),
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for src in [autzen, pcd] {
        let cloud = read(&src);
        for ext in ["pcd", "ply", "las", "laz"] {
            let out = dir.path().join(format!("out.{ext}"));
            write_cloud(&out, &cloud).unwrap();
            let back = read(&out);
            assert_eq!(back.len(), cloud.len(), "{} -> {ext}", src.display());
            let worst = (0..cloud.len())
                .map(|i| {
                    let (a, b) = (cloud.point(i), back.point(i));
                    (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max)
                })
                .fold(0.0, f64::max);
            assert!(
                worst <= 1e-3,
                "{} -> {ext}: worst coordinate error {worst} m",
                src.display()
            );
            assert!(back.classes() == cloud.classes(), "{ext}: classes differ");
            assert!(back.rgb == cloud.rgb, "{ext}: colours differ");
            let (a, b) = (
                cloud.intensity.clone().unwrap_or_default(),
                back.intensity.clone().unwrap_or_default(),
            );
            assert!(
                a.iter().zip(&b).all(|(x, y)| (x - y).abs() <= 0.5),
                "{ext} intensity"
            );
        }
    }
}
