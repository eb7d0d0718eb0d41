//! [`GpuScorer`]: a map view's points on the GPU, and particles scored in batches.

use std::sync::Mutex;

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;
use wgpu::util::DeviceExt;

use super::{GpuContext, GpuError};
use crate::camera::Camera;
use crate::render::{cull, key_scale, widest_ray_r2, Draw, RenderConfig};
use crate::score::{Confusion, Segmentation, CLASS_SLOTS, IGNORED};
use crate::scorer::ParticleScorer;
use crate::scoring_view::ScoringView;
use priormap_formats::ClassId;

/// The z-buffers of one batch take at most this much GPU memory, bytes.
const ZBUFFER_BUDGET_BYTES: u64 = 64 << 20;
/// Particles per batch at most (whatever the image size).
const MAX_BATCH: usize = 2048;
/// Counts per particle: segmentation, rendering and intersection per class.
const COUNTS: usize = 3 * CLASS_SLOTS;

/// A map view uploaded to the GPU, scoring particles against it.
pub struct GpuScorer<'a> {
    context: &'a GpuContext,
    view: &'a ScoringView,
    /// x, y, z (f32 bits) and class per point (bit 8 set on the ground).
    points: wgpu::Buffer,
    /// Three words of four per patch: its corner and class, and its two sides.
    patches: wgpu::Buffer,
    /// Buffers of the batches, grown as needed and reused.
    work: Mutex<Work>,
}

/// The per-batch buffers, kept between batches (each grows to the largest batch seen).
#[derive(Default)]
struct Work {
    params: Option<wgpu::Buffer>,
    poses: Option<wgpu::Buffer>,
    runs: Option<wgpu::Buffer>,
    patch_runs: Option<wgpu::Buffer>,
    zbuffer: Option<wgpu::Buffer>,
    counts: Option<wgpu::Buffer>,
    readback: Option<wgpu::Buffer>,
    /// The last segmentation uploaded, and its buffer: every round of a frame's search at one
    /// resolution scores against the same one.
    segmentation: Option<(Vec<u8>, wgpu::Buffer)>,
}

/// `slot`'s buffer, replaced by a larger one (twice the size asked) when it holds fewer than
/// `bytes`.
fn grown<'b>(
    device: &wgpu::Device,
    slot: &'b mut Option<wgpu::Buffer>,
    label: &str,
    usage: wgpu::BufferUsages,
    bytes: u64,
) -> &'b wgpu::Buffer {
    let bytes = bytes.max(16).next_multiple_of(16);
    if slot.as_ref().is_none_or(|b| b.size() < bytes) {
        *slot = None;
    }
    slot.get_or_insert_with(|| {
        device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes,
            usage,
            mapped_at_creation: false,
        })
    })
}

impl std::fmt::Debug for GpuScorer<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuScorer")
            .field("adapter", &self.context.adapter)
            .field("points", &self.view.len())
            .finish_non_exhaustive()
    }
}

