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
use crate::cpu::simd::Real;
use crate::plane::Plane;
use rayon::prelude::*;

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

/// The binomial taps as integers: B = [`TAPS`] / 16. Both passes sum unnormalised (16·B, with
/// two FMAs) and the horizontal (second) pass scales by 1/256 once, a power of two, so the only
/// roundings are those of the sums: 4 operations a pass instead of 7.
const TAPS: [f64; 5] = [
    BINOMIAL5[0] * 16.0,
    BINOMIAL5[1] * 16.0,
    BINOMIAL5[2] * 16.0,
    BINOMIAL5[3] * 16.0,
    BINOMIAL5[4] * 16.0,
];

/// 16 · (B applied at the centre sample c of a, b, c, d, e).
#[inline(always)]
fn tap5<E: Real>(a: E, b: E, c: E, d: E, e: E) -> E {
    let k = |i: usize| E::of(TAPS[i]);
    c.mul_add(k(2), (b + d).mul_add(k(1), (a + e) * k(0)))
}

/// 16 · (one 5-tap binomial sum of `s` at x) with reflect-101 beyond the ends.
#[inline(always)]
pub(crate) fn tap5_reflect<E: Real>(s: &[E], x: isize) -> E {
    let n = s.len();
    let v = |d: isize| s[reflect101(x + d, n)];
    tap5(v(-2), v(-1), v(0), v(1), v(2))
}

/// Vertical binomial pass, unnormalised: `out` = 16 · (B applied to the source rows
/// y − 2 ..= y + 2, border rows already reflected). The first half of every blur.
#[inline(always)]
pub(crate) fn blur_column<E: Real>(rows: [&[E]; 5], out: &mut [E]) {
    let [rm2, rm1, r0, rp1, rp2] = rows;
    for (((o, (a, e)), (b, d)), c) in out
        .iter_mut()
        .zip(rm2.iter().zip(rp2))
        .zip(rm1.iter().zip(rp1))
        .zip(r0)
    {
        *o = tap5(*a, *b, *c, *d, *e);
    }
}

/// `dst[i] = src[2 i]`: the even columns of a row (the half-octave cascade's decimation, in
/// [`decimate`] and as the streamed engine makes E_{o+1} from H_o), compiled for the CPU's ISA
/// so that LLVM gathers the even lanes with shuffles rather than one value at a time.
pub(crate) fn decimate_row(src: &[f64], dst: &mut [f64]) {
    assert!(src.len() >= 2 * dst.len() - 1 || dst.is_empty());
    crate::cpu::isa::dispatch!(fn(src: &[f64], dst: &mut [f64]) {
        let pairs = dst.len().min(src.len() / 2);
        for (d, s) in dst[..pairs].iter_mut().zip(src.chunks_exact(2)) {
            *d = s[0];
        }
        if pairs < dst.len() {
            dst[pairs] = src[2 * pairs];
        }
    })
}

/// 1/256: the two unnormalised passes' 16 · 16, a power of two (so exact).
const SCALE: f64 = 1.0 / 256.0;

/// Horizontal binomial pass of a [`blur_column`] row, scaled back by 1/256: `dst` = B ∗ B of
/// the source rows. The second half of every blur.
#[inline(always)]
pub(crate) fn blur_row(src: &[f64], dst: &mut [f64]) {
    let n = src.len();
    if n < 5 {
        for (x, d) in dst.iter_mut().enumerate() {
            *d = tap5_reflect(src, x as isize) * SCALE;
        }
        return;
    }
    blur_row_borders(src, dst);
    // Interior: no border; written so LLVM vectorises it.
    for ((((d, a), b), (c, e)), f) in dst[2..n - 2]
        .iter_mut()
        .zip(&src[0..n - 4])
        .zip(&src[1..n - 3])
        .zip(src[2..n - 2].iter().zip(&src[3..n - 1]))
        .zip(&src[4..n])
    {
        *d = tap5(*a, *b, *c, *e, *f) * SCALE;
    }
}

