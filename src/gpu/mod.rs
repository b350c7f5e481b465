//! The GPU feature engine (wgpu, WGSL compute in `shaders/`): every pyramid stage of every frame
//! of a batch, then the autocorrelation sums of all bands of all frames in one dispatch, reduced
//! on the device without float atomics (fixed-order trees and compensated sums), read back as
//! per-band sums and finished on the host in f64 by the same code as the CPU path
//! ([`FeatureSpec::finish`]). Arithmetic on the device is f32 (SPEC §3 tolerance).
//!
//! Plans are made per (width, height, batch) and own every buffer; the steady state allocates
//! nothing on the device. Two staging buffers rotate, so reading back one batch overlaps the
//! computation of the next.

mod plan;
mod shaders;
mod uniforms;

#[cfg(test)]
mod tests;

use crate::config::{FeatureConfig, Stereo};
use crate::error::{Error, Result};
use crate::frame::{AsFrame, Frame};
use crate::plane::Plane;
use crate::spec::FeatureSpec;
use plan::{Layout, OpKind};
use std::sync::Arc;
use uniforms::{Params, CHUNK};
use wgpu::util::DeviceExt;

/// Largest batch one plan takes; longer batches are processed in chunks of this size.
pub const DEFAULT_MAX_BATCH: usize = 64;

/// A device and queue, made here or handed in by the host application, and the compiled
/// pipelines (built once per context, shared by its extractors).
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's name and backend, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)".
    pub adapter: String,
    pipelines: std::sync::OnceLock<Arc<Pipelines>>,
    /// `tile_sums` specialised per mask table (see [`shaders::autocorr_for`]).
    sums_pipelines: std::sync::Mutex<Vec<(Vec<[i32; 4]>, wgpu::ComputePipeline)>>,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext")
            .field("adapter", &self.adapter)
            .finish_non_exhaustive()
    }
}

impl GpuContext {
    /// The first high-performance adapter of any backend, with the limits this engine needs
    /// raised to what the adapter allows. No adapter is an error saying so.
    pub fn new() -> Result<GpuContext> {
        // The native compute backends (Vulkan, Metal, DX12) unless WGPU_BACKEND says otherwise;
        // GL would need a display.
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        if std::env::var_os("WGPU_BACKEND").is_none() {
            desc.backends = wgpu::Backends::PRIMARY;
        }
        let instance = wgpu::Instance::new(desc);
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        }))
        .map_err(|e| Error::Gpu(format!("no GPU adapter found ({e})")))?;
        let info = adapter.get_info();
        // Everything the adapter offers: the planes of a large batch need big storage buffers.
        let limits = adapter.limits();
        if limits.max_storage_buffers_per_shader_stage < 6 {
            return Err(Error::Gpu(format!(
                "{} allows {} storage buffers per shader stage; the feature engine needs 6",
                info.name, limits.max_storage_buffers_per_shader_stage
            )));
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vctx"),
            required_features: wgpu::Features::empty(),
            required_limits: limits,
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| Error::Gpu(format!("cannot open {}: {e}", info.name)))?;
        Ok(GpuContext {
            device,
            queue,
            adapter: format!("{} ({:?})", info.name, info.backend),
            pipelines: Default::default(),
            sums_pipelines: Default::default(),
        })
    }

    /// A context on a device and queue of the host application (the host requested the limits:
    /// plans that exceed them are errors naming the limit).
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        adapter: impl Into<String>,
    ) -> Self {
        GpuContext {
            device,
            queue,
            adapter: adapter.into(),
            pipelines: Default::default(),
            sums_pipelines: Default::default(),
        }
    }

    /// Blocks until submission `index` has run.
    fn wait(&self, index: wgpu::SubmissionIndex) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(index),
                timeout: None,
            })
            .map(|_| ())
            .map_err(|e| Error::Gpu(format!("waiting for the device failed: {e}")))
    }

    /// The `tile_sums` pipeline for a mask table, compiled once per table; `None` for the
    /// generic, table-driven kernel.
    fn sums_pipeline(&self, masks: Option<&[[i32; 4]]>, radius: usize) -> wgpu::ComputePipeline {
        let key: Vec<[i32; 4]> = match masks {
            Some(m) => m.to_vec(),
            // The generic kernel's key: no table (it reads the masks buffer).
            None => Vec::new(),
        };
        let mut cache = self
            .sums_pipelines
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if let Some((_, p)) = cache.iter().find(|(m, _)| *m == key) {
            return p.clone();
        }
        let src = match masks {
            Some(m) => shaders::autocorr_for(m, radius),
            None => shaders::AUTOCORR.to_string(),
        };
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("autocorr.wgsl (specialised)"),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            });
        let p = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some("tile_sums"),
                layout: None,
                module: &module,
                entry_point: Some("tile_sums"),
                compilation_options: Default::default(),
                cache: None,
            });
        cache.push((key, p.clone()));
        p
    }

    fn pipelines(&self) -> Arc<Pipelines> {
        Arc::clone(
            self.pipelines
                .get_or_init(|| Arc::new(Pipelines::new(&self.device))),
        )
    }
}

