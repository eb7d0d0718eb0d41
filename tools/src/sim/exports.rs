//! What a simulated scene writes for people and tests: the truth mesh (PLY with a class per
//! face, and glTF coloured by class), the annotation truth (GeoJSON, WGS84), the truth
//! bird's-eye label raster (PNG of class ids with a JSON sidecar) and a coloured bird's-eye
//! PNG with a legend and a scale bar.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result};
use priormap_formats::fsutil::atomic_write;
use priormap_formats::georef::Georef;
use priormap_formats::map::annotation::{Feature, FeatureCollection, Geometry};
use priormap_formats::map::{Raster, RasterData};
use priormap_formats::taxonomy::CLASSES;
use priormap_formats::ClassId;
use serde_json::{json, Map, Value};

use super::layout::{Plan, Rect};
use super::mesh::TriMesh;
use super::params::Layout;
use crate::glb::{write_glb, Mode, Part};

/// Resolution of the truth bird's-eye raster, metres per cell.
pub const BEV_RESOLUTION_M: f64 = 0.1;

/// Writes the mesh as binary PLY: vertices, and faces with a `class` property.
pub fn write_mesh_ply(path: &Path, mesh: &TriMesh) -> Result<()> {
    atomic_write(path, |w| {
        let head = format!(
            "ply\nformat binary_little_endian 1.0\ncomment priormap simulated scene truth mesh; class = priormap class id\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar uint vertex_indices\nproperty uchar class\nend_header\n",
            mesh.positions.len(),
            mesh.len()
        );
        w.write_all(head.as_bytes())?;
        for p in &mesh.positions {
            for v in p {
                w.write_all(&v.to_le_bytes())?;
            }
        }
        for (t, c) in mesh.triangles.iter().zip(&mesh.class) {
            w.write_all(&[3])?;
            for i in t {
                w.write_all(&i.to_le_bytes())?;
            }
            w.write_all(&[c.0])?;
        }
        Ok(())
    })?;
    Ok(())
}

fn rect_polygon(georef: &Georef, r: &Rect, z_m: f64) -> Geometry {
    ring_polygon(georef, &r.ring(), z_m)
}

fn ring_polygon(georef: &Georef, ring_m: &[[f64; 2]], z_m: f64) -> Geometry {
    let mut ring: Vec<Vec<f64>> = ring_m
        .iter()
        .map(|p| {
            let w = georef.to_wgs84([p[0], p[1], z_m]);
            vec![w.lon_deg, w.lat_deg]
        })
        .collect();
    ring.push(ring[0].clone());
    Geometry::Polygon(vec![ring])
}

fn line(georef: &Georef, points_m: &[[f64; 2]], z_m: f64) -> Geometry {
    Geometry::LineString(
        points_m
            .iter()
            .map(|p| {
                let w = georef.to_wgs84([p[0], p[1], z_m]);
                vec![w.lon_deg, w.lat_deg]
            })
            .collect(),
    )
}

/// The carriageway as one counter-clockwise ring (a cross, or a T with its stem south).
fn road_ring(plan: &Plan) -> Vec<[f64; 2]> {
    let (e, h) = (plan.params.extent_m, plan.half_road_m);
    match plan.params.layout {
        Layout::FourWay => vec![
            [h, -e],
            [h, -h],
            [e, -h],
            [e, h],
            [h, h],
            [h, e],
            [-h, e],
            [-h, h],
            [-e, h],
            [-e, -h],
            [-h, -h],
            [-h, -e],
        ],
        Layout::TJunction => vec![
            [h, -e],
            [h, -h],
            [e, -h],
            [e, h],
            [-e, h],
            [-e, -h],
            [-h, -h],
            [-h, -e],
        ],
    }
}

/// The kerb lines: the centre lines of the kerb-stone strips along the road edges.
fn kerb_lines(plan: &Plan) -> Vec<Vec<[f64; 2]>> {
    let (e, c) = (plan.params.extent_m, plan.params.curb_width_m);
    let k = plan.half_road_m + c / 2.0;
    let corner = |sx: f64, sy: f64| vec![[sx * k, sy * e], [sx * k, sy * k], [sx * e, sy * k]];
    match plan.params.layout {
        Layout::FourWay => vec![
            corner(1.0, 1.0),
            corner(-1.0, 1.0),
            corner(-1.0, -1.0),
            corner(1.0, -1.0),
        ],
        Layout::TJunction => vec![
            [[-e, k], [e, k]].to_vec(),
            corner(-1.0, -1.0),
            corner(1.0, -1.0),
        ],
    }
}

