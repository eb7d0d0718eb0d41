//! Map format v1: writing, region queries, checksums, and atomic replacement.

use priormap_formats::cloud::Labels;
use priormap_formats::georef::{Georef, Wgs84};
use priormap_formats::map::{FeatureCollection, Map, MapWriter, Raster, RasterData, Tile, TileId};
use priormap_formats::{Aabb, LabelScheme, PointCloud};

fn tile(x: i32, y: i32, n: usize, class: u32) -> Tile {
    let s = 20.0;
    let mut points = PointCloud::from_points(
        [x as f64 * s, y as f64 * s, 0.0],
        (0..n).map(|i| {
            [
                x as f64 * s + (i % 19) as f64 + 0.5,
                y as f64 * s + (i / 19 % 19) as f64 + 0.5,
                0.1 * (i % 7) as f64,
            ]
        }),
    );
    points.labels = Some(Labels {
        scheme: LabelScheme::Priormap,
        ids: vec![class; n],
    });
    points.intensity = Some(vec![7.0; n]);
    let raster = Raster {
        name: "bev_label".into(),
        width: 200,
        height: 200,
        resolution_m: 0.1,
        origin_xy_m: [x as f64 * s, y as f64 * s],
        data: RasterData::U8(vec![class as u8; 40_000]),
    };
    Tile {
        id: TileId { x, y },
        points,
        rasters: vec![raster],
    }
}

fn georef() -> Option<Georef> {
    Some(Georef {
        origin: Wgs84 {
            lat_deg: 40.4433,
            lon_deg: -79.9436,
            height_m: 270.0,
        },
    })
}

fn write_map(dir: &std::path::Path, tiles: &[Tile]) -> Map {
    let mut w = MapWriter::create(dir, "test", georef(), 20.0).unwrap();
    for t in tiles {
        w.put_tile(t).unwrap();
    }
    w.commit().unwrap()
}

#[test]
fn tiles_round_trip_with_rasters_and_annotations() {
    let dir = tempfile::tempdir().unwrap();
    let tiles = [tile(0, 0, 500, 1), tile(-1, 0, 300, 2), tile(3, -2, 100, 3)];
    let mut w = MapWriter::create(dir.path(), "test", georef(), 20.0).unwrap();
    for t in &tiles {
        w.put_tile(t).unwrap();
    }
    let fc = FeatureCollection::from_json(
        r#"{"type":"FeatureCollection","features":[{"type":"Feature","geometry":{"type":"Point","coordinates":[-79.9436,40.4433]},"properties":{"class":"crosswalk"}}]}"#,
    )
    .unwrap();
    w.set_annotations(&fc).unwrap();
    let map = w.commit().unwrap();
    let again = Map::open(dir.path()).unwrap();
    assert_eq!(again.manifest(), map.manifest());
    assert_eq!(map.manifest().point_count(), 900);
    assert_eq!(map.manifest().georef, georef());
    assert_eq!(map.annotations().unwrap(), fc);
    for t in &tiles {
        let back = map.load_tile(t.id).unwrap();
        assert_eq!(back.points.len(), t.points.len());
        assert_eq!(back.points.labels, t.points.labels);
        assert_eq!(back.rasters, t.rasters);
        for i in 0..t.points.len() {
            let (a, b) = (t.points.point(i), back.points.point(i));
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-6));
        }
    }
    let counts = map.manifest().class_counts();
    assert_eq!(counts["road"], 500);
    assert_eq!(counts["sidewalk"], 300);
}

#[test]
fn region_queries_read_only_the_tiles_they_touch() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(
        dir.path(),
        &[tile(0, 0, 50, 1), tile(5, 5, 50, 1), tile(-3, 2, 50, 1)],
    );
    // Corrupt a tile far from the query: a region query must not read it.
    let far = map
        .manifest()
        .tiles
        .iter()
        .find(|t| t.id == TileId { x: 5, y: 5 })
        .unwrap();
    std::fs::write(dir.path().join(&far.file), b"garbage").unwrap();
    let region = Aabb {
        min: [2.0, 2.0, -10.0],
        max: [8.0, 8.0, 10.0],
    };
    let tiles = map.load_region(&region).unwrap();
    assert_eq!(
        tiles.iter().map(|t| t.id).collect::<Vec<_>>(),
        vec![TileId { x: 0, y: 0 }]
    );
    let e = map
        .load_tile(TileId { x: 5, y: 5 })
        .unwrap_err()
        .to_string();
    assert!(e.contains("tile 5_5") && e.contains(&far.file), "{e}");
}

