//! Particle scoring on a GPU through wgpu (cargo feature `gpu`): [`GpuContext`] opens an
//! adapter and compiles the compute shaders once; [`GpuScorer`] uploads a map view's points
//! once and scores batches of particles, giving the same counts as [`crate::scorer::CpuScorer`].
//!
//! Per batch, the CPU culls each particle's chunks (the same BVH walk and level-of-detail
//! choice as the CPU path) and uploads only the poses and the runs of points and of ground
//! patches to draw; the GPU projects, splats the points and rasterizes the patches into one
//! z-buffer per particle (`atomicMax` of the inverted [`crate::render::depth_key`], so
//! drawing order does not matter), and reduces each image against the segmentation into
//! per-class counts: 96 numbers per particle come back.
//!
//! Any adapter wgpu finds will do, a software one too (Mesa's lavapipe, `mesa-vulkan-drivers`
//! on Debian): `WGPU_BACKEND` and `VK_ICD_FILENAMES` pick one.

mod scorer;

use std::sync::{Arc, Mutex};

pub use scorer::GpuScorer;

/// What went wrong on the GPU side.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No adapter could be opened (no GPU, no driver, or no software adapter installed).
    #[error("no GPU adapter: {0} (a software one: Debian's mesa-vulkan-drivers)")]
    NoAdapter(String),
    /// The adapter refused a device.
    #[error("the GPU adapter {adapter} refused a device: {reason}")]
    Device {
        /// The adapter.
        adapter: String,
        /// Why.
        reason: String,
    },
    /// A validation, memory or device-lost error reported by wgpu.
    #[error("GPU error on {adapter}: {reason}")]
    Backend {
        /// The adapter.
        adapter: String,
        /// wgpu's message.
        reason: String,
    },
    /// More data than one buffer binding of the adapter holds.
    #[error("{what} needs {bytes} bytes in one GPU buffer; {adapter} binds at most {max}")]
    TooLarge {
        /// What did not fit.
        what: &'static str,
        /// Its size, bytes.
        bytes: u64,
        /// The adapter's largest storage binding, bytes.
        max: u64,
        /// The adapter.
        adapter: String,
    },
    /// The segmentation is not the size of the camera it is scored at.
    #[error("a segmentation of {seg_width}×{seg_height} scored at a camera of {width}×{height}")]
    SizeMismatch {
        /// Segmentation columns.
        seg_width: u32,
        /// Segmentation rows.
        seg_height: u32,
        /// Camera columns.
        width: u32,
        /// Camera rows.
        height: u32,
    },
}

/// An open GPU device with the scoring pipelines compiled.
pub struct GpuContext {
    device: wgpu::Device,
    queue: wgpu::Queue,
    draw: wgpu::ComputePipeline,
    draw_patches: wgpu::ComputePipeline,
    reduce: wgpu::ComputePipeline,
    adapter: String,
    software: bool,
    limits: wgpu::Limits,
    /// The first error wgpu reported since the last check.
    errors: Arc<Mutex<Option<String>>>,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext")
            .field("adapter", &self.adapter)
            .finish_non_exhaustive()
    }
}

impl GpuContext {
    /// Opens the best adapter wgpu finds (high-performance preference; `WGPU_BACKEND` is
    /// honoured) with its own limits, and compiles the shaders.
    pub fn new() -> Result<GpuContext, GpuError> {
        pollster::block_on(Self::open())
    }

    async fn open() -> Result<GpuContext, GpuError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                ..Default::default()
            })
            .await
            .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let name = format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type);
        let limits = adapter.limits();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("priormap particles"),
                required_limits: limits.clone(),
                ..Default::default()
            })
            .await
            .map_err(|e| GpuError::Device {
                adapter: name.clone(),
                reason: e.to_string(),
            })?;
        let errors: Arc<Mutex<Option<String>>> = Arc::default();
        let sink = Arc::clone(&errors);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut first) = sink.lock() {
                first.get_or_insert_with(|| e.to_string());
            }
        }));
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("particles.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("particles.wgsl").into()),
        });
        let pipeline = |entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        let (draw, reduce) = (pipeline("draw"), pipeline("reduce"));
        let draw_patches = pipeline("draw_patches");
        let context = GpuContext {
            device,
            queue,
            draw,
            draw_patches,
            reduce,
            adapter: name,
            software: info.device_type == wgpu::DeviceType::Cpu,
            limits,
            errors,
        };
        context.check()?;
        Ok(context)
    }

    /// The adapter's name, backend and kind, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan,
    /// Cpu)`.
    pub fn adapter_name(&self) -> &str {
        &self.adapter
    }

    /// Whether the adapter is a software one (lavapipe, WARP): it proves the path, not the
    /// speed.
    pub fn is_software(&self) -> bool {
        self.software
    }

    /// The largest storage buffer binding, bytes.
    fn max_binding_bytes(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    /// The first error wgpu reported since the last check, if any.
    fn check(&self) -> Result<(), GpuError> {
        let first = self.errors.lock().ok().and_then(|mut e| e.take());
        match first {
            Some(reason) => Err(GpuError::Backend {
                adapter: self.adapter.clone(),
                reason,
            }),
            None => Ok(()),
        }
    }
}
