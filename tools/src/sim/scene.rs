//! A simulated intersection: its plan, truth mesh and georeference, and writing its folder.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use priormap_formats::fsutil::atomic_write;
use priormap_formats::georef::{Georef, Wgs84};

use super::exports::{self, BevRaster};
use super::layout::Plan;
use super::mesh::{self, TriMesh};
use super::params::SceneParams;

/// The scene's parameter file inside a scene folder; everything else is rebuilt from it.
pub const SCENE_TOML: &str = "scene.toml";

/// A scene ready for the sensors.
pub struct Scene {
    /// The parameters.
    pub params: SceneParams,
    /// The plan.
    pub plan: Plan,
    /// The truth mesh.
    pub mesh: TriMesh,
    /// The map frame's WGS84 origin.
    pub georef: Georef,
}

impl Scene {
    /// Builds the scene of `params` (deterministic).
    pub fn new(params: SceneParams) -> Scene {
        let plan = Plan::new(&params);
        let mesh = mesh::build(&plan);
        let georef = Georef {
            origin: Wgs84 {
                lat_deg: params.origin_lat_deg,
                lon_deg: params.origin_lon_deg,
                height_m: params.origin_height_m,
            },
        };
        Scene {
            params,
            plan,
            mesh,
            georef,
        }
    }

    /// Loads the scene a folder written by [`Scene::write`] describes.
    pub fn load(dir: &Path) -> Result<Scene> {
        let path = dir.join(SCENE_TOML);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let params = SceneParams::from_toml(&text)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        Ok(Scene::new(params))
    }

    /// Writes the scene folder: parameters, truth mesh (PLY, GLB), annotation truth (GeoJSON),
    /// truth bird's-eye labels (PNG + JSON) and a bird's-eye picture with a legend.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let toml = self.params.to_toml();
        let p = |n: &str| dir.join(n);
        atomic_write(&p(SCENE_TOML), |w| {
            std::io::Write::write_all(w, toml.as_bytes())
        })?;
        exports::write_mesh_ply(&p("mesh.ply"), &self.mesh)?;
        exports::write_gltf(&p("scene.glb"), &self.mesh)?;
        let fc = exports::annotations(&self.plan, &self.georef);
        atomic_write(&p("annotations.geojson"), |w| {
            std::io::Write::write_all(w, fc.to_json().as_bytes())
        })?;
        let raster = BevRaster::from_plan(&self.plan);
        raster.write(&p("truth_labels.png"), Some(&self.georef))?;
        let picture = exports::bev_picture(&raster, "simulated scene");
        exports::write_png(&p("bev.png"), &image::DynamicImage::ImageRgb8(picture))?;
        Ok([
            "scene.toml",
            "mesh.ply",
            "scene.glb",
            "annotations.geojson",
            "truth_labels.png",
            "truth_labels.json",
            "bev.png",
        ]
        .iter()
        .map(|n| p(n))
        .collect())
    }
}