/// The compiled pipelines.
struct Pipelines {
    blur: wgpu::ComputePipeline,
    decimate: wgpu::ComputePipeline,
    pyr_up: wgpu::ComputePipeline,
    reduce_bands: wgpu::ComputePipeline,
    tile_means: wgpu::ComputePipeline,
    reduce_means: wgpu::ComputePipeline,
}

impl Pipelines {
    fn new(device: &wgpu::Device) -> Pipelines {
        let module = |label: &str, src: &str| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        };
        let pyr = module("pyramid.wgsl", shaders::PYRAMID);
        let ac = module("autocorr.wgsl", shaders::AUTOCORR);
        let pipe = |m: &wgpu::ShaderModule, entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: None,
                module: m,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: None,
            })
        };
        Pipelines {
            blur: pipe(&pyr, "blur"),
            decimate: pipe(&pyr, "decimate"),
            pyr_up: pipe(&pyr, "pyr_up"),
            reduce_bands: pipe(&ac, "reduce_bands"),
            tile_means: pipe(&ac, "tile_means"),
            reduce_means: pipe(&ac, "reduce_means"),
        }
    }
}

fn bind(
    device: &wgpu::Device,
    pipeline: &wgpu::ComputePipeline,
    entries: &[(u32, wgpu::BindingResource<'_>)],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry<'_>> = entries
        .iter()
        .map(|(b, r)| wgpu::BindGroupEntry {
            binding: *b,
            resource: r.clone(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &entries,
    })
}

/// Every buffer and bind group of one (width, height, batch).
struct GpuPlan {
    spec: FeatureSpec,
    layout: Layout,
    batch: usize,
    planes: wgpu::Buffer,
    sums: wgpu::Buffer,
    staging: [wgpu::Buffer; 2],
    op_groups: Vec<(OpKind, wgpu::BindGroup)>,
    ops: Vec<uniforms::PlaneOp>,
    g_tile_sums: wgpu::BindGroup,
    g_reduce_bands: wgpu::BindGroup,
    g_tile_means: Option<wgpu::BindGroup>,
    g_reduce_means: Option<wgpu::BindGroup>,
    /// Each mask's order (for the rms normalisation).
    orders: Vec<usize>,
    /// Host scratch: one cropped frame in f32, and the per-band sums in f64.
    upload: Vec<f32>,
    row: Vec<f64>,
    band_sums: Vec<f64>,
}

/// What the shaders need of a device (a host's own device may have been opened with less).
fn check_limits(device: &wgpu::Device) -> Result<()> {
    let l = device.limits();
    let need = [
        (
            "max_storage_buffers_per_shader_stage",
            l.max_storage_buffers_per_shader_stage,
            6,
        ),
        // autocorr.wgsl: CHUNK x WG f32 sums.
        (
            "max_compute_workgroup_storage_size",
            l.max_compute_workgroup_storage_size,
            CHUNK * uniforms::WG * 4,
        ),
        (
            "max_compute_invocations_per_workgroup",
            l.max_compute_invocations_per_workgroup,
            64,
        ),
        (
            "max_compute_workgroup_size_x",
            l.max_compute_workgroup_size_x,
            64,
        ),
    ];
    for (name, have, want) in need {
        if have < want {
            return Err(Error::Gpu(format!(
                "the device's {name} is {have}; the feature engine needs at least {want}"
            )));
        }
    }
    Ok(())
}

fn check_size(device: &wgpu::Device, what: &str, bytes: u64) -> Result<()> {
    let lim = device.limits();
    let max = lim.max_buffer_size.min(lim.max_storage_buffer_binding_size);
    if bytes > max {
        return Err(Error::Gpu(format!(
            "the {what} buffer needs {bytes} bytes but the device allows {max}: use a smaller batch or image"
        )));
    }
    Ok(())
}

impl GpuPlan {
    fn new(
        ctx: &GpuContext,
        p: &Pipelines,
        tile_sums: &wgpu::ComputePipeline,
        specialised: bool,
        spec: FeatureSpec,
        batch: usize,
    ) -> Result<GpuPlan> {
        let device = &ctx.device;
        let layout = Layout::new(&spec);
        let max_dim = device.limits().max_compute_workgroups_per_dimension;
        if layout.num_tiles.max(layout.num_mtiles) > max_dim || batch as u32 > max_dim {
            return Err(Error::Gpu(format!(
                "{} tiles of {} pixels exceed the device's {} workgroups per dimension",
                layout.num_tiles,
                plan::TILE_PIXELS,
                max_dim
            )));
        }
        let f32s = |n: usize| (n * 4) as u64;
        let nb = layout.bands.len();
        let nm = layout.masks.len();
        let planes_len = f32s(layout.frame_stride as usize * batch);
        check_size(device, "planes", planes_len)?;
        let partial_len =
            f32s(batch * (layout.num_tiles as usize * nm + layout.num_mtiles as usize)).max(4);
        check_size(device, "partial sums", partial_len)?;
        let storage = wgpu::BufferUsages::STORAGE;
        let buffer = |label: &str, size: u64, usage: wgpu::BufferUsages| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: false,
            })
        };
        let init = |label: &str, contents: &[u8], usage: wgpu::BufferUsages| {
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
        };
        let planes = buffer("planes", planes_len, storage | wgpu::BufferUsages::COPY_DST);
        let sums_len = f32s(batch * nb * nm);
        let sums = buffer("sums", sums_len, storage | wgpu::BufferUsages::COPY_SRC);
        let staging = [0, 1].map(|i| {
            buffer(
                if i == 0 { "staging 0" } else { "staging 1" },
                sums_len,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            )
        });
        let means = buffer("means", f32s(batch * nb), storage);
        let partials = buffer("partials", partial_len, storage);
        let bands = init("bands", bytemuck::cast_slice(&layout.bands), storage);
        let tiles = init("tiles", bytemuck::cast_slice(&layout.tiles), storage);
        let masks = init("masks", bytemuck::cast_slice(&layout.masks), storage);
        let params = Params {
            frame_stride: layout.frame_stride,
            num_bands: nb as u32,
            num_tiles: layout.num_tiles,
            num_mtiles: layout.num_mtiles,
            masks: nm as u32,
            radius: spec.config.grid.radius() as i32,
            use_mean: layout.use_mean as u32,
            frames: batch as u32,
        };
        let params = init(
            "params",
            bytemuck::bytes_of(&params),
            wgpu::BufferUsages::UNIFORM,
        );
        // One uniform slot per stage, at the device's offset alignment.
        let align = device.limits().min_uniform_buffer_offset_alignment as usize;
        let slot = std::mem::size_of::<uniforms::PlaneOp>().next_multiple_of(align);
        let mut op_bytes = vec![0u8; slot * layout.ops.len().max(1)];
        for (i, (_, o)) in layout.ops.iter().enumerate() {
            op_bytes[i * slot..i * slot + 32].copy_from_slice(bytemuck::bytes_of(o));
        }
        let op_buf = init("plane ops", &op_bytes, wgpu::BufferUsages::UNIFORM);
        let op_groups = layout
            .ops
            .iter()
            .enumerate()
            .map(|(i, (kind, _))| {
                let pipe = match kind {
                    OpKind::Blur => &p.blur,
                    OpKind::Decimate => &p.decimate,
                    OpKind::PyrUp => &p.pyr_up,
                };
                let group = bind(
                    device,
                    pipe,
                    &[
                        (
                            0,
                            wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                buffer: &op_buf,
                                offset: (i * slot) as u64,
                                size: wgpu::BufferSize::new(32),
                            }),
                        ),
                        (1, planes.as_entire_binding()),
                    ],
                );
                (*kind, group)
            })
            .collect();
        let mut entries = vec![
            (0, params.as_entire_binding()),
            (1, planes.as_entire_binding()),
            (2, bands.as_entire_binding()),
            (3, tiles.as_entire_binding()),
            (5, means.as_entire_binding()),
            (6, partials.as_entire_binding()),
        ];
        if !specialised {
            // Only the generic kernel reads the table from a buffer.
            entries.push((4, masks.as_entire_binding()));
        }
        let g_tile_sums = bind(device, tile_sums, &entries);
        let g_reduce_bands = bind(
            device,
            &p.reduce_bands,
            &[
                (0, params.as_entire_binding()),
                (2, bands.as_entire_binding()),
                (6, partials.as_entire_binding()),
                (7, sums.as_entire_binding()),
            ],
        );
        let (g_tile_means, g_reduce_means) = if layout.use_mean {
            (
                Some(bind(
                    device,
                    &p.tile_means,
                    &[
                        (0, params.as_entire_binding()),
                        (1, planes.as_entire_binding()),
                        (2, bands.as_entire_binding()),
                        (3, tiles.as_entire_binding()),
                        (6, partials.as_entire_binding()),
                    ],
                )),
                Some(bind(
                    device,
                    &p.reduce_means,
                    &[
                        (0, params.as_entire_binding()),
                        (2, bands.as_entire_binding()),
                        (5, means.as_entire_binding()),
                        (6, partials.as_entire_binding()),
                    ],
                )),
            )
        } else {
            (None, None)
        };
        let nm_cpu = spec.masks.len();
        Ok(GpuPlan {
            orders: spec.masks.iter().map(|m| m.order()).collect(),
            upload: vec![0.0; layout.input.0 * layout.input.1],
            row: Vec::new(),
            band_sums: vec![0.0; nb * (nm_cpu + 1)],
            ops: layout.ops.iter().map(|(_, o)| *o).collect(),
            spec,
            layout,
            batch,
            planes,
            sums,
            staging,
            op_groups,
            g_tile_sums,
            g_reduce_bands,
            g_tile_means,
            g_reduce_means,
        })
    }

    /// Uploads `frames` (at most `batch`), records every stage and the copy of the sums into
    /// staging buffer `slot`, and submits.
    fn submit(
        &mut self,
        ctx: &GpuContext,
        p: &Pipelines,
        tile_sums: &wgpu::ComputePipeline,
        frames: &[Frame],
        slot: usize,
        upload: bool,
    ) -> wgpu::SubmissionIndex {
        let cfg = &self.spec.config;
        let [cl, _, ct, _] = cfg.crop.map(|v| v as usize);
        let (w, h) = self.layout.input;
        let stride = self.layout.frame_stride as u64 * 4;
        for (f, img) in frames.iter().enumerate().filter(|_| upload) {
            for y in 0..h {
                self.row.resize(w, 0.0);
                img.gray_row(y + ct, cl, &mut self.row);
                for (d, s) in self.upload[y * w..(y + 1) * w].iter_mut().zip(&self.row) {
                    *d = *s as f32;
                }
            }
            ctx.queue.write_buffer(
                &self.planes,
                f as u64 * stride,
                bytemuck::cast_slice(&self.upload),
            );
        }
        let nf = frames.len() as u32;
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vctx"),
            });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("features"),
                timestamp_writes: None,
            });
            for ((kind, group), o) in self.op_groups.iter().zip(&self.ops) {
                pass.set_pipeline(match kind {
                    OpKind::Blur => &p.blur,
                    OpKind::Decimate => &p.decimate,
                    OpKind::PyrUp => &p.pyr_up,
                });
                pass.set_bind_group(0, group, &[]);
                pass.dispatch_workgroups(o.dst_w.div_ceil(8), o.dst_h.div_ceil(8), nf);
            }
            let nb = self.layout.bands.len() as u32;
            if let (Some(tm), Some(rm)) = (&self.g_tile_means, &self.g_reduce_means) {
                pass.set_pipeline(&p.tile_means);
                pass.set_bind_group(0, tm, &[]);
                pass.dispatch_workgroups(self.layout.num_mtiles, nf, 1);
                pass.set_pipeline(&p.reduce_means);
                pass.set_bind_group(0, rm, &[]);
                pass.dispatch_workgroups(nb, nf, 1);
            }
            pass.set_pipeline(tile_sums);
            pass.set_bind_group(0, &self.g_tile_sums, &[]);
            pass.dispatch_workgroups(self.layout.num_tiles, nf, self.layout.chunks);
            pass.set_pipeline(&p.reduce_bands);
            pass.set_bind_group(0, &self.g_reduce_bands, &[]);
            pass.dispatch_workgroups(nb, nf, 1);
        }
        let bytes = (frames.len() * self.layout.bands.len() * self.layout.masks.len() * 4) as u64;
        enc.copy_buffer_to_buffer(&self.sums, 0, &self.staging[slot], 0, bytes);
        ctx.queue.submit([enc.finish()])
    }

    /// Waits for staging buffer `slot` (holding `n` frames) and finishes their feature vectors
    /// into `out` (`n` vectors of `image_len`).
    fn collect(
        &mut self,
        ctx: &GpuContext,
        slot: usize,
        n: usize,
        index: wgpu::SubmissionIndex,
        out: &mut [f64],
    ) -> Result<()> {
        let nb = self.layout.bands.len();
        let nm = self.layout.masks.len();
        let bytes = (n * nb * nm * 4) as u64;
        let buf = &self.staging[slot];
        let (tx, rx) = std::sync::mpsc::channel();
        buf.slice(..bytes).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        ctx.wait(index)?;
        rx.recv()
            .map_err(|e| Error::Gpu(format!("readback never completed: {e}")))?
            .map_err(|e| Error::Gpu(format!("cannot map the readback buffer: {e}")))?;
        let orders = &self.orders;
        let nm_cpu = orders.len();
        let image_len = self.spec.image_len();
        let result = {
            let view = buf
                .slice(..bytes)
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("cannot read the readback buffer: {e}")))?;
            let sums: &[f32] = bytemuck::cast_slice(&view);
            let mut result = Ok(());
            for f in 0..n {
                let frame = &sums[f * nb * nm..(f + 1) * nb * nm];
                for b in 0..nb {
                    let dst = &mut self.band_sums[b * (nm_cpu + 1)..(b + 1) * (nm_cpu + 1)];
                    for (d, s) in dst.iter_mut().zip(&frame[b * nm..(b + 1) * nm]) {
                        *d = *s as f64;
                    }
                    if nm == nm_cpu {
                        dst[nm_cpu] = 0.0;
                    }
                }
                let o = &mut out[f * image_len..(f + 1) * image_len];
                if let Err(e) = self.spec.finish(&self.band_sums, orders, o) {
                    result = Err(e);
                    break;
                }
            }
            result
        };
        buf.unmap();
        result
    }
}

