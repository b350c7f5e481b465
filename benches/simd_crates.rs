//! Issue 32's question: could a maintained portable-SIMD crate carry the window kernels instead
//! of `src/cpu/simd/`? The same register-window pass, written once generic over `pulp::Simd`
//! (runtime dispatch by `pulp::Arch`), and once as the engine's kernels compile: intrinsics
//! inlined into a `#[target_feature(enable = "avx2,fma")]` function (what `Simd for Avx2Half`
//! is, op for op). The pass is a 3x3 one as `window3_16` cuts them: per reference vector u,
//! 9 order-1 accumulators (u times the 3x3 window) and 4 order-2 ones through one shared
//! product, every window vector an FMA's memory operand: 13 accumulators, 14 registers.
//! Both give the same sums (checked before timing); the figures are per row of 640 columns.
//!
//!     cargo bench --bench simd_crates
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

/// Vectors per row (640 f64 columns in 4-lane vectors) plus a margin of one on each side.
const M: usize = 160;

/// 13 sums over rows `r[0..3]` (vectors `1..=M`, margins 0 and M + 1), lane by lane.
mod pass {
    pub const ACCS: usize = 13;

    /// The order-2 second points of the product u · r1[j + 1]: (row, dx).
    pub const SECOND: [(usize, isize); 4] = [(0, -1), (0, 1), (2, 0), (2, 1)];

    #[cfg(target_arch = "x86_64")]
    pub mod intrinsics {
        use super::*;
        use std::arch::x86_64::*;

        /// # Safety
        /// AVX2 and FMA must be present; each row holds (M + 2) · 4 values.
        #[target_feature(enable = "avx2,fma")]
        pub unsafe fn sums(r: [&[f64]; 3], m: usize, out: &mut [[f64; 4]; ACCS]) {
            let at = |row: &[f64], j: isize| row.as_ptr().offset(j * 4);
            let mut acc = [_mm256_setzero_pd(); ACCS];
            for j in 1..=m as isize {
                let u = _mm256_loadu_pd(at(r[1], j));
                let mut k = 0;
                for row in r {
                    for dx in -1..=1 {
                        acc[k] = _mm256_fmadd_pd(u, _mm256_loadu_pd(at(row, j + dx)), acc[k]);
                        k += 1;
                    }
                }
                let p = _mm256_mul_pd(u, _mm256_loadu_pd(at(r[1], j + 1)));
                for (i, &(row, dx)) in SECOND.iter().enumerate() {
                    acc[9 + i] =
                        _mm256_fmadd_pd(p, _mm256_loadu_pd(at(r[row], j + dx)), acc[9 + i]);
                }
            }
            for (o, a) in out.iter_mut().zip(acc) {
                _mm256_storeu_pd(o.as_mut_ptr(), a);
            }
        }
    }

    /// The same pass generic over pulp's `Simd` (its widest f64 vector: 4 lanes on AVX2),
    /// vectors indexed with bounds checks (`checked`, safe Rust) or without.
    pub struct Pulp<'a> {
        pub r: [&'a [f64]; 3],
        pub m: usize,
        pub out: &'a mut [[f64; 4]; ACCS],
        pub checked: bool,
    }

    #[inline(always)]
    fn at<T: Copy>(v: &[T], i: usize, checked: bool) -> T {
        match checked {
            true => v[i],
            // SAFETY: the caller's indices stay within 0..=M + 1 (the rows' vectors).
            false => unsafe { *v.get_unchecked(i) },
        }
    }

    impl pulp::WithSimd for Pulp<'_> {
        type Output = ();

        #[inline(always)]
        fn with_simd<S: pulp::Simd>(self, simd: S) {
            let rows = self.r.map(|row| S::as_simd_f64s(row).0);
            let c = self.checked;
            let mut acc = [simd.splat_f64s(0.0); ACCS];
            for j in 1..=self.m {
                let u = at(rows[1], j, c);
                let mut k = 0;
                for row in rows {
                    for dx in 0..3 {
                        acc[k] = simd.mul_add_e_f64s(u, at(row, j + dx - 1, c), acc[k]);
                        k += 1;
                    }
                }
                let p = simd.mul_f64s(u, at(rows[1], j + 1, c));
                for (i, &(row, dx)) in SECOND.iter().enumerate() {
                    let v = at(rows[row], (j as isize + dx) as usize, c);
                    acc[9 + i] = simd.mul_add_e_f64s(p, v, acc[9 + i]);
                }
            }
            for (o, a) in self.out.iter_mut().zip(acc) {
                // pulp's vector is 4 lanes on AVX2 (as the intrinsics'); fewer elsewhere.
                let v: &[f64] = pulp::bytemuck::cast_slice(std::slice::from_ref(&a));
                o[..v.len()].copy_from_slice(v);
            }
        }
    }
}

fn rows() -> Vec<Vec<f64>> {
    (0..3)
        .map(|y| {
            (0..(M + 2) * 4)
                .map(|i| ((i * 7 + y * 13) % 17) as f64 / 17.0 - 0.4)
                .collect()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let data = rows();
    let r = [&data[0][..], &data[1][..], &data[2][..]];
    let arch = pulp::Arch::new();
    let mut by_pulp = [[0.0; 4]; pass::ACCS];
    arch.dispatch(pass::Pulp {
        r,
        m: M,
        out: &mut by_pulp,
        checked: true,
    });
    let mut g = c.benchmark_group("window pass, one 640-column f64 row");
    g.throughput(Throughput::Elements((M * 4) as u64));
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        let mut by_hand = [[0.0; 4]; pass::ACCS];
        // SAFETY: AVX2 and FMA detected; the rows hold (M + 2) · 4 values.
        unsafe { pass::intrinsics::sums(r, M, &mut by_hand) };
        for (a, b) in by_hand.iter().zip(&by_pulp) {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() <= 1e-12 * x.abs().max(1.0), "{x} vs {y}");
            }
        }
        g.bench_function("intrinsics (the engine's form)", |b| {
            b.iter(|| {
                // SAFETY: as above.
                unsafe { pass::intrinsics::sums(std::hint::black_box(r), M, &mut by_hand) };
                by_hand[0][0]
            })
        });
    }
    for (name, checked) in [
        ("pulp 0.22 (Arch::dispatch), safe indexing", true),
        ("pulp 0.22 (Arch::dispatch), unchecked", false),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                arch.dispatch(pass::Pulp {
                    r: std::hint::black_box(r),
                    m: M,
                    out: &mut by_pulp,
                    checked,
                });
                by_pulp[0][0]
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
