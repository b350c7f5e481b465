//! The GPU feature engine (wgpu, WGSL compute in `shaders/`). For half-octave spacing (the
//! default) one kernel per octave (`shaders/octave.wgsl`) makes every blur of the octave in
//! workgroup memory, reading octave 0 from the frame as the camera gave it (8- and 16-bit values
//! uploaded packed), and writes the octave's bands; one dispatch then computes the
//! autocorrelation sums of all bands of all frames per tile (`shaders/autocorr.wgsl`), read back
//! and added in f64 on the host in a fixed order, and finished by the code the CPU path uses
//! ([`FeatureSpec::finish`]). The 6-scale default is 4 dispatches per batch. Other
//! configurations (octave spacing, subsampling) run the staged kernels of
//! `shaders/pyramid.wgsl`, one dispatch per stage. Arithmetic on the device is f32 (SPEC §3
//! tolerance).
//!
//! Plans are made per (width, height, batch) and own every buffer; the steady state allocates
//! nothing on the device. A ring of `submit::SLOTS` persistently mapped upload and readback
//! buffers keeps batches in flight: the host packs one batch while the device runs another and
//! the host finishes a third. Where the adapter has timestamp queries, every pass is timed.

mod pack;
mod plan;
mod shaders;
mod stream_store;
mod submit;
mod tuning;
/// Moved to the crate root (the f32 CPU engine is held to the same tolerance).
pub use crate::tolerance;
mod uniforms;

#[cfg(test)]
mod tests;

use crate::config::{FeatureConfig, Stereo};
use crate::error::{Error, Result};
use crate::frame::{AsFrame, Frame};
use crate::spec::FeatureSpec;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use submit::GpuPlan;
pub use submit::{HostTimes, SLOTS};
pub use tuning::Tuning;
use uniforms::CHUNK;

/// Compiled sums pipelines by (mask table, band reads); an empty table is the generic kernel.
type SumsCache = Vec<((Vec<[i32; 4]>, plan::BandReads), Vec<wgpu::ComputePipeline>)>;

/// Largest batch one plan takes; longer batches are processed in chunks of this size.
pub const DEFAULT_MAX_BATCH: usize = 64;

/// How long a call waits for the device to finish a batch before it gives up with an error
/// ([`GpuContext::set_timeout`]): long enough for large batches on a software adapter.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(60);

