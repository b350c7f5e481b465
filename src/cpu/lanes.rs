//! The lane-interleaved row layout of the streamed engine: a row of `w` columns is held as `m`
//! vectors of L = [`Real::LANES`] values (8 f64 or 16 f32), lane l of vector j holding column
//! l·m + j (Lm ≥ w; the columns from w on are finite filler). A shift by ±dx columns is then the aligned vector
//! j ± dx in every lane, so a blur's horizontal taps and a window's displacements are aligned
//! loads of whole vectors: no shuffles and no loads across cache lines, which bound the
//! row-major blur (its ±1 taps took a shuffle each and its ±2 taps were split loads).
//!
//! The price is at the lanes' ends: lane l's columns just left of its first vector are lane
//! l − 1's last ones, so a row that a kernel reads shifted carries *margins*, vectors −k and
//! m − 1 + k (k = 1, 2), copied from the neighbouring lanes ([`Lanes::fill_margins`]). Lane 0's
//! left margin and the columns w and w + 1 hold the reflect-101 values a blur needs at the
//! row's ends, so every blur output at a column below w has the bits of the row-major blur
//! (`pyramid::blur_output_row`): the same operations on the same values.
//!
//! Decimation keeps the layout: with m even, the even columns of a row are its even vectors
//! (column l·m + 2i is lane l of vector 2i, and column l·m/2 + i of the half-width row), so
//! E_{o+1} = H_o decimated is a copy of every other vector.

use crate::cpu::simd::{Real, Simd, MAX_LANES};
use std::marker::PhantomData;

/// Margin vectors a row keeps on each side: a blur's reach (a 5x5 window's too).
pub(crate) const MARGIN: usize = 2;

/// The layout of one row of `E` values: `w` columns in `m` vectors per lane (`E::LANES`
/// lanes, L below: 8 for f64, 16 for f32).
#[derive(Debug)]
pub(crate) struct Lanes<E> {
    pub w: usize,
    pub m: usize,
    e: PhantomData<fn() -> E>,
}

impl<E> Clone for Lanes<E> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<E> Copy for Lanes<E> {}

impl<E> PartialEq for Lanes<E> {
    fn eq(&self, other: &Self) -> bool {
        (self.w, self.m) == (other.w, other.m)
    }
}

impl<E: Real> Lanes<E> {
    /// The layout of `w` columns in `m` vectors: Lm ≥ w, and w ≥ 3 and m ≥ [`MARGIN`] so that
    /// every margin value is one reflection or one lane away.
    pub fn new(w: usize, m: usize) -> Lanes<E> {
        assert!(
            w >= 3 && m >= MARGIN && E::LANES * m >= w,
            "{w} columns in {m} vectors"
        );
        Lanes {
            w,
            m,
            e: PhantomData,
        }
    }

    /// Vectors per lane for the first of `octaves` octaves of a `w`-wide image, the next
    /// octave's being half: even at every octave that is decimated, and at least [`MARGIN`]
    /// at the last.
    pub fn first_octave(w: usize, octaves: usize) -> usize {
        let unit = 1 << (octaves.max(1) - 1);
        w.div_ceil(E::LANES)
            .max(MARGIN * unit)
            .next_multiple_of(unit)
    }

    /// The layout of the next octave (ceil(w / 2) columns, m / 2 vectors).
    pub fn half(self) -> Lanes<E> {
        debug_assert!(self.m.is_multiple_of(2));
        Lanes::new(self.w.div_ceil(2), self.m / 2)
    }

    /// Values per row (no margins).
    pub fn len(self) -> usize {
        E::LANES * self.m
    }

    /// Where column `c` (< Lm) is in a row.
    pub fn at(self, c: usize) -> usize {
        (c % self.m) * E::LANES + c / self.m
    }

    /// Fills the `k` (≤ [`MARGIN`]) margin vectors on each side of the row whose vector 0 is at
    /// `p`: first the columns w and w + 1 when they are inside the row (reflect-101: columns
    /// w − 2 and w − 3), then each lane's margins from its neighbours, lane 0's left ones with
    /// columns 1 and 2 and the last lane's right ones with the reflections of columns Lm and Lm + 1
    /// where they are w or w + 1 (zero otherwise: those columns are filler).
    ///
    /// # Safety
    /// `p` must be valid for reads and writes from vector −k to vector m − 1 + k.
    #[inline(always)]
    pub unsafe fn fill_margins<S: Simd<E = E>>(self, p: *mut E, k: usize) {
        self.margins::<S>(p, k, false)
    }

    /// [`Self::fill_margins`] for a zero-padded row (`border = "zero"`): the columns −k .. 0
    /// and w .. w + k are zero instead of reflections.
    ///
    /// # Safety
    /// As [`Self::fill_margins`].
    #[inline(always)]
    pub unsafe fn fill_zero_margins<S: Simd<E = E>>(self, p: *mut E, k: usize) {
        self.margins::<S>(p, k, true)
    }

