//! Packs a batch's frames into a ring slot's mapped upload buffer.
//!
//! Each frame starts `frame_bytes` after the one before; its rows (cropped) follow each other as
//! 8- or 16-bit pixels as the camera gave them, or as f32 for any other encoding. The copy is
//! bound by memory bandwidth, which one core does not reach: a batch of at least
//! [`PARALLEL_BYTES`] is cut into runs of whole rows of about [`TASK_BYTES`], packed on the rayon
//! pool. Measured on lavapipe (2-core VM, 5 paired runs of `vctx bench --backend gpu --pixels
//! u8`, ms per frame, min–max (median)): 640x480, batch 32: 0.026–0.031 (0.028) instead of
//! 0.041–0.045 (0.043) on one thread; batch 16: 0.037–0.046 (0.041) instead of 0.041–0.047
//! (0.044); 1920x1080, batch 2: 0.20–0.35 (0.24) instead of 0.27–0.32 (0.30). A 320x240 batch of
//! 16 (1.2 MB) took longer in tasks (0.011–0.016 instead of 0.010–0.011): smaller batches stay
//! on one thread.

use super::stream_store;
use super::uniforms::{KIND_U16, KIND_U8};
use crate::frame::{Frame, Pixels};
use rayon::prelude::*;
use std::ptr::NonNull;
use wgpu::WriteOnly;

/// Bytes per task of a parallel pack: large enough that a task's start-up is a small part of
/// its copy (about 20 µs at 13 GB/s).
pub const TASK_BYTES: usize = 256 * 1024;

/// The smallest batch (bytes) packed in parallel.
pub const PARALLEL_BYTES: usize = 2 * 1024 * 1024;

/// Where and how a batch's frames go.
#[derive(Clone, Copy, Debug)]
pub struct Packing {
    /// `KIND_U8`, `KIND_U16` or `KIND_F32`: every frame of the batch in that form.
    pub kind: u32,
    /// The region of each frame that is uploaded: columns `left..left + w`, rows `top..top + h`.
    pub left: usize,
    pub top: usize,
    pub w: usize,
    pub h: usize,
    /// Bytes from one frame's start to the next's in the buffer.
    pub frame_bytes: usize,
}

impl Packing {
    fn row_bytes(&self) -> usize {
        match self.kind {
            KIND_U8 => self.w,
            KIND_U16 => 2 * self.w,
            _ => 4 * self.w,
        }
    }
}

/// The mapped buffer's start, shared by the tasks: each writes rows no other task writes.
#[derive(Clone, Copy)]
struct Base(NonNull<u8>);
// SAFETY: the tasks write disjoint byte ranges of the buffer (see `pack`) and it stays mapped
// until every task has returned.
unsafe impl Send for Base {}
unsafe impl Sync for Base {}

impl Base {
    /// `len` bytes from byte `at` (a method, so that closures capture the whole `Base`).
    ///
    /// # Safety
    /// `at..at + len` within the buffer, written by the caller alone.
    unsafe fn range(&self, at: usize, len: usize) -> WriteOnly<'_, [u8]> {
        // SAFETY: the caller's contract.
        unsafe { WriteOnly::new(NonNull::slice_from_raw_parts(self.0.add(at), len)) }
    }
}

/// Writes `frames` (of `p.kind`'s encoding where it is u8/u16; any encoding for f32) into `dst`.
pub fn pack(dst: WriteOnly<'_, [u8]>, frames: &[Frame], p: &Packing) {
    let bytes = frames.len() * p.h * p.row_bytes();
    let task = match bytes >= PARALLEL_BYTES {
        true => TASK_BYTES,
        false => bytes,
    };
    pack_in_tasks(dst, frames, p, task)
}

