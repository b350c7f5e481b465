//! Which vector instructions the CPU kernels use, detected once at run time (the binary itself
//! targets baseline x86-64, so it runs on any machine; on aarch64, NEON is always there).
//!
//! `VCTX_ISA=baseline|neon|avx2|avx512` caps the choice (to compare the paths, or to rule one
//! out); a request above what the CPU has falls back to the best it has.

use std::sync::OnceLock;

/// The kernel variants.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    Baseline,
    /// aarch64 NEON (f64x2 / f32x4, 32 registers).
    Neon,
    Avx2,
    Avx512,
}

impl Isa {
    /// The name used by `VCTX_ISA`.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Neon => "neon",
            Isa::Avx2 => "avx2",
            Isa::Avx512 => "avx512",
        }
    }
}

fn detect() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f") && has!("avx2") && has!("fma") {
            return Isa::Avx512;
        }
        if has!("avx2") && has!("fma") {
            return Isa::Avx2;
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        if std::arch::is_aarch64_feature_detected!("neon") {
            return Isa::Neon;
        }
    }
    Isa::Baseline
}

/// The variant in use: the best the CPU has, capped by `VCTX_ISA`.
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        let best = detect();
        let cap = match std::env::var("VCTX_ISA").as_deref() {
            Ok("baseline") => Isa::Baseline,
            Ok("neon") => Isa::Neon,
            Ok("avx2") => Isa::Avx2,
            _ => Isa::Avx512,
        };
        match best.min(cap) {
            // NEON is aarch64's only: elsewhere a cap at it is the baseline.
            Isa::Neon if !cfg!(target_arch = "aarch64") => Isa::Baseline,
            isa => isa,
        }
    })
}

/// Calls `fn(args) body` compiled for the ISA [`isa`] reports: the body is written once and
/// instantiated three times (AVX-512, AVX2 + FMA, baseline), so LLVM vectorises it for each
/// and `f64::mul_add` becomes an FMA instruction, not a library call. The body sees only its
/// arguments (the instances are plain functions) and must inline what it calls.
macro_rules! dispatch {
    (fn($($arg:ident : $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {{
        #[inline(always)]
        fn baseline($($arg: $ty),*) $(-> $ret)? $body
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn avx512($($arg: $ty),*) $(-> $ret)? $body
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2($($arg: $ty),*) $(-> $ret)? $body
        match $crate::cpu::isa::isa() {
            // SAFETY: isa() only reports features detected on this CPU.
            #[cfg(target_arch = "x86_64")]
            $crate::cpu::isa::Isa::Avx512 => unsafe { avx512($($arg),*) },
            #[cfg(target_arch = "x86_64")]
            $crate::cpu::isa::Isa::Avx2 => unsafe { avx2($($arg),*) },
            _ => baseline($($arg),*),
        }
    }};
}
pub(crate) use dispatch;
