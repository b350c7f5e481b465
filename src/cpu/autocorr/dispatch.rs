//! Which code sums the full 3x3 and 5x5 tables for each vector type: a register-window kernel
//! cut for the ISA's register file where one fits, else the mask groups ([`super::plan`]).
//!
//! | ISA | registers | 3x3 | 5x5 |
//! |---|---|---|---|
//! | AVX-512 | 32 zmm (8 f64) | [`super::window3`] | [`super::window5`] |
//! | NEON | 32 q (2 f64) | [`super::window3`], once per quarter | [`super::window5`], per quarter |
//! | AVX2 | 16 ymm (4 f64) | [`super::window3_16`], once per half | [`super::window5_16`], per half |
//! | baseline | — | mask groups | mask groups |
//!
//! A part (half, quarter) is a slice of the layout's lanes in one register
//! ([`crate::cpu::simd::Part`]): a kernel whose accumulators fit 32 (or 16) single registers
//! runs once per part, where the whole 8-lane values (2 or 4 registers each) would spill.

use super::window3::WINDOW3;
use super::window3_16::WINDOW3_16;
use super::window5::WINDOW5;
use super::window5_16::WINDOW5_16;
use crate::cpu::isa::Isa;
use crate::cpu::simd::{Portable, Portable32, Real};
use crate::masks::Disp;

/// The masks of the ISA's 3x3 and 5x5 window kernels, in the order of their accumulators
/// (None: the mask groups sum that table).
#[allow(clippy::type_complexity)]
pub(super) fn tables(
    isa: Isa,
) -> (
    Option<&'static [&'static [Disp]; 35]>,
    Option<&'static [&'static [Disp]; 219]>,
) {
    match isa {
        Isa::Avx512 | Isa::Neon => (Some(&WINDOW3), Some(&WINDOW5)),
        Isa::Avx2 => (Some(&WINDOW3_16), Some(&WINDOW5_16)),
        Isa::Baseline => (None, None),
    }
}

/// Whether the ISA's 3x3 kernel reads the reference point u from the ring where every lane is
/// valid ([`super::window3`]), so the zeroed reference row needs only the vectors outside.
pub(super) fn centre_from_ring(isa: Isa) -> bool {
    matches!(isa, Isa::Avx512 | Isa::Neon)
}

/// A vector type's window kernels (only called where [`tables`] gives the ISA one).
pub(crate) trait Windows: crate::cpu::simd::Simd {
    /// Sums the full 3x3 table of one reference row (see [`super::window3::window3`]; the
    /// 16-register kernel ignores `centre` and reads every u from `u`).
    ///
    /// # Safety
    /// As [`super::window3::window3`].
    unsafe fn window3(
        _rows: [*const Self::E; 3],
        _u: *const Self::E,
        _centre: std::ops::Range<usize>,
        _m: usize,
        _out: &[usize; 35],
        _acc: *mut Self::E,
    ) {
        unreachable!("no 3x3 window kernel is planned for this vector type")
    }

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
        unreachable!("no 5x5 window kernel is planned for this vector type")
    }
}

impl Windows for Portable {}
impl Windows for Portable32 {}

/// Pointers `p` moved on by `o` elements (to a part's first lane).
#[inline(always)]
unsafe fn at<E, const N: usize>(p: [*const E; N], o: usize) -> [*const E; N] {
    let mut q = p;
    for q in &mut q {
        *q = q.add(o);
    }
    q
}

/// An element type whose vector types all have their [`Windows`] (what the sums dispatch on).
#[cfg(target_arch = "x86_64")]
pub(crate) trait Kernels: Real<Portable: Windows, Avx2: Windows, Avx512: Windows> {}
#[cfg(target_arch = "aarch64")]
pub(crate) trait Kernels: Real<Portable: Windows, Neon: Windows> {}
#[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
pub(crate) trait Kernels: Real<Portable: Windows> {}

impl Kernels for f64 {}
impl Kernels for f32 {}

#[cfg(target_arch = "aarch64")]
mod neon {
    use super::{at, Windows};
    use crate::cpu::autocorr::{window3::window3, window5::window5};
    use crate::cpu::simd::neon::{Neon, NeonF32, NeonQuarter, NeonQuarterF32};
    use crate::cpu::simd::Part;

