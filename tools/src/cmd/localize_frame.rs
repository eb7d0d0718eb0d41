//! `priormap localize-frame`: one camera frame's global pose by particle scoring, or by
//! bird's-eye patch matching (`--method bev`, with a depth image). With `--depth`, the
//! particles' estimate is refined on the depth image (point-to-plane ICP against the map,
//! `localizer::depth_fit`).
//!
//! The map view holds only the tiles within `--range-m` of the prior; the segmentation is
//! remapped to the map's taxonomy; the answer comes with its covariance, score and status, and
//! optionally a PNG: the segmentation, the map rendered at the estimate, and where they agree.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use image::{Rgb, RgbImage};
use nalgebra::{Isometry3, Matrix6};
use priormap_formats::georef::Wgs84;
use priormap_formats::io::camera_info;
use priormap_formats::map::Map;
use priormap_formats::{ClassId, LabelScheme};
use priormap_localizer::bev::grid::LabelGrid;
use priormap_localizer::bev::patch::{BevPatch, PatchConfig};
use priormap_localizer::bev::search::{SearchWindow, Searcher};
use priormap_localizer::bev::{localize_bev, BevConfig};
use priormap_localizer::camera::Camera;
use priormap_localizer::depth_fit::DepthFitConfig;
use priormap_localizer::estimate::Status;
use priormap_localizer::ground::GroundGrid;
use priormap_localizer::map_view::MapView;
use priormap_localizer::particles::{refine_on_depth, ParticleConfig, ParticleEstimate, Prior};
use priormap_localizer::render::{render, RenderBuffers, RenderConfig};
use priormap_localizer::score::{Segmentation, IGNORED};
use priormap_localizer::scoring_view::{ScoringView, ViewConfig};
use serde_json::json;

use crate::scoring::Backend;
use crate::sim::exports::write_png;

