//! Which code sums the full 5x5 table for a vector type: the generated register-window kernel
//! ([`super::window5`]) exists for AVX-512 only (the other vector types would spill its
//! registers), compiled out of line for that ISA alone.

use crate::cpu::simd::Portable;

/// The 5x5 register-window kernel for a vector type; plans use it only on AVX-512
/// (`MaskPlan::window5`).
pub(super) trait Window5: crate::cpu::simd::Simd {
    /// Sums the full 5x5 table of one reference row (see [`super::window5::window5`]).
    ///
    /// # Safety
    /// As [`super::window5::window5`]: every row pointer valid for the row's vectors and
    /// margins, `acc` for the 219 accumulators.
    unsafe fn window5(
        _rows: [*const f64; 5],
        _up: *const f64,
        _m: usize,
        _out: &[usize; 219],
        _acc: *mut f64,
    ) {
        unreachable!("the 5x5 window kernel is planned for AVX-512 only")
    }
}

impl Window5 for Portable {}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Window5;
    use crate::cpu::simd::x86::{Avx2, Avx512};

    impl Window5 for Avx2 {}

    impl Window5 for Avx512 {
        /// Out of line (17 passes of unrolled code), and compiled for this vector type only.
        unsafe fn window5(
            rows: [*const f64; 5],
            up: *const f64,
            m: usize,
            out: &[usize; 219],
            acc: *mut f64,
        ) {
            window5_avx512(rows, up, m, out, acc)
        }
    }

    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline(never)]
    unsafe fn window5_avx512(
        rows: [*const f64; 5],
        up: *const f64,
        m: usize,
        out: &[usize; 219],
        acc: *mut f64,
    ) {
        super::super::window5::window5::<Avx512>(rows, up, m, out, acc)
    }
}
