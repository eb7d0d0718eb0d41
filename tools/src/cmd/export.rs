//! `priormap export MAP [--geojson OUT] [--bev-png OUT] [--bev-labels OUT] [--gltf OUT]`: the
//! annotation layer, the bird's-eye label raster (as a picture, or as class ids with a JSON
//! sidecar) and a 3-D model of the map.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use priormap_formats::fsutil::atomic_write;
use priormap_formats::map::raster::{
    mosaic, BEV_LABEL_LAYER, GROUND_HEIGHT_LAYER, INTENSITY_LAYER,
};
use priormap_formats::map::{Map, Raster, Tile};
use priormap_mapper::annotation::{from_geojson, right_hand_rule, Area, Shape};
use priormap_mapper::ground::{self, GroundConfig, GroundSegmentation};
use priormap_mapper::rasters::RasterConfig;
use priormap_mapper::tiling::tiles_with_rasters;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

use crate::glb::{write_glb, Mode, Part};
use crate::sim::exports::{bev_picture, value_picture, write_png, BevRaster};

/// Arguments of `priormap export`.
#[derive(clap::Args)]
pub struct Args {
    /// The map folder.
    pub map: PathBuf,
    /// Write the annotation layer as GeoJSON (RFC 7946, outer rings counter-clockwise).
    #[arg(long)]
    pub geojson: Option<PathBuf>,
    /// Write the bird's-eye label raster as a coloured PNG with a legend and a scale bar.
    #[arg(long)]
    pub bev_png: Option<PathBuf>,
    /// Write the bird's-eye label raster as a PNG of class ids (north up) with a JSON sidecar
    /// (`<stem>.json`: resolution, origin, georeference, label table).
    #[arg(long)]
    pub bev_labels: Option<PathBuf>,
    /// Write the ground-height raster as a PNG (colour ramp, legend in metres, scale bar).
    #[arg(long)]
    pub height_png: Option<PathBuf>,
    /// Write the ground-intensity raster as a PNG (colour ramp, legend, scale bar).
    #[arg(long)]
    pub intensity_png: Option<PathBuf>,
    /// Write a binary glTF: the ground as a Delaunay surface coloured by class, the other
    /// points, and the annotation outlines.
    #[arg(long)]
    pub gltf: Option<PathBuf>,
    /// Longest edge of a ground triangle, metres (longer ones are holes: buildings, gaps).
    #[arg(long, default_value_t = 1.0)]
    pub max_edge_m: f64,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let layered = [
        &args.bev_png,
        &args.bev_labels,
        &args.gltf,
        &args.height_png,
        &args.intensity_png,
    ];
    if args.geojson.is_none() && layered.iter().all(|o| o.is_none()) {
        bail!("nothing to export: give --geojson, --bev-png, --bev-labels, --height-png, --intensity-png and/or --gltf");
    }
    let map = Map::open(&args.map)?;
    let georef = map.manifest().georef;
    if let Some(out) = &args.geojson {
        let fc = right_hand_rule(&map.annotations()?);
        atomic_write(out, |w| w.write_all(fc.to_json().as_bytes()))
            .with_context(|| format!("writing {}", out.display()))?;
        eprintln!("wrote {} ({} features)", out.display(), fc.features.len());
    }
    if layered.iter().all(|o| o.is_none()) {
        return Ok(());
    }
    let layers = MapLayers::load(&map)?;
    if args.bev_png.is_some() || args.bev_labels.is_some() {
        let label = layers
            .mosaic(BEV_LABEL_LAYER)
            .context("the tiles' label rasters do not share one grid")?;
        let bev = BevRaster::from_raster(&label).context("the label raster is not u8")?;
        if let Some(out) = &args.bev_png {
            let title = format!("{} (bird's-eye labels)", map.manifest().name);
            write_png(
                out,
                &image::DynamicImage::ImageRgb8(bev_picture(&bev, &title)),
            )?;
            eprintln!(
                "wrote {} ({} × {} cells of {} m)",
                out.display(),
                bev.width,
                bev.height,
                bev.resolution_m
            );
        }
        if let Some(out) = &args.bev_labels {
            bev.write(out, georef.as_ref())?;
            eprintln!(
                "wrote {} and {}",
                out.display(),
                out.with_extension("json").display()
            );
        }
    }
    for (out, layer, what, unit) in [
        (&args.height_png, GROUND_HEIGHT_LAYER, "ground height", "m"),
        (&args.intensity_png, INTENSITY_LAYER, "ground intensity", ""),
    ] {
        let Some(out) = out else { continue };
        let raster = layers.mosaic(layer).with_context(|| {
            format!("the map has no {what} raster (its clouds carry no {what}?)")
        })?;
        let title = format!("{} ({what})", map.manifest().name);
        let img = value_picture(&raster, &title, unit).context("not a value raster")?;
        write_png(out, &image::DynamicImage::ImageRgb8(img))?;
        eprintln!("wrote {}", out.display());
    }
    if let Some(out) = &args.gltf {
        let parts = layers.gltf_parts(args.max_edge_m)?;
        let counts: Vec<String> = parts
            .iter()
            .map(|(p, _)| format!("{}: {} vertices", p.name, p.positions.len()))
            .collect();
        write_glb(out, "priormap export", &parts)?;
        eprintln!("wrote {} ({})", out.display(), counts.join(", "));
    }
    Ok(())
}

/// The map's points, ground and tiles (with rasters, made now for maps written without them).
struct MapLayers {
    tiles: Vec<Tile>,
    areas: Vec<Area>,
    cloud: priormap_formats::PointCloud,
    seg: GroundSegmentation,
}

