//! Second-order autocorrelation sums of one band (SPEC §3.2), the CPU reference path in f64.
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
//! (m = ceil(nx / 8)). A shift by dx is then the aligned vector j + dx, so the hot loop makes
//! only aligned loads (unaligned 64-byte loads split cache lines and halved the throughput) and
//! the ring stays in L1 even for 5x5. Each sum keeps 8 lanes per accumulator; rows are cut into
//! fixed blocks, independent of the thread count, and block sums are added in order, so results
//! do not depend on `--threads`.

use crate::masks::{Disp, Mask};

/// f64 lanes per accumulator and of the interleaved layout: one AVX-512 register, two AVX2.
const LANES: usize = 8;
/// Most masks summed in one pass over a row (the kernels are instantiated up to this many).
const MAX_GROUP: usize = 16;

/// A group of masks summed in one pass over a row.
#[derive(Clone, Debug)]
enum Group {
    /// Σ u (the order-0 mask, its output index).
    Order0(usize),
    /// Σ u · v · q_j with v the row shifted by `first` (order 2), or Σ u · q_j (order 1,
    /// `first` None); `seconds` holds (output index, displacement of q_j).
    Shared {
        first: Option<Disp>,
        seconds: Vec<(usize, Disp)>,
    },
    /// Σ u · v_j · q_j for masks whose first displacement no other mask shares, summed
    /// together so their FMA chains overlap: (output index, a_1, a_2).
    Pairs(Vec<(usize, Disp, Disp)>),
}

/// The masks of a table arranged into row-pass groups, for one window radius.
#[derive(Clone, Debug)]
pub struct MaskPlan {
    radius: usize,
    len: usize,
    orders: Vec<usize>,
    groups: Vec<Group>,
    /// For the full 3x3 table on AVX-512: the output index of each [`WINDOW3`] mask, summed by
    /// the register-window kernel [`window3`] instead of the groups.
    window3: Option<Box<[usize; 35]>>,
    /// The kernel variant (the groups are cut to fit its registers).
    isa: crate::isa::Isa,
}

impl MaskPlan {
    /// Arranges `masks` (every displacement within radius `radius`).
    pub fn new(masks: &[Mask], radius: usize) -> MaskPlan {
        let isa = crate::isa::isa();
        let group = group_size(isa);
        let mut groups: Vec<Group> = Vec::new();
        let mut order1: Vec<(usize, Disp)> = Vec::new();
        let mut by_first: Vec<(Disp, Vec<(usize, Disp)>)> = Vec::new();
        for (i, m) in masks.iter().enumerate() {
            match m.disps.as_slice() {
                [] => groups.push(Group::Order0(i)),
                [a] => order1.push((i, *a)),
                [a, b] => match by_first.iter_mut().find(|(f, _)| f == a) {
                    Some((_, v)) => v.push((i, *b)),
                    None => by_first.push((*a, vec![(i, *b)])),
                },
                _ => unreachable!("orders above 2 are rejected by FeatureConfig::validate"),
            }
        }
        for chunk in order1.chunks(group) {
            groups.push(Group::Shared {
                first: None,
                seconds: chunk.to_vec(),
            });
        }
        let mut singles = Vec::new();
        for (first, seconds) in by_first {
            if let [(i, second)] = seconds[..] {
                singles.push((i, first, second));
                continue;
            }
            for chunk in seconds.chunks(group) {
                groups.push(Group::Shared {
                    first: Some(first),
                    seconds: chunk.to_vec(),
                });
            }
        }
        for chunk in singles.chunks(group) {
            groups.push(Group::Pairs(chunk.to_vec()));
        }
        MaskPlan {
            radius,
            len: masks.len(),
            orders: masks.iter().map(|m| m.order()).collect(),
            groups,
            window3: window3_outputs(masks, radius, isa).map(Box::new),
            isa,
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

    /// Whether the register-window kernel sums this table (the full 3x3 table on AVX-512)
    /// rather than the mask groups.
    pub fn uses_window3(&self) -> bool {
        self.window3.is_some()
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

/// Pairwise sum of the lane accumulators.
#[inline(always)]
fn hsum(a: &[f64; LANES]) -> f64 {
    ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
}

/// The few vector operations the sums need, on `LANES` f64 values at once.
trait Simd {
    type V: Copy;
    /// Registers one `V` occupies, and the size of the register file (for group sizes).
    const REGS: usize;
    const FILE: usize;
    unsafe fn zero() -> Self::V;
    unsafe fn load(p: *const f64) -> Self::V;
    unsafe fn store(p: *mut f64, v: Self::V);
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
    /// a·b + c (fused where the CPU has FMA).
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// Writes the 8x8 block `src[l][j]` (8 rows of 8 values) transposed: `dst[j * 8 + l]`;
    /// with `minus` (8 rows to subtract), src − minus.
    #[inline(always)]
    unsafe fn transpose8(
        src: [*const f64; LANES],
        minus: Option<[*const f64; LANES]>,
        dst: *mut f64,
    ) {
        for j in 0..LANES {
            for l in 0..LANES {
                let v = *src[l].add(j);
                *dst.add(j * LANES + l) = match minus {
                    Some(b) => v - *b[l].add(j),
                    None => v,
                };
            }
        }
    }
}

/// Plain arrays: what LLVM makes of them with SSE2 (CPUs without AVX2).
struct Portable;

impl Simd for Portable {
    type V = [f64; LANES];
    const REGS: usize = 4;
    const FILE: usize = 16;
    #[inline(always)]
    unsafe fn zero() -> Self::V {
        [0.0; LANES]
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> Self::V {
        *(p as *const [f64; LANES])
    }
    #[inline(always)]
    unsafe fn store(p: *mut f64, v: Self::V) {
        *(p as *mut [f64; LANES]) = v;
    }
    #[inline(always)]
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|l| a[l] + b[l])
    }
    #[inline(always)]
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|l| a[l] * b[l])
    }
    #[inline(always)]
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        // Unfused: without FMA hardware `mul_add` is a libm call.
        std::array::from_fn(|l| a[l] * b[l] + c[l])
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Simd, LANES};
    use core::arch::x86_64::*;

