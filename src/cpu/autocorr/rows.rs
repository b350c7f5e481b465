//! The sums of one band fed a row at a time ([`RowSums`]): each row is put into a ring of
//! 2r + 1 rows in the interleaved layout once, and every reference row is summed by the
//! kernels of its [`MaskPlan`] as soon as its window is complete.

use super::dispatch::{centre_from_ring, Kernels, Windows};
use super::kernels::{pair_sums, sum0, sums};
use super::plan::{Group, MaskPlan};
use crate::cpu::simd::{align64, hsum, Real, Simd, MAX_LANES};
use crate::masks::Disp;

/// Vectors per interleaved ring row: the m + 2r the kernels read, rounded up to whole L x L
/// blocks so that every row is transposed by blocks (the vectors past m + 2r are never read).
pub(super) fn ring_cols<E: Real>(m: usize, r: usize) -> usize {
    (m + 2 * r).next_multiple_of(E::LANES)
}

/// Copies columns of band row `row` into the interleaved layout: lane l of vector j holds
/// x = x0 + l·m + j − r, so every displacement dx is the aligned vector j + dx. Columns past
/// x0 + nx + r (only reachable from reference points that do not exist) are zero. `dst` holds
/// [`ring_cols`] vectors; `pad` (2 · 8 · ring_cols values) takes zero-padded copies of the
/// lanes that reach past x0 + nx + r, so every block is a whole L x L transpose.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn interleave<E: Real, S: Simd<E = E>>(
    row: &[E],
    minus: Option<&[E]>,
    x0: usize,
    nx: usize,
    r: usize,
    m: usize,
    dst: &mut [E],
    pad: &mut [E],
) {
    let cols = ring_cols::<E>(m, r);
    assert!(dst.len() >= cols * E::LANES && pad.len() >= 2 * E::LANES * cols);
    assert!(minus.is_none_or(|b| b.len() == row.len()));
    let end = x0 + nx + r;
    assert!(end <= row.len() && x0 >= r);
    let (pad_row, pad_minus) = pad.split_at_mut(E::LANES * cols);
    let mut src = [row.as_ptr(); MAX_LANES];
    let mut sub = [row.as_ptr(); MAX_LANES];
    for l in 0..E::LANES {
        let s = x0 + l * m - r;
        if s + cols <= end {
            src[l] = row.as_ptr().add(s);
            if let Some(b) = minus {
                sub[l] = b.as_ptr().add(s);
            }
            continue;
        }
        let a = end.saturating_sub(s);
        let dr = &mut pad_row[l * cols..(l + 1) * cols];
        if a > 0 {
            dr[..a].copy_from_slice(&row[s..end]);
        }
        dr[a..].fill(E::ZERO);
        src[l] = dr.as_ptr();
        if let Some(b) = minus {
            let dm = &mut pad_minus[l * cols..(l + 1) * cols];
            if a > 0 {
                dm[..a].copy_from_slice(&b[s..end]);
            }
            dm[a..].fill(E::ZERO);
            sub[l] = dm.as_ptr();
        }
    }
    for j0 in (0..cols).step_by(E::LANES) {
        // The pointers past E::LANES are never read (kept in bounds all the same).
        let at = |v: &[*const E; MAX_LANES]| -> [*const E; MAX_LANES] {
            std::array::from_fn(|l| v[l.min(E::LANES - 1)].add(j0))
        };
        let minus = minus.map(|_| at(&sub));
        S::transpose(
            &at(&src),
            minus.as_ref(),
            dst.as_mut_ptr().add(j0 * E::LANES),
        );
    }
}

