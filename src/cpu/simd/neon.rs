//! The aarch64 NEON implementations of [`Simd`]: 8 f64 lanes as four `float64x2_t`, 16 f32
//! lanes as four `float32x4_t` (NEON has 32 such q registers). NEON and FMA are part of every
//! aarch64 CPU (ARMv8-A), so no run-time detection is needed beyond the architecture.

use super::{Simd, LANES, MAX_LANES};
use core::arch::aarch64::*;

/// Four 2-lane registers per 8-lane f64 value.
pub struct Neon;
/// Four 4-lane registers per 16-lane f32 value.
pub struct NeonF32;

macro_rules! neon {
    ($name:ident, $e:ty, $v:ty, $per:expr, $dup:ident, $ld:ident, $st:ident, $add:ident, $mul:ident, $fma:ident, $ext:ident, $transpose:ident) => {
        impl Simd for $name {
            type E = $e;
            type V = [$v; 4];
            const REGS: usize = 4;
            const FILE: usize = 32;
            #[inline(always)]
            unsafe fn zero() -> Self::V {
                [$dup(0.0); 4]
            }
            #[inline(always)]
            unsafe fn load(p: *const $e) -> Self::V {
                [
                    $ld(p),
                    $ld(p.add($per)),
                    $ld(p.add(2 * $per)),
                    $ld(p.add(3 * $per)),
                ]
            }
            #[inline(always)]
            unsafe fn store(p: *mut $e, v: Self::V) {
                $st(p, v[0]);
                $st(p.add($per), v[1]);
                $st(p.add(2 * $per), v[2]);
                $st(p.add(3 * $per), v[3]);
            }
            #[inline(always)]
            unsafe fn splat(x: $e) -> Self::V {
                [$dup(x); 4]
            }
            #[inline(always)]
            unsafe fn add(a: Self::V, b: Self::V) -> Self::V {
                [
                    $add(a[0], b[0]),
                    $add(a[1], b[1]),
                    $add(a[2], b[2]),
                    $add(a[3], b[3]),
                ]
            }
            #[inline(always)]
            unsafe fn mul(a: Self::V, b: Self::V) -> Self::V {
                [
                    $mul(a[0], b[0]),
                    $mul(a[1], b[1]),
                    $mul(a[2], b[2]),
                    $mul(a[3], b[3]),
                ]
            }
            /// a·b + c, fused (`vfmaq(c, a, b)` = c + a·b rounded once).
            #[inline(always)]
            unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
                [
                    $fma(c[0], a[0], b[0]),
                    $fma(c[1], a[1], b[1]),
                    $fma(c[2], a[2], b[2]),
                    $fma(c[3], a[3], b[3]),
                ]
            }
            /// In registers: `vext` joins the tail of one register to the head of the next.
            #[inline(always)]
            unsafe fn up(v: Self::V, fill: $e) -> Self::V {
                let f = $dup(fill);
                [
                    $ext::<{ $per as i32 - 1 }>(f, v[0]),
                    $ext::<{ $per as i32 - 1 }>(v[0], v[1]),
                    $ext::<{ $per as i32 - 1 }>(v[1], v[2]),
                    $ext::<{ $per as i32 - 1 }>(v[2], v[3]),
                ]
            }
            #[inline(always)]
            unsafe fn down(v: Self::V, fill: $e) -> Self::V {
                let f = $dup(fill);
                [
                    $ext::<1>(v[0], v[1]),
                    $ext::<1>(v[1], v[2]),
                    $ext::<1>(v[2], v[3]),
                    $ext::<1>(v[3], f),
                ]
            }
            #[inline(always)]
            unsafe fn transpose(
                src: &[*const $e; MAX_LANES],
                minus: Option<&[*const $e; MAX_LANES]>,
                dst: *mut $e,
            ) {
                $transpose(src, minus, dst)
            }
        }
    };
}