impl<'a> GpuScorer<'a> {
    /// Uploads `view`'s points (16 bytes each) once, for every batch scored against it.
    pub fn new(context: &'a GpuContext, view: &'a ScoringView) -> Result<GpuScorer<'a>, GpuError> {
        let words: Vec<[u32; 4]> = (0..view.len().max(1))
            .map(|i| match view.x.get(i) {
                Some(&x) => [
                    x.to_bits(),
                    view.y[i].to_bits(),
                    view.z[i].to_bits(),
                    view.class[i] as u32 | (view.flat[i] as u32) << 8,
                ],
                None => [0; 4],
            })
            .collect();
        let bytes = std::mem::size_of_val(words.as_slice()) as u64;
        fits(context, "the map view's points", bytes)?;
        let points = context
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("view points"),
                contents: bytemuck::cast_slice(&words),
                usage: wgpu::BufferUsages::STORAGE,
            });
        let patch_words: Vec<[u32; 4]> = view
            .patches
            .iter()
            .flat_map(|p| {
                let f = f32::to_bits;
                let word = |v: [f32; 3], last: u32| [f(v[0]), f(v[1]), f(v[2]), last];
                [
                    word(p.corner, p.class as u32),
                    word(p.side_u, 0),
                    word(p.side_v, 0),
                ]
            })
            .chain(view.patches.is_empty().then_some([0; 4]))
            .collect();
        let bytes = std::mem::size_of_val(patch_words.as_slice()) as u64;
        fits(context, "the map view's patches", bytes)?;
        let patches = context
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("view patches"),
                contents: bytemuck::cast_slice(&patch_words),
                usage: wgpu::BufferUsages::STORAGE,
            });
        context.check()?;
        Ok(GpuScorer {
            context,
            view,
            points,
            patches,
            work: Mutex::default(),
        })
    }

    /// Scores one batch: cull on the CPU, draw and reduce on the GPU, read the counts back.
    fn batch(
        &self,
        camera: &Camera,
        seg: &wgpu::Buffer,
        poses: &[Isometry3<f64>],
        cfg: &RenderConfig,
        out: &mut Vec<Confusion>,
    ) -> Result<(), GpuError> {
        // 1. Each particle's chunks in view, at their level of detail, as on the CPU.
        let culled: Vec<Vec<Draw>> = poses
            .par_iter()
            .map(|pose| {
                let mut runs = Vec::new();
                cull(self.view, camera, pose, cfg, &mut runs);
                runs
            })
            .collect();
        let fx = camera.fx as f32;
        let runs: Vec<[u32; 4]> = culled
            .iter()
            .enumerate()
            .flat_map(|(particle, draws)| {
                draws.iter().map(move |d| {
                    let size_scale = cfg.splat_factor * d.spacing_m * fx;
                    [particle as u32, d.start, d.end, size_scale.to_bits()]
                })
            })
            .collect();
        let patch_runs: Vec<[u32; 4]> = culled
            .iter()
            .enumerate()
            .flat_map(|(particle, draws)| {
                draws
                    .iter()
                    .filter(|d| d.patches[1] > d.patches[0])
                    .map(move |d| [particle as u32, d.patches[0], d.patches[1], 0])
            })
            .collect();
        let runs_bytes = std::mem::size_of_val(runs.as_slice()) as u64;
        let patch_runs_bytes = std::mem::size_of_val(patch_runs.as_slice()) as u64;
        let max_groups = self.context.limits.max_compute_workgroups_per_dimension as usize;
        let groups_x = runs.len().clamp(1, max_groups);
        let groups_y = runs.len().div_ceil(groups_x);
        let patch_groups_x = patch_runs.len().clamp(1, max_groups);
        let patch_groups_y = patch_runs.len().div_ceil(patch_groups_x);
        let too_many = runs_bytes.max(patch_runs_bytes) > self.context.max_binding_bytes()
            || groups_y.max(patch_groups_y) > max_groups;
        if too_many && poses.len() > 1 {
            // Too many runs for one binding or one dispatch: two half batches.
            let (a, b) = poses.split_at(poses.len() / 2);
            self.batch(camera, seg, a, cfg, out)?;
            return self.batch(camera, seg, b, cfg, out);
        }
        fits(self.context, "one particle's runs of points", runs_bytes)?;
        fits(
            self.context,
            "one particle's runs of patches",
            patch_runs_bytes,
        )?;
        // 2. Upload the poses, the runs and the parameters.
        let origin = Vector3::from(self.view.origin);
        let pose_words: Vec<[f32; 16]> = poses.iter().map(|p| pose_words(p, &origin)).collect();
        let params = params_words(
            camera,
            cfg,
            [runs.len(), groups_x, patch_runs.len(), patch_groups_x].map(|n| n as u32),
        );
        let device = &self.context.device;
        let queue = &self.context.queue;
        let mut work = self.lock_work()?;
        let work = &mut *work;
        use wgpu::BufferUsages as U;
        let upload = |slot: &mut Option<wgpu::Buffer>, label: &str, usage, data: &[u8]| {
            let buffer = grown(device, slot, label, usage | U::COPY_DST, data.len() as u64);
            queue.write_buffer(buffer, 0, data);
            buffer.clone()
        };
        let params = upload(
            &mut work.params,
            "params",
            U::UNIFORM,
            bytemuck::cast_slice(&params),
        );
        let poses_buffer = upload(
            &mut work.poses,
            "poses",
            U::STORAGE,
            bytemuck::cast_slice(&pose_words),
        );
        // (A batch with nothing in view still binds one run.)
        let runs_buffer = upload(
            &mut work.runs,
            "runs",
            U::STORAGE,
            bytemuck::cast_slice(if runs.is_empty() { &[[0u32; 4]] } else { &runs }),
        );
        let patch_runs_buffer = upload(
            &mut work.patch_runs,
            "patch runs",
            U::STORAGE,
            bytemuck::cast_slice(if patch_runs.is_empty() {
                &[[0u32; 4]]
            } else {
                &patch_runs
            }),
        );
        let image_bytes = (camera.width * camera.height) as u64 * 4;
        let zbuffer_bytes = image_bytes * poses.len() as u64;
        let zbuffer = grown(
            device,
            &mut work.zbuffer,
            "z-buffers",
            U::STORAGE | U::COPY_DST,
            zbuffer_bytes,
        );
        let counts_bytes = (poses.len() * COUNTS * 4) as u64;
        let counts = grown(
            device,
            &mut work.counts,
            "counts",
            U::STORAGE | U::COPY_SRC,
            counts_bytes,
        );
        let readback = grown(
            device,
            &mut work.readback,
            "counts readback",
            U::MAP_READ | U::COPY_DST,
            counts_bytes,
        );
        let bind = |pipeline: &wgpu::ComputePipeline, entries: &[(u32, &wgpu::Buffer)]| {
            let entries: Vec<wgpu::BindGroupEntry> = entries
                .iter()
                .map(|(binding, buffer)| wgpu::BindGroupEntry {
                    binding: *binding,
                    resource: buffer.as_entire_binding(),
                })
                .collect();
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &pipeline.get_bind_group_layout(0),
                entries: &entries,
            })
        };
        let draw_group = bind(
            &self.context.draw,
            &[
                (0, &params),
                (1, &self.points),
                (2, &poses_buffer),
                (3, &runs_buffer),
                (4, zbuffer),
            ],
        );
        let patch_group = bind(
            &self.context.draw_patches,
            &[
                (0, &params),
                (2, &poses_buffer),
                (4, zbuffer),
                (8, &self.patches),
                (9, &patch_runs_buffer),
            ],
        );
        let reduce_group = bind(
            &self.context.reduce,
            &[(0, &params), (5, seg), (6, zbuffer), (7, counts)],
        );
        // 3. Clear the z-buffers (0: empty), draw, reduce, copy the counts out.
        let mut encoder = device.create_command_encoder(&Default::default());
        encoder.clear_buffer(zbuffer, 0, Some(zbuffer_bytes));
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            if !runs.is_empty() {
                pass.set_pipeline(&self.context.draw);
                pass.set_bind_group(0, &draw_group, &[]);
                pass.dispatch_workgroups(groups_x as u32, groups_y as u32, 1);
            }
            if !patch_runs.is_empty() {
                pass.set_pipeline(&self.context.draw_patches);
                pass.set_bind_group(0, &patch_group, &[]);
                pass.dispatch_workgroups(patch_groups_x as u32, patch_groups_y as u32, 1);
            }
            pass.set_pipeline(&self.context.reduce);
            pass.set_bind_group(0, &reduce_group, &[]);
            pass.dispatch_workgroups(poses.len() as u32, 1, 1);
        }
        encoder.copy_buffer_to_buffer(counts, 0, readback, 0, counts_bytes);
        queue.submit([encoder.finish()]);
        // 4. Read the counts back.
        let words = self.read(readback, counts_bytes)?;
        out.extend(words.chunks_exact(COUNTS).map(confusion_of));
        Ok(())
    }

    /// The GPU copy of `segmentation`'s classes (one word a pixel), uploaded unless it is the
    /// one uploaded last.
    fn segmentation_buffer(&self, segmentation: &Segmentation) -> Result<wgpu::Buffer, GpuError> {
        let mut work = self.lock_work()?;
        if let Some((classes, buffer)) = &work.segmentation {
            if *classes == segmentation.class {
                return Ok(buffer.clone());
            }
        }
        let words: Vec<u32> = segmentation.class.iter().map(|&c| c as u32).collect();
        let buffer = self
            .context
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("segmentation"),
                contents: bytemuck::cast_slice(&words),
                usage: wgpu::BufferUsages::STORAGE,
            });
        work.segmentation = Some((segmentation.class.clone(), buffer.clone()));
        Ok(buffer)
    }

    /// The batch buffers (one batch at a time).
    fn lock_work(&self) -> Result<std::sync::MutexGuard<'_, Work>, GpuError> {
        self.work.lock().map_err(|_| GpuError::Backend {
            adapter: self.context.adapter.clone(),
            reason: "a batch panicked while holding the GPU buffers".into(),
        })
    }

    /// Waits for the GPU and reads a mappable buffer as words.
    fn read(&self, buffer: &wgpu::Buffer, bytes: u64) -> Result<Vec<u32>, GpuError> {
        let failed = |reason: String| GpuError::Backend {
            adapter: self.context.adapter.clone(),
            reason,
        };
        let (sender, receiver) = std::sync::mpsc::channel();
        buffer.map_async(wgpu::MapMode::Read, ..bytes, move |r| {
            let _ = sender.send(r);
        });
        self.context
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| failed(e.to_string()))?;
        self.context.check()?;
        receiver
            .recv()
            .map_err(|e| failed(e.to_string()))?
            .map_err(|e| failed(e.to_string()))?;
        let words = {
            let view = buffer
                .get_mapped_range(..bytes)
                .map_err(|e| failed(e.to_string()))?;
            bytemuck::cast_slice::<u8, u32>(&view).to_vec()
        };
        buffer.unmap();
        Ok(words)
    }
}