    pub struct Avx512;
    pub struct Avx2;

    impl Simd for Avx512 {
        type V = __m512d;
        const REGS: usize = 1;
        const FILE: usize = 32;
        #[inline(always)]
        unsafe fn zero() -> __m512d {
            _mm512_setzero_pd()
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> __m512d {
            _mm512_loadu_pd(p)
        }
        #[inline(always)]
        unsafe fn store(p: *mut f64, v: __m512d) {
            _mm512_storeu_pd(p, v)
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
        /// Three shuffle stages (24 shuffles) instead of 64 scalar moves.
        #[inline(always)]
        unsafe fn transpose8(
            src: [*const f64; LANES],
            minus: Option<[*const f64; LANES]>,
            dst: *mut f64,
        ) {
            let mut r = [_mm512_setzero_pd(); 8];
            for l in 0..8 {
                r[l] = match minus {
                    Some(b) => _mm512_sub_pd(_mm512_loadu_pd(src[l]), _mm512_loadu_pd(b[l])),
                    None => _mm512_loadu_pd(src[l]),
                };
            }
            // t[2i] = (r[2i]_0, r[2i+1]_0, r[2i]_2, r[2i+1]_2, ..), t[2i+1] the odd columns.
            let mut t = [_mm512_setzero_pd(); 8];
            for i in 0..4 {
                t[2 * i] = _mm512_unpacklo_pd(r[2 * i], r[2 * i + 1]);
                t[2 * i + 1] = _mm512_unpackhi_pd(r[2 * i], r[2 * i + 1]);
            }
            let lo2 = _mm512_set_epi64(13, 12, 5, 4, 9, 8, 1, 0);
            let hi2 = _mm512_set_epi64(15, 14, 7, 6, 11, 10, 3, 2);
            // u[0] = rows 0-3 of columns 0 and 4, u[1] columns 2 and 6, u[2] 1 and 5, u[3] 3 and 7;
            // u[4..8] the same for rows 4-7.
            let mut u = [_mm512_setzero_pd(); 8];
            for h in 0..2 {
                let (a, b, c, d) = (t[4 * h], t[4 * h + 1], t[4 * h + 2], t[4 * h + 3]);
                u[4 * h] = _mm512_permutex2var_pd(a, lo2, c);
                u[4 * h + 1] = _mm512_permutex2var_pd(a, hi2, c);
                u[4 * h + 2] = _mm512_permutex2var_pd(b, lo2, d);
                u[4 * h + 3] = _mm512_permutex2var_pd(b, hi2, d);
            }
            let lo4 = _mm512_set_epi64(11, 10, 9, 8, 3, 2, 1, 0);
            let hi4 = _mm512_set_epi64(15, 14, 13, 12, 7, 6, 5, 4);
            // Column j comes from u[k] (k = 0, 2, 1, 3 for j = 0, 1, 2, 3) and u[k + 4].
            for (j, k) in [(0, 0), (1, 2), (2, 1), (3, 3)] {
                let c0 = _mm512_permutex2var_pd(u[k], lo4, u[k + 4]);
                let c4 = _mm512_permutex2var_pd(u[k], hi4, u[k + 4]);
                _mm512_storeu_pd(dst.add(j * LANES), c0);
                _mm512_storeu_pd(dst.add((j + 4) * LANES), c4);
            }
        }
    }

    /// Two 4-lane registers per 8-lane value.
    impl Simd for Avx2 {
        type V = (__m256d, __m256d);
        const REGS: usize = 2;
        const FILE: usize = 16;
        #[inline(always)]
        unsafe fn zero() -> Self::V {
            (_mm256_setzero_pd(), _mm256_setzero_pd())
        }
        #[inline(always)]
        unsafe fn load(p: *const f64) -> Self::V {
            (_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(LANES / 2)))
        }
        #[inline(always)]
        unsafe fn store(p: *mut f64, v: Self::V) {
            _mm256_storeu_pd(p, v.0);
            _mm256_storeu_pd(p.add(LANES / 2), v.1)
        }
        #[inline(always)]
        unsafe fn add(a: Self::V, b: Self::V) -> Self::V {
            (_mm256_add_pd(a.0, b.0), _mm256_add_pd(a.1, b.1))
        }
        #[inline(always)]
        unsafe fn mul(a: Self::V, b: Self::V) -> Self::V {
            (_mm256_mul_pd(a.0, b.0), _mm256_mul_pd(a.1, b.1))
        }
        #[inline(always)]
        unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
            (
                _mm256_fmadd_pd(a.0, b.0, c.0),
                _mm256_fmadd_pd(a.1, b.1, c.1),
            )
        }
        /// Four 4x4 transposes (unpack, then 128-bit permutes).
        #[inline(always)]
        unsafe fn transpose8(
            src: [*const f64; LANES],
            minus: Option<[*const f64; LANES]>,
            dst: *mut f64,
        ) {
            // Macros, not closures: a closure does not inherit the caller's target features.
            macro_rules! load {
                ($l:expr, $c:expr) => {
                    match minus {
                        Some(b) => _mm256_sub_pd(
                            _mm256_loadu_pd(src[$l].add($c)),
                            _mm256_loadu_pd(b[$l].add($c)),
                        ),
                        None => _mm256_loadu_pd(src[$l].add($c)),
                    }
                };
            }
            // Block (rows 4·rb .. 4·rb + 4, columns 4·cb ..): output vectors j = 4·cb + i,
            // lanes 4·rb .. 4·rb + 4.
            for rb in 0..2 {
                for cb in 0..2 {
                    let (a, b) = (load!(4 * rb, 4 * cb), load!(4 * rb + 1, 4 * cb));
                    let (c, d) = (load!(4 * rb + 2, 4 * cb), load!(4 * rb + 3, 4 * cb));
                    let (t0, t1) = (_mm256_unpacklo_pd(a, b), _mm256_unpackhi_pd(a, b));
                    let (t2, t3) = (_mm256_unpacklo_pd(c, d), _mm256_unpackhi_pd(c, d));
                    let cols = [
                        _mm256_permute2f128_pd(t0, t2, 0x20),
                        _mm256_permute2f128_pd(t1, t3, 0x20),
                        _mm256_permute2f128_pd(t0, t2, 0x31),
                        _mm256_permute2f128_pd(t1, t3, 0x31),
                    ];
                    for (i, v) in cols.into_iter().enumerate() {
                        _mm256_storeu_pd(dst.add((4 * cb + i) * LANES + 4 * rb), v);
                    }
                }
            }
        }
    }
}

