//! Second-order autocorrelation sums of one band (SPEC §3.2), the CPU reference path in f64.
//!
//! For a mask {0, a_1, ..., a_k} the raw sum is S(m) = Σ_t b(t) · b(t + a_1) · ... · b(t + a_k)
//! over the reference points t of a rectangular region (the valid interior [r, h−r) x [r, w−r),
//! or, for `border = "zero"`, every pixel of a zero-padded copy).
//!
//! Rather than one pass per mask, each row is visited once per *group*: masks that share a_1 are
//! summed together as Σ_x u(x)·v(x)·q_j(x) with u the reference row, v the row shifted by a_1 and
//! q_j the rows shifted by each a_2, so the product u·v is formed once and reused across the
//! group (the Σ f·v vᵀ formulation, blocked by rows). Each sum uses `LANES` independent f64
//! accumulators, which LLVM vectorises (a single running sum would not vectorise, since float
//! addition is not reassociated). Rows are cut into fixed blocks, independent of the thread
//! count, and block sums are added in order, so results do not depend on `--threads`.

use crate::masks::{Disp, Mask};

/// f64 lanes per accumulator: one AVX-512 register, two AVX2 registers.
const LANES: usize = 8;
/// Most masks summed in one pass over a row (8: 16 accumulators in flight with two vectors per
/// step; measured 16% faster than 4 at 640x480, 3x3 and 5x5, one thread).
const GROUP: usize = 8;

/// A group of masks summed in one pass: Σ u · v · q_j (order 2), Σ u · q_j (order 1, `first`
/// is None), or Σ u (order 0, `seconds` empty).
#[derive(Clone, Debug)]
struct Group {
    first: Option<Disp>,
    /// (output index, displacement) of each q_j.
    seconds: Vec<(usize, Disp)>,
    /// Output index of the order-0 mask, for the group that sums u alone.
    order0: Option<usize>,
}

/// The masks of a table arranged into row-pass groups, for one window radius.
#[derive(Clone, Debug)]
pub struct MaskPlan {
    radius: usize,
    len: usize,
    orders: Vec<usize>,
    groups: Vec<Group>,
}

impl MaskPlan {
    /// Arranges `masks` (every displacement within radius `radius`).
    pub fn new(masks: &[Mask], radius: usize) -> MaskPlan {
        let mut groups: Vec<Group> = Vec::new();
        let mut order1: Vec<(usize, Disp)> = Vec::new();
        let mut by_first: Vec<(Disp, Vec<(usize, Disp)>)> = Vec::new();
        for (i, m) in masks.iter().enumerate() {
            match m.disps.as_slice() {
                [] => groups.push(Group {
                    first: None,
                    seconds: Vec::new(),
                    order0: Some(i),
                }),
                [a] => order1.push((i, *a)),
                [a, b] => match by_first.iter_mut().find(|(f, _)| f == a) {
                    Some((_, v)) => v.push((i, *b)),
                    None => by_first.push((*a, vec![(i, *b)])),
                },
                _ => unreachable!("orders above 2 are rejected by FeatureConfig::validate"),
            }
        }
        for chunk in order1.chunks(GROUP) {
            groups.push(Group {
                first: None,
                seconds: chunk.to_vec(),
                order0: None,
            });
        }
        for (first, seconds) in by_first {
            for chunk in seconds.chunks(GROUP) {
                groups.push(Group {
                    first: Some(first),
                    seconds: chunk.to_vec(),
                    order0: None,
                });
            }
        }
        MaskPlan {
            radius,
            len: masks.len(),
            orders: masks.iter().map(|m| m.order()).collect(),
            groups,
        }
    }

    /// Number of masks (outputs).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the table is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Window radius r.
    pub fn radius(&self) -> usize {
        self.radius
    }

    /// Order of each output.
    pub fn orders(&self) -> &[usize] {
        &self.orders
    }
}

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

/// a·b + c, unfused: the portable path runs on CPUs without FMA, where `mul_add` is a libm call.
#[inline(always)]
fn mac(a: f64, b: f64, c: f64) -> f64 {
    a * b + c
}

/// Pairwise sum of the lane accumulators.
#[inline(always)]
fn hsum(a: &[f64; LANES]) -> f64 {
    ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
}

/// Loads `LANES` values at `o` as a fixed-size array (one bounds check, then SIMD-friendly).
#[inline(always)]
fn lanes(s: &[f64], o: usize) -> &[f64; LANES] {
    s[o..o + LANES].try_into().expect("slice of LANES values")
}