/// The sums of one reference row into the lane accumulators `acc` (`plan.len()` vectors, then
/// one for Σ b² when `squares`). `ring` holds the interleaved rows; `slot[dy + r]` is the
/// offset of the row dy below the reference row. Lane l of vector j is the reference point
/// p = l·m + j of the row's lanes, and the points `valid` are summed (the others are zeroed
/// in `uref`, scratch for m vectors).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn reference_row<E: Real, S: Windows<E = E>>(
    plan: &MaskPlan,
    ring: &[E],
    slot: &[usize],
    m: usize,
    valid: std::ops::Range<usize>,
    uref: &mut [E],
    acc: &mut [E],
    squares: bool,
) {
    let r = plan.radius;
    let cols = m + 2 * r;
    assert!(slot.len() == 2 * r + 1 && slot.iter().all(|&s| s + cols * E::LANES <= ring.len()));
    assert!(uref.len() >= m * E::LANES && acc.len() >= (plan.len + squares as usize) * E::LANES);
    // Lane l's valid vectors: lo(l) .. hi(l).
    let lo = |l: usize| valid.start.saturating_sub(l * m).min(m);
    let hi = |l: usize| valid.end.saturating_sub(l * m).min(m);
    // The reference row, zero at the points not summed (only lane 0 has some before its
    // valid ones, and the last lanes after). The window kernel reads u from the ring where
    // every lane is valid, so only the vectors outside that are copied for it.
    let (head, tail) = match (&plan.window3, squares) {
        (Some(_), false) if centre_from_ring(plan.isa) => (lo(0), hi(E::LANES - 1).max(lo(0))),
        _ => (0, 0),
    };
    let s = slot[r] + r * E::LANES;
    uref[..head * E::LANES].copy_from_slice(&ring[s..s + head * E::LANES]);
    uref[tail * E::LANES..m * E::LANES]
        .copy_from_slice(&ring[s + tail * E::LANES..s + m * E::LANES]);
    for l in 0..E::LANES {
        for j in (0..lo(l)).chain(hi(l).max(lo(l))..m) {
            uref[j * E::LANES + l] = E::ZERO;
        }
    }
    let ring = ring.as_ptr();
    let up = uref.as_ptr();
    let accp = acc.as_mut_ptr();
    let at = |d: Disp| {
        let row = slot[(r as isize + d.0 as isize) as usize];
        ring.add(row + (r as isize + d.1 as isize) as usize * E::LANES)
    };
    if squares {
        sums::<S, 1>(up, None, [up], m, [accp.add(plan.len * E::LANES)]);
    }
    if let Some(out) = &plan.window3 {
        let rows = [at((-1, -1)), at((0, -1)), at((1, -1))];
        S::window3(rows, up, head..tail, m, out, accp);
        return;
    }
    if let Some(out) = &plan.window5 {
        let rows = [-2, -1, 0, 1, 2].map(|dy| at((dy, -2)));
        S::window5(rows, up, m, out, accp);
        return;
    }
    for g in &plan.groups {
        macro_rules! sizes {
            ($len:expr, $run:ident) => {
                match $len {
                    1 => $run!(1),
                    2 => $run!(2),
                    3 => $run!(3),
                    4 => $run!(4),
                    5 => $run!(5),
                    6 => $run!(6),
                    7 => $run!(7),
                    8 => $run!(8),
                    9 => $run!(9),
                    10 => $run!(10),
                    11 => $run!(11),
                    12 => $run!(12),
                    13 => $run!(13),
                    14 => $run!(14),
                    15 => $run!(15),
                    16 => $run!(16),
                    n => unreachable!("group of {n} masks"),
                }
            };
        }
        match g {
            Group::Order0(i) => sum0::<S>(up, m, accp.add(i * E::LANES)),
            Group::Shared { first, seconds } => {
                let v = first.map(at);
                macro_rules! run {
                    ($n:literal) => {{
                        let q: [*const E; $n] = std::array::from_fn(|k| at(seconds[k].1));
                        let o: [*mut E; $n] =
                            std::array::from_fn(|k| accp.add(seconds[k].0 * E::LANES));
                        sums::<S, $n>(up, v, q, m, o)
                    }};
                }
                sizes!(seconds.len(), run)
            }
            Group::Pairs(pairs) => {
                macro_rules! run {
                    ($n:literal) => {{
                        let v: [*const E; $n] = std::array::from_fn(|k| at(pairs[k].1));
                        let q: [*const E; $n] = std::array::from_fn(|k| at(pairs[k].2));
                        let o: [*mut E; $n] =
                            std::array::from_fn(|k| accp.add(pairs[k].0 * E::LANES));
                        pair_sums::<S, $n>(up, v, q, m, o)
                    }};
                }
                sizes!(pairs.len(), run)
            }
        }
    }
}

