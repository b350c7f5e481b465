//! The few vector operations the CPU kernels need, on [`Real::LANES`] values at once (8 f64
//! or 16 f32: one AVX-512 register), and one implementation per instruction set and element
//! type: [`Portable`] / [`Portable32`] (plain arrays, what LLVM makes of them with SSE2) and, on
//! x86-64, AVX2 + FMA and AVX-512 (`x86`), on aarch64 NEON (`neon`). Kernels are written once, generic over [`Simd`],
//! and instantiated per ISA behind a `#[target_feature]` function that
//! [`crate::cpu::isa::isa`] picks at run time.

/// f64 lanes per accumulator and of the interleaved layout: one AVX-512 register, two AVX2.
pub(crate) const LANES: usize = 8;

/// The most lanes of any element type (f32's), for fixed-size scratch arrays.
pub(crate) const MAX_LANES: usize = 16;

/// The element type of the streamed engine's rows: f64 (the reference) or f32 (twice the lanes
/// per register, `[features] precision = "f32"`), with its vector types per ISA.
pub(crate) trait Real:
    Copy
    + Default
    + PartialEq
    + PartialOrd
    + Send
    + Sync
    + std::fmt::Debug
    + 'static
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::AddAssign
{
    /// Values per vector of the interleaved layout (one AVX-512 register).
    const LANES: usize;
    const ZERO: Self;
    /// Whether sums accumulate in this type across rows (f64), or per reference row and are
    /// then added into f64 (f32: a row's sums keep SPEC §3's tolerance at any frame size).
    const WIDE: bool;
    /// `x` rounded to this type.
    fn of(x: f64) -> Self;
    fn get(self) -> f64;
    /// a·b + c rounded once.
    fn mul_add(self, b: Self, c: Self) -> Self;
    type Portable: Simd<E = Self>;
    #[cfg(target_arch = "x86_64")]
    type Avx2: Simd<E = Self>;
    #[cfg(target_arch = "x86_64")]
    type Avx512: Simd<E = Self>;
    #[cfg(target_arch = "aarch64")]
    type Neon: Simd<E = Self>;
}

impl Real for f64 {
    const LANES: usize = LANES;
    const ZERO: f64 = 0.0;
    const WIDE: bool = true;
    #[inline(always)]
    fn of(x: f64) -> f64 {
        x
    }
    #[inline(always)]
    fn get(self) -> f64 {
        self
    }
    #[inline(always)]
    fn mul_add(self, b: f64, c: f64) -> f64 {
        f64::mul_add(self, b, c)
    }
    type Portable = Portable;
    #[cfg(target_arch = "x86_64")]
    type Avx2 = x86::Avx2;
    #[cfg(target_arch = "x86_64")]
    type Avx512 = x86::Avx512;
    #[cfg(target_arch = "aarch64")]
    type Neon = neon::Neon;
}

impl Real for f32 {
    const LANES: usize = 16;
    const ZERO: f32 = 0.0;
    const WIDE: bool = false;
    #[inline(always)]
    fn of(x: f64) -> f32 {
        x as f32
    }
    #[inline(always)]
    fn get(self) -> f64 {
        self as f64
    }
    #[inline(always)]
    fn mul_add(self, b: f32, c: f32) -> f32 {
        f32::mul_add(self, b, c)
    }
    type Portable = Portable32;
    #[cfg(target_arch = "x86_64")]
    type Avx2 = x86::Avx2F32;
    #[cfg(target_arch = "x86_64")]
    type Avx512 = x86::Avx512F32;
    #[cfg(target_arch = "aarch64")]
    type Neon = neon::NeonF32;
}

/// Pairwise sum of the lane accumulators (8 or 16 values), in f64.
#[inline(always)]
pub(crate) fn hsum<E: Real>(a: &[E]) -> f64 {
    debug_assert!(a.len() == 8 || a.len() == 16);
    let v = |l: usize| match a.len() {
        16 => a[l].get() + a[l + 8].get(),
        _ => a[l].get(),
    };
    ((v(0) + v(4)) + (v(2) + v(6))) + ((v(1) + v(5)) + (v(3) + v(7)))
}

/// The few vector operations the sums need, on `E::LANES` values at once.
pub(crate) trait Simd {
    type E: Real;
    type V: Copy;
    /// `E::LANES`.
    const L: usize = <Self::E as Real>::LANES;
    /// Registers one `V` occupies, and the size of the register file (for group sizes).
    const REGS: usize;
    const FILE: usize;
    unsafe fn zero() -> Self::V;
    unsafe fn load(p: *const Self::E) -> Self::V;
    unsafe fn store(p: *mut Self::E, v: Self::V);
    /// Every lane `x`.
    #[inline(always)]
    unsafe fn splat(x: Self::E) -> Self::V {
        Self::load([x; MAX_LANES].as_ptr())
    }
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
    /// a·b + c (fused where the CPU has FMA).
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// a·b + c rounded once, as `mul_add` (the blurs' bits must be the planar engine's).
    #[inline(always)]
    unsafe fn fused(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        Self::fma(a, b, c)
    }
    /// The lanes moved up one: lane l + 1 gets lane l, lane 0 gets `fill`.
    #[inline(always)]
    unsafe fn up(v: Self::V, fill: Self::E) -> Self::V {
        let n = Self::E::LANES;
        let mut a = [Self::E::ZERO; MAX_LANES];
        Self::store(a.as_mut_ptr(), v);
        a.copy_within(0..n - 1, 1);
        a[0] = fill;
        Self::load(a.as_ptr())
    }
    /// The lanes moved down one: lane l gets lane l + 1, the last lane gets `fill`.
    #[inline(always)]
    unsafe fn down(v: Self::V, fill: Self::E) -> Self::V {
        let n = Self::E::LANES;
        let mut a = [Self::E::ZERO; MAX_LANES];
        Self::store(a.as_mut_ptr(), v);
        a.copy_within(1..n, 0);
        a[n - 1] = fill;
        Self::load(a.as_ptr())
    }
    /// Writes the L x L block `src[l][j]` (L = `E::LANES` rows of L values; `src` and `minus`
    /// hold at least L pointers) transposed: `dst[j * L + l]`; with `minus` (L rows to
    /// subtract), src − minus.
    #[inline(always)]
    unsafe fn transpose(
        src: &[*const Self::E; MAX_LANES],
        minus: Option<&[*const Self::E; MAX_LANES]>,
        dst: *mut Self::E,
    ) {
        let n = Self::E::LANES;
        for j in 0..n {
            for l in 0..n {
                let v = *src[l].add(j);
                *dst.add(j * n + l) = match minus {
                    Some(b) => v - *b[l].add(j),
                    None => v,
                };
            }
        }
    }
}

