//! The register-window kernel for the full 3x3 table: three passes over a reference row, each
//! keeping the 3x3 neighbourhood in registers, so a step loads 3 vectors instead of one per mask.

use super::kernels::flush;
use crate::cpu::simd::Part;
use crate::masks::Disp;

/// The masks [`window3`] sums, in the order of its accumulators (the SPEC's 3x3 table).
pub(super) const WINDOW3: [&[Disp]; 35] = [
    &[],
    &[(-1, -1)],
    &[(-1, 0)],
    &[(-1, 1)],
    &[(0, -1)],
    &[(0, 0)],
    &[(-1, -1), (-1, -1)],
    &[(-1, -1), (-1, 0)],
    &[(-1, -1), (-1, 1)],
    &[(-1, -1), (0, -1)],
    &[(-1, -1), (0, 0)],
    &[(-1, -1), (0, 1)],
    &[(-1, -1), (1, -1)],
    &[(-1, -1), (1, 0)],
    &[(-1, -1), (1, 1)],
    &[(-1, 0), (-1, 0)],
    &[(-1, 0), (-1, 1)],
    &[(-1, 0), (0, -1)],
    &[(-1, 0), (0, 0)],
    &[(-1, 0), (1, -1)],
    &[(-1, 0), (1, 0)],
    &[(-1, 0), (1, 1)],
    &[(-1, 1), (-1, 1)],
    &[(-1, 1), (0, -1)],
    &[(-1, 1), (0, 0)],
    &[(-1, 1), (1, -1)],
    &[(-1, 1), (1, 0)],
    &[(-1, 1), (1, 1)],
    &[(0, -1), (0, -1)],
    &[(0, -1), (0, 0)],
    &[(0, -1), (0, 1)],
    &[(0, -1), (1, 1)],
    &[(0, 0), (0, 0)],
    &[(0, 1), (1, -1)],
    &[(1, -1), (1, 1)],
];

/// Accumulators of each of [`window3`]'s passes.
pub(super) const WINDOW3_PASSES: [usize; 3] = [15, 13, 7];

/// The full 3x3 table of one reference row in three passes, each keeping a sliding window of
/// the 3x3 neighbourhood in registers: a step loads one new vector per window row (and u),
/// where the groups load one vector per mask. `rows[dy + 1]` is the interleaved row dy at the
/// vector of column −1 (so dx is vector j + 1 + dx); u is the window's centre for the vectors
/// `centre` and is read from `u` (the reference row with the points not summed zeroed)
/// elsewhere; `out[k]` is the accumulator of [`WINDOW3`]`[k]`.
#[inline(always)]
pub(super) unsafe fn window3<S: Part>(
    rows: [*const S::E; 3],
    u: *const S::E,
    centre: std::ops::Range<usize>,
    m: usize,
    out: &[usize; 35],
    acc: *mut S::E,
) {
    // Window vectors: n = row −1, c = row 0, s = row +1; suffix 0, 1, 2 = dx −1, 0, +1.
    macro_rules! window {
        ($( $row:ident = $src:expr ),*;
         |$j:ident, $u:ident, $($w:ident),*| centre $c:ident $body:block) => {{
            $( let mut $row = [S::load($src), S::load($src.add(S::L)), S::zero()]; )*
            for $j in 0..m {
                let o = ($j + 2) * S::L;
                $( $row[2] = S::load($src.add(o)); )*
                let [$($w),*] = [$($row),*];
                let $u = if centre.contains(&$j) {
                    $c[1]
                } else {
                    S::load(u.add($j * S::L))
                };
                $body
                $( $row = [$row[1], $row[2], $row[2]]; )*
            }
        }};
    }
    let [rn, rc, rs] = rows;
    // Pass 1: order 0, order 1, and the nine masks with a_1 = (−1, −1).
    let mut a = [S::zero(); 15];
    window!(wn = rn, wc = rc, ws = rs; |j, u, n, c, s| centre c {
        a[0] = S::add(a[0], u);
        a[1] = S::fma(u, n[0], a[1]);
        a[2] = S::fma(u, n[1], a[2]);
        a[3] = S::fma(u, n[2], a[3]);
        a[4] = S::fma(u, c[0], a[4]);
        a[5] = S::fma(u, c[1], a[5]);
        let p = S::mul(u, n[0]);
        let seconds = [n[0], n[1], n[2], c[0], c[1], c[2], s[0], s[1], s[2]];
        for (k, w) in seconds.into_iter().enumerate() {
            a[6 + k] = S::fma(p, w, a[6 + k]);
        }
    });
    flush::<S>(&a, &out[0..], acc);
    // Pass 2: a_1 = (−1, 0) and (−1, 1).
    let mut a = [S::zero(); 13];
    window!(wn = rn, wc = rc, ws = rs; |j, u, n, c, s| centre c {
        let p = S::mul(u, n[1]);
        for (k, w) in [n[1], n[2], c[0], c[1], s[0], s[1], s[2]].into_iter().enumerate() {
            a[k] = S::fma(p, w, a[k]);
        }
        let p = S::mul(u, n[2]);
        for (k, w) in [n[2], c[0], c[1], s[0], s[1], s[2]].into_iter().enumerate() {
            a[7 + k] = S::fma(p, w, a[7 + k]);
        }
    });
    flush::<S>(&a, &out[15..], acc);
    // Pass 3: a_1 in row 0 or below (row −1 is not read).
    // u·c[0] is the step before's u·c[2] (both the product of columns x − 1 and x) when both
    // steps read u from the ring: one multiplication of 42 saved.
    let mut a = [S::zero(); 7];
    let mut q = S::zero();
    window!(wc = rc, ws = rs; |j, u, c, s| centre c {
        let p = if j > centre.start && j < centre.end {
            q
        } else {
            S::mul(u, c[0])
        };
        for (k, w) in [c[0], c[1], c[2], s[2]].into_iter().enumerate() {
            a[k] = S::fma(p, w, a[k]);
        }
        a[4] = S::fma(S::mul(u, c[1]), c[1], a[4]);
        q = S::mul(u, c[2]);
        a[5] = S::fma(q, s[0], a[5]);
        a[6] = S::fma(S::mul(u, s[0]), s[2], a[6]);
    });
    flush::<S>(&a, &out[28..], acc);
}