/// The 8x8 f64 transpose as 2x2 blocks (`zip` of two rows' pairs), in registers: the trait's
/// scalar one is an element at a time.
#[inline(always)]
unsafe fn transpose_f64(
    src: &[*const f64; MAX_LANES],
    minus: Option<&[*const f64; MAX_LANES]>,
    dst: *mut f64,
) {
    for a in 0..LANES / 2 {
        for b in 0..LANES / 2 {
            let x = transpose_row!(vld1q_f64, vsubq_f64, src, minus, 2 * a, 2 * b);
            let y = transpose_row!(vld1q_f64, vsubq_f64, src, minus, 2 * a + 1, 2 * b);
            vst1q_f64(dst.add(2 * b * LANES + 2 * a), vzip1q_f64(x, y));
            vst1q_f64(dst.add((2 * b + 1) * LANES + 2 * a), vzip2q_f64(x, y));
        }
    }
}

/// The 16x16 f32 transpose as 4x4 blocks (`trn` of lane pairs, then of 64-bit pairs).
#[inline(always)]
unsafe fn transpose_f32(
    src: &[*const f32; MAX_LANES],
    minus: Option<&[*const f32; MAX_LANES]>,
    dst: *mut f32,
) {
    const L: usize = 16;
    for a in 0..L / 4 {
        for b in 0..L / 4 {
            let r: [float32x4_t; 4] = std::array::from_fn(|i| {
                transpose_row!(vld1q_f32, vsubq_f32, src, minus, 4 * a + i, 4 * b)
            });
            let (t0, t1) = (vtrn1q_f32(r[0], r[1]), vtrn2q_f32(r[0], r[1]));
            let (t2, t3) = (vtrn1q_f32(r[2], r[3]), vtrn2q_f32(r[2], r[3]));
            let pairs = |p: float32x4_t, q: float32x4_t, hi: bool| {
                let (p, q) = (vreinterpretq_f64_f32(p), vreinterpretq_f64_f32(q));
                vreinterpretq_f32_f64(match hi {
                    false => vtrn1q_f64(p, q),
                    true => vtrn2q_f64(p, q),
                })
            };
            let cols = [
                pairs(t0, t2, false),
                pairs(t1, t3, false),
                pairs(t0, t2, true),
                pairs(t1, t3, true),
            ];
            for (i, c) in cols.into_iter().enumerate() {
                vst1q_f32(dst.add((4 * b + i) * L + 4 * a), c);
            }
        }
    }
}

neon!(
    Neon,
    f64,
    float64x2_t,
    LANES / 4,
    vdupq_n_f64,
    vld1q_f64,
    vst1q_f64,
    vaddq_f64,
    vmulq_f64,
    vfmaq_f64,
    vextq_f64,
    transpose_f64
);
neon!(
    NeonF32,
    f32,
    float32x4_t,
    4,
    vdupq_n_f32,
    vld1q_f32,
    vst1q_f32,
    vaddq_f32,
    vmulq_f32,
    vfmaq_f32,
    vextq_f32,
    transpose_f32
);

/// One quarter (2 f64 lanes, one q register) of [`Neon`]'s 8-lane vectors: with 32 q
/// registers, the AVX-512 register-window kernels fit, run once per quarter.
pub struct NeonQuarter;
/// One quarter (4 f32 lanes) of [`NeonF32`]'s 16-lane vectors.
pub struct NeonQuarterF32;

macro_rules! neon_quarter {
    ($name:ident, $e:ty, $v:ty, $dup:ident, $ld:ident, $st:ident, $add:ident, $mul:ident, $fma:ident) => {
        impl super::Part for $name {
            type E = $e;
            type V = $v;
            const W: usize = <$e as super::Real>::LANES / 4;
            #[inline(always)]
            unsafe fn zero() -> $v {
                $dup(0.0)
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
            /// a·b + c, fused (`vfmaq(c, a, b)`).
            #[inline(always)]
            unsafe fn fma(a: $v, b: $v, c: $v) -> $v {
                $fma(c, a, b)
            }
        }
    };
}

neon_quarter!(
    NeonQuarter,
    f64,
    float64x2_t,
    vdupq_n_f64,
    vld1q_f64,
    vst1q_f64,
    vaddq_f64,
    vmulq_f64,
    vfmaq_f64
);
neon_quarter!(
    NeonQuarterF32,
    f32,
    float32x4_t,
    vdupq_n_f32,
    vld1q_f32,
    vst1q_f32,
    vaddq_f32,
    vmulq_f32,
    vfmaq_f32
);