/// The four border outputs of [`blur_row`] (n ≥ 5), reflect-101 written out.
#[inline(always)]
fn blur_row_borders(src: &[f64], dst: &mut [f64]) {
    let n = src.len();
    dst[0] = tap5(src[2], src[1], src[0], src[1], src[2]) * SCALE;
    dst[1] = tap5(src[1], src[0], src[1], src[2], src[3]) * SCALE;
    dst[n - 2] = tap5(src[n - 4], src[n - 3], src[n - 2], src[n - 1], src[n - 2]) * SCALE;
    dst[n - 1] = tap5(src[n - 3], src[n - 2], src[n - 1], src[n - 2], src[n - 3]) * SCALE;
}

/// One output row of B ∗ src from its source rows y − 2 ..= y + 2 (border rows already
/// reflected): the vertical pass into `tmp` (one row), then the horizontal pass into `out`.
/// Vertical first, so a blur needs no ring of its own: its input rows are read where they are.
/// The one formula every blur uses.
#[inline(always)]
pub(crate) fn blur_output_row(rows: [&[f64]; 5], tmp: &mut [f64], out: &mut [f64]) {
    blur_column(rows, tmp);
    blur_row(tmp, out);
}

/// Rows per chunk of a `height`-row pass over rows of `width` values: about 16k values, at least
/// 8 rows, when the chunks run in `parallel`; else the whole pass is one chunk.
fn rows_per_chunk(width: usize, height: usize, parallel: bool) -> usize {
    if parallel {
        (16384 / width.max(1)).max(8)
    } else {
        height.max(1)
    }
}

/// Output rows [y0, y1) of dst = B ∗ src, vertical pass first ([`blur_output_row`]): the
/// source rows are read in place and `tmp` is one row, so nothing full-size is written but the
/// output (the pyramid is memory-bound otherwise).
fn blur_rows(src: &Plane, y0: usize, y1: usize, out: &mut [f64], tmp: &mut [f64], diff: Diff) {
    crate::cpu::isa::dispatch!(fn(src: &Plane, y0: usize, y1: usize, out: &mut [f64], tmp: &mut [f64], diff: Diff) {
        blur_rows_impl(src, y0, y1, out, tmp, diff)
    })
}

#[inline(always)]
fn blur_rows_impl(
    src: &Plane,
    y0: usize,
    y1: usize,
    out: &mut [f64],
    tmp: &mut [f64],
    mut diff: Diff,
) {
    let (w, h) = (src.width, src.height);
    for y in y0..y1 {
        let r = |d: isize| src.row(reflect101(y as isize + d, h));
        let o = &mut out[(y - y0) * w..(y - y0 + 1) * w];
        blur_output_row([r(-2), r(-1), r(0), r(1), r(2)], &mut tmp[..w], o);
        if let Some((minuend, band)) = diff.as_mut() {
            let i = (y - y0) * w..(y - y0 + 1) * w;
            sub_into(&mut band[i], &minuend[y * w..(y + 1) * w], o);
        }
    }
}

/// A band written along with a blur: band = minuend − blurred, row by row while both are hot.
type Diff<'a> = Option<(&'a [f64], &'a mut [f64])>;

/// dst = B ∗ src (same size, reflect-101). `tmp` holds one vertically blurred row per chunk
/// (grown, never shrunk). Row chunks are spread over the current rayon pool when `parallel`.
pub fn blur_with(src: &Plane, dst: &mut Plane, tmp: &mut Vec<f64>, parallel: bool) {
    blur_diff(src, dst, None, tmp, parallel)
}