    #[inline(always)]
    unsafe fn margins<S: Simd<E = E>>(self, p: *mut E, k: usize, zero: bool) {
        let (w, m) = (self.w, self.m);
        debug_assert!(k <= MARGIN);
        for c in [w, w + 1] {
            if c < E::LANES * m {
                *p.add(self.at(c)) = if zero {
                    E::ZERO
                } else {
                    *p.add(self.at(2 * (w - 1) - c))
                };
            }
        }
        // Whole vectors, moved across lanes in registers: a load of part of a vector just
        // stored whole is not forwarded from the store and waits for it (~4% of the sums).
        for d in 1..=k {
            // Vector −d: lane l holds column l·m − d, lane l − 1's vector m − d.
            let v = S::load(p.add((m - d) * E::LANES));
            let fill = if zero { E::ZERO } else { *p.add(self.at(d)) };
            S::store(p.sub(d * E::LANES), S::up(v, fill));
            // Vector m − 1 + d: lane l holds column (l + 1)·m + d − 1, lane l + 1's vector d − 1.
            let c = E::LANES * m + d - 1;
            let fill = if c <= w + 1 && !zero {
                *p.add(self.at(2 * (w - 1) - c))
            } else {
                E::ZERO
            };
            let v = S::load(p.add((d - 1) * E::LANES));
            S::store(p.add((m - 1 + d) * E::LANES), S::down(v, fill));
        }
    }
}

/// A row buffer with margins: vector 0 on a 64-byte line, [`MARGIN`] vectors before it, and
/// room after the row for its margins and for whole L x L blocks (see [`blur_image_row`]).
#[derive(Clone, Debug)]
pub(crate) struct MarginRow<E> {
    data: Vec<E>,
}

impl<E: Real> MarginRow<E> {
    pub fn new(m: usize) -> MarginRow<E> {
        MarginRow {
            data: vec![E::ZERO; Self::len_for(m)],
        }
    }

    fn len_for(m: usize) -> usize {
        (MARGIN + m.next_multiple_of(E::LANES) + MARGIN + 1) * E::LANES
    }

    /// Vector 0 (the vectors −MARGIN .. m + MARGIN are in the buffer).
    pub fn origin(&mut self) -> *mut E {
        let a = crate::cpu::simd::align64(&self.data);
        // SAFETY: a + MARGIN·E::LANES is inside the buffer (its length is at least that + m).
        unsafe { self.data.as_mut_ptr().add(a + MARGIN * E::LANES) }
    }
}

/// Values of the row-major scratch row [`blur_image_row`] needs for `lanes`: the row, zero to
/// the end of the last lane and a block beyond (whole L x L blocks are read).
pub(crate) fn flat_len<E: Real>(lanes: Lanes<E>) -> usize {
    lanes.m.next_multiple_of(E::LANES) + (E::LANES - 1) * lanes.m
}

/// The binomial taps as vectors (the unnormalised 4 and 6, and 1/256).
#[inline(always)]
unsafe fn taps<E: Real, S: Simd<E = E>>() -> [S::V; 3] {
    [
        S::splat(E::of(4.0)),
        S::splat(E::of(6.0)),
        S::splat(E::of(1.0 / 256.0)),
    ]
}

/// `pyramid::tap5` on vectors: 6c + (4(b + d) + (a + e)).
#[inline(always)]
unsafe fn tap5<E: Real, S: Simd<E = E>>(
    k: &[S::V; 3],
    a: S::V,
    b: S::V,
    c: S::V,
    d: S::V,
    e: S::V,
) -> S::V {
    S::fused(c, k[1], S::fused(S::add(b, d), k[0], S::add(a, e)))
}

/// The horizontal pass of a blur: `out` (m vectors) = B ∗ the vertical pass `t` (vector 0 at
/// `t`, margins filled), the five taps kept in registers as the window slides.
#[inline(always)]
unsafe fn horizontal<E: Real, S: Simd<E = E>>(t: *const E, out: *mut E, m: usize) {
    let k = taps::<E, S>();
    let at = |j: isize| t.offset(j * E::LANES as isize);
    let (mut a, mut b, mut c, mut d) = (
        S::load(at(-2)),
        S::load(at(-1)),
        S::load(at(0)),
        S::load(at(1)),
    );
    for j in 0..m {
        let e = S::load(at(j as isize + 2));
        S::store(
            out.add(j * E::LANES),
            S::mul(tap5::<E, S>(&k, a, b, c, d, e), k[2]),
        );
        (a, b, c, d) = (b, c, d, e);
    }
}

/// One output row of a blur whose input rows y − 2 ..= y + 2 (`rows`, vector 0 of each,
/// border rows already reflected) are in `lanes`: the vertical pass into `t` (a
/// [`MarginRow`]'s origin), its margins, then the horizontal pass into `out`.
#[inline(always)]
unsafe fn blur_row<E: Real, S: Simd<E = E>>(
    lanes: Lanes<E>,
    rows: [*const E; 5],
    t: *mut E,
    out: *mut E,
) {
    let k = taps::<E, S>();
    for j in 0..lanes.m {
        // Indexed, not `rows.map(..)`: a closure does not inherit the caller's target features,
        // and left out of line it turned every load into a call (half the AVX2 frame time).
        let o = j * E::LANES;
        let v = [
            S::load(rows[0].add(o)),
            S::load(rows[1].add(o)),
            S::load(rows[2].add(o)),
            S::load(rows[3].add(o)),
            S::load(rows[4].add(o)),
        ];
        S::store(
            t.add(j * E::LANES),
            tap5::<E, S>(&k, v[0], v[1], v[2], v[3], v[4]),
        );
    }
    lanes.fill_margins::<S>(t, MARGIN);
    horizontal::<E, S>(t, out, lanes.m);
}