/// Arguments of `priormap localize-frame`.
#[derive(clap::Args)]
pub struct Args {
    /// The map (format v1).
    #[arg(long)]
    pub map: PathBuf,
    /// The segmentation image: one class id per pixel (8- or 16-bit grey PNG).
    #[arg(long)]
    pub seg: PathBuf,
    /// The scheme of the segmentation's ids: priormap, cityscapes, semantickitti, asprs.
    #[arg(long, default_value = "priormap", value_parser = super::parse_scheme)]
    pub seg_labels: LabelScheme,
    /// The camera's calibration, ROS camera_info YAML.
    #[arg(long)]
    pub camera_info: PathBuf,
    /// The prior in the map frame: X,Y in metres and the viewing direction's yaw in degrees,
    /// counter-clockwise from the map's +x axis.
    #[arg(long, value_parser = parse_triple, allow_hyphen_values = true)]
    pub prior: Option<[f64; 3]>,
    /// The prior as LAT,LON in degrees (WGS84) and yaw in degrees (the map must be
    /// georeferenced).
    #[arg(long, value_parser = parse_triple, allow_hyphen_values = true)]
    pub prior_wgs84: Option<[f64; 3]>,
    /// Uncertainty of the prior position (1σ), metres.
    #[arg(long, default_value_t = 5.0)]
    pub sigma_m: f64,
    /// Uncertainty of the prior yaw (1σ), degrees.
    #[arg(long, default_value_t = 30.0)]
    pub sigma_yaw_deg: f64,
    /// Downward tilt of the camera from gravity, degrees.
    #[arg(long, default_value_t = 15.0, allow_hyphen_values = true)]
    pub pitch_deg: f64,
    /// Roll of the camera from gravity, degrees.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub roll_deg: f64,
    /// Camera height above the ground, metres.
    #[arg(long, default_value_t = 1.6)]
    pub camera_height_m: f64,
    /// Map tiles within this distance of the prior are loaded, metres (the renderer draws to
    /// 40 m).
    #[arg(long, default_value_t = 45.0)]
    pub range_m: f64,
    /// The method: `particles` (frustum-projected particle scoring, 6-DoF) or `bev`
    /// (bird's-eye patch matching over x, y and yaw; needs `--depth`).
    #[arg(long, default_value = "particles")]
    pub method: String,
    /// The depth image aligned with the segmentation: 16-bit PNG in millimetres (0: none).
    /// `particles` refines its estimate on it; `bev` needs it.
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Seed of the particle sampling.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where particles are scored: `cpu`, `gpu` (any adapter wgpu finds, a software one
    /// too) or `auto` (a hardware GPU if there is one, else the CPU).
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: Backend,
    /// Write the segmentation, the rendering at the estimate and their agreement side by side.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Print the estimate as JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_triple(text: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let values: Result<Vec<f64>, _> = parts.iter().map(|p| p.parse::<f64>()).collect();
    match values {
        Ok(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => Ok([v[0], v[1], v[2]]),
        _ => Err(format!("expected three numbers A,B,C, found {text:?}")),
    }
}

/// Reads a segmentation PNG as classes of the map's taxonomy.
pub fn read_segmentation(path: &Path, scheme: LabelScheme) -> Result<Segmentation> {
    let img = image::open(path).with_context(|| format!("reading {}", path.display()))?;
    let ids: Vec<u32> = match &img {
        image::DynamicImage::ImageLuma8(g) => g.pixels().map(|p| p.0[0] as u32).collect(),
        image::DynamicImage::ImageLuma16(g) => g.pixels().map(|p| p.0[0] as u32).collect(),
        _ => bail!(
            "{}: expected a grey PNG of class ids (8 or 16 bit), found {:?}",
            path.display(),
            img.color()
        ),
    };
    let class: Vec<u8> = ids.iter().map(|&id| scheme.to_class(id).0).collect();
    Segmentation::new(img.width(), img.height(), class)
        .with_context(|| format!("{}: image size", path.display()))
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let t0 = Instant::now();
    let map = Map::open(&args.map)?;
    let info = camera_info::read(&args.camera_info)?;
    let camera = Camera::from_camera_info(&info);
    let seg = read_segmentation(&args.seg, args.seg_labels)?;
    if (seg.width, seg.height) != (camera.width, camera.height) {
        bail!(
            "{} is {}×{} pixels but {} describes a {}×{} camera",
            args.seg.display(),
            seg.width,
            seg.height,
            args.camera_info.display(),
            camera.width,
            camera.height
        );
    }
    let [x, y, yaw_deg] = match (args.prior, args.prior_wgs84) {
        (Some(p), None) => p,
        (None, Some([lat, lon, yaw])) => {
            let Some(georef) = map.manifest().georef else {
                bail!(
                    "--prior-wgs84 needs a georeferenced map; {} is not",
                    args.map.display()
                );
            };
            let enu = georef.to_enu(Wgs84 {
                lat_deg: lat,
                lon_deg: lon,
                height_m: georef.origin.height_m,
            });
            [enu[0], enu[1], yaw]
        }
        _ => bail!("give exactly one of --prior X,Y,YAW_DEG and --prior-wgs84 LAT,LON,YAW_DEG"),
    };
    let bev = match args.method.as_str() {
        "particles" => false,
        "bev" => true,
        other => bail!("unknown --method {other:?}; expected particles or bev"),
    };
    // The bird's-eye search reaches 10 m from the prior, its patch 23 m beyond.
    let range_m = if bev {
        args.range_m.max(BEV_REACH_M)
    } else {
        args.range_m
    };
    // 1. The map view: only the tiles within range of the prior.
    let view = MapView::load_around(&map, [x, y], range_m)?;
    if view.points.is_empty() {
        bail!(
            "{} has no labelled points within {} m of ({x:.1}, {y:.1})",
            args.map.display(),
            args.range_m
        );
    }
    let ground = GroundGrid::new(&view.points, 1.0);
    if bev {
        let depth = read_depth(args.depth.as_deref(), &camera)?;
        let answer = bird_eye(
            &view,
            &ground,
            &camera,
            &seg,
            &depth,
            &args,
            [x, y, yaw_deg],
        );
        let load_s = t0.elapsed().as_secs_f64() - answer.search_s;
        return report(&args, &map, &answer, view.tiles.len(), load_s);
    }
    let scoring = ScoringView::new(&view.points, &ViewConfig::default());
    let load_s = t0.elapsed().as_secs_f64();
    // 2. The search.
    let prior = Prior {
        xy_m: [x, y],
        sigma_xy_m: args.sigma_m,
        yaw_rad: yaw_deg.to_radians(),
        sigma_yaw_rad: args.sigma_yaw_deg.to_radians(),
        pitch_rad: args.pitch_deg.to_radians(),
        roll_rad: args.roll_deg.to_radians(),
        sigma_tilt_rad: 1f64.to_radians(),
        camera_height_m: args.camera_height_m,
        sigma_height_m: 0.1,
    };
    let cfg = ParticleConfig {
        seed: args.seed,
        ..ParticleConfig::default()
    };
    let backend = args.backend.open()?;
    let scorer = backend.scorer(&scoring)?;
    let t1 = Instant::now();
    let mut est = scorer.localize(&ground, &camera, &seg, &prior, &cfg)?;
    // 3. With depth, the estimate refined on it.
    let mut depth_fit = None;
    if args.depth.is_some() {
        let depth = read_depth(args.depth.as_deref(), &camera)?;
        let fit_cfg = DepthFitConfig::default();
        let refined = refine_on_depth(
            &scorer, &scoring, &camera, &seg, &depth, est, &cfg, &fit_cfg,
        )?;
        est = refined.estimate.clone();
        depth_fit = Some(refined);
    }
    let search_s = t1.elapsed().as_secs_f64();
    if let Some(png) = &args.png {
        let picture = side_by_side(&scoring, &camera, &seg, &est.map_from_camera, &cfg);
        write_png(png, &image::DynamicImage::ImageRgb8(picture))?;
    }
    let mut answer = Answer::from_particles(&est, search_s, backend.name());
    answer.depth_fit = depth_fit.map(|r| {
        json!({
            "applied": r.applied,
            "converged": r.fit.converged,
            "well_posed": r.fit.well_posed,
            "iterations": r.fit.iterations,
            "points": r.fit.points,
            "inliers": r.fit.inliers,
            "rmse_m": r.fit.rmse_m,
            "constraint": r.fit.constraint,
            "score": r.fit_score,
        })
    });
    report(&args, &map, &answer, view.tiles.len(), load_s)
}

/// How far the bird's-eye search reads the map from the prior, metres (a ±10 m window and a
/// 23 m patch, and a margin).
const BEV_REACH_M: f64 = 35.0;

/// The estimate of either method, as reported.
struct Answer {
    map_from_camera: Isometry3<f64>,
    covariance: Matrix6<f64>,
    status: Status,
    score: f64,
    runner_up_score: f64,
    method: &'static str,
    /// Where the particles were scored (`cpu`, or the GPU adapter); `cpu` for `bev`.
    backend: String,
    /// Particles scored, or search nodes bounded.
    work: usize,
    search_s: f64,
    /// How the depth fit went (`particles` with `--depth`).
    depth_fit: Option<serde_json::Value>,
}

impl Answer {
    fn from_particles(est: &ParticleEstimate, search_s: f64, backend: String) -> Answer {
        Answer {
            map_from_camera: est.map_from_camera,
            covariance: est.covariance,
            status: est.status,
            score: est.score,
            runner_up_score: est.runner_up_score,
            method: "particles",
            backend,
            work: est.particles_scored,
            search_s,
            depth_fit: None,
        }
    }
}

/// Reads a 16-bit depth PNG in millimetres as metres (infinity where 0).
fn read_depth(path: Option<&Path>, camera: &Camera) -> Result<Vec<f32>> {
    let Some(path) = path else {
        bail!("--method bev needs --depth DEPTH.png (16-bit, millimetres)");
    };
    let img = image::open(path).with_context(|| format!("reading {}", path.display()))?;
    let image::DynamicImage::ImageLuma16(g) = img else {
        bail!(
            "{}: expected a 16-bit grey PNG of millimetres, found {:?}",
            path.display(),
            img.color()
        );
    };
    if (g.width(), g.height()) != (camera.width, camera.height) {
        bail!(
            "{} is {}×{} pixels but the camera is {}×{}",
            path.display(),
            g.width(),
            g.height(),
            camera.width,
            camera.height
        );
    }
    Ok(g.pixels()
        .map(|p| {
            if p.0[0] == 0 {
                f32::INFINITY
            } else {
                p.0[0] as f32 * 1e-3
            }
        })
        .collect())
}

/// The bird's-eye estimate: the map's label grid around the prior, the camera's patch, the
/// search over ±10 m and the prior's yaw ± 3σ.
fn bird_eye(
    view: &MapView,
    ground: &GroundGrid,
    camera: &Camera,
    seg: &Segmentation,
    depth_m: &[f32],
    args: &Args,
    [x, y, yaw_deg]: [f64; 3],
) -> Answer {
    let patch_cfg = PatchConfig::default();
    let reach = BEV_REACH_M;
    // The map's stored label raster where it has one (what the mapper made, outlines
    // included), else the same vote over its points.
    let (min, max) = ([x - reach, y - reach], [x + reach, y + reach]);
    let grid = view
        .label_raster
        .as_ref()
        .and_then(|r| LabelGrid::from_raster(r, min, max, patch_cfg.cell_m))
        .unwrap_or_else(|| {
            LabelGrid::from_points(
                &view.points,
                ground,
                min,
                max,
                patch_cfg.cell_m,
                patch_cfg.max_height_m,
            )
        });
    let t = Instant::now();
    let searcher = Searcher::new(grid, 8);
    let (pitch, roll) = (args.pitch_deg.to_radians(), args.roll_deg.to_radians());
    let patch = BevPatch::from_frame(
        &seg.class,
        depth_m,
        camera,
        pitch,
        roll,
        args.camera_height_m,
        &patch_cfg,
    );
    let window = SearchWindow {
        center_xy_m: [x, y],
        half_extent_m: 10f64.min(3.0 * args.sigma_m).max(1.0),
        yaw_center_rad: yaw_deg.to_radians(),
        yaw_half_range_rad: (3.0 * args.sigma_yaw_deg)
            .to_radians()
            .min(std::f64::consts::PI),
        yaw_step_rad: 1f64.to_radians(),
    };
    let est = localize_bev(&searcher, &patch, &window, &BevConfig::default());
    let z = ground.height_at(est.xy_m).unwrap_or(0.0) + args.camera_height_m;
    let map_from_camera = priormap_localizer::estimate::map_from_camera(
        &nalgebra::Vector3::new(est.xy_m[0], est.xy_m[1], z),
        est.yaw_rad,
        pitch,
        roll,
    );
    // (x, y, yaw) from the search; height and tilt as given (0.1 m, 1°).
    let mut covariance = Matrix6::zeros();
    for (a, i) in [(0, 0), (1, 1), (3, 2)] {
        for (b, j) in [(0, 0), (1, 1), (3, 2)] {
            covariance[(a, b)] = est.covariance[(i, j)];
        }
    }
    covariance[(2, 2)] = 0.01;
    covariance[(4, 4)] = 1f64.to_radians().powi(2);
    covariance[(5, 5)] = 1f64.to_radians().powi(2);
    Answer {
        map_from_camera,
        covariance,
        status: est.status,
        score: est.score,
        runner_up_score: est.runner_up_score,
        method: "bev",
        backend: "cpu".into(),
        work: est.nodes,
        search_s: t.elapsed().as_secs_f64(),
        depth_fit: None,
    }
}

fn report(args: &Args, map: &Map, est: &Answer, tiles: usize, load_s: f64) -> Result<()> {
    let search_s = est.search_s;
    let m = est.map_from_camera.to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..4)
        .map(|r| (0..4).map(|c| m[(r, c)]).collect())
        .collect();
    let cov: Vec<Vec<f64>> = (0..6)
        .map(|r| (0..6).map(|c| est.covariance[(r, c)]).collect())
        .collect();
    let (yaw, pitch, roll) = priormap_localizer::estimate::yaw_pitch_roll(&est.map_from_camera);
    let p = est.map_from_camera.translation.vector;
    let wgs84 = map.manifest().georef.map(|g| g.to_wgs84([p.x, p.y, p.z]));
    if args.json {
        let v = json!({
            "map_from_camera": rows,
            "status": est.status.name(),
            "score": est.score,
            "runner_up_score": est.runner_up_score,
            "covariance": cov,
            "position_m": [p.x, p.y, p.z],
            "yaw_deg": yaw.to_degrees(),
            "pitch_deg": pitch.to_degrees(),
            "roll_deg": roll.to_degrees(),
            "wgs84": wgs84.map(|w| json!({"lat_deg": w.lat_deg, "lon_deg": w.lon_deg, "height_m": w.height_m})),
            "method": est.method,
            "backend": est.backend,
            "work": est.work,
            "tiles_loaded": tiles,
            "load_s": load_s,
            "search_s": search_s,
            "depth_fit": est.depth_fit,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "{}: x {:.3} m, y {:.3} m, z {:.3} m, yaw {:.2}°, pitch {:.2}°, roll {:.2}°",
            est.status.name(),
            p.x,
            p.y,
            p.z,
            yaw.to_degrees(),
            pitch.to_degrees(),
            roll.to_degrees()
        );
        println!(
            "score {:.3} (runner-up {:.3}), σ x {:.2} m, y {:.2} m, yaw {:.2}°; {} {} in {:.2} s, {} tiles loaded in {:.2} s",
            est.score,
            est.runner_up_score,
            est.covariance[(0, 0)].max(0.0).sqrt(),
            est.covariance[(1, 1)].max(0.0).sqrt(),
            est.covariance[(3, 3)].max(0.0).sqrt().to_degrees(),
            est.work,
            if est.method == "bev" { "search nodes" } else { "particles" },
            search_s,
            tiles,
            load_s
        );
        if let Some(fit) = &est.depth_fit {
            println!(
                "depth fit: {} ({} of {} points paired, {:.1} mm rms, mIoU there {:.3})",
                if fit["applied"] == true {
                    "applied"
                } else {
                    "not applied"
                },
                fit["inliers"],
                fit["points"],
                fit["rmse_m"].as_f64().unwrap_or(f64::NAN) * 1e3,
                fit["score"].as_f64().unwrap_or(0.0)
            );
        }
    }
    Ok(())
}

/// Segmentation | rendering at the estimate | agreement (green: same class, red: different,
/// grey: ignored or empty), at the segmentation's resolution.
fn side_by_side(
    view: &ScoringView,
    camera: &Camera,
    seg: &Segmentation,
    map_from_camera: &Isometry3<f64>,
    cfg: &ParticleConfig,
) -> RgbImage {
    let mut buffers = RenderBuffers::default();
    // Splats may grow as much as at the scoring resolution.
    let full = RenderConfig {
        max_splat_px: (cfg.render.max_splat_px as f64 / cfg.scoring_scale).ceil() as i32,
        ..cfg.render
    };
    render(view, camera, map_from_camera, &full, &mut buffers);
    let (w, h) = (camera.width, camera.height);
    let colour = |c: u8| match c {
        IGNORED | 0 => [40, 40, 40],
        c => ClassId(c).info().map_or([255, 0, 255], |i| i.rgb),
    };
    let mut img = RgbImage::new(w * 3, h);
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) as usize;
            let (s, r) = (seg.class[i], buffers.class[i]);
            let agree = match (s, r) {
                (IGNORED, _) | (_, 0) => [90, 90, 90],
                (a, b) if a == b => [40, 200, 60],
                _ => [220, 40, 40],
            };
            img.put_pixel(u, v, Rgb(colour(s)));
            img.put_pixel(w + u, v, Rgb(colour(r)));
            img.put_pixel(2 * w + u, v, Rgb(agree));
        }
    }
    img
}