/// Most masks one row pass sums for this vector width: the accumulators, the product and a
/// loaded row must fit the register file (16 for AVX-512, the cap; 6 for AVX2; 2 without).
fn group_size(isa: crate::isa::Isa) -> usize {
    fn fit<S: Simd>() -> usize {
        (S::FILE / S::REGS).saturating_sub(2).clamp(1, MAX_GROUP)
    }
    match isa {
        #[cfg(target_arch = "x86_64")]
        crate::isa::Isa::Avx512 => fit::<x86::Avx512>(),
        #[cfg(target_arch = "x86_64")]
        crate::isa::Isa::Avx2 => fit::<x86::Avx2>(),
        _ => fit::<Portable>(),
    }
}

/// Σ_j u·v·q_k (v = None: Σ_j u·q_k) over `m` lane vectors, added into the lane accumulators
/// `acc[k]`. With few masks two vectors go per step, so enough FMA chains are in flight.
#[inline(always)]
unsafe fn sums<S: Simd, const N: usize>(
    u: *const f64,
    v: Option<*const f64>,
    q: [*const f64; N],
    m: usize,
    acc: [*mut f64; N],
) {
    // A macro, not a closure: a closure does not inherit the caller's target features (and
    // was left out of line for AVX2, turning every intrinsic into a call).
    macro_rules! prod {
        ($o:expr) => {
            match v {
                Some(v) => S::mul(S::load(u.add($o)), S::load(v.add($o))),
                None => S::load(u.add($o)),
            }
        };
    }
    let mut a0 = [S::zero(); N];
    let mut j = 0;
    if 2 * (N + 2) * S::REGS <= S::FILE {
        let mut a1 = [S::zero(); N];
        while j + 2 <= m {
            let (o0, o1) = (j * LANES, (j + 1) * LANES);
            let (p0, p1) = (prod!(o0), prod!(o1));
            for k in 0..N {
                a0[k] = S::fma(p0, S::load(q[k].add(o0)), a0[k]);
                a1[k] = S::fma(p1, S::load(q[k].add(o1)), a1[k]);
            }
            j += 2;
        }
        for k in 0..N {
            a0[k] = S::add(a0[k], a1[k]);
        }
    }
    while j < m {
        let o = j * LANES;
        let p = prod!(o);
        for k in 0..N {
            a0[k] = S::fma(p, S::load(q[k].add(o)), a0[k]);
        }
        j += 1;
    }
    for k in 0..N {
        S::store(acc[k], S::add(S::load(acc[k]), a0[k]));
    }
}