/// The same for input rows in row-major order (the image): the vertical pass row-major into
/// `flat` ([`flat_len`] values, zero from column w on: only the first w are written), then
/// L x L transposes into the layout.
#[inline(always)]
unsafe fn blur_image_row<E: Real, S: Simd<E = E>>(
    lanes: Lanes<E>,
    rows: [&[E]; 5],
    flat: &mut [E],
    t: *mut E,
    out: *mut E,
) {
    let (w, m) = (lanes.w, lanes.m);
    assert!(flat.len() >= flat_len(lanes) && rows.iter().all(|r| r.len() == w));
    // Inlined here, so compiled for S's features (`mul_add` an FMA instruction).
    crate::cpu::pyramid::blur_column::<E>(rows, &mut flat[..w]);
    into_lanes::<E, S>(flat.as_ptr(), m, t);
    lanes.fill_margins::<S>(t, MARGIN);
    horizontal::<E, S>(t, out, m);
}

/// A row-major row at `f` (whole L x L blocks of every lane readable, [`flat_len`]) into the
/// layout of m vectors per lane at `t` (whole blocks written): L x L transposes.
#[inline(always)]
unsafe fn into_lanes<E: Real, S: Simd<E = E>>(f: *const E, m: usize, t: *mut E) {
    for j0 in (0..m).step_by(E::LANES) {
        let src = std::array::from_fn(|l| f.add(l.min(E::LANES - 1) * m + j0));
        S::transpose(&src, None, t.add(j0 * E::LANES));
    }
}