/// A device and queue, made here or handed in by the host application, and the compiled
/// pipelines (built once per context, shared by its extractors).
pub struct GpuContext {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter's name and backend, e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)".
    pub adapter: String,
    /// Whether passes are timed (the device has timestamp queries).
    pub timestamps: bool,
    /// The kernels' shapes ([`Self::with_tuning`]).
    tuning: Tuning,
    /// The longest wait for the device in nanoseconds ([`Self::set_timeout`]).
    timeout_ns: AtomicU64,
    /// Why the device was lost, once it was ([`Self::lost`]).
    lost: Arc<Mutex<Option<String>>>,
    pipelines: std::sync::OnceLock<Arc<Pipelines>>,
    /// `tile_sums` specialised per mask table (see [`shaders::autocorr_for`]).
    sums_pipelines: std::sync::Mutex<SumsCache>,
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
        let timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        // Timestamps and subgroup operations where the adapter has them.
        let required_features =
            adapter.features() & (wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SUBGROUP);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("vctx"),
            required_features,
            required_limits: limits,
            default_queue: wgpu::QueueDescriptor::default(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| Error::Gpu(format!("cannot open {}: {e}", info.name)))?;
        let lost: Arc<Mutex<Option<String>>> = Default::default();
        let why = Arc::clone(&lost);
        device.set_device_lost_callback(move |reason, message| {
            let text = match message.is_empty() {
                true => format!("{reason:?}"),
                false => format!("{reason:?}: {message}"),
            };
            *why.lock().unwrap_or_else(|e| e.into_inner()) = Some(text);
        });
        Ok(GpuContext {
            lost,
            timestamps,
            tuning: Tuning::for_adapter(info.device_type)?,
            timeout_ns: AtomicU64::new(DEFAULT_TIMEOUT.as_nanos() as u64),
            device,
            queue,
            adapter: format!("{} ({:?})", info.name, info.backend),
            pipelines: Default::default(),
            sums_pipelines: Default::default(),
        })
    }

    /// A context on a device and queue of the host application (the host requested the limits:
    /// plans that exceed them are errors naming the limit), with the GPU shapes (see
    /// [`Self::with_tuning`]).
    pub fn from_device(
        device: wgpu::Device,
        queue: wgpu::Queue,
        adapter: impl Into<String>,
    ) -> Self {
        GpuContext {
            timestamps: device.features().contains(wgpu::Features::TIMESTAMP_QUERY),
            tuning: Tuning::GPU,
            timeout_ns: AtomicU64::new(DEFAULT_TIMEOUT.as_nanos() as u64),
            lost: Default::default(),
            device,
            queue,
            adapter: adapter.into(),
            pipelines: Default::default(),
            sums_pipelines: Default::default(),
        }
    }

    /// The context with other kernel shapes (pipelines compiled for the old ones are dropped);
    /// shapes the kernels cannot take are an error saying what they can.
    pub fn with_tuning(mut self, tuning: Tuning) -> Result<Self> {
        tuning.check()?;
        self.tuning = tuning;
        self.pipelines = Default::default();
        self.sums_pipelines = Default::default();
        Ok(self)
    }

    /// The kernels' shapes.
    pub fn tuning(&self) -> Tuning {
        self.tuning
    }

    /// Whether the sums use subgroup operations: the tuning asks for them and the device has
    /// them.
    pub fn subgroups(&self) -> bool {
        self.tuning.subgroups && self.device.features().contains(wgpu::Features::SUBGROUP)
    }

    /// Waits at most `timeout` for the device to finish a batch (default [`DEFAULT_TIMEOUT`];
    /// every extractor of the context): a device that hangs or is lost then makes a call fail
    /// with an error saying so instead of blocking it for ever. The extractor drops that call's
    /// buffers; a later call starts afresh (and fails again if the device is gone).
    pub fn set_timeout(&self, timeout: Duration) {
        let ns = u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX);
        self.timeout_ns.store(ns, Ordering::Relaxed);
    }

    /// The longest wait for the device.
    pub fn timeout(&self) -> Duration {
        Duration::from_nanos(self.timeout_ns.load(Ordering::Relaxed))
    }

    /// Why the device was lost, once it was: for contexts made by [`Self::new`] (a host
    /// application's device reports to the host's own callback; calls on it still fail with
    /// errors).
    pub fn lost(&self) -> Option<String> {
        self.lost.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// An error saying the device is gone, if it is.
    fn check_lost(&self) -> Result<()> {
        match self.lost() {
            Some(why) => Err(Error::Gpu(format!(
                "the GPU device was lost ({why}): make a new GpuContext"
            ))),
            None => Ok(()),
        }
    }

    /// The end of a wait that starts now (a timeout past what an `Instant` holds: 136 years).
    pub(crate) fn deadline(&self) -> Instant {
        let now = Instant::now();
        now.checked_add(self.timeout())
            .unwrap_or(now + Duration::from_secs(u32::MAX as u64))
    }

    /// Waits until submission `index` has run (`None`: every submission so far), at most until
    /// `deadline`.
    pub(crate) fn wait_until(
        &self,
        index: Option<wgpu::SubmissionIndex>,
        deadline: Instant,
    ) -> Result<()> {
        let left = deadline.saturating_duration_since(Instant::now());
        match self.device.poll(wgpu::PollType::Wait {
            submission_index: index,
            timeout: Some(left),
        }) {
            Ok(_) => Ok(()),
            Err(wgpu::PollError::Timeout) => Err(self.timed_out()),
            Err(e) => Err(Error::Gpu(format!("waiting for the device failed: {e}"))),
        }
    }

    /// The error of a wait that reached its deadline.
    pub(crate) fn timed_out(&self) -> Error {
        Error::Gpu(format!(
            "the device did not finish a batch within {:?} (hung, lost or too slow for the \
             batch; GpuContext::set_timeout sets the limit)",
            self.timeout()
        ))
    }

    /// Runs `f` (work on the device: buffers, pipelines, a submission) and returns the first
    /// validation, out-of-memory or internal error the device reports for it, as an error
    /// naming `what`, instead of leaving it to the device's handler (which panics by default).
    pub(crate) fn scoped<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let invalid = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let internal = self.device.push_error_scope(wgpu::ErrorFilter::Internal);
        let value = f();
        // Popped in reverse order of pushing.
        let errors = [internal.pop(), invalid.pop(), oom.pop()].map(pollster::block_on);
        match errors.into_iter().flatten().next() {
            Some(e) => Err(Error::Gpu(format!("{what}: {e}"))),
            None => Ok(value),
        }
    }

    /// The `tile_sums` pipelines for a mask table, one per chunk of CHUNK masks, compiled once
    /// per table; `None` for the generic, table-driven kernel (one pipeline for every chunk).
    fn sums_pipelines(
        &self,
        masks: Option<&[[i32; 4]]>,
        radius: usize,
        reads: plan::BandReads,
    ) -> Vec<wgpu::ComputePipeline> {
        let key = (
            match masks {
                Some(m) => m.to_vec(),
                // The generic kernel's key: no table (it reads the masks buffer).
                None => Vec::new(),
            },
            reads,
        );
        let mut cache = self
            .sums_pipelines
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if let Some((_, p)) = cache.iter().find(|(m, _)| *m == key) {
            return p.clone();
        }
        let rows = self.tuning.sums_rows(radius);
        // A table of several chunks (5x5) is summed by one shared-tile kernel where the shapes
        // say so: the band's values loaded once for all chunks.
        let shared_tile =
            self.tuning.shared_tile_sums && masks.is_some_and(|m| m.len() > CHUNK as usize);
        let src = match masks {
            Some(m) if shared_tile => {
                shaders::autocorr_shared_tile(m, radius, rows, self.subgroups())
            }
            Some(m) => shaders::autocorr_for(m, radius, rows, self.subgroups()),
            None => shaders::AUTOCORR.to_string(),
        };
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some("autocorr.wgsl (specialised)"),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            });
        // The generic kernel takes the chunk from the dispatch (CHUNK_ID = NONE); the
        // shared-tile one sums them all (no CHUNK_ID).
        let chunks: Vec<Option<u32>> = match masks {
            Some(_) if shared_tile => vec![None],
            Some(m) => (0..(m.len() as u32).div_ceil(CHUNK)).map(Some).collect(),
            None => vec![Some(uniforms::NONE)],
        };
        let pipelines: Vec<_> = chunks
            .iter()
            .map(|&chunk| {
                let mut constants = vec![
                    ("ZERO_BORDER", reads.zero_border as u8 as f64),
                    ("DIFFERENCE", reads.difference as u8 as f64),
                    ("CENTRED", reads.centred as u8 as f64),
                ];
                constants.extend(chunk.map(|c| ("CHUNK_ID", c as f64)));
                self.device
                    .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                        label: Some("tile_sums"),
                        layout: None,
                        module: &module,
                        entry_point: Some("tile_sums"),
                        compilation_options: wgpu::PipelineCompilationOptions {
                            constants: &constants,
                            zero_initialize_workgroup_memory: true,
                        },
                        cache: None,
                    })
            })
            .collect();
        cache.push((key, pipelines.clone()));
        pipelines
    }

    fn pipelines(&self) -> Arc<Pipelines> {
        Arc::clone(
            self.pipelines
                .get_or_init(|| Arc::new(Pipelines::new(&self.device, self.tuning))),
        )
    }
}

