//! Band-pass and low-pass image pyramids (SPEC §2).
//!
//! Kernel B = [1, 4, 6, 4, 1] / 16 ([`BINOMIAL5`]), separable, rows then columns, reflect-101
//! border (`c b | a b c ... | b a`).
//!
//! - Octave spacing: OpenCV's `pyrDown` / `pyrUp` ([`pyr_down`], [`pyr_up`]); band k is
//!   G_k − pyr_up(G_{k+1}) (laplace) or G_k (gauss), G_0 the image.
//! - Half-octave spacing: G_0 = B∗I; even k: G_{k+1} = B∗G_k; odd k: G_{k+1} = decimate(B∗B∗G_k);
//!   band k = G_k minus the next level before decimation (laplace) or G_k (gauss).
//!
//! [`Pyramid`] is a plan for one input size: it owns every level and band and allocates nothing
//! per frame.

use crate::config::{Filter, ScaleDist};
use crate::plane::Plane;

/// The binomial kernel taps, the one source for CPU and GPU.
pub const BINOMIAL5: [f64; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];

/// OpenCV's `borderInterpolate(p, len, BORDER_REFLECT_101)`: `... c b | a b c ... | b a ...`.
#[inline]
pub fn reflect101(p: isize, len: usize) -> usize {
    let n = len as isize;
    if n == 1 {
        return 0;
    }
    let mut p = p;
    while p < 0 || p >= n {
        p = if p < 0 { -p } else { 2 * (n - 1) - p };
    }
    p as usize
}

/// One 5-tap binomial sum of `s` at x with reflect-101 beyond the ends.
#[inline]
fn tap5_reflect(s: &[f64], x: isize) -> f64 {
    let n = s.len();
    let v = |d: isize| s[reflect101(x + d, n)];
    (v(-2) + v(2)) * BINOMIAL5[0] + (v(-1) + v(1)) * BINOMIAL5[1] + v(0) * BINOMIAL5[2]
}

/// Horizontal binomial pass of one row.
fn blur_row(src: &[f64], dst: &mut [f64]) {
    let n = src.len();
    let [k0, k1, k2, _, _] = BINOMIAL5;
    if n < 5 {
        for (x, d) in dst.iter_mut().enumerate() {
            *d = tap5_reflect(src, x as isize);
        }
        return;
    }
    for x in [0, 1, n - 2, n - 1] {
        dst[x] = tap5_reflect(src, x as isize);
    }
    // Interior: no border; written so LLVM vectorises it.
    for ((((d, a), b), (c, e)), f) in dst[2..n - 2]
        .iter_mut()
        .zip(&src[0..n - 4])
        .zip(&src[1..n - 3])
        .zip(src[2..n - 2].iter().zip(&src[3..n - 1]))
        .zip(&src[4..n])
    {
        *d = (a + f) * k0 + (b + e) * k1 + c * k2;
    }
}

/// Vertical binomial pass producing output row y of `dst` from `src` (same size).
fn blur_col_row(src: &Plane, y: usize, out: &mut [f64]) {
    let h = src.height as isize;
    let [k0, k1, k2, _, _] = BINOMIAL5;
    let r = |d: isize| src.row(reflect101(y as isize + d, h as usize));
    let (rm2, rm1, r0, rp1, rp2) = (r(-2), r(-1), r(0), r(1), r(2));
    for (i, o) in out.iter_mut().enumerate() {
        *o = (rm2[i] + rp2[i]) * k0 + (rm1[i] + rp1[i]) * k1 + r0[i] * k2;
    }
}

/// dst = B ∗ src (same size, reflect-101); `tmp` holds the horizontal pass.
pub fn blur(src: &Plane, dst: &mut Plane, tmp: &mut Plane) {
    tmp.resize(src.width, src.height);
    dst.resize(src.width, src.height);
    for y in 0..src.height {
        blur_row(src.row(y), tmp.row_mut(y));
    }
    for y in 0..src.height {
        blur_col_row(tmp, y, dst.row_mut(y));
    }
}