fn feature(id: &str, geometry: Geometry, props: Value) -> Feature {
    let mut properties = match props {
        Value::Object(m) => m,
        _ => Map::new(),
    };
    properties.insert("id".into(), json!(id));
    properties.insert("source".into(), json!("simulator truth"));
    Feature {
        kind: "Feature".into(),
        id: Some(json!(id)),
        geometry: Some(geometry),
        properties,
    }
}

/// The annotation truth: crosswalks, tactile plates (with their crosswalk and role), the
/// guiding strip, sidewalks, turn areas, kerb lines and destinations, in WGS84.
pub fn annotations(plan: &Plan, georef: &Georef) -> FeatureCollection {
    let mut features = Vec::new();
    let z = plan.params.curb_height_m;
    features.push(feature(
        "road_0",
        ring_polygon(georef, &road_ring(plan), 0.0),
        json!({"class": "road", "area:highway": "primary"}),
    ));
    for (k, l) in kerb_lines(plan).iter().enumerate() {
        features.push(feature(
            &format!("kerb_{k}"),
            line(georef, l, z),
            json!({"class": "curb", "barrier": "kerb", "kerb": "raised", "width_m": plan.params.curb_width_m}),
        ));
    }
    for (k, (b, _)) in plan.buildings.iter().enumerate() {
        features.push(feature(
            &format!("building_{k}"),
            rect_polygon(georef, b, z),
            json!({"class": "building", "building": "yes"}),
        ));
    }
    for cw in &plan.crosswalks {
        features.push(feature(
            &cw.id,
            rect_polygon(georef, &cw.band, 0.0),
            json!({"class": "crosswalk", "footway": "crossing", "crossing": "marked", "crossing_ref": "zebra", "signals": true,
                   "direction": if cw.along_y { "south_to_north" } else { "west_to_east" }}),
        ));
        for (k, role) in ["start", "end"].into_iter().enumerate() {
            features.push(feature(
                &format!("{}_plate_{role}", cw.id),
                rect_polygon(georef, &cw.plates[k], 0.0),
                json!({"class": "tactile_warning", "crosswalk": cw.id, "role": role, "tactile_paving": "yes", "kerb": "lowered"}),
            ));
            features.push(feature(
                &format!("{}_ramp_{role}", cw.id),
                rect_polygon(georef, &cw.ramps[k], 0.0),
                json!({"class": "curb_ramp", "crosswalk": cw.id, "kerb": "lowered"}),
            ));
        }
    }
    for (k, g) in plan.guiding.iter().enumerate() {
        features.push(feature(
            &format!("guiding_{k}"),
            rect_polygon(georef, g, z),
            json!({"class": "tactile_guiding", "tactile_paving": "yes"}),
        ));
    }
    for (k, s) in plan.sidewalks.iter().enumerate() {
        features.push(feature(
            &format!("sidewalk_{k}"),
            rect_polygon(georef, s, z),
            json!({"class": "sidewalk", "footway": "sidewalk"}),
        ));
    }
    for (k, t) in plan.turn_areas.iter().enumerate() {
        features.push(feature(
            &format!("turn_area_{k}"),
            rect_polygon(georef, t, z),
            json!({"class": "sidewalk", "area": "turn"}),
        ));
    }
    if let Some(w) = &plan.water {
        features.push(feature(
            "water_0",
            rect_polygon(georef, w, 0.0),
            json!({"class": "water", "hazard": "puddle"}),
        ));
    }
    for d in &plan.destinations {
        let w = georef.to_wgs84([d.xy_m[0], d.xy_m[1], z]);
        features.push(feature(
            &d.name.replace(' ', "_"),
            Geometry::Point(vec![w.lon_deg, w.lat_deg]),
            json!({"class": "destination", "name": d.name}),
        ));
    }
    FeatureCollection {
        kind: "FeatureCollection".into(),
        features,
    }
}

/// The truth bird's-eye label raster: class ids, `BEV_RESOLUTION_M` cells over the scene, row
/// 0 at the north edge (as images are drawn).
pub struct BevRaster {
    /// Cells along x.
    pub width: u32,
    /// Cells along y.
    pub height: u32,
    /// Cell size, metres.
    pub resolution_m: f64,
    /// The south-west corner (x, y) of the raster, metres.
    pub origin_xy_m: [f64; 2],
    /// Class ids, row-major, north row first.
    pub classes: Vec<u8>,
}