/// The compiled pipelines.
struct Pipelines {
    blur: wgpu::ComputePipeline,
    decimate: wgpu::ComputePipeline,
    pyr_up: wgpu::ComputePipeline,
    /// The octave kernel per input kind (`OctaveOp::kind`), on one explicit layout.
    octave: [wgpu::ComputePipeline; 4],
    octave_layout: wgpu::BindGroupLayout,
    tile_means: wgpu::ComputePipeline,
    reduce_means: wgpu::ComputePipeline,
}

impl Pipelines {
    fn new(device: &wgpu::Device, tuning: Tuning) -> Pipelines {
        let module = |label: &str, src: &str| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        };
        let pyr = module("pyramid.wgsl", shaders::PYRAMID);
        let ac = module("autocorr.wgsl", shaders::AUTOCORR);
        let oc = module("octave.wgsl", shaders::OCTAVE);
        let entry = |binding: u32, ty: wgpu::BindingType| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty,
            count: None,
        };
        let storage = |read_only: bool| wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        };
        let octave_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("octave"),
            entries: &[
                entry(
                    0,
                    wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                ),
                entry(1, storage(false)),
                entry(2, storage(true)),
                entry(3, storage(true)),
            ],
        });
        let octave_pipeline_layout =
            device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("octave"),
                bind_group_layouts: &[Some(&octave_layout)],
                immediate_size: 0,
            });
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
            octave: std::array::from_fn(|kind| {
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some("octave"),
                    layout: Some(&octave_pipeline_layout),
                    module: &oc,
                    entry_point: Some("octave"),
                    compilation_options: wgpu::PipelineCompilationOptions {
                        constants: &[
                            ("KIND", kind as f64),
                            ("NI", tuning.octave_invocations as f64),
                        ],
                        // Every workgroup value is written before it is read.
                        zero_initialize_workgroup_memory: false,
                    },
                    cache: None,
                })
            }),
            octave_layout,
            tile_means: pipe(&ac, "tile_means"),
            reduce_means: pipe(&ac, "reduce_means"),
        }
    }
}