/// [`pack`] in tasks of about `task_bytes`.
fn pack_in_tasks(mut dst: WriteOnly<'_, [u8]>, frames: &[Frame], p: &Packing, task_bytes: usize) {
    let row_bytes = p.row_bytes();
    assert!(
        frames.is_empty() || (frames.len() - 1) * p.frame_bytes + p.h * row_bytes <= dst.len(),
        "a batch of {} frames overruns the upload buffer",
        frames.len()
    );
    let base = Base(dst.as_raw_element_ptr());
    // Row `g` of the batch is row g % h of frame g / h.
    let rows = frames.len() * p.h;
    let per_task = (task_bytes / row_bytes.max(1)).max(1);
    let run = |scratch: &mut (Vec<f64>, Vec<u8>), first: usize| {
        for g in first..(first + per_task).min(rows) {
            let (f, y) = (g / p.h, g % p.h);
            let at = f * p.frame_bytes + y * row_bytes;
            // SAFETY: `at..at + row_bytes` lies within `dst` (asserted above), and row g's
            // range is written by this task alone.
            let out = unsafe { base.range(at, row_bytes) };
            write_row(out, &frames[f], p, p.top + y, scratch);
        }
        // The streaming stores of this thread, ordered before the pool hands back.
        stream_store::fence();
    };
    let scratch = || (vec![0.0; p.w], vec![0u8; 4 * p.w]);
    if rows > per_task && rayon::current_num_threads() > 1 {
        (0..rows)
            .into_par_iter()
            .step_by(per_task)
            .for_each_init(scratch, run);
    } else {
        let mut s = scratch();
        (0..rows).step_by(per_task).for_each(|g| run(&mut s, g));
    }
}

/// One row `y` of a frame, as `p.kind`.
fn write_row(
    out: WriteOnly<'_, [u8]>,
    img: &Frame,
    p: &Packing,
    y: usize,
    (row, f32_row): &mut (Vec<f64>, Vec<u8>),
) {
    let start = y * img.stride() + p.left;
    match (p.kind, img.pixels()) {
        (KIND_U8, Pixels::U8(px)) => stream_store::copy(out, &px[start..start + p.w]),
        (KIND_U16, Pixels::U16(px)) => {
            stream_store::copy(out, bytemuck::cast_slice(&px[start..start + p.w]))
        }
        _ => {
            img.gray_row(y, p.left, row);
            for (o, v) in f32_row.chunks_exact_mut(4).zip(row.iter()) {
                o.copy_from_slice(&(*v as f32).to_le_bytes());
            }
            stream_store::copy(out, f32_row);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::uniforms::KIND_F32;

    /// Every row of every frame lands at its place in every form, in one task and in parallel
    /// tasks of three rows (which cut the frames mid-way); the gaps between frames are left as
    /// they were.
    #[test]
    fn rows_land_in_place() {
        let (w, h, stride) = (300, 7, 311);
        let px8: Vec<Vec<u8>> = (0..5)
            .map(|k| (0..stride * 9).map(|i| (i * 7 + k * 13) as u8).collect())
            .collect();
        let px16: Vec<Vec<u16>> = (0..5)
            .map(|k| (0..stride * 9).map(|i| (i * 977 + k * 31) as u16).collect())
            .collect();
        let f8: Vec<Frame> = px8
            .iter()
            .map(|p| Frame::mono8(stride - 4, 9, stride, p).unwrap())
            .collect();
        let f16: Vec<Frame> = px16
            .iter()
            .map(|p| Frame::mono16(stride - 4, 9, stride, p).unwrap())
            .collect();
        for (kind, frames, bpp) in [(KIND_U8, &f8, 1), (KIND_U16, &f16, 2), (KIND_F32, &f8, 4)] {
            let p = Packing {
                kind,
                left: 3,
                top: 1,
                w,
                h,
                frame_bytes: (w * h * 4) + 8,
            };
            for (threads, task_bytes) in [(1, TASK_BYTES), (3, 3 * w * bpp + 1)] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let mut buf = vec![0xAAu8; p.frame_bytes * frames.len()];
                pool.install(|| {
                    pack_in_tasks(WriteOnly::from_mut(&mut buf[..]), frames, &p, task_bytes)
                });
                for (f, img) in frames.iter().enumerate() {
                    let mut row = vec![0.0; w];
                    for y in 0..h {
                        img.gray_row(p.top + y, p.left, &mut row);
                        let at = f * p.frame_bytes + y * w * bpp;
                        let got = &buf[at..at + w * bpp];
                        let want: Vec<u8> = match kind {
                            KIND_U8 => row.iter().map(|v| (v * 255.0).round() as u8).collect(),
                            KIND_U16 => row
                                .iter()
                                .flat_map(|v| ((v * 65535.0).round() as u16).to_le_bytes())
                                .collect(),
                            _ => row.iter().flat_map(|v| (*v as f32).to_le_bytes()).collect(),
                        };
                        assert_eq!(got, &want[..], "kind {kind} frame {f} row {y}");
                    }
                    let gap = f * p.frame_bytes + h * w * bpp..(f + 1) * p.frame_bytes;
                    assert!(buf[gap].iter().all(|&b| b == 0xAA), "kind {kind} frame {f}");
                }
            }
        }
    }
}