/// Calls `$body` with `S` the kernel type of the ISA in use for the element type `E` (the
/// body is a function generic over both, instantiated per ISA inside a `#[target_feature]`
/// function, so its intrinsics and `mul_add` compile for that ISA).
macro_rules! with_simd {
    (unsafe fn $name:ident($($arg:ident : $ty:ty),*) { S => $body:expr }) => {{
        #[inline(always)]
        unsafe fn body<E: Real, S: Simd<E = E>>($($arg: $ty),*) {
            $body
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn avx512<E: Real>($($arg: $ty),*) {
            body::<E, <E as Real>::Avx512>($($arg),*)
        }
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2<E: Real>($($arg: $ty),*) {
            body::<E, <E as Real>::Avx2>($($arg),*)
        }
        #[cfg(target_arch = "aarch64")]
        unsafe fn neon<E: Real>($($arg: $ty),*) {
            body::<E, <E as Real>::Neon>($($arg),*)
        }
        unsafe fn baseline<E: Real>($($arg: $ty),*) {
            body::<E, <E as Real>::Portable>($($arg),*)
        }
        match crate::cpu::isa::isa() {
            #[cfg(target_arch = "aarch64")]
            crate::cpu::isa::Isa::Neon => neon::<E>($($arg),*),
            #[cfg(target_arch = "x86_64")]
            crate::cpu::isa::Isa::Avx512 => avx512::<E>($($arg),*),
            #[cfg(target_arch = "x86_64")]
            crate::cpu::isa::Isa::Avx2 => avx2::<E>($($arg),*),
            _ => baseline::<E>($($arg),*),
        }
    }};
}

/// B ∗ five rows in `lanes` into `out` (`lanes.len()` values), with `t` a [`MarginRow`] of
/// `lanes.m` vectors for the vertical pass.
///
/// # Safety
/// Each of `rows` must hold `lanes.len()` values from its pointer, and `out` as many.
pub(crate) unsafe fn blur<E: Real>(
    lanes: Lanes<E>,
    rows: [*const E; 5],
    t: &mut MarginRow<E>,
    out: *mut E,
) {
    assert!(t.data.len() >= MarginRow::<E>::len_for(lanes.m));
    let t = t.origin();
    with_simd!(unsafe fn go(lanes: Lanes<E>, rows: [*const E; 5], t: *mut E, out: *mut E) {
        S => blur_row::<E, S>(lanes, rows, t, out)
    })
}

/// B ∗ five row-major rows (`lanes.w` values each) into `out` in `lanes`.
pub(crate) fn blur_image<E: Real>(
    lanes: Lanes<E>,
    rows: [&[E]; 5],
    flat: &mut [E],
    t: &mut MarginRow<E>,
    out: &mut [E],
) {
    assert!(t.data.len() >= MarginRow::<E>::len_for(lanes.m) && out.len() >= lanes.len());
    let (t, o) = (t.origin(), out.as_mut_ptr());
    // SAFETY: the kernels only use features isa() found; the buffers' sizes are asserted.
    unsafe {
        with_simd!(unsafe fn go(lanes: Lanes<E>, rows: [&[E]; 5], flat: &mut [E], t: *mut E, o: *mut E) {
            S => blur_image_row::<E, S>(lanes, rows, flat, t, o)
        })
    }
}

/// Σ over the columns `cols` (below w) of `row` − `minus` (or `row`), rows in `lanes`: four
/// vector partial sums over the vectors whose lanes all hold columns in `cols`, then the
/// lanes, then the rest one value at a time (a fixed order, whatever the thread count).
pub(crate) fn row_sum<E: Real>(
    lanes: Lanes<E>,
    row: &[E],
    minus: Option<&[E]>,
    cols: std::ops::Range<usize>,
) -> f64 {
    let n = lanes.len();
    assert!(row.len() >= n && minus.is_none_or(|b| b.len() >= n));
    let (w, m) = (lanes.w, lanes.m);
    assert!(cols.end <= w);
    // Vectors `start .. full` hold a column of `cols` in every lane (lane 0's first is
    // cols.start, the last lane's last cols.end − 1).
    let start = cols.start.min(m);
    let full = cols
        .end
        .saturating_sub((E::LANES - 1) * m)
        .min(m)
        .max(start);
    let mut vectors = [E::ZERO; MAX_LANES];
    let (r, b, v) = (
        row.as_ptr(),
        minus.map(|b| b.as_ptr()),
        vectors.as_mut_ptr(),
    );
    // SAFETY: `full` ≤ m vectors of both rows (asserted); the kernels only use features
    // isa() found.
    unsafe {
        with_simd!(unsafe fn go(r: *const E, b: Option<*const E>, start: usize, full: usize, v: *mut E) {
            S => {
                let mut acc = [S::zero(); 4];
                let minus_one = S::splat(E::of(-1.0));
                for j in start..full {
                    let x = S::load(r.add(j * E::LANES));
                    // a − b as a + (−1)·b: rounded once, so the bits of a − b.
                    let x = match b {
                        Some(b) => S::fma(S::load(b.add(j * E::LANES)), minus_one, x),
                        None => x,
                    };
                    acc[j % 4] = S::add(acc[j % 4], x);
                }
                S::store(v, S::add(S::add(acc[0], acc[1]), S::add(acc[2], acc[3])));
            }
        })
    }
    // In f64: a row of f32 values is summed in f32 per lane only.
    let mut total: f64 = vectors[..E::LANES].iter().map(|v| v.get()).sum();
    for l in 0..E::LANES {
        // Lane l's columns of `cols` outside the vectors summed: before `start`, from `full`.
        let lo = cols.start.saturating_sub(l * m).min(m);
        let hi = cols.end.saturating_sub(l * m).min(m);
        for j in (lo..start.min(hi)).chain(full.max(lo)..hi) {
            let i = j * E::LANES + l;
            total += match minus {
                Some(b) => row[i] - b[i],
                None => row[i],
            }
            .get();
        }
    }
    total
}

/// `dst` (m / 2 vectors) = the even columns of `src` (m vectors): its even vectors.
pub(crate) fn decimate<E: Real>(src: &[E], dst: &mut [E]) {
    assert!(dst.len().is_multiple_of(E::LANES) && src.len() >= 2 * dst.len());
    let (n, s, d) = (dst.len() / E::LANES, src.as_ptr(), dst.as_mut_ptr());
    // SAFETY: n vectors of `dst` and 2n of `src` (asserted); the kernels only use features
    // isa() found (whole vectors: a plain copy is compiled for SSE2, ~1.4% of a frame).
    unsafe {
        with_simd!(unsafe fn go(n: usize, s: *const E, d: *mut E) {
            S => {
                for i in 0..n {
                    S::store(d.add(i * E::LANES), S::load(s.add(2 * i * E::LANES)));
                }
            }
        })
    }
}

/// One row of OpenCV's `pyrUp` expansion (SPEC §2.1), in lanes: `out` (in `full`, m even) =
/// the horizontal expansion of the even columns of `row` (a row in `full`: the even vectors are
/// the pyramid's next level in `full.half()`), unscaled as `pyramid::expand_line`: column 2i is
/// `s[i−1] + 6 s[i] + s[i+1]`, column 2i + 1 is `4 (s[i] + s[i+1])`, with `s[−1] = s[1]`
/// (reflect-101) and `s[n] = s[n−1]` (the last sample repeated). `t` (a [`MarginRow`] of at
/// least `full.m` vectors) holds the half row and its margins.
pub(crate) fn expand_row<E: Real>(full: Lanes<E>, row: &[E], t: &mut MarginRow<E>, out: &mut [E]) {
    let half = full.half();
    let (n, mh) = (half.w, half.m);
    assert!(row.len() >= full.len() && out.len() >= full.len());
    assert!(t.data.len() >= MarginRow::<E>::len_for(full.m));
    let p = t.origin();
    // SAFETY: `t` holds vectors −MARGIN .. mh + MARGIN from `p` (len_for(full.m) ≥
    // len_for(mh)); `row` has 2·mh vectors and `out` as many (asserted); the kernels only use
    // features isa() found.
    unsafe {
        decimate(row, std::slice::from_raw_parts_mut(p, mh * E::LANES));
        let col = |c: usize| *p.add(half.at(c));
        // The filler column n (when the row has one) is the repeated last sample.
        if n < E::LANES * mh {
            *p.add(half.at(n)) = col(n - 1);
        }
        for l in 0..E::LANES {
            // Vector −1 in lane l is column l·mh − 1; vector mh is column (l + 1)·mh.
            *p.sub(E::LANES).add(l) = match l {
                0 => col(if n > 1 { 1 } else { 0 }),
                _ => col(l * mh - 1),
            };
            let c = (l + 1) * mh;
            *p.add(mh * E::LANES + l) = match (c < E::LANES * mh, c == n) {
                (true, _) => col(c),
                (false, true) => col(n - 1),
                (false, false) => E::ZERO,
            };
        }
        let o = out.as_mut_ptr();
        with_simd!(unsafe fn go(p: *const E, mh: usize, o: *mut E) {
            S => {
                let (six, four) = (S::splat(E::of(6.0)), S::splat(E::of(4.0)));
                for i in 0..mh {
                    let prev = S::load(p.sub(E::LANES).add(i * E::LANES));
                    let s = S::load(p.add(i * E::LANES));
                    let next = S::load(p.add((i + 1) * E::LANES));
                    // (prev + 6 s) + next and 4 (s + next): expand_line's operations.
                    S::store(o.add(2 * i * E::LANES), S::add(S::add(prev, S::mul(six, s)), next));
                    S::store(o.add((2 * i + 1) * E::LANES), S::mul(four, S::add(s, next)));
                }
            }
        })
    }
}

/// One row of `pyrUp`'s vertical pass, in lanes: (prev + 6 cur + next) / 64 for an even output
/// row, 4 (cur + next) / 64 for an odd one (`pyramid::pyr_up`'s operations), rows of expanded
/// rows ([`expand_row`]).
pub(crate) fn up_row<E: Real>(
    lanes: Lanes<E>,
    prev: &[E],
    cur: &[E],
    next: &[E],
    even: bool,
    out: &mut [E],
) {
    let n = lanes.len();
    assert!(prev.len() >= n && cur.len() >= n && next.len() >= n && out.len() >= n);
    let (a, b, c, o) = (prev.as_ptr(), cur.as_ptr(), next.as_ptr(), out.as_mut_ptr());
    // SAFETY: n values of each row (asserted); the kernels only use features isa() found.
    unsafe {
        with_simd!(unsafe fn go(a: *const E, b: *const E, c: *const E, even: bool, n: usize, o: *mut E) {
            S => {
                let (six, four) = (S::splat(E::of(6.0)), S::splat(E::of(4.0)));
                let scale = S::splat(E::of(1.0 / 64.0));
                for j in (0..n).step_by(E::LANES) {
                    let (cur, next) = (S::load(b.add(j)), S::load(c.add(j)));
                    let v = match even {
                        true => S::add(S::add(S::load(a.add(j)), S::mul(six, cur)), next),
                        false => S::mul(four, S::add(cur, next)),
                    };
                    S::store(o.add(j), S::mul(v, scale));
                }
            }
        })
    }
}

/// Values of the scratch row [`decimate_row_major`] needs for `lanes`.
pub(crate) fn half_len<E: Real>(lanes: Lanes<E>) -> usize {
    E::LANES * (lanes.m / 2).next_multiple_of(E::LANES)
}

/// Decimation into a row-major row: `dst[(x0 + c) / 2]` = column c of `row` (in `lanes`, m
/// even), for the even columns c of `own` (x0 and own.start even). The even vectors are the
/// even columns in half-width lanes ([`decimate`]); L x L transposes of them give the half row
/// row-major in `half` ([`half_len`] values), whose columns of `own` are then copied.
pub(crate) fn decimate_row_major<E: Real>(
    lanes: Lanes<E>,
    row: &[E],
    own: std::ops::Range<usize>,
    x0: usize,
    half: &mut [E],
    dst: &mut [E],
) {
    let (m, n) = (lanes.m, lanes.m / 2);
    assert!(m.is_multiple_of(2) && x0.is_multiple_of(2) && own.start.is_multiple_of(2));
    assert!(row.len() >= lanes.len() && own.end <= lanes.w && half.len() >= half_len(lanes));
    let (lo, hi) = (own.start / 2, own.end.div_ceil(2));
    assert!(x0 / 2 + hi <= dst.len());
    let (r, hp) = (row.as_ptr(), half.as_mut_ptr());
    // SAFETY: the vectors read are even vectors below m (clamped), the blocks written are
    // inside `half` (half_len: n rounded up to whole blocks, per lane), and the kernels only
    // use features isa() found.
    unsafe {
        with_simd!(unsafe fn go(r: *const E, n: usize, hp: *mut E) {
            S => {
                let mut block = [E::ZERO; MAX_LANES * MAX_LANES];
                for j0 in (0..n).step_by(E::LANES) {
                    // Vector j0 + k of the half row (even vector 2(j0 + k) of the row) holds
                    // column l·n + j0 + k in lane l: transposed, lane l's L columns.
                    let src = std::array::from_fn(|k| r.add(2 * (j0 + k).min(n - 1) * E::LANES));
                    S::transpose(&src, None, block.as_mut_ptr());
                    let k = (n - j0).min(E::LANES);
                    for l in 0..E::LANES {
                        std::ptr::copy_nonoverlapping(block.as_ptr().add(l * E::LANES), hp.add(l * n + j0), k);
                    }
                }
            }
        })
    }
    dst[x0 / 2 + lo..x0 / 2 + hi].copy_from_slice(&half[lo..hi]);
}

/// A row-major row (`lanes.w` values) into `out` (`lanes.len()` values) in `lanes`: copied
/// into `flat` ([`flat_len`] values, zero from column w on), then L x L transposes into `t` (whole
/// blocks) and the row into `out`.
pub(crate) fn copy_image_row<E: Real>(
    lanes: Lanes<E>,
    row: &[E],
    flat: &mut [E],
    t: &mut MarginRow<E>,
    out: &mut [E],
) {
    let (w, m) = (lanes.w, lanes.m);
    assert!(row.len() == w && flat.len() >= flat_len(lanes) && out.len() >= lanes.len());
    assert!(t.data.len() >= MarginRow::<E>::len_for(m));
    flat[..w].copy_from_slice(row);
    let (f, tp) = (flat.as_ptr(), t.origin());
    // SAFETY: `flat` holds whole blocks of every lane (flat_len), `t` whole blocks of m
    // vectors; the kernels only use features isa() found.
    unsafe {
        with_simd!(unsafe fn go(f: *const E, m: usize, tp: *mut E) {
            S => into_lanes::<E, S>(f, m, tp)
        });
        out[..lanes.len()].copy_from_slice(std::slice::from_raw_parts(tp, lanes.len()));
    }
}

/// `row` (`lanes.len()` values) in row-major order: the columns below w.
#[cfg(test)]
pub(crate) fn to_row_major<E: Real>(lanes: Lanes<E>, row: &[E]) -> Vec<E> {
    (0..lanes.w).map(|c| row[lanes.at(c)]).collect()
}

/// A row-major row in `lanes` (filler zero).
#[cfg(test)]
pub(crate) fn from_row_major<E: Real>(lanes: Lanes<E>, row: &[E]) -> Vec<E> {
    assert_eq!(row.len(), lanes.w);
    let mut out = vec![E::ZERO; lanes.len()];
    for (c, v) in row.iter().enumerate() {
        out[lanes.at(c)] = *v;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cpu::pyramid::{blur_output_row, reflect101};
    use crate::cpu::simd::LANES;

    type Lanes = super::Lanes<f64>;
    type MarginRow = super::MarginRow<f64>;

    fn noise(n: usize, seed: u64) -> Vec<f64> {
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                (s >> 11) as f64 / (1u64 << 53) as f64 - 0.3
            })
            .collect()
    }

    /// Widths at lane boundaries and not, 8m = w and 8m > w, the smallest m and w, and
    /// column strips' shapes: m not a multiple of 8 with the last lane short (the copy's
    /// blocks read the row in place, then the scratch; write the row, then the tail).
    const SHAPES: [(usize, usize); 11] = [
        (650, 82),
        (1000, 126),
        (3, 2),
        (5, 2),
        (16, 2),
        (17, 4),
        (40, 5),
        (41, 8),
        (64, 8),
        (100, 16),
        (640, 80),
    ];

    /// Both blurs give the row-major blur's bits at every column, and the margins hold the
    /// values a shifted read expects (the neighbouring lane's column, or its reflection).
    #[test]
    fn blurs_in_lanes_equal_the_row_major_blur() {
        for (i, &(w, m)) in SHAPES.iter().enumerate() {
            let lanes = Lanes::new(w, m);
            let rows: Vec<Vec<f64>> = (0..5).map(|k| noise(w, 10 * i as u64 + k)).collect();
            let rm: [&[f64]; 5] = std::array::from_fn(|k| &rows[k][..]);
            let mut tmp = vec![0.0; w + 64];
            let mut want = vec![0.0; w];
            blur_output_row(rm, &mut tmp[..w], &mut want);

            let il: Vec<Vec<f64>> = rows.iter().map(|r| from_row_major(lanes, r)).collect();
            let mut t = MarginRow::new(m);
            let mut got = vec![f64::NAN; lanes.len()];
            unsafe {
                blur(
                    lanes,
                    std::array::from_fn(|k| il[k].as_ptr()),
                    &mut t,
                    got.as_mut_ptr(),
                )
            };
            let got_rm = to_row_major(lanes, &got);
            assert!(
                got_rm
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{w} columns in {m} vectors: {got_rm:?} vs {want:?}"
            );
            assert!(got.iter().all(|v| v.is_finite()));

            let mut flat = vec![0.0; flat_len(lanes)];
            let mut got2 = vec![f64::NAN; lanes.len()];
            blur_image(lanes, rm, &mut flat, &mut t, &mut got2);
            assert_eq!(to_row_major(lanes, &got2), got_rm, "{w} in {m}, image rows");

            // The margins of the last vertical pass: every shifted column a blur reads.
            let p = t.origin();
            let mut vertical = vec![0.0; w];
            crate::cpu::pyramid::blur_column(rm, &mut vertical);
            // Reflect-101 at both ends (one reflection: only columns −2 ..= w + 1 are read).
            let col = |c: isize| {
                let c = if c < w as isize {
                    reflect101(c, w)
                } else {
                    2 * (w - 1) - c as usize
                };
                vertical[c]
            };
            for l in 0..LANES {
                for j in -(MARGIN as isize)..(m + MARGIN) as isize {
                    let c = (l * m) as isize + j;
                    if c >= w as isize + 2 {
                        continue;
                    }
                    let v = unsafe { *p.offset(j * LANES as isize + l as isize) };
                    assert_eq!(
                        v.to_bits(),
                        col(c).to_bits(),
                        "{w} in {m}: lane {l} vector {j}"
                    );
                }
            }
        }
    }

    #[test]
    fn decimation_takes_the_even_columns() {
        for &(w, m) in &SHAPES {
            if m % 2 == 1 || m < 2 * MARGIN || w < 5 {
                continue;
            }
            let lanes = Lanes::new(w, m);
            let row = noise(w, w as u64);
            let mut half = vec![f64::NAN; lanes.len() / 2];
            decimate(&from_row_major(lanes, &row), &mut half);
            let want: Vec<f64> = row.iter().step_by(2).copied().collect();
            assert_eq!(to_row_major(lanes.half(), &half), want, "{w} in {m}");
        }
    }

    /// A column strip's pieces: the row-major copy into lanes, the decimation back into a
    /// row-major row (only the owned columns written) and the column-ranged row sum.
    #[test]
    fn strips_copy_decimate_and_sum_their_columns() {
        for &(w, m) in &SHAPES {
            let lanes = Lanes::new(w, m);
            let row = noise(w, 7 * w as u64);
            let mut flat = vec![0.0; flat_len(lanes)];
            let mut t = MarginRow::new(m);
            let mut got = vec![f64::NAN; lanes.len()];
            copy_image_row(lanes, &row, &mut flat, &mut t, &mut got);
            assert_eq!(to_row_major(lanes, &got), row, "{w} in {m}");
            let minus = noise(lanes.len(), 3);
            for cols in [0..w, 1..w, 0..w - 1, w / 3..w / 2, 2..2, w - 1..w] {
                let want: f64 = cols
                    .clone()
                    .map(|c| got[lanes.at(c)] - minus[lanes.at(c)])
                    .sum();
                let sum = row_sum(lanes, &got, Some(&minus), cols.clone());
                assert!(
                    (sum - want).abs() <= 1e-13 * w as f64,
                    "{w} in {m} {cols:?}"
                );
            }
            if m % 2 == 1 {
                continue;
            }
            for (x0, own) in [
                (0, 0..w),
                (2, 2..w),
                (4, 2..w.max(3) - 1),
                (6, 0..(w / 2) & !1),
            ] {
                if own.start >= own.end || own.start % 2 == 1 {
                    continue;
                }
                let mut half = vec![0.0; half_len(lanes)];
                let n = (x0 + w).div_ceil(2);
                let mut dst = vec![f64::NAN; n];
                decimate_row_major(lanes, &got, own.clone(), x0, &mut half, &mut dst);
                for (i, v) in dst.iter().enumerate() {
                    match (2 * i).checked_sub(x0).filter(|c| own.contains(c)) {
                        Some(c) => assert_eq!(v.to_bits(), row[c].to_bits(), "{w} in {m} x0 {x0}"),
                        None => assert!(v.is_nan(), "{w} in {m} x0 {x0}: {i} written"),
                    }
                }
            }
        }
    }

    /// The transpose of the ISA in use.
    unsafe fn transpose_here<E: Real>(
        src: &[*const E; MAX_LANES],
        minus: Option<&[*const E; MAX_LANES]>,
        d: *mut E,
    ) {
        with_simd!(unsafe fn go(src: &[*const E; MAX_LANES], minus: Option<&[*const E; MAX_LANES]>, d: *mut E) {
            S => S::transpose(src, minus, d)
        })
    }

    /// `up` and `down` of the ISA in use on a vector at `v`, into `out` (two vectors).
    unsafe fn shifts_here<E: Real>(v: *const E, fill: E, out: *mut E) {
        with_simd!(unsafe fn go(v: *const E, fill: E, out: *mut E) {
            S => {
                S::store(out, S::up(S::load(v), fill));
                S::store(out.add(E::LANES), S::down(S::load(v), fill));
            }
        })
    }

    /// The lane shifts the margins are made of, the ISA's (in registers on AVX-512, AVX2 and
    /// NEON) against their definition, for both element types.
    #[test]
    fn the_lane_shifts_move_every_lane_by_one() {
        fn check<E: Real + std::fmt::Debug>(of: impl Fn(usize) -> E) {
            let n = E::LANES;
            let v: Vec<E> = (0..n).map(&of).collect();
            let fill = of(99);
            let mut got = vec![E::ZERO; 2 * n];
            unsafe { shifts_here(v.as_ptr(), fill, got.as_mut_ptr()) };
            let up: Vec<E> = std::iter::once(fill)
                .chain(v[..n - 1].iter().copied())
                .collect();
            let down: Vec<E> = v[1..]
                .iter()
                .copied()
                .chain(std::iter::once(fill))
                .collect();
            assert_eq!(&got[..n], &up[..], "up, {n} lanes");
            assert_eq!(&got[n..], &down[..], "down, {n} lanes");
        }
        check::<f64>(|i| 1.5 + i as f64);
        check::<f32>(|i| 0.25 - i as f32);
    }

    /// The L x L transpose of the ISA in use against the trait's scalar one (`E::Portable`),
    /// with and without the rows to subtract, on rows of L + 1 values from `of`.
    fn check_transpose<E: Real + std::fmt::Debug>(of: impl Fn(usize, u64) -> Vec<E>) {
        let n = E::LANES;
        let block = of(n * n + n, 1);
        let minus = of(n * n + n, 2);
        let src: [*const E; MAX_LANES] =
            std::array::from_fn(|l| block[(l % n) * (n + 1)..].as_ptr());
        let sub: [*const E; MAX_LANES] =
            std::array::from_fn(|l| minus[(l % n) * (n + 1)..].as_ptr());
        for m in [None, Some(&sub)] {
            let (mut got, mut want) = (vec![E::ZERO; n * n], vec![E::ZERO; n * n]);
            unsafe {
                transpose_here(&src, m, got.as_mut_ptr());
                <E::Portable as Simd>::transpose(&src, m, want.as_mut_ptr());
            }
            assert_eq!(got, want, "{n} lanes, minus {}", m.is_some());
        }
    }

    #[test]
    fn the_transposes_equal_the_scalar_ones() {
        check_transpose::<f64>(noise);
        check_transpose::<f32>(|n, seed| noise(n, seed).iter().map(|&v| v as f32).collect());
    }

    /// The f32 instantiation (16 lanes; its transpose is in `the_transposes_equal_the_scalar_ones`):
    /// both blurs against the row-major blur in f32 (the same operations, so the same bits), the
    /// copy, the decimation and the ranged sum.
    #[test]
    fn f32_lanes_equal_the_row_major_operations() {
        type L32 = super::Lanes<f32>;
        let f32s = |n: usize, seed: u64| -> Vec<f32> {
            noise(n, seed).iter().map(|&v| v as f32).collect()
        };
        for (i, &(w, m8)) in SHAPES.iter().enumerate() {
            let m = m8.div_ceil(2).max(MARGIN);
            if 16 * m < w {
                continue;
            }
            let lanes = L32::new(w, m);
            let rows: Vec<Vec<f32>> = (0..5).map(|k| f32s(w, 10 * i as u64 + k)).collect();
            let rm: [&[f32]; 5] = std::array::from_fn(|k| &rows[k][..]);
            let mut vertical = vec![0f32; w];
            crate::cpu::pyramid::blur_column::<f32>(rm, &mut vertical);
            let want: Vec<f32> = (0..w)
                .map(|x| crate::cpu::pyramid::tap5_reflect(&vertical, x as isize) * (1.0 / 256.0))
                .collect();
            let il: Vec<Vec<f32>> = rows.iter().map(|r| from_row_major(lanes, r)).collect();
            let mut t = super::MarginRow::<f32>::new(m);
            let mut got = vec![f32::NAN; lanes.len()];
            unsafe {
                blur(
                    lanes,
                    std::array::from_fn(|k| il[k].as_ptr()),
                    &mut t,
                    got.as_mut_ptr(),
                )
            };
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&to_row_major(lanes, &got)), bits(&want), "{w} in {m}");
            let mut flat = vec![0f32; flat_len(lanes)];
            let mut got2 = vec![f32::NAN; lanes.len()];
            blur_image(lanes, rm, &mut flat, &mut t, &mut got2);
            assert_eq!(
                bits(&to_row_major(lanes, &got2)),
                bits(&want),
                "{w} in {m}, image rows"
            );

            let row = f32s(w, 7 * w as u64);
            let mut copied = vec![f32::NAN; lanes.len()];
            copy_image_row(lanes, &row, &mut flat, &mut t, &mut copied);
            assert_eq!(to_row_major(lanes, &copied), row, "{w} in {m}: copy");
            let cols = w / 3..w;
            let want_sum: f64 = cols.clone().map(|c| copied[lanes.at(c)] as f64).sum();
            let sum = row_sum(lanes, &copied, None, cols);
            assert!((sum - want_sum).abs() <= 1e-5 * w as f64, "{w} in {m}: sum");
            if m % 2 == 0 && w >= 5 {
                let mut half = vec![0f32; half_len(lanes)];
                let mut dst = vec![f32::NAN; w.div_ceil(2)];
                decimate_row_major(lanes, &copied, 0..w, 0, &mut half, &mut dst);
                let even: Vec<f32> = row.iter().step_by(2).copied().collect();
                assert_eq!(dst, even, "{w} in {m}: decimation");
            }
        }
    }

    #[test]
    fn every_octave_has_an_even_vector_count_and_room() {
        for w in [3usize, 7, 24, 160, 333, 640, 1280] {
            for octaves in 1..=6 {
                if (1..octaves).fold(w, |w, _| w.div_ceil(2)) < 3 {
                    continue;
                }
                let mut lanes = Lanes::new(w, Lanes::first_octave(w, octaves));
                for _ in 1..octaves {
                    lanes = lanes.half();
                }
                assert!(lanes.m >= MARGIN);
            }
        }
        assert_eq!(Lanes::first_octave(640, 3), 80);
    }
}