pub(crate) fn bind(
    device: &wgpu::Device,
    pipeline: &wgpu::ComputePipeline,
    entries: &[(u32, wgpu::BindingResource<'_>)],
) -> wgpu::BindGroup {
    bind_layout(device, &pipeline.get_bind_group_layout(0), entries)
}

/// A bind group of `layout` from (binding, resource) pairs.
pub(crate) fn bind_layout(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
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
        layout,
        entries: &entries,
    })
}

/// What the shaders need of a device (a host's own device may have been opened with less).
fn check_limits(device: &wgpu::Device) -> Result<()> {
    let l = device.limits();
    let need = [
        (
            "max_storage_buffers_per_shader_stage",
            l.max_storage_buffers_per_shader_stage,
            4,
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
            256,
        ),
        (
            "max_compute_workgroup_size_x",
            l.max_compute_workgroup_size_x,
            64,
        ),
        // octave.wgsl: 256 invocations, 7376 f32 values of workgroup memory.
        (
            "max_compute_workgroup_size_x",
            l.max_compute_workgroup_size_x,
            256,
        ),
        (
            "max_compute_workgroup_storage_size",
            l.max_compute_workgroup_storage_size,
            7376 * 4,
        ),
        // The octave kernel's table of 8- and 16-bit pixel values.
        (
            "max_storage_buffer_binding_size",
            l.max_storage_buffer_binding_size.min(u32::MAX as u64) as u32,
            submit::PIXEL_TABLE_BYTES,
        ),
        (
            "max_buffer_size",
            l.max_buffer_size.min(u32::MAX as u64) as u32,
            submit::PIXEL_TABLE_BYTES,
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

pub(crate) fn check_size(device: &wgpu::Device, what: &str, bytes: u64) -> Result<()> {
    let lim = device.limits();
    let max = lim.max_buffer_size.min(lim.max_storage_buffer_binding_size);
    if bytes > max {
        return Err(Error::Gpu(format!(
            "the {what} buffer needs {bytes} bytes but the device allows {max}: use a smaller batch or image"
        )));
    }
    Ok(())
}

/// Builds feature vectors on the GPU. Build it once, call it per frame or per batch.
pub struct GpuExtractor {
    ctx: Arc<GpuContext>,
    pipelines: Arc<Pipelines>,
    /// One per mask chunk (specialised) or one for all (generic).
    tile_sums: Vec<wgpu::ComputePipeline>,
    specialised: bool,
    config: FeatureConfig,
    max_batch: usize,
    /// Plans by (input width, height, batch), most recent last (at most four kept).
    plans: Vec<GpuPlan>,
    dispatches: usize,
    /// See [`GpuExtractor::degenerate`].
    degenerate: bool,
    /// The CPU engine that computes band-shifted training views (made on first use).
    shifts: Option<Box<crate::cpu::CpuExtractor>>,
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
        ctx.check_lost()?;
        check_limits(&ctx.device)?;
        let rows = plan::mask_rows(config);
        let (pipelines, tile_sums) = ctx.scoped("compiling the GPU kernels", || {
            let tile_sums = ctx.sums_pipelines(
                specialised.then_some(&rows[..]),
                config.grid.radius(),
                plan::BandReads::of(config),
            );
            (ctx.pipelines(), tile_sums)
        })?;
        Ok(GpuExtractor {
            ctx,
            pipelines,
            tile_sums,
            specialised,
            config: config.clone(),
            max_batch: DEFAULT_MAX_BATCH,
            plans: Vec::new(),
            dispatches: 0,
            degenerate: false,
            shifts: None,
        })
    }

    /// Band-shift training samples of one mono image (SPEC §9.1): with shifts, computed by the
    /// CPU engine (training is not the time-critical path, and its features agree with this
    /// engine's within SPEC §3's tolerance); without, this engine's vector.
    pub fn extract_shifts<F: AsFrame + Sync>(
        &mut self,
        image: &F,
        shifts: usize,
    ) -> Result<Vec<Vec<f64>>> {
        if shifts == 0 {
            return Ok(vec![self.extract(image)?]);
        }
        if self.shifts.is_none() {
            self.shifts = Some(Box::new(crate::cpu::CpuExtractor::new(&self.config)?));
        }
        let cpu = self.shifts.as_mut().expect("made above");
        let views = cpu.extract_shifts(image, shifts)?;
        self.degenerate = cpu.degenerate();
        Ok(views)
    }

    /// Sets the largest batch one submission takes (at least 1; lowered per frame size where the
    /// device's buffer limits need it, see [`Self::submission_batch`]).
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
            self.dispatches = self.plans[i].dispatches();
            return Ok(i);
        }
        let spec = FeatureSpec::new(&self.config, width, height)?;
        if self.plans.len() >= 4 {
            self.plans.remove(0);
        }
        let what = format!("allocating a {width}x{height} batch of {batch}");
        let plan = self.ctx.scoped(&what, || {
            GpuPlan::new(
                &self.ctx,
                &self.pipelines,
                &self.tile_sums,
                self.specialised,
                spec,
                batch,
            )
        })??;
        self.dispatches = plan.dispatches();
        self.plans.push(plan);
        Ok(self.plans.len() - 1)
    }

    /// Features of images of one size (ignoring `stereo`): `image_len` values each into `out`,
    /// in submissions of at most `max_batch` frames, `submit::SLOTS` of them in flight.
    fn images_into(&mut self, images: &[Frame], out: &mut [f64]) -> Result<()> {
        let Some(first) = images.first() else {
            return Ok(());
        };
        for im in images {
            im.check_len()?;
        }
        self.ctx.check_lost()?;
        crate::spec::check_frames(images.iter().copied(), false)?;
        // Submissions as large as asked and as the device's buffer limits allow.
        let spec = FeatureSpec::new(&self.config, first.width(), first.height())?;
        let layout = plan::Layout::new(&spec);
        let batch =
            submit::fitting_batch(&self.ctx.device, &layout, images.len().min(self.max_batch));
        let pi = self.plan(first.width(), first.height(), batch)?;
        let ctx = Arc::clone(&self.ctx);
        let plan = &mut self.plans[pi];
        plan.degenerate = 0;
        let mut run = || -> Result<()> {
            for (c, chunk) in images.chunks(batch).enumerate() {
                let s = c % submit::SLOTS;
                // The slot's earlier batch finishes (into `out`) before its buffers are reused.
                plan.drain(&ctx, s, out)?;
                plan.submit(&ctx, &self.pipelines, &self.tile_sums, chunk, c * batch)?;
            }
            (0..submit::SLOTS).try_for_each(|s| plan.drain(&ctx, s, out))
        };
        let mut result = run();
        self.degenerate = plan.degenerate > 0;
        if result.is_err() {
            // Said plainly when the device is gone (a wait on it fails obscurely); a poll runs
            // a lost-device callback still pending.
            let _ = self.ctx.device.poll(wgpu::PollType::Poll);
            result = self.ctx.check_lost().and(result);
            // Its batches in flight are abandoned with its buffers (the device keeps them
            // until it is done): no slot keeps a stale batch, and a hung device is not waited
            // for again. A later call makes a new plan.
            self.plans.remove(pi);
        }
        result
    }

    /// Feature vectors of a stream of equally sized mono frames into `out`, submitted in
    /// batches of `batch` with `submit::SLOTS` batches in flight: the host packs one batch and
    /// finishes another while the device runs a third.
    pub fn extract_stream<F: AsFrame + Sync>(
        &mut self,
        frames: &[F],
        batch: usize,
        out: &mut [f64],
    ) -> Result<()> {
        crate::spec::check_mono_output(&self.config, "extract_stream", frames.len(), out.len())?;
        let keep = self.max_batch;
        self.max_batch = batch.max(1);
        let frames: Vec<Frame> = frames.iter().map(AsFrame::as_frame).collect();
        let r = self.images_into(&frames, out);
        self.max_batch = keep;
        r
    }

    /// Frames per submission of the last plan used: the batch asked for (`set_max_batch`, or
    /// the frames given), lowered where the device's buffer limits need it.
    pub fn submission_batch(&self) -> usize {
        self.plans.last().map_or(0, |p| p.batch)
    }

    /// Whether a frame of the last call had a band without contrast (as
    /// [`crate::CpuExtractor::degenerate`]).
    pub fn degenerate(&self) -> bool {
        self.degenerate
    }

    /// Dispatches per batch of the last plan used.
    pub fn dispatches(&self) -> usize {
        self.dispatches
    }

    /// The last batch's pass times on the device (name, ms), where the adapter has timestamp
    /// queries (empty otherwise).
    pub fn pass_times(&self) -> Vec<(String, f64)> {
        self.plans
            .last()
            .map(|p| p.passes.clone())
            .unwrap_or_default()
    }

    /// Host time per phase since the last call (summed over the plans), and resets it.
    pub fn take_host_times(&mut self) -> HostTimes {
        let mut t = HostTimes::default();
        for p in &mut self.plans {
            let h = std::mem::take(&mut p.host);
            t.prepare += h.prepare;
            t.upload += h.upload;
            t.wait += h.wait;
            t.finish += h.finish;
            t.frames += h.frames;
        }
        t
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
}