/// Builds feature vectors on the GPU. Build it once, call it per frame or per batch.
pub struct GpuExtractor {
    ctx: Arc<GpuContext>,
    pipelines: Arc<Pipelines>,
    tile_sums: wgpu::ComputePipeline,
    specialised: bool,
    config: FeatureConfig,
    max_batch: usize,
    /// Plans by (input width, height, batch), most recent last (at most four kept).
    plans: Vec<GpuPlan>,
}

impl GpuExtractor {
    /// The device context (to share it with more extractors).
    pub fn context(&self) -> Arc<GpuContext> {
        Arc::clone(&self.ctx)
    }

    /// An extractor on a new device (the first high-performance adapter).
    pub fn new(config: &FeatureConfig) -> Result<GpuExtractor> {
        Self::with_context(Arc::new(GpuContext::new()?), config)
    }

    /// An extractor on a given device (e.g. the host application's), with the sums kernel
    /// specialised for the configuration's mask table.
    pub fn with_context(ctx: Arc<GpuContext>, config: &FeatureConfig) -> Result<GpuExtractor> {
        Self::with_kernel(ctx, config, true)
    }

    /// As [`Self::with_context`]; `specialised = false` uses the generic, table-driven sums
    /// kernel instead (one pipeline for every configuration: quicker to build, slower to run).
    pub fn with_kernel(
        ctx: Arc<GpuContext>,
        config: &FeatureConfig,
        specialised: bool,
    ) -> Result<GpuExtractor> {
        config.validate()?;
        check_limits(&ctx.device)?;
        let pipelines = ctx.pipelines();
        let rows = plan::mask_rows(config);
        let tile_sums = ctx.sums_pipeline(specialised.then_some(&rows[..]), config.grid.radius());
        Ok(GpuExtractor {
            ctx,
            pipelines,
            tile_sums,
            specialised,
            config: config.clone(),
            max_batch: DEFAULT_MAX_BATCH,
            plans: Vec::new(),
        })
    }

