//! The AVX2 + FMA and AVX-512 implementations of [`Simd`]: the same 8 f64 lanes (16 f32) as
//! two 256-bit registers or one 512-bit register.

use super::{Simd, LANES, MAX_LANES};
use core::arch::x86_64::*;

pub struct Avx512;
pub struct Avx2;

impl Simd for Avx512 {
    type E = f64;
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
    unsafe fn splat(x: f64) -> __m512d {
        _mm512_set1_pd(x)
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
    unsafe fn up(v: __m512d, fill: f64) -> __m512d {
        let (v, f) = (
            _mm512_castpd_si512(v),
            _mm512_castpd_si512(_mm512_set1_pd(fill)),
        );
        _mm512_castsi512_pd(_mm512_alignr_epi64::<7>(v, f))
    }
    #[inline(always)]
    unsafe fn down(v: __m512d, fill: f64) -> __m512d {
        let (v, f) = (
            _mm512_castpd_si512(v),
            _mm512_castpd_si512(_mm512_set1_pd(fill)),
        );
        _mm512_castsi512_pd(_mm512_alignr_epi64::<1>(f, v))
    }
    /// Three shuffle stages (24 shuffles) instead of 64 scalar moves.
    #[inline(always)]
    unsafe fn transpose(
        src: &[*const f64; MAX_LANES],
        minus: Option<&[*const f64; MAX_LANES]>,
        dst: *mut f64,
    ) {
        let mut r = [_mm512_setzero_pd(); 8];
        for l in 0..8 {
            r[l] = transpose_row!(_mm512_loadu_pd, _mm512_sub_pd, src, minus, l, 0);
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
    type E = f64;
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
    unsafe fn splat(x: f64) -> Self::V {
        (_mm256_set1_pd(x), _mm256_set1_pd(x))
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
    /// In registers (the trait's default goes through memory, and its narrow reload of a
    /// wide store waits for the store: a fifth of an AVX2 blur).
    #[inline(always)]
    unsafe fn up(v: Self::V, fill: f64) -> Self::V {
        let f = _mm256_set1_pd(fill);
        (up4(f, v.0), up4(v.0, v.1))
    }
    #[inline(always)]
    unsafe fn down(v: Self::V, fill: f64) -> Self::V {
        let f = _mm256_set1_pd(fill);
        (down4(v.0, v.1), down4(v.1, f))
    }
    /// Four 4x4 transposes (unpack, then 128-bit permutes).
    #[inline(always)]
    unsafe fn transpose(
        src: &[*const f64; MAX_LANES],
        minus: Option<&[*const f64; MAX_LANES]>,
        dst: *mut f64,
    ) {
        macro_rules! load {
            ($l:expr, $c:expr) => {
                transpose_row!(_mm256_loadu_pd, _mm256_sub_pd, src, minus, $l, $c)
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

pub struct Avx512F32;
pub struct Avx2F32;

impl Simd for Avx512F32 {
    type E = f32;
    type V = __m512;
    const REGS: usize = 1;
    const FILE: usize = 32;
    #[inline(always)]
    unsafe fn zero() -> __m512 {
        _mm512_setzero_ps()
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> __m512 {
        _mm512_loadu_ps(p)
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: __m512) {
        _mm512_storeu_ps(p, v)
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> __m512 {
        _mm512_set1_ps(x)
    }
    #[inline(always)]
    unsafe fn add(a: __m512, b: __m512) -> __m512 {
        _mm512_add_ps(a, b)
    }
    #[inline(always)]
    unsafe fn mul(a: __m512, b: __m512) -> __m512 {
        _mm512_mul_ps(a, b)
    }
    #[inline(always)]
    unsafe fn fma(a: __m512, b: __m512, c: __m512) -> __m512 {
        _mm512_fmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn up(v: __m512, fill: f32) -> __m512 {
        let (v, f) = (
            _mm512_castps_si512(v),
            _mm512_castps_si512(_mm512_set1_ps(fill)),
        );
        _mm512_castsi512_ps(_mm512_alignr_epi32::<15>(v, f))
    }
    #[inline(always)]
    unsafe fn down(v: __m512, fill: f32) -> __m512 {
        let (v, f) = (
            _mm512_castps_si512(v),
            _mm512_castps_si512(_mm512_set1_ps(fill)),
        );
        _mm512_castsi512_ps(_mm512_alignr_epi32::<1>(f, v))
    }
    /// Four shuffle stages (64 shuffles) instead of 256 scalar moves: pairs of rows
    /// interleaved, then pairs of pairs (each 128-bit lane q then holds column 4q + c of four
    /// rows), then a 4x4 transpose of 128-bit lanes.
    #[inline(always)]
    unsafe fn transpose(
        src: &[*const f32; MAX_LANES],
        minus: Option<&[*const f32; MAX_LANES]>,
        dst: *mut f32,
    ) {
        let mut r = [_mm512_setzero_ps(); 16];
        for l in 0..16 {
            r[l] = transpose_row!(_mm512_loadu_ps, _mm512_sub_ps, src, minus, l, 0);
        }
        let mut t = [_mm512_setzero_ps(); 16];
        for i in 0..8 {
            t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
            t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
        }
        // s[4g + c]: lane q holds column 4q + c of rows 4g .. 4g + 4.
        let mut s = [_mm512_setzero_ps(); 16];
        for g in 0..4 {
            let (a, b) = (_mm512_castps_pd(t[4 * g]), _mm512_castps_pd(t[4 * g + 1]));
            let (c, d) = (
                _mm512_castps_pd(t[4 * g + 2]),
                _mm512_castps_pd(t[4 * g + 3]),
            );
            s[4 * g] = _mm512_castpd_ps(_mm512_unpacklo_pd(a, c));
            s[4 * g + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(a, c));
            s[4 * g + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(b, d));
            s[4 * g + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(b, d));
        }
        for c in 0..4 {
            let (s0, s1, s2, s3) = (s[c], s[4 + c], s[8 + c], s[12 + c]);
            let x0 = _mm512_shuffle_f32x4::<0x44>(s0, s1);
            let x1 = _mm512_shuffle_f32x4::<0xEE>(s0, s1);
            let y0 = _mm512_shuffle_f32x4::<0x44>(s2, s3);
            let y1 = _mm512_shuffle_f32x4::<0xEE>(s2, s3);
            _mm512_storeu_ps(dst.add(c * 16), _mm512_shuffle_f32x4::<0x88>(x0, y0));
            _mm512_storeu_ps(dst.add((4 + c) * 16), _mm512_shuffle_f32x4::<0xDD>(x0, y0));
            _mm512_storeu_ps(dst.add((8 + c) * 16), _mm512_shuffle_f32x4::<0x88>(x1, y1));
            _mm512_storeu_ps(dst.add((12 + c) * 16), _mm512_shuffle_f32x4::<0xDD>(x1, y1));
        }
    }
}

/// Two 8-lane registers per 16-lane value.
impl Simd for Avx2F32 {
    type E = f32;
    type V = (__m256, __m256);
    const REGS: usize = 2;
    const FILE: usize = 16;
    #[inline(always)]
    unsafe fn zero() -> Self::V {
        (_mm256_setzero_ps(), _mm256_setzero_ps())
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> Self::V {
        (_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8)))
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: Self::V) {
        _mm256_storeu_ps(p, v.0);
        _mm256_storeu_ps(p.add(8), v.1)
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> Self::V {
        (_mm256_set1_ps(x), _mm256_set1_ps(x))
    }
    #[inline(always)]
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V {
        (_mm256_add_ps(a.0, b.0), _mm256_add_ps(a.1, b.1))
    }
    #[inline(always)]
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V {
        (_mm256_mul_ps(a.0, b.0), _mm256_mul_ps(a.1, b.1))
    }
    #[inline(always)]
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        (
            _mm256_fmadd_ps(a.0, b.0, c.0),
            _mm256_fmadd_ps(a.1, b.1, c.1),
        )
    }
    /// Four 8x8 transposes (unpack, shuffle, then 128-bit permutes); the trait's scalar one
    /// was a tenth of an f32 frame (the image's rows enter the layout through it).
    #[inline(always)]
    unsafe fn transpose(
        src: &[*const f32; MAX_LANES],
        minus: Option<&[*const f32; MAX_LANES]>,
        dst: *mut f32,
    ) {
        macro_rules! load {
            ($l:expr, $c:expr) => {
                transpose_row!(_mm256_loadu_ps, _mm256_sub_ps, src, minus, $l, $c)
            };
        }
        const L: usize = 16;
        // Block (rows 8·rb .. 8·rb + 8, columns 8·cb ..): output vectors j = 8·cb + i,
        // lanes 8·rb .. 8·rb + 8.
        for rb in 0..2 {
            for cb in 0..2 {
                let r: [__m256; 8] = [
                    load!(8 * rb, 8 * cb),
                    load!(8 * rb + 1, 8 * cb),
                    load!(8 * rb + 2, 8 * cb),
                    load!(8 * rb + 3, 8 * cb),
                    load!(8 * rb + 4, 8 * cb),
                    load!(8 * rb + 5, 8 * cb),
                    load!(8 * rb + 6, 8 * cb),
                    load!(8 * rb + 7, 8 * cb),
                ];
                // Pairs of rows interleaved, then quadruples, then the 128-bit halves.
                let t = [
                    _mm256_unpacklo_ps(r[0], r[1]),
                    _mm256_unpackhi_ps(r[0], r[1]),
                    _mm256_unpacklo_ps(r[2], r[3]),
                    _mm256_unpackhi_ps(r[2], r[3]),
                    _mm256_unpacklo_ps(r[4], r[5]),
                    _mm256_unpackhi_ps(r[4], r[5]),
                    _mm256_unpacklo_ps(r[6], r[7]),
                    _mm256_unpackhi_ps(r[6], r[7]),
                ];
                let u = [
                    _mm256_shuffle_ps::<0x44>(t[0], t[2]),
                    _mm256_shuffle_ps::<0xEE>(t[0], t[2]),
                    _mm256_shuffle_ps::<0x44>(t[1], t[3]),
                    _mm256_shuffle_ps::<0xEE>(t[1], t[3]),
                    _mm256_shuffle_ps::<0x44>(t[4], t[6]),
                    _mm256_shuffle_ps::<0xEE>(t[4], t[6]),
                    _mm256_shuffle_ps::<0x44>(t[5], t[7]),
                    _mm256_shuffle_ps::<0xEE>(t[5], t[7]),
                ];
                let cols = [
                    _mm256_permute2f128_ps::<0x20>(u[0], u[4]),
                    _mm256_permute2f128_ps::<0x20>(u[1], u[5]),
                    _mm256_permute2f128_ps::<0x20>(u[2], u[6]),
                    _mm256_permute2f128_ps::<0x20>(u[3], u[7]),
                    _mm256_permute2f128_ps::<0x31>(u[0], u[4]),
                    _mm256_permute2f128_ps::<0x31>(u[1], u[5]),
                    _mm256_permute2f128_ps::<0x31>(u[2], u[6]),
                    _mm256_permute2f128_ps::<0x31>(u[3], u[7]),
                ];
                for (i, v) in cols.into_iter().enumerate() {
                    _mm256_storeu_ps(dst.add((8 * cb + i) * L + 8 * rb), v);
                }
            }
        }
    }
    /// In registers, as [`Avx2`]'s.
    #[inline(always)]
    unsafe fn up(v: Self::V, fill: f32) -> Self::V {
        let f = _mm256_set1_ps(fill);
        (up8(f, v.0), up8(v.0, v.1))
    }
    #[inline(always)]
    unsafe fn down(v: Self::V, fill: f32) -> Self::V {
        let f = _mm256_set1_ps(fill);
        (down8(v.0, v.1), down8(v.1, f))
    }
}

/// `[prev₃, cur₀, cur₁, cur₂]`: `cur`'s lanes up one, lane 0 from `prev`'s last (the
/// 128-bit halves swapped across the pair, then one shuffle).
#[inline(always)]
unsafe fn up4(prev: __m256d, cur: __m256d) -> __m256d {
    let t = _mm256_permute2f128_pd::<0x21>(prev, cur); // [prev₂, prev₃, cur₀, cur₁]
    _mm256_shuffle_pd::<0b0101>(t, cur)
}

/// `[cur₁, cur₂, cur₃, next₀]`: `cur`'s lanes down one, the last from `next`'s first.
#[inline(always)]
unsafe fn down4(cur: __m256d, next: __m256d) -> __m256d {
    let t = _mm256_permute2f128_pd::<0x21>(cur, next); // [cur₂, cur₃, next₀, next₁]
    _mm256_shuffle_pd::<0b0101>(cur, t)
}

/// `[prev₇, cur₀ ..= cur₆]` (`alignr` shifts each 128-bit half of a pair of vectors).
#[inline(always)]
unsafe fn up8(prev: __m256, cur: __m256) -> __m256 {
    let t = _mm256_permute2f128_ps::<0x21>(prev, cur); // [prev₄..₇, cur₀..₃]
    _mm256_castsi256_ps(_mm256_alignr_epi8::<12>(
        _mm256_castps_si256(cur),
        _mm256_castps_si256(t),
    ))
}

/// `[cur₁ ..= cur₇, next₀]`.
#[inline(always)]
unsafe fn down8(cur: __m256, next: __m256) -> __m256 {
    let t = _mm256_permute2f128_ps::<0x21>(cur, next); // [cur₄..₇, next₀..₃]
    _mm256_castsi256_ps(_mm256_alignr_epi8::<4>(
        _mm256_castps_si256(t),
        _mm256_castps_si256(cur),
    ))
}

/// One half (4 f64 lanes, one ymm) of [`Avx2`]'s 8-lane vectors: the 16-register kernels run
/// once per half.
pub struct Avx2Half;
/// One half (8 f32 lanes) of [`Avx2F32`]'s 16-lane vectors.
pub struct Avx2HalfF32;

macro_rules! avx2_half {
    ($name:ident, $e:ty, $v:ty, $zero:ident, $ld:ident, $st:ident, $add:ident, $mul:ident, $fma:ident) => {
        impl super::Part for $name {
            type E = $e;
            type V = $v;
            const W: usize = <$e as super::Real>::LANES / 2;
            #[inline(always)]
            unsafe fn zero() -> $v {
                $zero()
            }
            #[inline(always)]
            unsafe fn load(p: *const $e) -> $v {
                $ld(p)
            }
            #[inline(always)]
            unsafe fn store(p: *mut $e, v: $v) {
                $st(p, v)
            }
            #[inline(always)]
            unsafe fn add(a: $v, b: $v) -> $v {
                $add(a, b)
            }
            #[inline(always)]
            unsafe fn mul(a: $v, b: $v) -> $v {
                $mul(a, b)
            }
            #[inline(always)]
            unsafe fn fma(a: $v, b: $v, c: $v) -> $v {
                $fma(a, b, c)
            }
        }
    };
}

avx2_half!(
    Avx2Half,
    f64,
    __m256d,
    _mm256_setzero_pd,
    _mm256_loadu_pd,
    _mm256_storeu_pd,
    _mm256_add_pd,
    _mm256_mul_pd,
    _mm256_fmadd_pd
);
avx2_half!(
    Avx2HalfF32,
    f32,
    __m256,
    _mm256_setzero_ps,
    _mm256_loadu_ps,
    _mm256_storeu_ps,
    _mm256_add_ps,
    _mm256_mul_ps,
    _mm256_fmadd_ps
);