/// A [`Simd`] of plain arrays of `$lanes` `$e` values: what LLVM makes of them with SSE2 (CPUs
/// without AVX2).
macro_rules! portable {
    ($(#[$doc:meta])* $name:ident, $e:ty, $lanes:expr) => {
        $(#[$doc])*
        pub(crate) struct $name;

        impl Simd for $name {
            type E = $e;
            type V = [$e; $lanes];
            const REGS: usize = 4;
            const FILE: usize = 16;
            #[inline(always)]
            unsafe fn zero() -> Self::V {
                [0.0; $lanes]
            }
            #[inline(always)]
            unsafe fn load(p: *const $e) -> Self::V {
                *(p as *const [$e; $lanes])
            }
            #[inline(always)]
            unsafe fn store(p: *mut $e, v: Self::V) {
                *(p as *mut [$e; $lanes]) = v;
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
            #[inline(always)]
            unsafe fn fused(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
                std::array::from_fn(|l| a[l].mul_add(b[l], c[l]))
            }
        }
    };
}

portable!(
    /// Plain arrays of 8 f64.
    Portable,
    f64,
    LANES
);
portable!(
    /// Plain arrays of 16 f32.
    Portable32,
    f32,
    16
);

/// Offset of the first 64-byte aligned element of `v` (taken from the pointer, so a clone, in
/// another allocation, is laid out aligned too).
pub(crate) fn align64<E: Real>(v: &[E]) -> usize {
    v.as_ptr().align_offset(64).min(E::LANES)
}

/// What the register-window kernels need, on a *part* of the layout's `L`-lane vectors: `W`
/// consecutive lanes in one register (AVX2's halves, NEON's quarters), so that a kernel whose
/// accumulators fit a register file of `FILE` single registers runs once per part, where the
/// whole `L`-lane values (several registers each) would spill. Vector j of the layout is still
/// at offset j·L; a part's pointers are offset by its first lane. Every [`Simd`] is a part of
/// its own width (`W = L`).
pub(crate) trait Part {
    /// The element type.
    type E: Real;
    /// `W` lanes in one register.
    type V: Copy;
    /// Elements between consecutive vectors of the layout.
    const L: usize = <Self::E as Real>::LANES;
    /// Lanes a value holds.
    const W: usize;
    unsafe fn zero() -> Self::V;
    unsafe fn load(p: *const Self::E) -> Self::V;
    unsafe fn store(p: *mut Self::E, v: Self::V);
    unsafe fn add(a: Self::V, b: Self::V) -> Self::V;
    unsafe fn mul(a: Self::V, b: Self::V) -> Self::V;
    /// a·b + c (fused where the ISA has FMA, as [`Simd::fma`]).
    unsafe fn fma(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
}

impl<S: Simd> Part for S {
    type E = S::E;
    type V = S::V;
    const W: usize = <S::E as Real>::LANES;
    #[inline(always)]
    unsafe fn zero() -> S::V {
        S::zero()
    }
    #[inline(always)]
    unsafe fn load(p: *const S::E) -> S::V {
        S::load(p)
    }
    #[inline(always)]
    unsafe fn store(p: *mut S::E, v: S::V) {
        S::store(p, v)
    }
    #[inline(always)]
    unsafe fn add(a: S::V, b: S::V) -> S::V {
        S::add(a, b)
    }
    #[inline(always)]
    unsafe fn mul(a: S::V, b: S::V) -> S::V {
        S::mul(a, b)
    }
    #[inline(always)]
    unsafe fn fma(a: S::V, b: S::V, c: S::V) -> S::V {
        S::fma(a, b, c)
    }
}

/// A transpose's source row `l` at column `c`, loaded with `$load`, less the row `l` of
/// `minus` (`$sub`) when given: every ISA's [`Simd::transpose`] reads its rows so. A macro, not
/// a closure: a closure does not inherit the caller's target features.
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
macro_rules! transpose_row {
    ($load:ident, $sub:ident, $src:expr, $minus:expr, $l:expr, $c:expr) => {
        match $minus {
            Some(b) => $sub($load($src[$l].add($c)), $load(b[$l].add($c))),
            None => $load($src[$l].add($c)),
        }
    };
}

#[cfg(target_arch = "aarch64")]
pub(crate) mod neon;
#[cfg(target_arch = "x86_64")]
pub(crate) mod x86;
