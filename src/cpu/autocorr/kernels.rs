//! The row-pass kernels of the mask groups (see [`super::plan`]): Σ u·v·q_j over the lane
//! vectors of one reference row, with enough independent FMA chains in flight.

use crate::cpu::simd::{Part, Simd};

/// Σ_j u·v·q_k (v = None: Σ_j u·q_k) over `m` lane vectors, added into the lane accumulators
/// `acc[k]`. With few masks two vectors go per step, so enough FMA chains are in flight.
#[inline(always)]
pub(super) unsafe fn sums<S: Simd, const N: usize>(
    u: *const S::E,
    v: Option<*const S::E>,
    q: [*const S::E; N],
    m: usize,
    acc: [*mut S::E; N],
) {
    // A macro, not a closure: a closure does not inherit the caller's target features (and
    // was left out of line for AVX2, turning every intrinsic into a call).
    macro_rules! prod {
        ($o:expr) => {
            match v {
                Some(v) => S::mul(S::load(u.add($o)), S::load(v.add($o))),
                None => S::load(u.add($o)),
            }
        };
    }
    let mut a0 = [S::zero(); N];
    let mut j = 0;
    if 2 * (N + 2) * S::REGS <= S::FILE {
        let mut a1 = [S::zero(); N];
        while j + 2 <= m {
            let (o0, o1) = (j * S::L, (j + 1) * S::L);
            let (p0, p1) = (prod!(o0), prod!(o1));
            for k in 0..N {
                a0[k] = S::fma(p0, S::load(q[k].add(o0)), a0[k]);
                a1[k] = S::fma(p1, S::load(q[k].add(o1)), a1[k]);
            }
            j += 2;
        }
        for k in 0..N {
            a0[k] = S::add(a0[k], a1[k]);
        }
    }
    while j < m {
        let o = j * S::L;
        let p = prod!(o);
        for k in 0..N {
            a0[k] = S::fma(p, S::load(q[k].add(o)), a0[k]);
        }
        j += 1;
    }
    for k in 0..N {
        S::store(acc[k], S::add(S::load(acc[k]), a0[k]));
    }
}

/// Σ_j u·v_k·q_k over `m` lane vectors, each k with its own rows, into `acc[k]`.
#[inline(always)]
pub(super) unsafe fn pair_sums<S: Simd, const N: usize>(
    u: *const S::E,
    v: [*const S::E; N],
    q: [*const S::E; N],
    m: usize,
    acc: [*mut S::E; N],
) {
    let mut a = [S::zero(); N];
    for j in 0..m {
        let o = j * S::L;
        let uj = S::load(u.add(o));
        for k in 0..N {
            a[k] = S::fma(S::mul(uj, S::load(v[k].add(o))), S::load(q[k].add(o)), a[k]);
        }
    }
    for k in 0..N {
        S::store(acc[k], S::add(S::load(acc[k]), a[k]));
    }
}

/// Σ_j u over `m` lane vectors into `acc` (order 0), four chains so additions overlap.
#[inline(always)]
pub(super) unsafe fn sum0<S: Simd>(u: *const S::E, m: usize, acc: *mut S::E) {
    let mut a = [S::zero(); 4];
    let mut j = 0;
    while j + 4 <= m {
        for (k, a) in a.iter_mut().enumerate() {
            *a = S::add(*a, S::load(u.add((j + k) * S::L)));
        }
        j += 4;
    }
    while j < m {
        a[0] = S::add(a[0], S::load(u.add(j * S::L)));
        j += 1;
    }
    let total = S::add(S::add(a[0], a[1]), S::add(a[2], a[3]));
    S::store(acc, S::add(S::load(acc), total));
}

/// Adds a window kernel pass's lane accumulators `a` into `acc`, accumulator k at output
/// `out[k]` (one vector per output).
#[inline(always)]
pub(super) unsafe fn flush<S: Part>(a: &[S::V], out: &[usize], acc: *mut S::E) {
    for (a, &o) in a.iter().zip(out) {
        let p = acc.add(o * S::L);
        S::store(p, S::add(S::load(p), *a));
    }
}