/// The sums of one band fed a row at a time (the streamed engine): rows arrive top to bottom,
/// each is interleaved into a ring of 2r + 1 rows once, and every valid reference row
/// [r, h − r) x [r, w − r) is summed as soon as its window is complete. Rows come row-major
/// ([`RowSums::push`]) or already in the streamed engine's lanes ([`RowSums::push_lanes`]).
#[derive(Clone, Debug)]
pub struct RowSums<E = f64> {
    width: usize,
    /// The window radius and mask count of the plan the buffer is laid out for.
    radius: usize,
    masks: usize,
    m: usize,
    /// The ring's layout: lane l of vector j (after the r margin vectors) is the reference
    /// point p = l·m + j, column r + p of a row-major row (m = ceil((w − 2r) / L)) or column p
    /// of a row in `lanes`; the points `valid` are summed.
    lanes: Option<crate::cpu::lanes::Lanes<E>>,
    valid: std::ops::Range<usize>,
    /// Rows in lanes are zero-padded (`border = "zero"`), not reflected, past their ends.
    zero: bool,
    /// Subtracted from the row being pushed (see [`Self::push_lanes`]).
    mean: E,
    /// Rows received so far, the band row of the first, and the reference rows to sum.
    rows: usize,
    first: usize,
    refs: std::ops::Range<usize>,
    squares: bool,
    /// Ring, reference row and accumulators, 64-byte aligned from `base`; the accumulators
    /// start at `acc_at`. In f32 ([`Real::WIDE`] false) they hold the sums of a block of
    /// `every` reference rows (about [`F32_TERMS`] products per lane), then are added into
    /// `wide` (f64); `since` counts the block's rows so far.
    buf: Vec<E>,
    base: usize,
    acc_at: usize,
    wide: Vec<f64>,
    every: usize,
    since: usize,
}

/// Products an f32 lane accumulator takes before it is added into f64: its rounding error
/// stays ~256 · 2⁻²⁴ ≈ 1.5e-5 of the sum of |products| at worst (SPEC §3's tolerance is 1e-4)
/// at every frame size, while the adds into f64 (which cost ~13% of the sums when done after
/// every 640-column row) are amortised over several rows.
const F32_TERMS: usize = 256;

impl<E: Kernels> RowSums<E> {
    /// Sums for rows `width` wide (at least 2r + 1), with Σ b² when `squares`.
    pub fn new(plan: &MaskPlan, width: usize, squares: bool) -> RowSums<E> {
        let mut sums = RowSums {
            width: 0,
            radius: 0,
            masks: 0,
            m: 0,
            lanes: None,
            valid: 0..0,
            zero: false,
            mean: E::ZERO,
            rows: 0,
            first: 0,
            refs: 0..usize::MAX,
            squares,
            buf: Vec::new(),
            base: 0,
            acc_at: 0,
            wide: Vec::new(),
            every: 1,
            since: 0,
        };
        sums.shape(plan, width, squares);
        sums
    }

    /// Lays the buffer out afresh for `plan` and rows `width` wide, as `new` would, growing it
    /// but never shrinking it (so one `RowSums` can serve bands of every size in turn).
    pub fn shape(&mut self, plan: &MaskPlan, width: usize, squares: bool) {
        let r = plan.radius;
        assert!(width > 2 * r, "band narrower than the window");
        self.lay_out(plan, width, (width - 2 * r).div_ceil(E::LANES), squares);
        (self.lanes, self.valid) = (None, 0..width - 2 * r);
    }

    /// Sums for rows in `lanes` (the streamed engine's layout, see [`crate::cpu::lanes`]). With
    /// `zero` (`border = "zero"`) every column is a reference point and the columns beyond
    /// the row are zero; the caller pushes the r zero rows above and below the band.
    pub(crate) fn for_lanes(
        plan: &MaskPlan,
        lanes: crate::cpu::lanes::Lanes<E>,
        squares: bool,
        zero: bool,
    ) -> RowSums<E> {
        let r = plan.radius;
        assert!(
            lanes.w > 2 * r && lanes.m >= r,
            "band narrower than the window"
        );
        let mut sums = RowSums::new(plan, lanes.w, squares);
        sums.lay_out(plan, lanes.w, lanes.m, squares);
        sums.lanes = Some(lanes);
        sums.zero = zero;
        sums.valid = if zero { 0..lanes.w } else { r..lanes.w - r };
        sums
    }

    /// Sums only the reference points of the columns `valid` (a column strip's own), within
    /// the ones [`Self::for_lanes`] chose.
    pub(crate) fn restrict(&mut self, valid: std::ops::Range<usize>) {
        assert!(
            self.lanes.is_some() && valid.start >= self.valid.start && valid.end <= self.valid.end
        );
        self.valid = valid;
    }

