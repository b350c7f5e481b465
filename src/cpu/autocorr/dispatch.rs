//! Which code sums the full 5x5 table for a vector type: the generated register-window kernel
//! ([`super::window5`]) exists for AVX-512 only (the other vector types would spill its
//! registers), compiled out of line for that ISA alone, in f64 and f32.

use crate::cpu::simd::{Portable, Portable32, Real};

/// The 5x5 register-window kernel for a vector type; plans use it only on AVX-512
/// (`MaskPlan::window5`).
pub(crate) trait Window5: crate::cpu::simd::Simd {
    /// Sums the full 5x5 table of one reference row (see [`super::window5::window5`]).
    ///
    /// # Safety
    /// As [`super::window5::window5`]: every row pointer valid for the row's vectors and
    /// margins, `acc` for the 219 accumulators.
    unsafe fn window5(
        _rows: [*const Self::E; 5],
        _up: *const Self::E,
        _m: usize,
        _out: &[usize; 219],
        _acc: *mut Self::E,
    ) {
        unreachable!("the 5x5 window kernel is planned for AVX-512 only")
    }
}

impl Window5 for Portable {}
impl Window5 for Portable32 {}

/// An element type whose vector types all have a [`Window5`] (what the sums dispatch on).
#[cfg(target_arch = "x86_64")]
pub(crate) trait Kernels: Real<Portable: Window5, Avx2: Window5, Avx512: Window5> {}
#[cfg(target_arch = "aarch64")]
pub(crate) trait Kernels: Real<Portable: Window5, Neon: Window5> {}
#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
pub(crate) trait Kernels: Real<Portable: Window5> {}

#[cfg(target_arch = "aarch64")]
impl Window5 for crate::cpu::simd::neon::Neon {}
#[cfg(target_arch = "aarch64")]
impl Window5 for crate::cpu::simd::neon::NeonF32 {}

impl Kernels for f64 {}
impl Kernels for f32 {}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Window5;
    use crate::cpu::simd::x86::{Avx2, Avx2F32, Avx512, Avx512F32};

    impl Window5 for Avx2 {}
    impl Window5 for Avx2F32 {}

    impl Window5 for Avx512 {
        /// Out of line (17 passes of unrolled code), and compiled for this vector type only.
        unsafe fn window5(
            rows: [*const f64; 5],
            up: *const f64,
            m: usize,
            out: &[usize; 219],
            acc: *mut f64,
        ) {
            window5_avx512::<Avx512>(rows, up, m, out, acc)
        }
    }

    impl Window5 for Avx512F32 {
        /// As [`Avx512`]'s.
        unsafe fn window5(
            rows: [*const f32; 5],
            up: *const f32,
            m: usize,
            out: &[usize; 219],
            acc: *mut f32,
        ) {
            window5_avx512::<Avx512F32>(rows, up, m, out, acc)
        }
    }

    /// The kernel for either AVX-512 vector type (f64, f32), compiled for AVX-512 only.
    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline(never)]
    unsafe fn window5_avx512<S: crate::cpu::simd::Simd>(
        rows: [*const S::E; 5],
        up: *const S::E,
        m: usize,
        out: &[usize; 219],
        acc: *mut S::E,
    ) {
        super::super::window5::window5::<S>(rows, up, m, out, acc)
    }
}
