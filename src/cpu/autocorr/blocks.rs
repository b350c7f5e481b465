//! Sums over fixed row blocks of a row-major band (the planar engine): each block is fed to a
//! per-thread [`RowSums`] as a band of its own; blocks are fixed by the band's size alone, so
//! the sums do not depend on the thread count.

use super::plan::MaskPlan;
use super::rows::RowSums;
use crate::cpu::simd::{hsum, LANES};

/// A block of reference rows of one band: rows [y0, y1), columns [x0, x0 + nx).
#[derive(Clone, Copy, Debug)]
pub struct RowBlock {
    pub y0: usize,
    pub y1: usize,
    pub x0: usize,
    pub nx: usize,
}

/// Cuts the reference rows [y0, y1) into blocks of about `target` pixels (fixed by the size alone).
pub fn row_blocks(y0: usize, y1: usize, x0: usize, nx: usize, target: usize) -> Vec<RowBlock> {
    let rows = (target / nx.max(1)).max(1);
    (y0..y1)
        .step_by(rows)
        .map(|y| RowBlock {
            y0: y,
            y1: (y + rows).min(y1),
            x0,
            nx,
        })
        .collect()
}

/// Adds the raw sums S(m) of the reference points in `blk` of a row-major band to `out`
/// (one value per mask of `plan`). Displacements must stay inside the band: the caller chooses
/// the block inside [r, h−r) x [r, w−r) of the (possibly zero-padded) band.
pub fn block_sums(plan: &MaskPlan, data: &[f64], width: usize, blk: RowBlock, out: &mut [f64]) {
    assert_eq!(out.len(), plan.len());
    let r = plan.radius;
    assert!(blk.x0 >= r && blk.y0 >= r && blk.x0 + blk.nx + r <= width);
    assert!((blk.y1 + r) * width <= data.len() || blk.y0 == blk.y1);
    if blk.y0 == blk.y1 || blk.nx == 0 {
        return;
    }
    // The block is a band of its own: rows y0 − r .. y1 + r, columns x0 − r .. x0 + nx + r,
    // fed to a per-thread RowSums (reshaped per block, its buffer only ever grown, so nothing
    // is allocated per block) that sums the reference rows y0 .. y1.
    thread_local! {
        static SUMS: std::cell::RefCell<Option<RowSums>> = const { std::cell::RefCell::new(None) };
    }
    let cols = blk.x0 - r..blk.x0 + blk.nx + r;
    SUMS.with_borrow_mut(|slot| {
        let sums = slot.get_or_insert_with(|| RowSums::new(plan, cols.len(), false));
        sums.shape(plan, cols.len(), false);
        sums.reset(blk.y0..blk.y1);
        for y in blk.y0 - r..blk.y1 + r {
            sums.push(
                plan,
                y,
                &data[y * width..(y + 1) * width][cols.clone()],
                None,
            );
        }
        sums.finish(plan, out);
    })
}

/// Σ b² over the block (for `intensity = "rms"`).
pub fn block_sum_squares(data: &[f64], width: usize, blk: RowBlock) -> f64 {
    let mut total = 0.0;
    for y in blk.y0..blk.y1 {
        let row = &data[y * width + blk.x0..y * width + blk.x0 + blk.nx];
        let mut acc = [0.0f64; LANES];
        let chunks = row.chunks_exact(LANES);
        let tail: f64 = chunks.remainder().iter().map(|v| v * v).sum();
        for c in chunks {
            for l in 0..LANES {
                acc[l] += c[l] * c[l];
            }
        }
        total += hsum(&acc) + tail;
    }
    total
}