/// Σ_j u·v_k·q_k over `m` lane vectors, each k with its own rows, into `acc[k]`.
#[inline(always)]
unsafe fn pair_sums<S: Simd, const N: usize>(
    u: *const f64,
    v: [*const f64; N],
    q: [*const f64; N],
    m: usize,
    acc: [*mut f64; N],
) {
    let mut a = [S::zero(); N];
    for j in 0..m {
        let o = j * LANES;
        let uj = S::load(u.add(o));
        for k in 0..N {
            a[k] = S::fma(S::mul(uj, S::load(v[k].add(o))), S::load(q[k].add(o)), a[k]);
        }
    }
    for k in 0..N {
        S::store(acc[k], S::add(S::load(acc[k]), a[k]));
    }
}

/// Σ_j u over `m` lane vectors into `acc` (order 0), four chains so additions overlap.
#[inline(always)]
unsafe fn sum0<S: Simd>(u: *const f64, m: usize, acc: *mut f64) {
    let mut a = [S::zero(); 4];
    let mut j = 0;
    while j + 4 <= m {
        for (k, a) in a.iter_mut().enumerate() {
            *a = S::add(*a, S::load(u.add((j + k) * LANES)));
        }
        j += 4;
    }
    while j < m {
        a[0] = S::add(a[0], S::load(u.add(j * LANES)));
        j += 1;
    }
    let total = S::add(S::add(a[0], a[1]), S::add(a[2], a[3]));
    S::store(acc, S::add(S::load(acc), total));
}

