//! One (width, height, batch) on the device: every buffer and bind group, a ring of upload and
//! readback slots, and the submission of a batch.
//!
//! A batch's frames are written straight into a persistently mapped upload buffer of its slot
//! as the camera gave them (8- and 16-bit values packed, no f64 pass: they cannot hold NaN;
//! f32/f64 and colour frames as f32 gray), copied to the device, turned into features by the
//! octave kernels and the sums kernel, and the per-tile partial sums copied into the slot's
//! readback buffer. While the device works on one slot's batch, the host prepares the next
//! slot's and finishes the one before (`SLOTS` in flight). The host adds each band's tile
//! partials in tile order in f64: deterministic, and a frame gives the same numbers alone or in
//! any batch.

use super::plan::{Layout, OpKind, OCTAVE_TILE};
use super::uniforms::{OctaveOp, Params, KIND_F32, KIND_U16, KIND_U8};
use super::{bind, bind_layout, check_size, pack, GpuContext, Pipelines};
use crate::error::{Error, Result};
use crate::frame::{Encoding, Frame};
use crate::spec::FeatureSpec;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Batches in flight per plan.
pub const SLOTS: usize = 3;

/// Host time per phase (seconds, summed over calls): packing frames into the upload buffer,
/// encoding and submitting, waiting for the device, and reading back and finishing the
/// feature vectors.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct HostTimes {
    /// Waiting for a slot's upload buffer and writing the frames into it.
    pub prepare: f64,
    /// Unmapping, encoding and submitting.
    pub upload: f64,
    /// Waiting for the device to finish a batch.
    pub wait: f64,
    /// Reading the partial sums back and finishing the feature vectors in f64.
    pub finish: f64,
    /// Frames processed.
    pub frames: u64,
}

/// A buffer's mapping, as its map callback leaves it.
#[derive(Clone, Default)]
struct MapState(Arc<AtomicU8>);

impl MapState {
    const PENDING: u8 = 0;
    const MAPPED: u8 = 1;
    const FAILED: u8 = 2;

    fn mapped() -> MapState {
        MapState(Arc::new(AtomicU8::new(Self::MAPPED)))
    }

    fn set_pending(&self) {
        self.0.store(Self::PENDING, Ordering::Release);
    }

    /// The callback of `map_async`.
    fn callback(&self) -> impl FnOnce(std::result::Result<(), wgpu::BufferAsyncError>) + use<> {
        let state = Arc::clone(&self.0);
        move |r| {
            let v = if r.is_ok() {
                Self::MAPPED
            } else {
                Self::FAILED
            };
            state.store(v, Ordering::Release)
        }
    }

    /// Waits (polling the device, until `ctx`'s timeout) for the mapping; a failed one is an
    /// error naming the `buffer`.
    fn wait(&self, ctx: &GpuContext, buffer: &str) -> Result<()> {
        let deadline = ctx.deadline();
        loop {
            match self.0.load(Ordering::Acquire) {
                Self::MAPPED => return Ok(()),
                Self::FAILED => {
                    return Err(Error::Gpu(format!(
                        "the {buffer} buffer could not be mapped (device lost?)"
                    )))
                }
                _ if Instant::now() >= deadline => return Err(ctx.timed_out()),
                // The callback runs in a poll once the device is done with the buffer.
                _ => ctx.wait_until(None, deadline)?,
            }
        }
    }
}

/// One slot of the ring: its host-visible buffers and the batch it holds.
struct Slot {
    upload: wgpu::Buffer,
    /// Mapped again (writable) once the device is done with the upload buffer.
    writable: MapState,
    readback: wgpu::Buffer,
    readable: MapState,
    /// The submission using this slot (None where the backend gives no index: waiting then
    /// waits for all work), the first frame's index and the frame count.
    pending: Option<(Option<wgpu::SubmissionIndex>, usize, usize)>,
}

