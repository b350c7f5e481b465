//! Second-order autocorrelation sums of one band (SPEC §3.2), in f64 (the reference) or f32.
//!
//! For a mask {0, a_1, ..., a_k} the raw sum is S(m) = Σ_t b(t) · b(t + a_1) · ... · b(t + a_k)
//! over the reference points t of a rectangular region (the valid interior [r, h−r) x [r, w−r),
//! or, for `border = "zero"`, every pixel of a zero-padded copy).
//!
//! Rather than one pass per mask, each row is visited once per *group*: masks that share a_1 are
//! summed together as Σ_x u(x)·v(x)·q_j(x) with u the reference row, v the row shifted by a_1 and
//! q_j the rows shifted by each a_2, so the product u·v is formed once and reused across the
//! group (the Σ f·v vᵀ formulation, blocked by rows).
//!
//! Memory layout: the 2r + 1 rows a reference row needs are kept in a small ring, each copied
//! once into an *interleaved* layout where lane l of vector j holds column x0 + l·m + j − r
//! (m = ceil(nx / L), L = 8 f64 or 16 f32 lanes). A shift by dx is then the aligned vector j + dx, so the hot loop makes
//! only aligned loads (unaligned 64-byte loads split cache lines and halved the throughput) and
//! the ring stays in L1 even for 5x5. Each sum keeps L lanes per accumulator (in f32, added into f64 every ~256 products); rows are cut into
//! fixed blocks, independent of the thread count, and block sums are added in order, so results
//! do not depend on `--threads`.

mod blocks;
mod dispatch;
mod kernels;
mod plan;
mod rows;
mod window3;
mod window3_16;
mod window5;
mod window5_16;

pub use blocks::{block_sum_squares, block_sums, row_blocks, RowBlock};
pub(crate) use dispatch::Kernels;
pub use plan::{KernelSet, MaskPlan};
pub use rows::RowSums;
