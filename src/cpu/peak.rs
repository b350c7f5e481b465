//! This machine's multiply-add rate for the kernels in use (`vctx bench --peak`): the limit
//! the autocorrelation sums are measured against.
//!
//! Each thread runs [`CHAINS`] independent FMA chains on single registers of the dispatched
//! ISA (a ymm for AVX2, a zmm for AVX-512, a q register for NEON), enough to cover the FMA
//! latency on every core this targets (4 cycles x 2 pipes), so the rate is the FMA units'
//! throughput, not their latency.

use super::isa::{isa, Isa};
use super::simd::{Part, Real, MAX_LANES};
use crate::config::Precision;
use std::time::Instant;

/// Independent accumulators per thread (with the two operands, 12 registers: no spills on a
/// 16-register file).
const CHAINS: usize = 10;

/// The chains, `iters` steps each; returns their sum (so nothing is optimised away).
#[inline(always)]
unsafe fn chains<P: Part>(iters: u64) -> f64 {
    let b = [P::E::of(std::hint::black_box(0.999_999)); MAX_LANES];
    let c = [P::E::of(std::hint::black_box(1e-7)); MAX_LANES];
    let (b, c) = (P::load(b.as_ptr()), P::load(c.as_ptr()));
    let mut a = [P::zero(); CHAINS];
    for _ in 0..iters {
        for a in &mut a {
            *a = P::fma(*a, b, c);
        }
    }
    let mut total = 0.0;
    let mut out = [P::E::ZERO; MAX_LANES];
    for a in a {
        P::store(out.as_mut_ptr(), a);
        total += out[..P::W].iter().map(|v| v.get()).sum::<f64>();
    }
    total
}

/// Runs the chains in the ISA's single-register type; returns (lanes per register, sum).
fn run(precision: Precision, iters: u64) -> (usize, f64) {
    macro_rules! go {
        ($p:ty, $n:expr) => {
            (<$p as Part>::W, chains::<$p>($n))
        };
    }
    #[cfg(target_arch = "x86_64")]
    {
        use super::simd::x86::{Avx2Half, Avx2HalfF32, Avx512, Avx512F32};
        #[target_feature(enable = "avx512f,avx2,fma")]
        unsafe fn avx512(p: Precision, iters: u64) -> (usize, f64) {
            match p {
                Precision::F64 => go!(Avx512, iters),
                Precision::F32 => go!(Avx512F32, iters),
            }
        }
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2(p: Precision, iters: u64) -> (usize, f64) {
            match p {
                Precision::F64 => go!(Avx2Half, iters),
                Precision::F32 => go!(Avx2HalfF32, iters),
            }
        }
        match isa() {
            // SAFETY: isa() only reports features detected on this CPU.
            Isa::Avx512 => return unsafe { avx512(precision, iters) },
            Isa::Avx2 => return unsafe { avx2(precision, iters) },
            _ => {}
        }
    }
    #[cfg(target_arch = "aarch64")]
    if isa() == Isa::Neon {
        use super::simd::neon::{NeonQuarter, NeonQuarterF32};
        // SAFETY: NEON is part of every aarch64 CPU.
        return unsafe {
            match precision {
                Precision::F64 => go!(NeonQuarter, iters),
                Precision::F32 => go!(NeonQuarterF32, iters),
            }
        };
    }
    // SAFETY: the portable types need no CPU feature.
    unsafe {
        match precision {
            Precision::F64 => go!(super::simd::Portable, iters),
            Precision::F32 => go!(super::simd::Portable32, iters),
        }
    }
}

/// Vector-lane multiply-adds per second per thread, with `threads` threads running the chains
/// at once (so a shared core or a lower all-core clock shows), the best of three rounds of
/// about `seconds` each.
pub fn fma_rate(precision: Precision, threads: usize, seconds: f64) -> f64 {
    let threads = threads.max(1);
    // Calibrate the steps to the time asked for.
    let t = Instant::now();
    let (lanes, _) = run(precision, 1 << 20);
    let per_step = t.elapsed().as_secs_f64().max(1e-9) / (1u64 << 20) as f64;
    let iters = ((seconds / per_step) as u64).max(1 << 20);
    let mut best = 0.0f64;
    for _ in 0..3 {
        let t = Instant::now();
        std::thread::scope(|s| {
            let runs: Vec<_> = (0..threads)
                .map(|_| s.spawn(move || run(precision, iters).1))
                .collect();
            for r in runs {
                std::hint::black_box(r.join().expect("an FMA chain thread"));
            }
        });
        let secs = t.elapsed().as_secs_f64();
        best = best.max((iters * (CHAINS * lanes) as u64) as f64 / secs);
    }
    best
}

#[cfg(test)]
mod tests {
    /// The chains compute what they say: a ← a·b + c from 0, `n` times, is c·(1 − bⁿ)/(1 − b)
    /// in every lane of every chain.
    #[test]
    fn the_chains_compute_the_recurrence() {
        for precision in [super::Precision::F64, super::Precision::F32] {
            let (lanes, total) = super::run(precision, 1000);
            let (b, c) = (0.999_999f64, 1e-7f64);
            let want = c * (1.0 - b.powi(1000)) / (1.0 - b) * (lanes * super::CHAINS) as f64;
            let tol = match precision {
                super::Precision::F64 => 1e-12,
                super::Precision::F32 => 1e-3,
            };
            assert!(
                (total - want).abs() <= tol * want,
                "{precision:?}: {total} vs {want}"
            );
        }
    }
}