/// Keeps even rows and columns: size ceil(h/2) x ceil(w/2).
pub fn decimate(src: &Plane, dst: &mut Plane) {
    let (w, h) = (src.width.div_ceil(2), src.height.div_ceil(2));
    dst.resize(w, h);
    for y in 0..h {
        let s = src.row(2 * y);
        for (x, d) in dst.row_mut(y).iter_mut().enumerate() {
            *d = s[2 * x];
        }
    }
}

/// OpenCV `pyrDown`: blur with B (reflect-101), keep even rows and columns.
pub fn pyr_down(src: &Plane, dst: &mut Plane, tmp: &mut Plane) {
    let (w, h) = (src.width.div_ceil(2), src.height.div_ceil(2));
    // Horizontal pass at even columns only, then vertical at even rows.
    tmp.resize(w, src.height);
    for y in 0..src.height {
        let s = src.row(y);
        let t = tmp.row_mut(y);
        for (x, o) in t.iter_mut().enumerate() {
            *o = tap5_reflect(s, 2 * x as isize);
        }
    }
    dst.resize(w, h);
    let [k0, k1, k2, _, _] = BINOMIAL5;
    for y in 0..h {
        let r = |d: isize| tmp.row(reflect101(2 * y as isize + d, src.height));
        let (rm2, rm1, r0, rp1, rp2) = (r(-2), r(-1), r(0), r(1), r(2));
        for (i, o) in dst.row_mut(y).iter_mut().enumerate() {
            *o = (rm2[i] + rp2[i]) * k0 + (rm1[i] + rp1[i]) * k1 + r0[i] * k2;
        }
    }
}

/// One line of OpenCV's `pyrUp` expansion (unscaled, ×8 of the 1-D result): output sample 2i
/// is s[i−1] + 6 s[i] + s[i+1], sample 2i+1 is 4 (s[i] + s[i+1]); at the start s[−1] = s[1]
/// (reflect-101), at the end s[n] = s[n−1] (OpenCV repeats the last sample). `out.len()` may be
/// 2n or 2n − 1.
fn expand_line(
    get: impl Fn(usize) -> f64,
    n: usize,
    mut put: impl FnMut(usize, f64),
    out_len: usize,
) {
    for i in 0..n {
        let s = get(i);
        let prev = if i > 0 {
            get(i - 1)
        } else if n > 1 {
            get(1)
        } else {
            s
        };
        let next = if i + 1 < n { get(i + 1) } else { s };
        if 2 * i < out_len {
            put(2 * i, prev + 6.0 * s + next);
        }
        if 2 * i + 1 < out_len {
            put(2 * i + 1, 4.0 * (s + next));
        }
    }
}

/// OpenCV `pyrUp(src, dstsize = (width, height))` for width ∈ {2w_s − 1, 2w_s} (likewise height):
/// zeros inserted, filtered with 4·B⊗B, left/top reflect-101, right/bottom last sample repeated.
pub fn pyr_up(src: &Plane, width: usize, height: usize, dst: &mut Plane, tmp: &mut Plane) {
    debug_assert!(width.div_ceil(2) == src.width && height.div_ceil(2) == src.height);
    tmp.resize(width, src.height);
    for y in 0..src.height {
        let s = src.row(y);
        let t = &mut tmp.data[y * width..(y + 1) * width];
        expand_line(|i| s[i], src.width, |x, v| t[x] = v, width);
    }
    dst.resize(width, height);
    let scale = 1.0 / 64.0;
    for x in 0..width {
        let t = &*tmp;
        let d = &mut dst.data;
        expand_line(
            |i| t.data[i * width + x],
            src.height,
            |y, v| d[y * width + x] = v * scale,
            height,
        );
    }
}

/// The size (width, height) of every band for a base image of `width` x `height`.
pub fn band_sizes(
    dist: ScaleDist,
    scales: usize,
    width: usize,
    height: usize,
) -> Vec<(usize, usize)> {
    let (mut w, mut h) = (width, height);
    let mut out = Vec::with_capacity(scales);
    for k in 0..scales {
        out.push((w, h));
        let decimates = match dist {
            ScaleDist::Octave => true,
            ScaleDist::HalfOctave => k % 2 == 1,
        };
        if decimates {
            w = w.div_ceil(2);
            h = h.div_ceil(2);
        }
    }
    out
}