/// [`blur_with`], also writing `band = minuend − dst` when `band` is given (minuend, band and
/// src of one size).
fn blur_diff(
    src: &Plane,
    dst: &mut Plane,
    band: Option<(&Plane, &mut Plane)>,
    tmp: &mut Vec<f64>,
    parallel: bool,
) {
    let (w, h) = (src.width, src.height);
    dst.resize(w, h);
    let rows = rows_per_chunk(w, h, parallel);
    let chunks = h.div_ceil(rows);
    if tmp.len() < chunks * w {
        tmp.resize(chunks * w, 0.0);
    }
    let rows_tmp = &mut tmp[..chunks * w];
    let (minuend, band): (&[f64], &mut [f64]) = match band {
        Some((m, b)) => {
            debug_assert!(m.width == w && m.height == h && b.width == w && b.height == h);
            (&m.data, &mut b.data)
        }
        None => (&[], &mut []),
    };
    let with_band = !band.is_empty();
    if chunks > 1 {
        // An empty band splits into no chunks: pad the zip with empty slices instead.
        let mut bands: Vec<&mut [f64]> = if with_band {
            band.chunks_mut(rows * w).collect()
        } else {
            Vec::new()
        };
        bands.resize_with(chunks, Default::default);
        dst.data
            .par_chunks_mut(rows * w)
            .zip(rows_tmp.par_chunks_mut(w))
            .zip(bands.into_par_iter())
            .enumerate()
            .for_each(|(c, ((out, tmp), b))| {
                let y0 = c * rows;
                let diff = if with_band { Some((minuend, b)) } else { None };
                blur_rows(src, y0, (y0 + rows).min(h), out, tmp, diff)
            });
    } else if h > 0 {
        let diff = if with_band {
            Some((minuend, band))
        } else {
            None
        };
        blur_rows(src, 0, h, &mut dst.data, rows_tmp, diff);
    }
}

/// dst = B ∗ src (same size, reflect-101); `tmp` holds the horizontal pass.
pub fn blur(src: &Plane, dst: &mut Plane, tmp: &mut Plane) {
    blur_with(src, dst, &mut tmp.data, false);
}

/// Keeps even rows and columns: size ceil(h/2) x ceil(w/2).
pub fn decimate(src: &Plane, dst: &mut Plane) {
    let (w, h) = (src.width.div_ceil(2), src.height.div_ceil(2));
    dst.resize(w, h);
    for y in 0..h {
        decimate_row(src.row(2 * y), dst.row_mut(y));
    }
}

/// OpenCV `pyrDown`: blur with B (reflect-101), keep even rows and columns.
pub fn pyr_down(src: &Plane, dst: &mut Plane, tmp: &mut Plane) {
    pyr_down_with(src, dst, &mut tmp.data);
}

/// [`pyr_down`] with a horizontal-pass buffer that is grown, never shrunk.
pub fn pyr_down_with(src: &Plane, dst: &mut Plane, tmp: &mut Vec<f64>) {
    pyr_down_par(src, dst, tmp, false)
}

/// [`pyr_down_with`], its row chunks spread over the current rayon pool when `parallel` (`tmp`
/// then holds one vertically blurred row per chunk). Every output row is computed the same way
/// either way, so the bits do not depend on it.
fn pyr_down_par(src: &Plane, dst: &mut Plane, tmp: &mut Vec<f64>, parallel: bool) {
    let (w, h) = (src.width.div_ceil(2), src.height.div_ceil(2));
    dst.resize(w, h);
    let rows = rows_per_chunk(w, h, parallel);
    let (chunks, sw) = (h.div_ceil(rows).max(1), src.width);
    if tmp.len() < chunks * sw {
        tmp.resize(chunks * sw, 0.0);
    }
    if chunks > 1 {
        dst.data
            .par_chunks_mut(rows * w)
            .zip(tmp.par_chunks_mut(sw))
            .enumerate()
            .for_each(|(c, (out, t))| pyr_down_rows(src, c * rows, out, t));
    } else {
        pyr_down_rows(src, 0, &mut dst.data, &mut tmp[..sw]);
    }
}

/// Output rows y0.. of `pyr_down(src)` into `out` (whole rows); `tmp` is one source row.
fn pyr_down_rows(src: &Plane, y0: usize, out: &mut [f64], tmp: &mut [f64]) {
    // The taps are FMAs: compiled for the CPU's features (a plain call of `mul_add` would be a
    // library call per sample).
    crate::cpu::isa::dispatch!(fn(src: &Plane, y0: usize, out: &mut [f64], tmp: &mut [f64]) {
        pyr_down_rows_impl(src, y0, out, tmp)
    })
}