    macro_rules! quarters {
        ($whole:ty, $part:ty, $e:ty) => {
            /// The 32-register kernels, once per quarter (2 f64 or 4 f32 lanes in a q
            /// register).
            impl Windows for $whole {
                #[inline(always)]
                unsafe fn window3(
                    rows: [*const $e; 3],
                    u: *const $e,
                    centre: std::ops::Range<usize>,
                    m: usize,
                    out: &[usize; 35],
                    acc: *mut $e,
                ) {
                    for o in (0..<$part as Part>::L).step_by(<$part as Part>::W) {
                        window3::<$part>(at(rows, o), u.add(o), centre.clone(), m, out, acc.add(o));
                    }
                }
                #[inline(always)]
                unsafe fn window5(
                    rows: [*const $e; 5],
                    up: *const $e,
                    m: usize,
                    out: &[usize; 219],
                    acc: *mut $e,
                ) {
                    for o in (0..<$part as Part>::L).step_by(<$part as Part>::W) {
                        window5::<$part>(at(rows, o), up.add(o), m, out, acc.add(o));
                    }
                }
            }
        };
    }
    quarters!(Neon, NeonQuarter, f64);
    quarters!(NeonF32, NeonQuarterF32, f32);
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{at, Windows};
    use crate::cpu::autocorr::window5_16::window5_16;
    use crate::cpu::autocorr::{window3::window3, window3_16::window3_16, window5::window5};
    use crate::cpu::simd::x86::{Avx2, Avx2F32, Avx2Half, Avx2HalfF32, Avx512, Avx512F32};
    use crate::cpu::simd::{Part, Simd};

    macro_rules! halves {
        ($whole:ty, $part:ty, $e:ty) => {
            /// The 16-register kernels, once per half (one ymm register), compiled out of line
            /// for AVX2 alone.
            impl Windows for $whole {
                #[inline(always)]
                unsafe fn window3(
                    rows: [*const $e; 3],
                    u: *const $e,
                    _centre: std::ops::Range<usize>,
                    m: usize,
                    out: &[usize; 35],
                    acc: *mut $e,
                ) {
                    for o in (0..<$part as Part>::L).step_by(<$part as Part>::W) {
                        window3_avx2::<$part>(at(rows, o), u.add(o), m, out, acc.add(o));
                    }
                }
                #[inline(always)]
                unsafe fn window5(
                    rows: [*const $e; 5],
                    up: *const $e,
                    m: usize,
                    out: &[usize; 219],
                    acc: *mut $e,
                ) {
                    for o in (0..<$part as Part>::L).step_by(<$part as Part>::W) {
                        window5_avx2::<$part>(at(rows, o), up.add(o), m, out, acc.add(o));
                    }
                }
            }
        };
    }
    halves!(Avx2, Avx2Half, f64);
    halves!(Avx2F32, Avx2HalfF32, f32);

    #[target_feature(enable = "avx2,fma")]
    #[inline(never)]
    unsafe fn window3_avx2<S: Part>(
        rows: [*const S::E; 3],
        up: *const S::E,
        m: usize,
        out: &[usize; 35],
        acc: *mut S::E,
    ) {
        window3_16::<S>(rows, up, m, out, acc)
    }

    #[target_feature(enable = "avx2,fma")]
    #[inline(never)]
    unsafe fn window5_avx2<S: Part>(
        rows: [*const S::E; 5],
        up: *const S::E,
        m: usize,
        out: &[usize; 219],
        acc: *mut S::E,
    ) {
        window5_16::<S>(rows, up, m, out, acc)
    }

    macro_rules! whole {
        ($t:ty) => {
            /// The 32-register kernels on whole zmm values; 5x5 out of line (17 passes of
            /// unrolled code), compiled for AVX-512 only.
            impl Windows for $t {
                #[inline(always)]
                unsafe fn window3(
                    rows: [*const <$t as Simd>::E; 3],
                    u: *const <$t as Simd>::E,
                    centre: std::ops::Range<usize>,
                    m: usize,
                    out: &[usize; 35],
                    acc: *mut <$t as Simd>::E,
                ) {
                    window3::<$t>(rows, u, centre, m, out, acc)
                }
                #[inline(always)]
                unsafe fn window5(
                    rows: [*const <$t as Simd>::E; 5],
                    up: *const <$t as Simd>::E,
                    m: usize,
                    out: &[usize; 219],
                    acc: *mut <$t as Simd>::E,
                ) {
                    window5_avx512::<$t>(rows, up, m, out, acc)
                }
            }
        };
    }
    whole!(Avx512);
    whole!(Avx512F32);

    #[target_feature(enable = "avx512f,avx2,fma")]
    #[inline(never)]
    unsafe fn window5_avx512<S: Simd>(
        rows: [*const S::E; 5],
        up: *const S::E,
        m: usize,
        out: &[usize; 219],
        acc: *mut S::E,
    ) {
        window5::<S>(rows, up, m, out, acc)
    }
}