/// Every buffer and bind group of one (width, height, batch).
pub(super) struct GpuPlan {
    pub spec: FeatureSpec,
    layout: Layout,
    pub batch: usize,
    slots: Vec<Slot>,
    next_slot: usize,
    input: wgpu::Buffer,
    planes: wgpu::Buffer,
    partials: wgpu::Buffer,
    octave_ops: wgpu::Buffer,
    octave_groups: Vec<wgpu::BindGroup>,
    /// The input kind octave 0's uniform holds now.
    kind: u32,
    op_groups: Vec<(OpKind, wgpu::BindGroup)>,
    /// One per `tile_sums` pipeline (auto layouts differ per pipeline).
    g_tile_sums: Vec<wgpu::BindGroup>,
    g_tile_means: Option<wgpu::BindGroup>,
    g_reduce_means: Option<wgpu::BindGroup>,
    /// Timestamps: (query set, resolve buffer, pass names) when the device has them.
    timestamps: Option<(wgpu::QuerySet, wgpu::Buffer, Vec<String>)>,
    /// Bytes per frame in the upload buffer, and the readback layout.
    frame_bytes: usize,
    /// The sums kernels are specialised for the mask table (one dispatch per pipeline).
    specialised: bool,
    partial_bytes: u64,
    orders: Vec<usize>,
    band_sums: Vec<f64>,
    /// The last batch's pass times (name, ms), and the host phases so far.
    pub passes: Vec<(String, f64)>,
    pub host: HostTimes,
    /// Frames finished with a band without contrast (`FeatureSpec::finish`), since the
    /// extractor last reset it.
    pub degenerate: usize,
}

/// Bytes of the table of 8- and 16-bit pixel values (256 + 65536 f32).
pub const PIXEL_TABLE_BYTES: u32 = (256 + 65536) * 4;

fn storage_bytes(words: usize) -> u64 {
    (words.max(1) * 4) as u64
}

/// The largest batch of at most `batch` frames of `layout` whose buffers the device allows
/// (at least 1: a single frame that does not fit is `GpuPlan::new`'s error to report).
pub fn fitting_batch(device: &wgpu::Device, layout: &Layout, batch: usize) -> usize {
    let lim = device.limits();
    let max = lim.max_buffer_size.min(lim.max_storage_buffer_binding_size);
    let (w, h) = layout.input;
    let nm = layout.masks.len();
    // Bytes per frame of the largest buffers (planes, partial sums, input as f32).
    let per_frame = [
        layout.frame_stride as u64,
        (layout.num_tiles as usize * nm + layout.num_mtiles as usize) as u64,
        (w * h) as u64,
    ]
    .map(|words| (words * 4).max(1));
    let fit = per_frame.iter().map(|b| max / b).min().unwrap_or(1);
    let fit = fit.min(lim.max_compute_workgroups_per_dimension as u64);
    (batch as u64).min(fit).max(1) as usize
}