/// The masks [`window3`] sums, in the order of its accumulators (the SPEC's 3x3 table).
const WINDOW3: [&[Disp]; 35] = [
    &[],
    &[(-1, -1)],
    &[(-1, 0)],
    &[(-1, 1)],
    &[(0, -1)],
    &[(0, 0)],
    &[(-1, -1), (-1, -1)],
    &[(-1, -1), (-1, 0)],
    &[(-1, -1), (-1, 1)],
    &[(-1, -1), (0, -1)],
    &[(-1, -1), (0, 0)],
    &[(-1, -1), (0, 1)],
    &[(-1, -1), (1, -1)],
    &[(-1, -1), (1, 0)],
    &[(-1, -1), (1, 1)],
    &[(-1, 0), (-1, 0)],
    &[(-1, 0), (-1, 1)],
    &[(-1, 0), (0, -1)],
    &[(-1, 0), (0, 0)],
    &[(-1, 0), (1, -1)],
    &[(-1, 0), (1, 0)],
    &[(-1, 0), (1, 1)],
    &[(-1, 1), (-1, 1)],
    &[(-1, 1), (0, -1)],
    &[(-1, 1), (0, 0)],
    &[(-1, 1), (1, -1)],
    &[(-1, 1), (1, 0)],
    &[(-1, 1), (1, 1)],
    &[(0, -1), (0, -1)],
    &[(0, -1), (0, 0)],
    &[(0, -1), (0, 1)],
    &[(0, -1), (1, 1)],
    &[(0, 0), (0, 0)],
    &[(0, 1), (1, -1)],
    &[(1, -1), (1, 1)],
];

/// Where each [`WINDOW3`] mask sits in `masks`, when `masks` is exactly that set (in any order),
/// the window radius is 1 and the kernel is AVX-512 (32 registers: the others would spill).
fn window3_outputs(masks: &[Mask], radius: usize, isa: crate::isa::Isa) -> Option<[usize; 35]> {
    if radius != 1 || masks.len() != WINDOW3.len() || isa != crate::isa::Isa::Avx512 {
        return None;
    }
    let mut out = [0; 35];
    for (o, want) in out.iter_mut().zip(WINDOW3) {
        *o = masks.iter().position(|m| m.disps == *want)?;
    }
    let mut seen = out;
    seen.sort_unstable();
    seen.windows(2).all(|w| w[0] != w[1]).then_some(out)
}