#[inline(always)]
fn pyr_down_rows_impl(src: &Plane, y0: usize, out: &mut [f64], tmp: &mut [f64]) {
    // Vertical pass at even rows only, then horizontal at even columns ([`blur_output_row`]'s
    // formula at the kept samples).
    let w = src.width.div_ceil(2);
    for (i, d) in out.chunks_mut(w).enumerate() {
        let y = y0 + i;
        let r = |dy: isize| src.row(reflect101(2 * y as isize + dy, src.height));
        blur_column([r(-2), r(-1), r(0), r(1), r(2)], tmp);
        for (x, o) in d.iter_mut().enumerate() {
            *o = tap5_reflect(tmp, 2 * x as isize) * SCALE;
        }
    }
}

/// One line of OpenCV's `pyrUp` expansion (unscaled, ×8 of the 1-D result): output sample 2i
/// is `s[i−1] + 6 s[i] + s[i+1]`, sample 2i+1 is `4 (s[i] + s[i+1])`; at the start
/// `s[−1] = s[1]` (reflect-101), at the end `s[n] = s[n−1]` (OpenCV repeats the last sample). `out.len()` may be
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
    pyr_up_with(src, width, height, dst, &mut tmp.data);
}

/// [`pyr_up`] with a horizontal-pass buffer that is grown, never shrunk.
pub fn pyr_up_with(src: &Plane, width: usize, height: usize, dst: &mut Plane, tmp: &mut Vec<f64>) {
    pyr_up_par(src, width, height, dst, tmp, false)
}