impl MapLayers {
    fn load(map: &Map) -> Result<MapLayers> {
        let bounds = map.manifest().bounds();
        let mut tiles = map.load_region(&bounds)?;
        let mut cloud = priormap_formats::PointCloud::default();
        for t in &tiles {
            cloud.append(&t.points);
        }
        let seg = ground::segment(&cloud, &GroundConfig::default());
        let areas = match map.manifest().georef {
            Some(georef) => match from_geojson(&map.annotations()?, &georef, None) {
                Ok(a) => a.areas,
                Err(e) => {
                    eprintln!("the map's annotations are left out: {e}");
                    Vec::new()
                }
            },
            None => Vec::new(),
        };
        if tiles
            .iter()
            .any(|t| !t.rasters.iter().any(|r| r.name == BEV_LABEL_LAYER))
        {
            eprintln!("the map has no bird's-eye rasters stored (written by an older priormap); making them now");
            tiles = tiles_with_rasters(
                &cloud,
                &seg,
                &areas,
                map.manifest().tile_size_m,
                &RasterConfig::default(),
            );
        }
        Ok(MapLayers {
            tiles,
            areas,
            cloud,
            seg,
        })
    }

    /// The layer `name` of every tile as one raster (`None` where no tile has it).
    fn mosaic(&self, name: &str) -> Option<Raster> {
        let layers: Vec<&Raster> = self
            .tiles
            .iter()
            .flat_map(|t| t.rasters.iter().filter(|r| r.name == name))
            .collect();
        mosaic(&layers)
    }

    fn gltf_parts(&self, max_edge_m: f64) -> Result<Vec<(Part, Mode)>> {
        let classes = self.cloud.classes();
        let colour = |i: usize| {
            let rgb = classes
                .as_ref()
                .and_then(|c| c[i].info())
                .filter(|c| c.id.0 != 0)
                .map_or([150, 150, 150], |c| c.rgb);
            [rgb[0], rgb[1], rgb[2], 255]
        };
        // One point per 20 cm cell of ground and per 10 cm voxel of the rest.
        let mut ground_cells = std::collections::BTreeMap::new();
        let mut other_cells = std::collections::BTreeMap::new();
        for i in 0..self.cloud.len() {
            let p = self.cloud.point(i);
            let key = |s: f64| {
                [
                    (p[0] / s).floor() as i64,
                    (p[1] / s).floor() as i64,
                    (p[2] / s).floor() as i64,
                ]
            };
            if self.seg.is_ground[i] {
                let k = key(0.2);
                ground_cells.entry([k[0], k[1]]).or_insert(i);
            } else {
                other_cells.entry(key(0.1)).or_insert(i);
            }
        }
        let vertices: Vec<GroundVertex> = ground_cells
            .values()
            .map(|&i| {
                let p = self.cloud.point(i);
                GroundVertex {
                    xy: Point2::new(p[0], p[1]),
                    z_m: p[2] as f32,
                    rgba: colour(i),
                }
            })
            .collect();
        let tri: DelaunayTriangulation<GroundVertex> =
            DelaunayTriangulation::bulk_load(vertices)
                .map_err(|e| anyhow::anyhow!("triangulating the ground: {e:?}"))?;
        let mut ground = Part {
            name: "ground".into(),
            ..Default::default()
        };
        for v in tri.vertices() {
            let d = v.data();
            ground.positions.push([d.xy.x as f32, d.xy.y as f32, d.z_m]);
            ground.colours.push(d.rgba);
        }
        let max2 = max_edge_m * max_edge_m;
        for face in tri.inner_faces() {
            let vs = face.vertices();
            let long = (0..3).any(|k| {
                let (a, b) = (vs[k].position(), vs[(k + 1) % 3].position());
                (a.x - b.x).powi(2) + (a.y - b.y).powi(2) > max2
            });
            if !long {
                ground
                    .indices
                    .extend(vs.iter().map(|v| v.fix().index() as u32));
            }
        }
        let mut points = Part {
            name: "points".into(),
            ..Default::default()
        };
        for &i in other_cells.values() {
            let p = self.cloud.point(i);
            points
                .positions
                .push([p[0] as f32, p[1] as f32, p[2] as f32]);
            points.colours.push(colour(i));
        }
        let mut outlines = Part {
            name: "annotations".into(),
            ..Default::default()
        };
        for area in &self.areas {
            let rgb = area.class.info().map_or([255, 0, 255], |c| c.rgb);
            let rings: Vec<&Vec<[f64; 2]>> = match &area.shape {
                Shape::Polygon { outer_m, holes_m } => {
                    std::iter::once(outer_m).chain(holes_m).collect()
                }
                Shape::Line { points_m, .. } => vec![points_m],
            };
            for ring in rings {
                let start = outlines.positions.len() as u32;
                for p in ring {
                    let z = self.seg.surface.height_at(*p, 2.0).unwrap_or(0.0) + 0.05;
                    outlines
                        .positions
                        .push([p[0] as f32, p[1] as f32, z as f32]);
                    outlines.colours.push([rgb[0], rgb[1], rgb[2], 255]);
                }
                for k in 1..ring.len() as u32 {
                    outlines.indices.extend([start + k - 1, start + k]);
                }
            }
        }
        Ok(vec![
            (ground, Mode::Triangles),
            (points, Mode::Points),
            (outlines, Mode::Lines),
        ])
    }
}

/// A ground vertex for the triangulation: position in the plane, height and colour.
struct GroundVertex {
    xy: Point2<f64>,
    z_m: f32,
    rgba: [u8; 4],
}

impl HasPosition for GroundVertex {
    type Scalar = f64;
    fn position(&self) -> Point2<f64> {
        self.xy
    }
}