/// The full 3x3 table of one reference row in three passes, each keeping a sliding window of
/// the 3x3 neighbourhood in registers: a step loads one new vector per window row (and u),
/// where the groups load one vector per mask. `rows[dy + 1]` is the interleaved row dy at the
/// vector of column −1 (so dx is vector j + 1 + dx); u is the window's centre for vectors
/// j < `tail` and is read from `u` (the reference row with positions past the row zeroed) from
/// there on; `out[k]` is the accumulator of [`WINDOW3`]`[k]`.
#[inline(always)]
unsafe fn window3<S: Simd>(
    rows: [*const f64; 3],
    u: *const f64,
    tail: usize,
    m: usize,
    out: &[usize; 35],
    acc: *mut f64,
) {
    // Window vectors: n = row −1, c = row 0, s = row +1; suffix 0, 1, 2 = dx −1, 0, +1.
    macro_rules! window {
        ($( $row:ident = $src:expr ),*;
         |$j:ident, $u:ident, $($w:ident),*| centre $c:ident $body:block) => {{
            $( let mut $row = [S::load($src), S::load($src.add(LANES)), S::zero()]; )*
            for $j in 0..m {
                let o = ($j + 2) * LANES;
                $( $row[2] = S::load($src.add(o)); )*
                let [$($w),*] = [$($row),*];
                let $u = if $j < tail { $c[1] } else { S::load(u.add($j * LANES)) };
                $body
                $( $row = [$row[1], $row[2], $row[2]]; )*
            }
        }};
    }
    macro_rules! flush {
        ($a:expr, $first:expr) => {
            for (k, a) in $a.iter().enumerate() {
                let p = acc.add(out[$first + k] * LANES);
                S::store(p, S::add(S::load(p), *a));
            }
        };
    }
    let [rn, rc, rs] = rows;
    // Pass 1: order 0, order 1, and the nine masks with a_1 = (−1, −1).
    let mut a = [S::zero(); 15];
    window!(wn = rn, wc = rc, ws = rs; |j, u, n, c, s| centre c {
        a[0] = S::add(a[0], u);
        a[1] = S::fma(u, n[0], a[1]);
        a[2] = S::fma(u, n[1], a[2]);
        a[3] = S::fma(u, n[2], a[3]);
        a[4] = S::fma(u, c[0], a[4]);
        a[5] = S::fma(u, c[1], a[5]);
        let p = S::mul(u, n[0]);
        let seconds = [n[0], n[1], n[2], c[0], c[1], c[2], s[0], s[1], s[2]];
        for (k, w) in seconds.into_iter().enumerate() {
            a[6 + k] = S::fma(p, w, a[6 + k]);
        }
    });
    flush!(a, 0);
    // Pass 2: a_1 = (−1, 0) and (−1, 1).
    let mut a = [S::zero(); 13];
    window!(wn = rn, wc = rc, ws = rs; |j, u, n, c, s| centre c {
        let p = S::mul(u, n[1]);
        for (k, w) in [n[1], n[2], c[0], c[1], s[0], s[1], s[2]].into_iter().enumerate() {
            a[k] = S::fma(p, w, a[k]);
        }
        let p = S::mul(u, n[2]);
        for (k, w) in [n[2], c[0], c[1], s[0], s[1], s[2]].into_iter().enumerate() {
            a[7 + k] = S::fma(p, w, a[7 + k]);
        }
    });
    flush!(a, 15);
    // Pass 3: a_1 in row 0 or below (row −1 is not read).
    let mut a = [S::zero(); 7];
    window!(wc = rc, ws = rs; |j, u, c, s| centre c {
        let p = S::mul(u, c[0]);
        for (k, w) in [c[0], c[1], c[2], s[2]].into_iter().enumerate() {
            a[k] = S::fma(p, w, a[k]);
        }
        a[4] = S::fma(S::mul(u, c[1]), c[1], a[4]);
        a[5] = S::fma(S::mul(u, c[2]), s[0], a[5]);
        a[6] = S::fma(S::mul(u, s[0]), s[2], a[6]);
    });
    flush!(a, 28);
}

/// Offset of the first 64-byte aligned element of `v`.
fn align64(v: &[f64]) -> usize {
    v.as_ptr().align_offset(64).min(LANES)
}

/// Vectors per interleaved ring row: the m + 2r the kernels read, rounded up to whole 8x8
/// blocks so that every row is transposed by blocks (the vectors past m + 2r are never read).
fn ring_cols(m: usize, r: usize) -> usize {
    (m + 2 * r).next_multiple_of(LANES)
}

/// Copies columns of band row `row` into the interleaved layout: lane l of vector j holds
/// x = x0 + l·m + j − r, so every displacement dx is the aligned vector j + dx. Columns past
/// x0 + nx + r (only reachable from reference points that do not exist) are zero. `dst` holds
/// [`ring_cols`] vectors; `pad` (2 · 8 · ring_cols values) takes zero-padded copies of the
/// lanes that reach past x0 + nx + r, so every block is a whole 8x8 transpose.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn interleave<S: Simd>(
    row: &[f64],
    minus: Option<&[f64]>,
    x0: usize,
    nx: usize,
    r: usize,
    m: usize,
    dst: &mut [f64],
    pad: &mut [f64],
) {
    let cols = ring_cols(m, r);
    assert!(dst.len() >= cols * LANES && pad.len() >= 2 * LANES * cols);
    assert!(minus.is_none_or(|b| b.len() == row.len()));
    let end = x0 + nx + r;
    assert!(end <= row.len() && x0 >= r);
    let (pad_row, pad_minus) = pad.split_at_mut(LANES * cols);
    let mut src = [row.as_ptr(); LANES];
    let mut sub = [row.as_ptr(); LANES];
    for l in 0..LANES {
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
        dr[a..].fill(0.0);
        src[l] = dr.as_ptr();
        if let Some(b) = minus {
            let dm = &mut pad_minus[l * cols..(l + 1) * cols];
            if a > 0 {
                dm[..a].copy_from_slice(&b[s..end]);
            }
            dm[a..].fill(0.0);
            sub[l] = dm.as_ptr();
        }
    }
    for j0 in (0..cols).step_by(LANES) {
        let minus = minus.map(|_| sub.map(|p| p.add(j0)));
        S::transpose8(
            src.map(|p| p.add(j0)),
            minus,
            dst.as_mut_ptr().add(j0 * LANES),
        );
    }
}

