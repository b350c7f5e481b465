//! The mask table (SPEC §3.1): displacement multisets {0, a_1, ..., a_k} with every a_i in the
//! window [-r, r]², one per translation class, in the canonical order.
//!
//! Order: orders ascending; within an order, (a_1, ..., a_k) runs over
//! `combinations_with_replacement` of the window points in row-major order (dy major, then dx,
//! each from -r to r), and the first mask of each translation class is kept. This table is the
//! one source of masks for the CPU path and the GPU shaders.

use crate::config::Grid;
use std::collections::HashSet;

/// One displacement (dy, dx).
pub type Disp = (i32, i32);

/// One mask: the displacements a_1..a_k (the reference point 0 is implicit).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    /// The displacements a_1 .. a_k (order k).
    pub disps: Vec<Disp>,
}

impl Mask {
    /// The order k (number of displacements besides the reference point).
    pub fn order(&self) -> usize {
        self.disps.len()
    }
}

/// The window points in row-major order, and their index `(dy + r) * (2r + 1) + (dx + r)`.
pub fn window_points(radius: usize) -> Vec<Disp> {
    let r = radius as i32;
    let mut pts = Vec::with_capacity((2 * radius + 1).pow(2));
    for dy in -r..=r {
        for dx in -r..=r {
            pts.push((dy, dx));
        }
    }
    pts
}

/// Index of a displacement in [`window_points`].
pub fn window_index(radius: usize, d: Disp) -> usize {
    let side = 2 * radius as i32 + 1;
    ((d.0 + radius as i32) * side + d.1 + radius as i32) as usize
}

/// Translation-invariant key of a multiset of points: sorted, translated so the smallest is 0.
fn canonical_key(points: &mut [Disp]) -> Vec<Disp> {
    points.sort_unstable();
    let base = points[0];
    points
        .iter()
        .map(|p| (p.0 - base.0, p.1 - base.1))
        .collect()
}

/// The canonical masks of one order.
fn masks_of_order(radius: usize, order: usize) -> Vec<Mask> {
    let pts = window_points(radius);
    let mut seen: HashSet<Vec<Disp>> = HashSet::new();
    let mut out = Vec::new();
    // combinations_with_replacement over indices: i_1 <= i_2 <= ... <= i_k.
    let mut idx = vec![0usize; order];
    loop {
        let disps: Vec<Disp> = idx.iter().map(|&i| pts[i]).collect();
        let mut all: Vec<Disp> = std::iter::once((0, 0))
            .chain(disps.iter().copied())
            .collect();
        if seen.insert(canonical_key(&mut all)) {
            out.push(Mask { disps });
        }
        // Advance the non-decreasing index tuple (rightmost first).
        let mut pos = order;
        loop {
            if pos == 0 {
                return out;
            }
            pos -= 1;
            if idx[pos] + 1 < pts.len() {
                idx[pos] += 1;
                for j in pos + 1..order {
                    idx[j] = idx[pos];
                }
                break;
            }
        }
    }
}

/// The mask table for a grid and a set of orders (ascending).
pub fn mask_table(grid: Grid, orders: &[u32]) -> Vec<Mask> {
    let mut sorted: Vec<u32> = orders.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    sorted
        .into_iter()
        .flat_map(|k| masks_of_order(grid.radius(), k as usize))
        .collect()
}

/// The most masks a band has (5x5, orders 0 to 2: 1 + 13 + 205).
pub const MAX_MASKS: usize = 219;

/// `mask_table(grid, orders).len()` without building the table (it is asked per frame, by the
/// output-length checks): the counts of orders 0 to 2 are taken from the tables once.
pub fn mask_count(grid: Grid, orders: &[u32]) -> usize {
    static COUNTS: std::sync::OnceLock<[[usize; 3]; 2]> = std::sync::OnceLock::new();
    let counts = COUNTS.get_or_init(|| {
        [Grid::G3x3, Grid::G5x5].map(|g| [0, 1, 2].map(|k| masks_of_order(g.radius(), k).len()))
    });
    let g = match grid {
        Grid::G3x3 => 0,
        Grid::G5x5 => 1,
    };
    let mut total = 0;
    for (i, &k) in orders.iter().enumerate() {
        // mask_table counts each order once.
        if orders[..i].contains(&k) {
            continue;
        }
        total += match counts[g].get(k as usize) {
            Some(&n) => n,
            None => masks_of_order(grid.radius(), k as usize).len(),
        };
    }
    total
}

/// Formats a mask as the `vctx masks` line: `index order (dy,dx) (dy,dx) ...`.
pub fn format_mask(index: usize, mask: &Mask) -> String {
    let mut s = format!("{index} {}", mask.order());
    for d in &mask.disps {
        s.push_str(&format!(" ({},{})", d.0, d.1));
    }
    s
}
