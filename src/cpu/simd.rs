//! The few vector operations the CPU kernels need, on [`LANES`] f64 values at once, and one
//! implementation per instruction set: [`Portable`] (plain arrays, what LLVM makes of them
//! with SSE2) and, on x86-64, AVX2 + FMA and AVX-512 ([`x86`]). Kernels are written once,
//! generic over [`Simd`], and instantiated per ISA behind a `#[target_feature]` function that
//! [`crate::cpu::isa::isa`] picks at run time.

/// f64 lanes per accumulator and of the interleaved layout: one AVX-512 register, two AVX2.
pub(crate) const LANES: usize = 8;

/// Pairwise sum of the lane accumulators.
#[inline(always)]
pub(crate) fn hsum(a: &[f64; LANES]) -> f64 {
    ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]))
}

/// The few vector operations the sums need, on `LANES` f64 values at once.
pub(crate) trait Simd {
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
    /// a·b + c rounded once, as `f64::mul_add` (the blurs' bits must be the planar engine's).
    #[inline(always)]
    unsafe fn fused(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        Self::fma(a, b, c)
    }
    /// The lanes moved up one: lane l + 1 gets lane l, lane 0 gets `fill`.
    #[inline(always)]
    unsafe fn up(v: Self::V, fill: f64) -> Self::V {
        let mut a = [0.0; LANES];
        Self::store(a.as_mut_ptr(), v);
        a.copy_within(0..LANES - 1, 1);
        a[0] = fill;
        Self::load(a.as_ptr())
    }
    /// The lanes moved down one: lane l gets lane l + 1, lane 7 gets `fill`.
    #[inline(always)]
    unsafe fn down(v: Self::V, fill: f64) -> Self::V {
        let mut a = [0.0; LANES];
        Self::store(a.as_mut_ptr(), v);
        a.copy_within(1..LANES, 0);
        a[LANES - 1] = fill;
        Self::load(a.as_ptr())
    }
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
pub(crate) struct Portable;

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
    #[inline(always)]
    unsafe fn fused(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        std::array::from_fn(|l| a[l].mul_add(b[l], c[l]))
    }
}

/// Offset of the first 64-byte aligned element of `v` (taken from the pointer, so a clone, in
/// another allocation, is laid out aligned too).
pub(crate) fn align64(v: &[f64]) -> usize {
    v.as_ptr().align_offset(64).min(LANES)
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod x86;