    /// The buffer for m vectors per lane.
    fn lay_out(&mut self, plan: &MaskPlan, width: usize, m: usize, squares: bool) {
        let r = plan.radius;
        // Ring rows, the reference row, the lanes' padding, then the accumulators.
        let acc = (2 * r + 1) * ring_cols::<E>(m, r) * E::LANES
            + m * E::LANES
            + 2 * E::LANES * ring_cols::<E>(m, r);
        let need = acc + (plan.len + 1) * E::LANES + E::LANES;
        if self.buf.len() < need {
            self.buf.resize(need, E::ZERO);
        }
        self.base = align64(&self.buf);
        self.acc_at = self.base + acc;
        (self.width, self.radius, self.masks, self.m) = (width, r, plan.len, m);
        self.every = (F32_TERMS / m).max(1);
        self.squares = squares;
    }

    /// Whether Σ b² is kept.
    pub fn squares(&self) -> bool {
        self.squares
    }

    /// Starts a new band (the accumulators are zeroed) that sums the reference rows `refs`
    /// (band row indices; rows outside the band's valid rows are never summed).
    pub fn reset(&mut self, refs: std::ops::Range<usize>) {
        self.rows = 0;
        self.refs = refs;
        // Only the accumulators: ring rows are written before they are read.
        self.buf[self.acc_at..self.acc_at + (self.masks + 1) * E::LANES].fill(E::ZERO);
        if !E::WIDE {
            self.wide.clear();
            self.wide.resize((self.masks + 1) * E::LANES, 0.0);
            self.since = 0;
        }
    }

    /// Adds band row `y` = `row` − `minus` (when given): rows arrive consecutively, from any
    /// first row. The difference is formed while the row is interleaved (no extra pass).
    pub fn push(&mut self, plan: &MaskPlan, y: usize, row: &[E], minus: Option<&[E]>) {
        assert!(self.lanes.is_none(), "rows in lanes go to push_lanes");
        self.push_any(plan, y, row, minus, self.width)
    }

    /// [`Self::push`] for a row in the streamed engine's lanes (this `RowSums`'s, see
    /// [`Self::for_lanes`]), which are the ring's: the row is copied in (or the difference
    /// formed) and its margins filled, with no transposition.
    /// `mean` is subtracted from every value of the row (acv's centring: (row − minus) −
    /// mean, as the planar engine centres its band planes; 0 leaves the row as it is).
    pub(crate) fn push_lanes(
        &mut self,
        plan: &MaskPlan,
        y: usize,
        row: &[E],
        minus: Option<&[E]>,
        mean: f64,
    ) {
        let lanes = self.lanes.expect("a RowSums made for lanes");
        self.mean = E::of(mean);
        self.push_any(plan, y, row, minus, lanes.len())
    }