impl ParticleScorer for GpuScorer<'_> {
    type Error = GpuError;

    fn confusions(
        &self,
        camera: &Camera,
        segmentation: &Segmentation,
        map_from_cameras: &[Isometry3<f64>],
        cfg: &RenderConfig,
    ) -> Result<Vec<Confusion>, GpuError> {
        if (segmentation.width, segmentation.height) != (camera.width, camera.height) {
            return Err(GpuError::SizeMismatch {
                seg_width: segmentation.width,
                seg_height: segmentation.height,
                width: camera.width,
                height: camera.height,
            });
        }
        let image_bytes = (camera.width * camera.height) as u64 * 4;
        fits(self.context, "one particle's z-buffer", image_bytes)?;
        let budget = ZBUFFER_BUDGET_BYTES.min(self.context.max_binding_bytes());
        let max_groups = self.context.limits.max_compute_workgroups_per_dimension as usize;
        let per_batch = ((budget / image_bytes) as usize).clamp(1, MAX_BATCH.min(max_groups));
        let seg = self.segmentation_buffer(segmentation)?;
        let mut out = Vec::with_capacity(map_from_cameras.len());
        for batch in map_from_cameras.chunks(per_batch) {
            self.batch(camera, &seg, batch, cfg, &mut out)?;
        }
        Ok(out)
    }

    fn name(&self) -> String {
        self.context.adapter.clone()
    }
}