/// Number of halvings between the base image and the last band.
pub fn halvings_to_last_band(dist: ScaleDist, scales: usize) -> u32 {
    match dist {
        ScaleDist::Octave => scales as u32 - 1,
        ScaleDist::HalfOctave => (scales as u32 - 1) / 2,
    }
}

/// Smallest n with ceil^k(n / 2) >= m (k halvings): (m − 1)·2^k + 1.
pub fn min_size_for(m: usize, halvings: u32) -> usize {
    (m.max(1) - 1) * (1usize << halvings) + 1
}

/// A pyramid plan for one base size: owns every level, band and scratch plane.
#[derive(Debug, Clone)]
pub struct Pyramid {
    dist: ScaleDist,
    filter: Filter,
    scales: usize,
    width: usize,
    height: usize,
    /// The bands, finest first.
    pub bands: Vec<Plane>,
    cur: Plane,
    next: Plane,
    n1: Plane,
    n2: Plane,
    tmp: Plane,
}

impl Pyramid {
    /// A plan for `width` x `height` base images (sizes are checked by [`crate::FeatureSpec`]).
    pub fn new(
        dist: ScaleDist,
        filter: Filter,
        scales: usize,
        width: usize,
        height: usize,
    ) -> Self {
        let bands = band_sizes(dist, scales, width, height)
            .into_iter()
            .map(|(w, h)| Plane::zeros(w, h))
            .collect();
        let z = || Plane::zeros(width, height);
        Pyramid {
            dist,
            filter,
            scales,
            width,
            height,
            bands,
            cur: z(),
            next: z(),
            n1: z(),
            n2: z(),
            tmp: z(),
        }
    }

    /// The base size this plan was made for.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Builds every band of `image` (which must have the plan's size).
    pub fn build(&mut self, image: &Plane) {
        assert_eq!(
            (image.width, image.height),
            (self.width, self.height),
            "pyramid plan size"
        );
        match self.dist {
            ScaleDist::Octave => self.build_octave(image),
            ScaleDist::HalfOctave => self.build_half_octave(image),
        }
    }

    fn build_octave(&mut self, image: &Plane) {
        let laplace = self.filter == Filter::Laplace;
        self.cur.clone_from(image);
        for k in 0..self.scales {
            let last = k + 1 == self.scales;
            if laplace || !last {
                pyr_down(&self.cur, &mut self.next, &mut self.tmp);
            }
            let band = &mut self.bands[k];
            if laplace {
                pyr_up(
                    &self.next,
                    self.cur.width,
                    self.cur.height,
                    &mut self.n1,
                    &mut self.tmp,
                );
                for ((b, g), u) in band.data.iter_mut().zip(&self.cur.data).zip(&self.n1.data) {
                    *b = g - u;
                }
            } else {
                band.data.copy_from_slice(&self.cur.data);
            }
            std::mem::swap(&mut self.cur, &mut self.next);
        }
    }

    fn build_half_octave(&mut self, image: &Plane) {
        let laplace = self.filter == Filter::Laplace;
        blur(image, &mut self.cur, &mut self.tmp);
        for k in 0..self.scales {
            let last = k + 1 == self.scales;
            let need_next = laplace || !last;
            let odd = k % 2 == 1;
            if need_next {
                blur(&self.cur, &mut self.n1, &mut self.tmp);
                if odd {
                    blur(&self.n1, &mut self.n2, &mut self.tmp);
                }
            }
            let band = &mut self.bands[k];
            if laplace {
                let low = if odd { &self.n2 } else { &self.n1 };
                for ((b, g), l) in band.data.iter_mut().zip(&self.cur.data).zip(&low.data) {
                    *b = g - l;
                }
            } else {
                band.data.copy_from_slice(&self.cur.data);
            }
            if need_next && !last {
                if odd {
                    decimate(&self.n2, &mut self.cur);
                } else {
                    std::mem::swap(&mut self.cur, &mut self.n1);
                }
            }
        }
    }
}