/// [`pyr_up_with`], both passes in row chunks spread over the current rayon pool when
/// `parallel` (every output row is computed the same way either way: the same bits).
fn pyr_up_par(
    src: &Plane,
    width: usize,
    height: usize,
    dst: &mut Plane,
    tmp: &mut Vec<f64>,
    parallel: bool,
) {
    debug_assert!(width.div_ceil(2) == src.width && height.div_ceil(2) == src.height);
    let (sw, sh) = (src.width, src.height);
    let n = width * sh;
    if tmp.len() < n {
        tmp.resize(n, 0.0);
    }
    let tmp = &mut tmp[..n];
    // Source rows per chunk (each makes two output rows).
    let rows = rows_per_chunk(2 * width, sh, parallel);
    // The horizontal pass: each source row expanded to `width` samples.
    let expand = |(t, s): (&mut [f64], &[f64])| {
        for (t, s) in t.chunks_mut(width).zip(s.chunks(sw)) {
            expand_line(|i| s[i], sw, |x, v| t[x] = v, width);
        }
    };
    if sh > rows {
        tmp.par_chunks_mut(rows * width)
            .zip(src.data.par_chunks(rows * sw))
            .for_each(expand);
    } else {
        expand((&mut *tmp, &src.data));
    }
    dst.resize(width, height);
    // The vertical pass: rows 2i and 2i+1 from source rows i−1, i, i+1.
    let tmp = &*tmp;
    let vertical = |(c, d): (usize, &mut [f64])| {
        let scale = 1.0 / 64.0;
        let row = |i: usize| &tmp[i * width..(i + 1) * width];
        for (k, d) in d.chunks_mut(2 * width).enumerate() {
            let i = c * rows + k;
            let cur = row(i);
            let prev = row(if i > 0 {
                i - 1
            } else if sh > 1 {
                1
            } else {
                0
            });
            let next = row(if i + 1 < sh { i + 1 } else { i });
            let (even, odd) = d.split_at_mut(width);
            for (((o, p), c), n) in even.iter_mut().zip(prev).zip(cur).zip(next) {
                *o = (p + 6.0 * c + n) * scale;
            }
            // Absent when the height is odd and this is the last source row.
            for ((o, c), n) in odd.iter_mut().zip(cur).zip(next) {
                *o = 4.0 * (c + n) * scale;
            }
        }
    };
    if sh > rows {
        dst.data
            .par_chunks_mut(2 * rows * width)
            .enumerate()
            .for_each(vertical);
    } else {
        vertical((0, &mut dst.data));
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

/// A pyramid plan for one base size: owns every level, band and scratch plane, each at its
/// fixed size, so building allocates nothing.
#[derive(Debug, Clone)]
pub struct Pyramid {
    dist: ScaleDist,
    filter: Filter,
    scales: usize,
    width: usize,
    height: usize,
    /// The bands, finest first.
    pub bands: Vec<Plane>,
    /// Gauss levels G_0..G_S (octave: G_0 is the image itself and `levels[0]` stays empty).
    levels: Vec<Plane>,
    /// Per level: B∗G_k (half-octave) or pyr_up(G_{k+1}) (octave).
    n1: Vec<Plane>,
    /// Per odd level: B∗B∗G_k (half-octave).
    n2: Vec<Plane>,
    tmp: Vec<f64>,
    /// Split blur rows across the current rayon pool.
    pub parallel: bool,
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
        let sizes = band_sizes(dist, scales + 1, width, height);
        let planes = |n: usize| -> Vec<Plane> {
            sizes[..n]
                .iter()
                .map(|&(w, h)| Plane::zeros(w, h))
                .collect()
        };
        let mut levels = planes(scales + 1);
        if dist == ScaleDist::Octave {
            levels[0] = Plane::default();
        }
        Pyramid {
            dist,
            filter,
            scales,
            width,
            height,
            bands: planes(scales),
            levels,
            n1: planes(scales),
            n2: planes(scales),
            tmp: vec![0.0; width * height],
            parallel: false,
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
        for k in 0..self.scales {
            let (lo, hi) = self.levels.split_at_mut(k + 1);
            let g: &Plane = if k == 0 { image } else { &lo[k] };
            if laplace || k + 1 < self.scales {
                pyr_down_par(g, &mut hi[0], &mut self.tmp, self.parallel);
            }
            let band = &mut self.bands[k];
            if laplace {
                let up = &mut self.n1[k];
                pyr_up_par(&hi[0], g.width, g.height, up, &mut self.tmp, self.parallel);
                sub_into(&mut band.data, &g.data, &up.data);
            } else {
                band.data.copy_from_slice(&g.data);
            }
        }
    }

    fn build_half_octave(&mut self, image: &Plane) {
        let laplace = self.filter == Filter::Laplace;
        let par = self.parallel;
        blur_with(image, &mut self.levels[0], &mut self.tmp, par);
        for k in 0..self.scales {
            let last = k + 1 == self.scales;
            let odd = k % 2 == 1;
            let (lo, hi) = self.levels.split_at_mut(k + 1);
            let g = &lo[k];
            let band = &mut self.bands[k];
            if laplace {
                // The band is written by the blur that makes the next level's input.
                if odd {
                    blur_with(g, &mut self.n1[k], &mut self.tmp, par);
                    blur_diff(
                        &self.n1[k],
                        &mut self.n2[k],
                        Some((g, band)),
                        &mut self.tmp,
                        par,
                    );
                } else {
                    blur_diff(g, &mut self.n1[k], Some((g, band)), &mut self.tmp, par);
                }
            } else {
                band.data.copy_from_slice(&g.data);
                if !last {
                    blur_with(g, &mut self.n1[k], &mut self.tmp, par);
                    if odd {
                        blur_with(&self.n1[k], &mut self.n2[k], &mut self.tmp, par);
                    }
                }
            }
            if !last {
                if odd {
                    decimate(&self.n2[k], &mut hi[0]);
                } else {
                    // Same grid: the blurred level is the next level; swap instead of copying.
                    std::mem::swap(&mut hi[0], &mut self.n1[k]);
                }
            }
        }
    }
}

/// out = a − b, element-wise.
fn sub_into(out: &mut [f64], a: &[f64], b: &[f64]) {
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        *o = x - y;
    }
}