#[test]
fn corrupt_and_missing_tiles_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path(), &[tile(0, 0, 50, 1), tile(1, 0, 50, 1)]);
    let entries = map.manifest().tiles.clone();
    let path0 = dir.path().join(&entries[0].file);
    let mut bytes = std::fs::read(&path0).unwrap();
    bytes[100] ^= 0xff;
    std::fs::write(&path0, &bytes).unwrap();
    let e = map.load_tile(entries[0].id).unwrap_err().to_string();
    assert!(
        e.contains("corrupt") && e.contains("checksum") && e.contains(&entries[0].file),
        "{e}"
    );
    std::fs::remove_file(dir.path().join(&entries[1].file)).unwrap();
    let e = map.load_tile(entries[1].id).unwrap_err().to_string();
    assert!(e.contains("missing") && e.contains(&entries[1].file), "{e}");
}

#[test]
fn an_interrupted_write_leaves_the_previous_map_intact() {
    let dir = tempfile::tempdir().unwrap();
    let old = write_map(dir.path(), &[tile(0, 0, 50, 1)]);
    // A writer that dies before commit: new tiles are on disk but unreferenced.
    {
        let mut w = MapWriter::create(dir.path(), "new", None, 20.0).unwrap();
        w.put_tile(&tile(0, 0, 80, 2)).unwrap();
        w.put_tile(&tile(2, 2, 80, 2)).unwrap();
    }
    let still = Map::open(dir.path()).unwrap();
    assert_eq!(still.manifest(), old.manifest());
    assert_eq!(
        still.load_tile(TileId { x: 0, y: 0 }).unwrap().points.len(),
        50
    );
    // The next committed write replaces the map and removes every file it does not name.
    let new = write_map(dir.path(), &[tile(1, 1, 10, 3)]);
    assert_eq!(new.manifest().generation, old.manifest().generation + 1);
    let files: Vec<_> = std::fs::read_dir(dir.path().join("tiles"))
        .unwrap()
        .flatten()
        .collect();
    assert_eq!(files.len(), 1, "orphaned tiles removed: {files:?}");
    assert_eq!(
        new.load_tile(TileId { x: 1, y: 1 }).unwrap().points.len(),
        10
    );
}

#[test]
fn update_keeps_tiles_and_replaces_annotations() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path(), &[tile(0, 0, 50, 1)]);
    let mut w = MapWriter::update(&map).unwrap();
    w.set_annotations(&FeatureCollection::default()).unwrap();
    let updated = w.commit().unwrap();
    assert_eq!(updated.manifest().tiles, map.manifest().tiles);
    assert!(updated.annotations().unwrap().features.is_empty());
    assert!(updated.load_tile(TileId { x: 0, y: 0 }).is_ok());
}

#[test]
fn foreign_folders_and_bad_manifests_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("thesis.tex"), b"precious").unwrap();
    let e = MapWriter::create(dir.path(), "m", None, 20.0)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("non-empty"), "{e}");
    assert!(dir.path().join("thesis.tex").is_file());

    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("manifest.json"),
        b"{\"format\": \"priormap-map\", \"version\": 1",
    )
    .unwrap();
    let e = Map::open(dir.path()).unwrap_err().to_string();
    assert!(e.contains("manifest.json") && e.contains("line"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path(), &[tile(0, 0, 5, 1)]);
    let text = std::fs::read_to_string(dir.path().join("manifest.json"))
        .unwrap()
        .replace("\"version\": 1", "\"version\": 9");
    std::fs::write(dir.path().join("manifest.json"), text).unwrap();
    let e = Map::open(map.dir()).unwrap_err().to_string();
    assert!(e.contains("version 1, found 9"), "{e}");
}

#[test]
fn corrupt_tile_bytes_never_panic() {
    let t = tile(0, 0, 40, 1);
    let bytes = priormap_formats::map::tile::encode(&t);
    let path = std::path::Path::new("t.pmt");
    for cut in [0, 7, 8, 30, 64, 100, bytes.len() - 1] {
        assert!(
            priormap_formats::map::tile::decode(path, &bytes[..cut]).is_err(),
            "cut at {cut}"
        );
    }
    for at in (0..bytes.len()).step_by(37) {
        let mut b = bytes.clone();
        b[at] = b[at].wrapping_add(0x5a);
        let _ = priormap_formats::map::tile::decode(path, &b);
    }
    let mut huge = bytes.clone();
    huge[24..32].copy_from_slice(&u64::MAX.to_le_bytes());
    assert!(priormap_formats::map::tile::decode(path, &huge)
        .unwrap_err()
        .to_string()
        .contains("point count"));
}