/// Σ_x u v q_j for N rows q_j (v = None: Σ_x u q_j).
#[inline(always)]
fn sums<const N: usize>(u: &[f64], v: Option<&[f64]>, q: [&[f64]; N]) -> [f64; N] {
    let n = u.len();
    let mut acc = [[0.0f64; LANES]; N];
    let chunks = n / LANES;
    for c in 0..chunks {
        let o = c * LANES;
        let uc = lanes(u, o);
        let p: [f64; LANES] = match v {
            Some(v) => {
                let vc = lanes(v, o);
                std::array::from_fn(|l| uc[l] * vc[l])
            }
            None => *uc,
        };
        for k in 0..N {
            let qc = lanes(q[k], o);
            let a = &mut acc[k];
            for l in 0..LANES {
                a[l] = mac(p[l], qc[l], a[l]);
            }
        }
    }
    let mut out = [0.0; N];
    for k in 0..N {
        let mut tail = 0.0;
        for x in chunks * LANES..n {
            let p = match v {
                Some(v) => u[x] * v[x],
                None => u[x],
            };
            tail = mac(p, q[k][x], tail);
        }
        out[k] = hsum(&acc[k]) + tail;
    }
    out
}

/// Σ_x u (order 0).
#[inline(always)]
fn sum1(u: &[f64]) -> f64 {
    let mut acc = [0.0f64; LANES];
    let chunks = u.chunks_exact(LANES);
    let tail: f64 = chunks.remainder().iter().sum();
    for c in chunks {
        for l in 0..LANES {
            acc[l] += c[l];
        }
    }
    hsum(&acc) + tail
}

/// Raw sums of one block of rows of a band (data row-major, `width` wide), added into `out`.
#[inline(always)]
fn block_sums_impl(plan: &MaskPlan, data: &[f64], width: usize, blk: RowBlock, out: &mut [f64]) {
    let slice = |y: usize, d: Disp| -> &[f64] {
        let start = (y as isize + d.0 as isize) as usize * width
            + (blk.x0 as isize + d.1 as isize) as usize;
        &data[start..start + blk.nx]
    };
    for y in blk.y0..blk.y1 {
        let u = slice(y, (0, 0));
        for g in &plan.groups {
            if let Some(i) = g.order0 {
                out[i] += sum1(u);
                continue;
            }
            let v = g.first.map(|d| slice(y, d));
            let s = &g.seconds;
            macro_rules! run {
                ($n:literal) => {{
                    let q: [&[f64]; $n] = std::array::from_fn(|j| slice(y, s[j].1));
                    let r = sums::<$n>(u, v, q);
                    for j in 0..$n {
                        out[s[j].0] += r[j];
                    }
                }};
            }
            match s.len() {
                1 => run!(1),
                2 => run!(2),
                3 => run!(3),
                4 => run!(4),
                5 => run!(5),
                6 => run!(6),
                7 => run!(7),
                8 => run!(8),
                n => unreachable!("group of {n} masks"),
            }
        }
    }
}

/// Explicit SIMD for the row sums: LLVM's auto-vectoriser splits the lane arrays above into
/// 128-bit pieces with shuffles, so the hot loop is written with intrinsics, once, generically.
#[cfg(target_arch = "x86_64")]
mod simd {
    use super::{Disp, MaskPlan, RowBlock};
    use core::arch::x86_64::*;

    /// The few vector operations the sums need.
    pub trait Simd {
        type V: Copy;
        const L: usize;
        unsafe fn zero() -> Self::V;
        unsafe fn load(p: *const f64) -> Self::V;
        unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
        unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
        unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
        unsafe fn hsum(v: Self::V) -> f64;
    }

    pub struct Avx512;
    pub struct Avx2;

    impl Simd for Avx512 {
        type V = __m512d;
        const L: usize = 8;
        #[inline(always)]
        unsafe fn zero() -> __m512d {
            _mm512_setzero_pd()
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> __m512d {
            _mm512_loadu_pd(p)
        }
        #[inline(always)]
        unsafe fn add(a: __m512d, b: __m512d) -> __m512d {
            _mm512_add_pd(a, b)
        }
        #[inline(always)]
        unsafe fn mul(a: __m512d, b: __m512d) -> __m512d {
            _mm512_mul_pd(a, b)
        }
        #[inline(always)]
        unsafe fn fma(a: __m512d, b: __m512d, c: __m512d) -> __m512d {
            _mm512_fmadd_pd(a, b, c)
        }
        #[inline(always)]
        unsafe fn hsum(v: __m512d) -> f64 {
            let mut a = [0.0f64; 8];
            _mm512_storeu_pd(a.as_mut_ptr(), v);
            ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
        }
    }

    impl Simd for Avx2 {
        type V = __m256d;
        const L: usize = 4;
        #[inline(always)]
        unsafe fn zero() -> __m256d {
            _mm256_setzero_pd()
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> __m256d {
            _mm256_loadu_pd(p)
        }
        #[inline(always)]
        unsafe fn add(a: __m256d, b: __m256d) -> __m256d {
            _mm256_add_pd(a, b)
        }
        #[inline(always)]
        unsafe fn mul(a: __m256d, b: __m256d) -> __m256d {
            _mm256_mul_pd(a, b)
        }
        #[inline(always)]
        unsafe fn fma(a: __m256d, b: __m256d, c: __m256d) -> __m256d {
            _mm256_fmadd_pd(a, b, c)
        }
        #[inline(always)]
        unsafe fn hsum(v: __m256d) -> f64 {
            let mut a = [0.0f64; 4];
            _mm256_storeu_pd(a.as_mut_ptr(), v);
            (a[0] + a[2]) + (a[1] + a[3])
        }
    }