/// Refuses a buffer larger than the adapter binds.
fn fits(context: &GpuContext, what: &'static str, bytes: u64) -> Result<(), GpuError> {
    let max = context.max_binding_bytes();
    if bytes > max {
        return Err(GpuError::TooLarge {
            what,
            bytes,
            max,
            adapter: context.adapter.clone(),
        });
    }
    Ok(())
}

/// A pose as the shader's `Pose`: the camera's axes in the view frame, then its centre
/// relative to the view's origin (each as the CPU renderer rounds them).
fn pose_words(map_from_camera: &Isometry3<f64>, origin: &Vector3<f64>) -> [f32; 16] {
    let r = map_from_camera.rotation.to_rotation_matrix();
    let r = r.matrix();
    let c = map_from_camera.translation.vector - origin;
    let mut w = [0f32; 16];
    for k in 0..3 {
        for row in 0..3 {
            w[4 * k + row] = r[(row, k)] as f32;
        }
        w[12 + k] = c[k] as f32;
    }
    w
}

/// The shader's `Params`, word by word: the camera, the renderer's settings, and the runs
/// of points and of patches with their dispatches' workgroups per row.
fn params_words(camera: &Camera, cfg: &RenderConfig, counts: [u32; 4]) -> [u32; 23] {
    let [runs, groups_x, patch_runs, patch_groups_x] = counts;
    let f = f32::to_bits;
    let [k1, k2, p1, p2, k3] = camera.distortion.map(|d| f(d as f32));
    [
        camera.width,
        camera.height,
        (2 * cfg.max_splat_px + 1) as u32,
        u32::from(camera.is_distorted()),
        f(camera.fx as f32),
        f(camera.fy as f32),
        f(camera.cx as f32 + 0.5),
        f(camera.cy as f32 + 0.5),
        f(cfg.near_m),
        f(cfg.max_range_m),
        f(key_scale(cfg)),
        runs,
        k1,
        k2,
        p1,
        p2,
        k3,
        groups_x,
        ClassId::UNLABELED.0 as u32,
        IGNORED as u32,
        f(widest_ray_r2(camera, cfg)),
        patch_runs,
        patch_groups_x,
    ]
}

/// Counts of one particle as a [`Confusion`] (as [`crate::score::confusion`] gives them).
fn confusion_of(words: &[u32]) -> Confusion {
    let (seg_n, rest) = words.split_at(CLASS_SLOTS);
    let (ren_n, inter) = rest.split_at(CLASS_SLOTS);
    Confusion {
        scored: seg_n.iter().sum(),
        segmented: std::array::from_fn(|c| seg_n[c]),
        rendered: std::array::from_fn(|c| ren_n[c]),
        intersection: std::array::from_fn(|c| inter[c]),
        union: std::array::from_fn(|c| seg_n[c] + ren_n[c] - inter[c]),
    }
}