impl GpuPlan {
    pub fn new(
        ctx: &GpuContext,
        p: &Pipelines,
        tile_sums: &[wgpu::ComputePipeline],
        specialised: bool,
        spec: FeatureSpec,
        batch: usize,
    ) -> Result<GpuPlan> {
        let device = &ctx.device;
        let layout = Layout::new(&spec);
        let max_dim = device.limits().max_compute_workgroups_per_dimension;
        if layout.num_tiles.max(layout.num_mtiles) > max_dim || batch as u32 > max_dim {
            return Err(Error::Gpu(format!(
                "{} tiles exceed the device's {} workgroups per dimension",
                layout.num_tiles.max(layout.num_mtiles),
                max_dim
            )));
        }
        let nm = layout.masks.len();
        let (w, h) = layout.input;
        let fused = !layout.octaves.is_empty();
        let planes_len = storage_bytes(layout.frame_stride as usize * batch);
        check_size(device, "planes", planes_len)?;
        let partial_words = batch * (layout.num_tiles as usize * nm + layout.num_mtiles as usize);
        let partial_len = storage_bytes(partial_words);
        check_size(device, "partial sums", partial_len)?;
        // A frame's upload: as f32 (the largest form; u8 and u16 frames use less of it).
        let frame_bytes = (w * h * 4).next_multiple_of(4);
        let input_len = (frame_bytes * batch).max(4) as u64;
        check_size(device, "input", input_len)?;
        use wgpu::BufferUsages as U;
        let buffer = |label: &str, size: u64, usage: U, mapped: bool| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage,
                mapped_at_creation: mapped,
            })
        };
        // wgpu's `create_buffer_init`, but a new buffer the device cannot map (it was lost) is
        // an error, not a panic.
        let init = |label: &str, contents: &[u8], usage: U| -> Result<wgpu::Buffer> {
            let align = wgpu::COPY_BUFFER_ALIGNMENT;
            let size = (contents.len() as u64).next_multiple_of(align).max(align);
            let b = buffer(label, size, usage, true);
            b.slice(..)
                .get_mapped_range_mut()
                .map_err(|e| Error::Gpu(format!("cannot fill the {label} buffer: {e}")))?
                .slice(..contents.len())
                .copy_from_slice(contents);
            b.unmap();
            Ok(b)
        };
        let planes = buffer("planes", planes_len, U::STORAGE | U::COPY_DST, false);
        let input = buffer("input", input_len, U::STORAGE | U::COPY_DST, false);
        let partials = buffer("partials", partial_len, U::STORAGE | U::COPY_SRC, false);
        // Timestamps around every pass, when the device has them.
        let mut pass_names: Vec<String> = layout
            .octaves
            .iter()
            .enumerate()
            .map(|(i, _)| format!("octave {i}"))
            .collect();
        for (kind, _) in &layout.ops {
            pass_names.push(format!("{kind:?}").to_lowercase());
        }
        if layout.use_mean {
            pass_names.extend(["tile_means".to_string(), "reduce_means".to_string()]);
        }
        pass_names.push("tile_sums".into());
        let ts_bytes = (pass_names.len() * 2 * 8) as u64;
        let timestamps = ctx.timestamps.then(|| {
            let set = device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("pass timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count: (pass_names.len() * 2) as u32,
            });
            let resolve = buffer(
                "timestamps",
                ts_bytes,
                U::QUERY_RESOLVE | U::COPY_SRC,
                false,
            );
            (set, resolve, pass_names.clone())
        });
        let readback_len = partial_len.next_multiple_of(8) + ts_bytes;
        let slots = (0..SLOTS)
            .map(|i| Slot {
                upload: buffer(
                    &format!("upload {i}"),
                    input_len,
                    U::MAP_WRITE | U::COPY_SRC,
                    true,
                ),
                writable: MapState::mapped(),
                readback: buffer(
                    &format!("readback {i}"),
                    readback_len,
                    U::MAP_READ | U::COPY_DST,
                    false,
                ),
                readable: MapState::default(),
                pending: None,
            })
            .collect();
        // The values of 8- and 16-bit pixels, as the f64 path rounds them to f32.
        let lut: Vec<f32> = (0..256u32)
            .map(|v| (v as f64 / 255.0) as f32)
            .chain((0..65536u32).map(|v| (v as f64 / 65535.0) as f32))
            .collect();
        let lut = init("pixel values", bytemuck::cast_slice(&lut), U::STORAGE)?;
        let align = device.limits().min_uniform_buffer_offset_alignment as usize;
        let slot_of = |size: usize| size.next_multiple_of(align);
        let oslot = slot_of(std::mem::size_of::<OctaveOp>());
        let mut obytes = vec![0u8; oslot * layout.octaves.len().max(1)];
        for (i, o) in layout.octaves.iter().enumerate() {
            obytes[i * oslot..i * oslot + std::mem::size_of::<OctaveOp>()]
                .copy_from_slice(bytemuck::bytes_of(o));
        }
        let octave_ops = init("octave ops", &obytes, U::UNIFORM | U::COPY_DST)?;
        let octave_groups = (0..layout.octaves.len())
            .map(|i| {
                bind_layout(
                    device,
                    &p.octave_layout,
                    &[
                        (
                            0,
                            wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                buffer: &octave_ops,
                                offset: (i * oslot) as u64,
                                size: wgpu::BufferSize::new(std::mem::size_of::<OctaveOp>() as u64),
                            }),
                        ),
                        (1, planes.as_entire_binding()),
                        (2, input.as_entire_binding()),
                        (3, lut.as_entire_binding()),
                    ],
                )
            })
            .collect();
        // The staged path's stages.
        let pslot = slot_of(32);
        let mut op_bytes = vec![0u8; pslot * layout.ops.len().max(1)];
        for (i, (_, o)) in layout.ops.iter().enumerate() {
            op_bytes[i * pslot..i * pslot + 32].copy_from_slice(bytemuck::bytes_of(o));
        }
        let op_buf = init("plane ops", &op_bytes, U::UNIFORM)?;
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
                                offset: (i * pslot) as u64,
                                size: wgpu::BufferSize::new(32),
                            }),
                        ),
                        (1, planes.as_entire_binding()),
                    ],
                );
                (*kind, group)
            })
            .collect();
        let nb = layout.bands.len();
        let means = buffer("means", storage_bytes(batch * nb), U::STORAGE, false);
        let bands = init("bands", bytemuck::cast_slice(&layout.bands), U::STORAGE)?;
        let tiles = init("tiles", bytemuck::cast_slice(&layout.tiles), U::STORAGE)?;
        let masks = init("masks", bytemuck::cast_slice(&layout.masks), U::STORAGE)?;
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
        let params = init("params", bytemuck::bytes_of(&params), U::UNIFORM)?;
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
        let g_tile_sums = tile_sums
            .iter()
            .map(|t| bind(device, t, &entries))
            .collect();
        let (g_tile_means, g_reduce_means) = match layout.use_mean {
            true => (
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
            ),
            false => (None, None),
        };
        let _ = fused;
        Ok(GpuPlan {
            orders: spec.masks.iter().map(|m| m.order()).collect(),
            band_sums: vec![0.0; nb * (spec.masks.len() + 1)],
            kind: KIND_F32,
            spec,
            batch,
            slots,
            next_slot: 0,
            input,
            planes,
            partials,
            octave_ops,
            octave_groups,
            op_groups,
            g_tile_sums,
            g_tile_means,
            g_reduce_means,
            timestamps,
            frame_bytes,
            specialised,
            partial_bytes: (batch * layout.num_tiles as usize * nm * 4) as u64,
            layout,
            passes: Vec::new(),
            host: HostTimes::default(),
            degenerate: 0,
        })
    }

    /// Dispatches per batch.
    pub fn dispatches(&self) -> usize {
        self.layout.octaves.len()
            + self.layout.ops.len()
            + if self.layout.use_mean { 2 } else { 0 }
            + self.g_tile_sums.len()
    }

    /// The input kind of a batch: packed 8- or 16-bit for the fused path when every frame is
    /// mono8 / mono16, else f32.
    fn kind_of(&self, frames: &[Frame]) -> u32 {
        let fused = !self.layout.octaves.is_empty();
        let all = |e: Encoding| frames.iter().all(|f| f.encoding() == e);
        match (fused, all(Encoding::Mono8), all(Encoding::Mono16)) {
            (true, true, _) => KIND_U8,
            (true, _, true) => KIND_U16,
            _ => KIND_F32,
        }
    }

    /// Waits until slot `s`'s buffers are free: its batch (if any) read back into `out` (the
    /// caller's feature rows of the whole call) and its upload buffer mapped again.
    pub fn drain(&mut self, ctx: &GpuContext, s: usize, out: &mut [f64]) -> Result<()> {
        let t = Instant::now();
        if let Some((index, start, n)) = self.slots[s].pending.take() {
            ctx.wait_until(index, ctx.deadline())?;
            self.host.wait += t.elapsed().as_secs_f64();
            let len = self.spec.image_len();
            self.collect(ctx, s, n, &mut out[start * len..(start + n) * len])?;
        }
        let t = Instant::now();
        self.slots[s].writable.wait(ctx, "upload")?;
        self.host.wait += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// Submits `frames` (at most `batch`, one size) as the batch starting at frame `start` of
    /// the call, in the next slot of the ring (the caller drained it); returns the slot.
    pub fn submit(
        &mut self,
        ctx: &GpuContext,
        p: &Pipelines,
        tile_sums: &[wgpu::ComputePipeline],
        frames: &[Frame],
        start: usize,
    ) -> Result<usize> {
        let s = self.next_slot;
        self.next_slot = (s + 1) % SLOTS;
        let t = Instant::now();
        let kind = self.kind_of(frames);
        let fused = !self.layout.octaves.is_empty();
        let cfg = &self.spec.config;
        let [cl, _, ct, _] = cfg.crop.map(|v| v as usize);
        let (w, h) = self.layout.input;
        {
            let slot = &self.slots[s];
            let mut view = slot
                .upload
                .slice(..)
                .get_mapped_range_mut()
                .map_err(|e| Error::Gpu(format!("cannot write the upload buffer: {e}")))?;
            let packing = pack::Packing {
                kind,
                left: cl,
                top: ct,
                w,
                h,
                frame_bytes: self.frame_bytes,
            };
            pack::pack(view.slice(..), frames, &packing);
        }
        self.host.prepare += t.elapsed().as_secs_f64();
        let t = Instant::now();
        self.slots[s].upload.unmap();
        self.slots[s].writable.set_pending();
        if fused && kind != self.kind {
            let mut op = self.layout.octaves[0];
            op.kind = kind;
            // Words per frame in the input buffer: the same frame_bytes slot for every kind.
            op.src_frame_words = (self.frame_bytes / 4) as u32;
            ctx.queue
                .write_buffer(&self.octave_ops, 0, bytemuck::bytes_of(&op));
            self.kind = kind;
        }
        let nf = frames.len() as u32;
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("vctx"),
            });
        if fused {
            enc.copy_buffer_to_buffer(
                &self.slots[s].upload,
                0,
                &self.input,
                0,
                (self.frame_bytes * frames.len()) as u64,
            );
        } else {
            // The staged path reads the frame (f32) at offset 0 of each frame's planes.
            for f in 0..frames.len() {
                enc.copy_buffer_to_buffer(
                    &self.slots[s].upload,
                    (f * self.frame_bytes) as u64,
                    &self.planes,
                    f as u64 * self.layout.frame_stride as u64 * 4,
                    (w * h * 4) as u64,
                );
            }
        }
        let mut q = 0u32;
        let ts = self.timestamps.as_ref().map(|(set, _, _)| set);
        let mut pass = |enc: &mut wgpu::CommandEncoder,
                        f: &mut dyn FnMut(&mut wgpu::ComputePass<'_>)| {
            let writes = ts.map(|set| wgpu::ComputePassTimestampWrites {
                query_set: set,
                beginning_of_pass_write_index: Some(q),
                end_of_pass_write_index: Some(q + 1),
            });
            q += 2;
            let mut cp = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("features"),
                timestamp_writes: writes,
            });
            f(&mut cp);
        };
        for (i, (o, group)) in self
            .layout
            .octaves
            .iter()
            .zip(&self.octave_groups)
            .enumerate()
        {
            let kind = if i == 0 { kind } else { 0 } as usize;
            pass(&mut enc, &mut |cp| {
                cp.set_pipeline(&p.octave[kind]);
                cp.set_bind_group(0, group, &[]);
                cp.dispatch_workgroups(o.w.div_ceil(OCTAVE_TILE), o.h.div_ceil(OCTAVE_TILE), nf);
            });
        }
        for ((kind, group), (_, o)) in self.op_groups.iter().zip(&self.layout.ops) {
            pass(&mut enc, &mut |cp| {
                cp.set_pipeline(match kind {
                    OpKind::Blur => &p.blur,
                    OpKind::Decimate => &p.decimate,
                    OpKind::PyrUp => &p.pyr_up,
                });
                cp.set_bind_group(0, group, &[]);
                cp.dispatch_workgroups(o.dst_w.div_ceil(8), o.dst_h.div_ceil(8), nf);
            });
        }
        let nb = self.layout.bands.len() as u32;
        if let (Some(tm), Some(rm)) = (&self.g_tile_means, &self.g_reduce_means) {
            let mt = self.layout.num_mtiles;
            pass(&mut enc, &mut |cp| {
                cp.set_pipeline(&p.tile_means);
                cp.set_bind_group(0, tm, &[]);
                cp.dispatch_workgroups(mt, nf, 1);
            });
            pass(&mut enc, &mut |cp| {
                cp.set_pipeline(&p.reduce_means);
                cp.set_bind_group(0, rm, &[]);
                cp.dispatch_workgroups(nb, nf, 1);
            });
        }
        // Specialised: a pipeline per chunk or one for all (one dispatch each); generic: one
        // pipeline over all chunks (z).
        let tiles = self.layout.num_tiles;
        let z = match self.specialised {
            true => 1,
            false => self.layout.chunks,
        };
        pass(&mut enc, &mut |cp| {
            for (t, g) in tile_sums.iter().zip(&self.g_tile_sums) {
                cp.set_pipeline(t);
                cp.set_bind_group(0, g, &[]);
                cp.dispatch_workgroups(tiles, nf, z);
            }
        });
        let nm = self.layout.masks.len();
        let bytes = (frames.len() * self.layout.num_tiles as usize * nm * 4) as u64;
        let slot = &self.slots[s];
        enc.copy_buffer_to_buffer(&self.partials, 0, &slot.readback, 0, bytes);
        if let Some((set, resolve, names)) = &self.timestamps {
            let n = (names.len() * 2) as u32;
            enc.resolve_query_set(set, 0..n, resolve, 0);
            enc.copy_buffer_to_buffer(
                resolve,
                0,
                &slot.readback,
                self.partial_bytes.next_multiple_of(8),
                (n * 8) as u64,
            );
        }
        let index = ctx.scoped("submitting a batch", || {
            let index = ctx.queue.submit([enc.finish()]);
            // Both buffers map once the device is done with this submission.
            slot.upload
                .slice(..)
                .map_async(wgpu::MapMode::Write, slot.writable.callback());
            slot.readable.set_pending();
            slot.readback
                .slice(..)
                .map_async(wgpu::MapMode::Read, slot.readable.callback());
            index
        })?;
        self.slots[s].pending = Some((index, start, frames.len()));
        self.host.upload += t.elapsed().as_secs_f64();
        self.host.frames += frames.len() as u64;
        Ok(s)
    }

    /// Reads slot `s`'s partial sums (its submission has run) and finishes `n` feature vectors
    /// into `out`.
    fn collect(&mut self, ctx: &GpuContext, s: usize, n: usize, out: &mut [f64]) -> Result<()> {
        let t = Instant::now();
        let slot = &self.slots[s];
        slot.readable.wait(ctx, "readback")?;
        let nm = self.layout.masks.len();
        let nm_cpu = self.orders.len();
        let nt = self.layout.num_tiles as usize;
        let image_len = self.spec.image_len();
        let result = {
            let view = slot
                .readback
                .slice(..)
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("cannot read the readback buffer: {e}")))?;
            let all: &[u8] = &view;
            let partials: &[f32] = bytemuck::cast_slice(&all[..(n * nt * nm * 4)]);
            if let Some((_, _, names)) = &self.timestamps {
                let off = self.partial_bytes.next_multiple_of(8) as usize;
                let stamps: &[u64] = bytemuck::cast_slice(&all[off..off + names.len() * 16]);
                let period = ctx.queue.get_timestamp_period() as f64 * 1e-6;
                self.passes = names
                    .iter()
                    .zip(stamps.chunks_exact(2))
                    .map(|(name, t)| (name.clone(), t[1].saturating_sub(t[0]) as f64 * period))
                    .collect();
            }
            for f in 0..n {
                let frame = &partials[f * nt * nm..(f + 1) * nt * nm];
                for (b, band) in self.layout.bands.iter().enumerate() {
                    let dst = &mut self.band_sums[b * (nm_cpu + 1)..(b + 1) * (nm_cpu + 1)];
                    dst.fill(0.0);
                    // The band's tiles in tile order, in f64.
                    let tiles =
                        band.first_tile as usize..(band.first_tile + band.num_tiles) as usize;
                    for t in tiles {
                        for (d, v) in dst.iter_mut().zip(&frame[t * nm..(t + 1) * nm]) {
                            *d += *v as f64;
                        }
                    }
                }
                let o = &mut out[f * image_len..(f + 1) * image_len];
                if self.spec.finish(&self.band_sums, &self.orders, o) > 0 {
                    self.degenerate += 1;
                }
            }
            Ok(())
        };
        slot.readback.unmap();
        self.host.finish += t.elapsed().as_secs_f64();
        result
    }
}