    /// Σ_x u·v·q_k (v = None: Σ_x u·q_k), two vectors per step so 2N FMA chains are in flight.
    /// Every slice must hold at least `u.len()` values.
    #[inline(always)]
    unsafe fn sums<S: Simd, const N: usize>(
        u: &[f64],
        v: Option<&[f64]>,
        q: [&[f64]; N],
    ) -> [f64; N] {
        let n = u.len();
        let up = u.as_ptr();
        let qp: [*const f64; N] = std::array::from_fn(|k| {
            assert!(q[k].len() >= n);
            q[k].as_ptr()
        });
        let vp = v.map(|v| {
            assert!(v.len() >= n);
            v.as_ptr()
        });
        let prod = |o: usize| match vp {
            Some(vp) => S::mul(S::load(up.add(o)), S::load(vp.add(o))),
            None => S::load(up.add(o)),
        };
        let mut a0 = [S::zero(); N];
        let mut a1 = [S::zero(); N];
        let mut o = 0;
        while o + 2 * S::L <= n {
            let (p0, p1) = (prod(o), prod(o + S::L));
            for k in 0..N {
                a0[k] = S::fma(p0, S::load(qp[k].add(o)), a0[k]);
                a1[k] = S::fma(p1, S::load(qp[k].add(o + S::L)), a1[k]);
            }
            o += 2 * S::L;
        }
        if o + S::L <= n {
            let p0 = prod(o);
            for k in 0..N {
                a0[k] = S::fma(p0, S::load(qp[k].add(o)), a0[k]);
            }
            o += S::L;
        }
        let mut out = [0.0; N];
        for k in 0..N {
            let mut tail = 0.0;
            for x in o..n {
                let p = match vp {
                    Some(vp) => *up.add(x) * *vp.add(x),
                    None => *up.add(x),
                };
                tail = p.mul_add(*qp[k].add(x), tail);
            }
            out[k] = S::hsum(S::add(a0[k], a1[k])) + tail;
        }
        out
    }

    #[inline(always)]
    unsafe fn block<S: Simd>(
        plan: &MaskPlan,
        data: &[f64],
        width: usize,
        blk: RowBlock,
        out: &mut [f64],
    ) {
        let slice = |y: usize, d: Disp| -> &[f64] {
            let start = (y as isize + d.0 as isize) as usize * width
                + (blk.x0 as isize + d.1 as isize) as usize;
            &data[start..start + blk.nx]
        };
        for y in blk.y0..blk.y1 {
            let u = slice(y, (0, 0));
            for g in &plan.groups {
                if let Some(i) = g.order0 {
                    out[i] += super::sum1(u);
                    continue;
                }
                let v = g.first.map(|d| slice(y, d));
                let s = &g.seconds;
                macro_rules! run {
                    ($n:literal) => {{
                        let q: [&[f64]; $n] = std::array::from_fn(|j| slice(y, s[j].1));
                        let r = sums::<S, $n>(u, v, q);
                        for j in 0..$n {
                            out[s[j].0] += r[j];
                        }
                    }};
                }
                match s.len() {
                    1 => run!(1),
                    2 => run!(2),
                    3 => run!(3),
                    4 => run!(4),
                    5 => run!(5),
                    6 => run!(6),
                    7 => run!(7),
                    8 => run!(8),
                    n => unreachable!("group of {n} masks"),
                }
            }
        }
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    pub unsafe fn block_avx512(
        plan: &MaskPlan,
        data: &[f64],
        width: usize,
        blk: RowBlock,
        out: &mut [f64],
    ) {
        block::<Avx512>(plan, data, width, blk, out)
    }

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn block_avx2(
        plan: &MaskPlan,
        data: &[f64],
        width: usize,
        blk: RowBlock,
        out: &mut [f64],
    ) {
        block::<Avx2>(plan, data, width, blk, out)
    }
}

/// Adds the raw sums S(m) of the reference points in `blk` of a row-major band to `out`
/// (one value per mask of `plan`). Displacements must stay inside the band: the caller chooses
/// the block inside [r, h−r) x [r, w−r) of the (possibly zero-padded) band.
pub fn block_sums(plan: &MaskPlan, data: &[f64], width: usize, blk: RowBlock, out: &mut [f64]) {
    assert_eq!(out.len(), plan.len());
    let r = plan.radius;
    assert!(blk.x0 >= r && blk.y0 >= r && blk.x0 + blk.nx + r <= width);
    assert!((blk.y1 + r) * width <= data.len() || blk.y0 == blk.y1);
    #[cfg(target_arch = "x86_64")]
    match crate::isa::isa() {
        // SAFETY: isa() only reports features detected on this CPU, and the asserts above keep
        // every displaced row inside `data`.
        crate::isa::Isa::Avx512 => {
            return unsafe { simd::block_avx512(plan, data, width, blk, out) }
        }
        crate::isa::Isa::Avx2 => return unsafe { simd::block_avx2(plan, data, width, blk, out) },
        crate::isa::Isa::Baseline => {}
    }
    block_sums_impl(plan, data, width, blk, out)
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