impl BevRaster {
    /// Samples the plan at every cell centre.
    pub fn from_plan(plan: &Plan) -> BevRaster {
        let e = plan.params.extent_m;
        let n = (2.0 * e / BEV_RESOLUTION_M).round() as u32;
        let mut classes = Vec::with_capacity((n * n) as usize);
        for row in 0..n {
            let y = e - (row as f64 + 0.5) * BEV_RESOLUTION_M;
            for col in 0..n {
                let x = -e + (col as f64 + 0.5) * BEV_RESOLUTION_M;
                classes.push(plan.bev_class_at(x, y).0);
            }
        }
        BevRaster {
            width: n,
            height: n,
            resolution_m: BEV_RESOLUTION_M,
            origin_xy_m: [-e, -e],
            classes,
        }
    }

    /// The raster of a map-format label layer (rows turned north first).
    pub fn from_raster(raster: &Raster) -> Option<BevRaster> {
        let RasterData::U8(cells) = &raster.data else {
            return None;
        };
        let w = raster.width as usize;
        let classes = cells.chunks(w.max(1)).rev().flatten().copied().collect();
        Some(BevRaster {
            width: raster.width,
            height: raster.height,
            resolution_m: raster.resolution_m,
            origin_xy_m: raster.origin_xy_m,
            classes,
        })
    }

    /// The JSON sidecar that says where the raster lies.
    pub fn sidecar(&self, georef: Option<&Georef>) -> Value {
        json!({
            "kind": "bev_labels",
            "resolution_m": self.resolution_m,
            "width": self.width,
            "height": self.height,
            "origin_xy_m": self.origin_xy_m,
            "row_order": "north_first",
            "frame": "enu",
            "origin_wgs84": georef.map(|g| json!({"lat_deg": g.origin.lat_deg, "lon_deg": g.origin.lon_deg, "height_m": g.origin.height_m})),
            "labels": CLASSES.iter().map(|c| json!({"id": c.id.0, "name": c.name, "rgb": c.rgb})).collect::<Vec<_>>(),
        })
    }

    /// Writes the class-id PNG and its sidecar `<stem>.json`.
    pub fn write(&self, png: &Path, georef: Option<&Georef>) -> Result<()> {
        let img = image::GrayImage::from_raw(self.width, self.height, self.classes.clone())
            .context("raster size")?;
        write_png(png, &image::DynamicImage::ImageLuma8(img))?;
        let text = serde_json::to_string_pretty(&self.sidecar(georef))?;
        atomic_write(&png.with_extension("json"), |w| {
            w.write_all(text.as_bytes())
        })?;
        Ok(())
    }
}

/// Writes a PNG atomically.
pub fn write_png(path: &Path, img: &image::DynamicImage) -> Result<()> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )?;
    atomic_write(path, |w| w.write_all(&bytes))?;
    Ok(())
}

/// Draws `text` with the 8×8 bitmap font at (x, y), `scale` pixels per font pixel.
pub fn draw_text(img: &mut image::RgbImage, x: u32, y: u32, text: &str, scale: u32, rgb: [u8; 3]) {
    use font8x8::UnicodeFonts;
    for (k, ch) in text.chars().enumerate() {
        let Some(glyph) = font8x8::BASIC_FONTS.get(ch) else {
            continue;
        };
        for (gy, bits) in glyph.iter().enumerate() {
            for gx in 0..8 {
                if bits & (1 << gx) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let px = x + (k as u32 * 8 + gx) * scale + dx;
                        let py = y + gy as u32 * scale + dy;
                        if px < img.width() && py < img.height() {
                            img.put_pixel(px, py, image::Rgb(rgb));
                        }
                    }
                }
            }
        }
    }
}

/// A 10 m scale bar at the bottom left of `img` (raster `w` pixels wide, `resolution_m` per
/// pixel), on a white box.
fn draw_scale_bar(img: &mut image::RgbImage, w: u32, resolution_m: f64) {
    let h = img.height();
    let bar_px = (10.0 / resolution_m).round() as u32;
    for y in h - 40..h - 8 {
        for x in 8..(bar_px + 60).min(w) {
            img.put_pixel(x, y, image::Rgb([255, 255, 255]));
        }
    }
    for y in h - 20..h - 14 {
        for x in 16..(16 + bar_px).min(w) {
            img.put_pixel(x, y, image::Rgb([0, 0, 0]));
        }
    }
    draw_text(img, 20 + bar_px, h - 24, "10 m", 1, [0, 0, 0]);
}

/// A colour ramp from dark blue through green to yellow, `t` in 0..1.
fn ramp(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let stops = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let f = t * (stops.len() - 1) as f64;
    let (k, u) = (
        (f.floor() as usize).min(stops.len() - 2),
        f - f.floor().min((stops.len() - 2) as f64),
    );
    std::array::from_fn(|c| (stops[k][c] + (stops[k + 1][c] - stops[k][c]) * u).round() as u8)
}