/// The sums of one reference row into the lane accumulators `acc` (`plan.len()` vectors, then
/// one for Σ b² when `squares`). `ring` holds the interleaved rows; `slot[dy + r]` is the
/// offset of the row dy below the reference row. `uref` is scratch for m vectors.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn reference_row<S: Simd>(
    plan: &MaskPlan,
    ring: &[f64],
    slot: &[usize],
    m: usize,
    nx: usize,
    uref: &mut [f64],
    acc: &mut [f64],
    squares: bool,
) {
    let r = plan.radius;
    let cols = m + 2 * r;
    assert!(slot.len() == 2 * r + 1 && slot.iter().all(|&s| s + cols * LANES <= ring.len()));
    assert!(uref.len() >= m * LANES && acc.len() >= (plan.len + squares as usize) * LANES);
    // The reference row, zero where lane l·m + j is past the row (only the last lanes have
    // such positions).
    // The window kernel reads u from the ring up to the first such vector, so only the
    // vectors from there on are copied for it.
    let tail = match (&plan.window3, squares) {
        (Some(_), false) => nx.saturating_sub((LANES - 1) * m).min(m),
        _ => 0,
    };
    let s = slot[r] + r * LANES;
    uref[tail * LANES..m * LANES].copy_from_slice(&ring[s + tail * LANES..s + m * LANES]);
    for l in 0..LANES {
        for j in nx.saturating_sub(l * m).min(m)..m {
            uref[j * LANES + l] = 0.0;
        }
    }
    let ring = ring.as_ptr();
    let up = uref.as_ptr();
    let accp = acc.as_mut_ptr();
    let at = |d: Disp| {
        let row = slot[(r as isize + d.0 as isize) as usize];
        ring.add(row + (r as isize + d.1 as isize) as usize * LANES)
    };
    if squares {
        sums::<S, 1>(up, None, [up], m, [accp.add(plan.len * LANES)]);
    }
    if let Some(out) = &plan.window3 {
        let rows = [at((-1, -1)), at((0, -1)), at((1, -1))];
        window3::<S>(rows, up, tail, m, out, accp);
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
            Group::Order0(i) => sum0::<S>(up, m, accp.add(i * LANES)),
            Group::Shared { first, seconds } => {
                let v = first.map(at);
                macro_rules! run {
                    ($n:literal) => {{
                        let q: [*const f64; $n] = std::array::from_fn(|k| at(seconds[k].1));
                        let o: [*mut f64; $n] =
                            std::array::from_fn(|k| accp.add(seconds[k].0 * LANES));
                        sums::<S, $n>(up, v, q, m, o)
                    }};
                }
                sizes!(seconds.len(), run)
            }
            Group::Pairs(pairs) => {
                macro_rules! run {
                    ($n:literal) => {{
                        let v: [*const f64; $n] = std::array::from_fn(|k| at(pairs[k].1));
                        let q: [*const f64; $n] = std::array::from_fn(|k| at(pairs[k].2));
                        let o: [*mut f64; $n] =
                            std::array::from_fn(|k| accp.add(pairs[k].0 * LANES));
                        pair_sums::<S, $n>(up, v, q, m, o)
                    }};
                }
                sizes!(pairs.len(), run)
            }
        }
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

/// The sums of one band fed a row at a time (the streamed engine): rows arrive top to bottom,
/// each is interleaved into a ring of 2r + 1 rows once, and every valid reference row
/// [r, h − r) x [r, w − r) is summed as soon as its window is complete.
#[derive(Clone, Debug)]
pub struct RowSums {
    width: usize,
    /// The window radius and mask count of the plan the buffer is laid out for.
    radius: usize,
    masks: usize,
    m: usize,
    /// Rows received so far, the band row of the first, and the reference rows to sum.
    rows: usize,
    first: usize,
    refs: std::ops::Range<usize>,
    squares: bool,
    /// Ring, reference row and accumulators, 64-byte aligned from `base`; the accumulators
    /// start at `acc_at`.
    buf: Vec<f64>,
    base: usize,
    acc_at: usize,
}

impl RowSums {
    /// Sums for rows `width` wide (at least 2r + 1), with Σ b² when `squares`.
    pub fn new(plan: &MaskPlan, width: usize, squares: bool) -> RowSums {
        let mut sums = RowSums {
            width: 0,
            radius: 0,
            masks: 0,
            m: 0,
            rows: 0,
            first: 0,
            refs: 0..usize::MAX,
            squares,
            buf: Vec::new(),
            base: 0,
            acc_at: 0,
        };
        sums.shape(plan, width, squares);
        sums
    }

    /// Lays the buffer out afresh for `plan` and rows `width` wide, as `new` would, growing it
    /// but never shrinking it (so one `RowSums` can serve bands of every size in turn).
    pub fn shape(&mut self, plan: &MaskPlan, width: usize, squares: bool) {
        let r = plan.radius;
        assert!(width > 2 * r, "band narrower than the window");
        let m = (width - 2 * r).div_ceil(LANES);
        // Ring rows, the reference row, the lanes' padding, then the accumulators.
        let acc = (2 * r + 1) * ring_cols(m, r) * LANES + m * LANES + 2 * LANES * ring_cols(m, r);
        let need = acc + (plan.len + 1) * LANES + LANES;
        if self.buf.len() < need {
            self.buf.resize(need, 0.0);
        }
        self.base = align64(&self.buf);
        self.acc_at = self.base + acc;
        (self.width, self.radius, self.masks, self.m) = (width, r, plan.len, m);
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
        self.buf[self.acc_at..self.acc_at + (self.masks + 1) * LANES].fill(0.0);
    }

    /// Adds band row `y` = `row` − `minus` (when given): rows arrive consecutively, from any
    /// first row. The difference is formed while the row is interleaved (no extra pass).
    pub fn push(&mut self, plan: &MaskPlan, y: usize, row: &[f64], minus: Option<&[f64]>) {
        assert_eq!(row.len(), self.width);
        assert!(minus.is_none_or(|b| b.len() == self.width));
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
                crate::isa::Isa::Avx512 => self.push_avx512(plan, row, minus),
                #[cfg(target_arch = "x86_64")]
                crate::isa::Isa::Avx2 => self.push_avx2(plan, row, minus),
                _ => self.push_impl::<Portable>(plan, row, minus),
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn push_avx512(&mut self, plan: &MaskPlan, row: &[f64], minus: Option<&[f64]>) {
        self.push_impl::<x86::Avx512>(plan, row, minus)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn push_avx2(&mut self, plan: &MaskPlan, row: &[f64], minus: Option<&[f64]>) {
        self.push_impl::<x86::Avx2>(plan, row, minus)
    }

    #[inline(always)]
    unsafe fn push_impl<S: Simd>(&mut self, plan: &MaskPlan, row: &[f64], minus: Option<&[f64]>) {
        let r = plan.radius;
        let (m, slots) = (self.m, 2 * r + 1);
        let cols = ring_cols(m, r);
        let ring_len = slots * cols * LANES;
        let nx = self.width - 2 * r;
        let (ring, rest) = self.buf[self.base..].split_at_mut(ring_len);
        let (uref, rest) = rest.split_at_mut(m * LANES);
        let (pad, acc) = rest.split_at_mut(2 * LANES * cols);
        let y = self.rows;
        let s = (y % slots) * cols * LANES;
        interleave::<S>(row, minus, r, nx, r, m, &mut ring[s..s + cols * LANES], pad);
        self.rows += 1;
        if y >= 2 * r && self.refs.contains(&(self.first + y - r)) {
            // Reference row y − r: its window is rows y − 2r ..= y.
            let mut offs = [0usize; 5];
            for (d, o) in offs[..slots].iter_mut().enumerate() {
                *o = ((y - 2 * r + d) % slots) * cols * LANES;
            }
            reference_row::<S>(plan, ring, &offs[..slots], m, nx, uref, acc, self.squares);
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
        let acc = &self.buf[self.acc_at..self.acc_at + n * LANES];
        for (o, a) in out.iter_mut().zip(acc.chunks_exact(LANES)) {
            *o += hsum(a.try_into().expect("LANES values"));
        }
    }
}