    /// Sets the largest batch one submission takes (at least 1).
    pub fn set_max_batch(&mut self, n: usize) {
        self.max_batch = n.max(1);
    }

    /// The adapter's description.
    pub fn adapter(&self) -> &str {
        &self.ctx.adapter
    }

    /// The configuration.
    pub fn config(&self) -> &FeatureConfig {
        &self.config
    }

    /// Length of one sample's feature vector.
    pub fn descriptor_len(&self) -> usize {
        crate::spec::descriptor_len(&self.config)
    }

    fn plan(&mut self, width: usize, height: usize, batch: usize) -> Result<usize> {
        if let Some(i) = self
            .plans
            .iter()
            .position(|p| p.spec.input == (width, height) && p.batch == batch)
        {
            return Ok(i);
        }
        let spec = FeatureSpec::new(&self.config, width, height)?;
        if self.plans.len() >= 4 {
            self.plans.remove(0);
        }
        let plan = GpuPlan::new(
            &self.ctx,
            &self.pipelines,
            &self.tile_sums,
            self.specialised,
            spec,
            batch,
        )?;
        self.plans.push(plan);
        Ok(self.plans.len() - 1)
    }

    /// Features of images of one size (ignoring `stereo`): `image_len` values each into `out`,
    /// in chunks of at most `max_batch` frames, reading one chunk back while the next runs.
    fn images_into(&mut self, images: &[Frame], out: &mut [f64]) -> Result<()> {
        let Some(first) = images.first() else {
            return Ok(());
        };
        for im in images {
            im.check_len()?;
        }
        crate::spec::check_frames(images.iter().copied(), false)?;
        let batch = images.len().min(self.max_batch);
        let pi = self.plan(first.width(), first.height(), batch)?;
        let ctx = Arc::clone(&self.ctx);
        let plan = &mut self.plans[pi];
        let len = plan.spec.image_len();
        let mut pending: Option<(usize, usize, usize, wgpu::SubmissionIndex)> = None;
        for (c, chunk) in images.chunks(batch).enumerate() {
            let slot = c % 2;
            let index = plan.submit(&ctx, &self.pipelines, &self.tile_sums, chunk, slot, true);
            if let Some((s, start, n, idx)) = pending.take() {
                plan.collect(&ctx, s, n, idx, &mut out[start * len..(start + n) * len])?;
            }
            pending = Some((slot, c * batch, chunk.len(), index));
        }
        if let Some((s, start, n, idx)) = pending {
            plan.collect(&ctx, s, n, idx, &mut out[start * len..(start + n) * len])?;
        }
        Ok(())
    }

