//! `--backend cpu|gpu|auto` of the commands that score particles: which [`ParticleScorer`]
//! scores them.
//!
//! `auto` takes a hardware GPU when wgpu finds one and otherwise scores on the CPU, saying so
//! in one line on stderr; a software adapter (lavapipe) is slower than the CPU path, so only
//! `gpu` asks for it by name.

use anyhow::Result;
use nalgebra::Isometry3;
use priormap_localizer::camera::Camera;
use priormap_localizer::ground::GroundGrid;
use priormap_localizer::particles::{localize_with, ParticleConfig, ParticleEstimate, Prior};
use priormap_localizer::render::RenderConfig;
use priormap_localizer::score::{Confusion, Segmentation};
use priormap_localizer::scorer::{CpuScorer, ParticleScorer};
use priormap_localizer::scoring_view::ScoringView;

/// The backend asked for on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// All cores of the CPU.
    Cpu,
    /// The GPU wgpu finds (a software adapter too); an error when there is none.
    Gpu,
    /// A hardware GPU if there is one, else the CPU (with a one-line notice).
    Auto,
}

/// An opened backend: the CPU, or a GPU device with its pipelines compiled.
pub enum Scoring {
    /// The CPU.
    Cpu,
    /// A GPU.
    #[cfg(feature = "gpu")]
    Gpu(Box<priormap_localizer::gpu::GpuContext>),
}

impl Backend {
    /// Opens the backend.
    pub fn open(self) -> Result<Scoring> {
        #[cfg(feature = "gpu")]
        {
            use priormap_localizer::gpu::GpuContext;
            match self {
                Backend::Cpu => Ok(Scoring::Cpu),
                Backend::Gpu => Ok(Scoring::Gpu(Box::new(GpuContext::new()?))),
                Backend::Auto => match GpuContext::new() {
                    Ok(gpu) if !gpu.is_software() => Ok(Scoring::Gpu(Box::new(gpu))),
                    Ok(gpu) => {
                        eprintln!(
                            "note: only a software GPU adapter ({}); scoring on the CPU \
                             (--backend gpu uses it)",
                            gpu.adapter_name()
                        );
                        Ok(Scoring::Cpu)
                    }
                    Err(e) => {
                        eprintln!("note: {e}; scoring on the CPU");
                        Ok(Scoring::Cpu)
                    }
                },
            }
        }
        #[cfg(not(feature = "gpu"))]
        match self {
            Backend::Gpu => anyhow::bail!("this priormap was built without the `gpu` feature"),
            Backend::Cpu | Backend::Auto => Ok(Scoring::Cpu),
        }
    }
}

impl Scoring {
    /// A scorer of `view` (on a GPU, its points uploaded once).
    pub fn scorer<'a>(&'a self, view: &'a ScoringView) -> Result<ViewScorer<'a>> {
        Ok(match self {
            Scoring::Cpu => ViewScorer::Cpu(CpuScorer { view }),
            #[cfg(feature = "gpu")]
            Scoring::Gpu(gpu) => ViewScorer::Gpu(Box::new(
                priormap_localizer::gpu::GpuScorer::new(gpu, view)?,
            )),
        })
    }

    /// `cpu`, or the adapter's name.
    pub fn name(&self) -> String {
        match self {
            Scoring::Cpu => "cpu".into(),
            #[cfg(feature = "gpu")]
            Scoring::Gpu(gpu) => gpu.adapter_name().into(),
        }
    }
}

/// A scorer of one view on the opened backend.
pub enum ViewScorer<'a> {
    /// On the CPU.
    Cpu(CpuScorer<'a>),
    /// On a GPU.
    #[cfg(feature = "gpu")]
    Gpu(Box<priormap_localizer::gpu::GpuScorer<'a>>),
}

impl ParticleScorer for ViewScorer<'_> {
    type Error = anyhow::Error;

    fn confusions(
        &self,
        camera: &Camera,
        segmentation: &Segmentation,
        poses: &[Isometry3<f64>],
        render: &RenderConfig,
    ) -> Result<Vec<Confusion>> {
        match self {
            ViewScorer::Cpu(cpu) => match cpu.confusions(camera, segmentation, poses, render) {
                Ok(counts) => Ok(counts),
                Err(never) => match never {},
            },
            #[cfg(feature = "gpu")]
            ViewScorer::Gpu(gpu) => Ok(gpu.confusions(camera, segmentation, poses, render)?),
        }
    }

    fn name(&self) -> String {
        match self {
            ViewScorer::Cpu(cpu) => cpu.name(),
            #[cfg(feature = "gpu")]
            ViewScorer::Gpu(gpu) => gpu.name(),
        }
    }
}

impl ViewScorer<'_> {
    /// The particle search of [`priormap_localizer::particles`] scored here.
    pub fn localize(
        &self,
        ground: &GroundGrid,
        camera: &Camera,
        segmentation: &Segmentation,
        prior: &Prior,
        cfg: &ParticleConfig,
    ) -> Result<ParticleEstimate> {
        localize_with(self, ground, camera, segmentation, prior, cfg)
    }
}