/// A picture of a value raster (ground height, intensity), north up: a colour ramp between
/// the 2nd and 98th percentiles with its legend (`unit` after the numbers), white where
/// empty, and a 10 m scale bar. `None` for a raster of class ids.
pub fn value_picture(raster: &Raster, title: &str, unit: &str) -> Option<image::RgbImage> {
    let RasterData::F32(values) = &raster.data else {
        return None;
    };
    let (w, h) = (raster.width, raster.height);
    let mut finite: Vec<f32> = values.iter().copied().filter(|v| v.is_finite()).collect();
    finite.sort_by(f32::total_cmp);
    let at = |q: f64| {
        finite
            .get(((finite.len().max(1) - 1) as f64 * q) as usize)
            .copied()
            .unwrap_or(0.0) as f64
    };
    let (lo, hi) = (at(0.02), at(0.98));
    let span = (hi - lo).max(1e-6);
    let legend_w = 340.max(title.chars().count() as u32 * 16 + 24);
    let mut img =
        image::RgbImage::from_pixel(w + legend_w, h.max(560), image::Rgb([255, 255, 255]));
    for (i, v) in values.iter().enumerate() {
        if v.is_finite() {
            let (x, row) = (i as u32 % w, i as u32 / w);
            img.put_pixel(x, h - 1 - row, image::Rgb(ramp((*v as f64 - lo) / span)));
        }
    }
    draw_scale_bar(&mut img, w, raster.resolution_m);
    draw_text(&mut img, w + 12, 12, title, 2, [0, 0, 0]);
    for k in 0..256u32 {
        let rgb = ramp(1.0 - k as f64 / 255.0);
        for x in w + 12..w + 40 {
            img.put_pixel(x, 48 + k, image::Rgb(rgb));
        }
    }
    draw_text(
        &mut img,
        w + 48,
        48,
        &format!("{hi:.2} {unit}"),
        2,
        [0, 0, 0],
    );
    draw_text(
        &mut img,
        w + 48,
        48 + 240,
        &format!("{lo:.2} {unit}"),
        2,
        [0, 0, 0],
    );
    Some(img)
}

/// A coloured bird's-eye image of class ids (north up) with a legend and a 10 m scale bar.
pub fn bev_picture(raster: &BevRaster, title: &str) -> image::RgbImage {
    let legend_w = 340.max(title.chars().count() as u32 * 16 + 24);
    let (w, h) = (raster.width, raster.height);
    let mut img =
        image::RgbImage::from_pixel(w + legend_w, h.max(560), image::Rgb([255, 255, 255]));
    let mut present = [false; 256];
    for (i, &c) in raster.classes.iter().enumerate() {
        present[c as usize] = true;
        let rgb = ClassId(c).info().map_or([255, 0, 255], |k| k.rgb);
        // White crosswalks would vanish on the white page: draw them light grey.
        let rgb = if c == ClassId::CROSSWALK.0 {
            [235, 235, 235]
        } else {
            rgb
        };
        img.put_pixel(i as u32 % w, i as u32 / w, image::Rgb(rgb));
    }
    draw_scale_bar(&mut img, w, raster.resolution_m);
    draw_text(&mut img, w + 12, 12, title, 2, [0, 0, 0]);
    for (row, c) in CLASSES
        .iter()
        .filter(|c| present[c.id.0 as usize])
        .enumerate()
    {
        let row = row as u32;
        let y = 48 + row * 22;
        let rgb = if c.id == ClassId::CROSSWALK {
            [235, 235, 235]
        } else {
            c.rgb
        };
        for yy in y..y + 16 {
            for xx in w + 12..w + 40 {
                let edge = yy == y || yy == y + 15 || xx == w + 12 || xx == w + 39;
                img.put_pixel(xx, yy, image::Rgb(if edge { [0, 0, 0] } else { rgb }));
            }
        }
        draw_text(&mut img, w + 48, y + 1, c.name, 2, [0, 0, 0]);
    }
    img
}

/// Writes the mesh as a GLB file with vertex colours by class.
pub fn write_gltf(path: &Path, mesh: &TriMesh) -> Result<()> {
    let mut colours = vec![[0u8; 4]; mesh.positions.len()];
    for (t, c) in mesh.triangles.iter().zip(&mesh.class) {
        let rgb = c.info().map_or([255, 0, 255], |k| k.rgb);
        for &v in t {
            colours[v as usize] = [rgb[0], rgb[1], rgb[2], 255];
        }
    }
    let part = Part {
        name: "truth mesh".into(),
        positions: mesh.positions.clone(),
        colours,
        indices: mesh.triangles.iter().flatten().copied().collect(),
    };
    write_glb(path, "priormap simulate", &[(part, Mode::Triangles)])
}