    /// The feature vector of one mono image into `out` (`stereo` must be `mono`).
    pub fn extract_into<F: AsFrame + Sync>(&mut self, image: &F, out: &mut [f64]) -> Result<()> {
        crate::spec::check_mono_output(&self.config, "a single image", 1, out.len())?;
        self.images_into(&[image.as_frame()], out)
    }

    /// The feature vector of one mono image.
    pub fn extract<F: AsFrame + Sync>(&mut self, image: &F) -> Result<Vec<f64>> {
        let mut out = vec![0.0; self.descriptor_len()];
        self.extract_into(image, &mut out)?;
        Ok(out)
    }

    /// The samples of a stereo pair (both images in one submission).
    pub fn extract_pair<F: AsFrame + Sync>(
        &mut self,
        left: &F,
        right: &F,
    ) -> Result<Vec<Vec<f64>>> {
        let (left, right) = (left.as_frame(), right.as_frame());
        crate::spec::check_pair(&left, &right)?;
        let n = crate::spec::image_len(&self.config);
        if self.config.stereo == Stereo::Mono {
            let mut l = vec![0.0; n];
            self.images_into(&[left], &mut l)?;
            return Ok(vec![l]);
        }
        let mut both = vec![0.0; 2 * n];
        self.images_into(&[left, right], &mut both)?;
        let r = both.split_off(n);
        Ok(crate::spec::combine_pair(self.config.stereo, both, r))
    }

    /// Feature vectors of a batch of equally sized mono images into `out`.
    pub fn extract_batch<F: AsFrame + Sync>(
        &mut self,
        images: &[F],
        out: &mut [f64],
    ) -> Result<()> {
        crate::spec::check_mono_output(&self.config, "extract_batch", images.len(), out.len())?;
        let frames: Vec<Frame> = images.iter().map(AsFrame::as_frame).collect();
        self.images_into(&frames, out)
    }

    /// Runs the device stages on `frames` (one batch, at most `max_batch`) without reading the
    /// results back; with `upload = false` the frames already on the device are used again, so
    /// a benchmark can time the resident compute alone.
    pub fn compute_resident(&mut self, frames: &[Plane], upload: bool) -> Result<()> {
        let Some(first) = frames.first() else {
            return Ok(());
        };
        let batch = frames.len().min(self.max_batch);
        let pi = self.plan(first.width, first.height, batch)?;
        let ctx = Arc::clone(&self.ctx);
        let refs: Vec<Frame> = frames[..batch].iter().map(Frame::from).collect();
        let idx = self.plans[pi].submit(&ctx, &self.pipelines, &self.tile_sums, &refs, 0, upload);
        ctx.wait(idx)?;
        Ok(())
    }
}