    fn push_any(&mut self, plan: &MaskPlan, y: usize, row: &[E], minus: Option<&[E]>, len: usize) {
        assert_eq!(row.len(), len);
        assert!(minus.is_none_or(|b| b.len() == len));
        assert_eq!(
            (plan.radius, plan.len),
            (self.radius, self.masks),
            "another mask plan"
        );
        if self.rows == 0 {
            self.first = y;
        }
        assert_eq!(y, self.first + self.rows, "band rows must arrive in order");
        // SAFETY: isa() only reports features this CPU has; every access is bounds-checked
        // or asserted in `push_impl`.
        unsafe {
            match plan.isa {
                #[cfg(target_arch = "x86_64")]
                crate::cpu::isa::Isa::Avx512 => self.push_avx512(plan, row, minus),
                #[cfg(target_arch = "x86_64")]
                crate::cpu::isa::Isa::Avx2 => self.push_avx2(plan, row, minus),
                #[cfg(target_arch = "aarch64")]
                crate::cpu::isa::Isa::Neon => self.push_impl::<E::Neon>(plan, row, minus),
                _ => self.push_impl::<E::Portable>(plan, row, minus),
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn push_avx512(&mut self, plan: &MaskPlan, row: &[E], minus: Option<&[E]>) {
        self.push_impl::<E::Avx512>(plan, row, minus)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn push_avx2(&mut self, plan: &MaskPlan, row: &[E], minus: Option<&[E]>) {
        self.push_impl::<E::Avx2>(plan, row, minus)
    }

    #[inline(always)]
    unsafe fn push_impl<S: Windows<E = E>>(
        &mut self,
        plan: &MaskPlan,
        row: &[E],
        minus: Option<&[E]>,
    ) {
        let r = plan.radius;
        let (m, slots) = (self.m, 2 * r + 1);
        let cols = ring_cols::<E>(m, r);
        let ring_len = slots * cols * E::LANES;
        let valid = self.valid.clone();
        let (ring, rest) = self.buf[self.base..].split_at_mut(ring_len);
        let (uref, rest) = rest.split_at_mut(m * E::LANES);
        let (pad, acc) = rest.split_at_mut(2 * E::LANES * cols);
        let y = self.rows;
        let s = (y % slots) * cols * E::LANES;
        let dst = &mut ring[s..s + cols * E::LANES];
        match self.lanes {
            None => interleave::<E, S>(row, minus, r, self.width - 2 * r, r, m, dst, pad),
            Some(lanes) => {
                let body = &mut dst[r * E::LANES..(r + m) * E::LANES];
                let mean = self.mean;
                match (minus, mean != E::ZERO) {
                    (Some(b), false) => {
                        for ((d, a), b) in body.iter_mut().zip(row).zip(b) {
                            *d = *a - *b;
                        }
                    }
                    (Some(b), true) => {
                        for ((d, a), b) in body.iter_mut().zip(row).zip(b) {
                            *d = (*a - *b) - mean;
                        }
                    }
                    (None, false) => body.copy_from_slice(row),
                    (None, true) => {
                        for (d, a) in body.iter_mut().zip(row) {
                            *d = *a - mean;
                        }
                    }
                }
                // SAFETY: the slot holds the r margin vectors either side of the m (cols ≥ m + 2r).
                let p = dst.as_mut_ptr().add(r * E::LANES);
                if self.zero {
                    lanes.fill_zero_margins::<S>(p, r);
                } else {
                    lanes.fill_margins::<S>(p, r);
                }
            }
        }
        self.rows += 1;
        if y >= 2 * r && self.refs.contains(&(self.first + y - r)) {
            // Reference row y − r: its window is rows y − 2r ..= y.
            let mut offs = [0usize; 5];
            for (d, o) in offs[..slots].iter_mut().enumerate() {
                *o = ((y - 2 * r + d) % slots) * cols * E::LANES;
            }
            reference_row::<E, S>(
                plan,
                ring,
                &offs[..slots],
                m,
                valid,
                uref,
                acc,
                self.squares,
            );
            if !E::WIDE {
                self.since += 1;
                if self.since == self.every {
                    // The block's sums into f64 (compiled for S's features: vector conversions).
                    let n = (self.masks + self.squares as usize) * E::LANES;
                    for (w, a) in self.wide[..n].iter_mut().zip(&mut acc[..n]) {
                        *w += a.get();
                        *a = E::ZERO;
                    }
                    self.since = 0;
                }
            }
        }
    }

    /// Adds the band's raw sums (and Σ b², when kept) to `out` (`plan.len()` values, one more
    /// with squares).
    pub fn finish(&self, plan: &MaskPlan, out: &mut [f64]) {
        assert_eq!(
            (plan.radius, plan.len),
            (self.radius, self.masks),
            "another mask plan"
        );
        let n = plan.len + self.squares as usize;
        assert_eq!(out.len(), n);
        if E::WIDE {
            let acc = &self.buf[self.acc_at..self.acc_at + n * E::LANES];
            for (o, a) in out.iter_mut().zip(acc.chunks_exact(E::LANES)) {
                *o += hsum(a);
            }
        } else {
            // The added blocks, and the rows since.
            let acc = &self.buf[self.acc_at..self.acc_at + n * E::LANES];
            let mut lanes = [0.0; MAX_LANES];
            for ((o, w), a) in out
                .iter_mut()
                .zip(self.wide.chunks_exact(E::LANES))
                .zip(acc.chunks_exact(E::LANES))
            {
                for ((l, w), a) in lanes.iter_mut().zip(w).zip(a) {
                    *l = w + a.get();
                }
                *o += hsum(&lanes[..E::LANES]);
            }
        }
    }
}
