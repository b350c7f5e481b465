//! The streamed CPU engine for half-octave pyramids (any features, border, filter, grid): the
//! pyramid is built a row at a time and every band row goes straight into its [`RowSums`]; the
//! only planes stored are the octaves' quarter-size inputs E_{o+1}. With `border = "zero"` the
//! sums take r zero rows before and after each band and zero columns beyond its ends
//! ([`crate::cpu::lanes::Lanes::fill_zero_margins`]): no padded copy. With `features = "acv"` a
//! first pass through the chain takes each band's total ([`Pass::Means`]), and the second
//! sums the rows centred by the band's mean.
//! The planar engine writes and re-reads about ten full-size f64 planes per frame (2.4 MB each
//! at 640x480, more than a core's L2); here the working set is a few rows per stage and stays
//! in cache, which is what made the frame memory-bound before.
//!
//! The chain (SPEC §2.2), per octave o with E_0 = B∗I and E_{o+1} = decimate(H_o):
//! O_o = B∗E_o, T_o = B∗O_o, H_o = B∗T_o; laplace bands 2o = E_o − O_o and 2o+1 = O_o − H_o,
//! gauss bands E_o and O_o. A blur stage reads its input rows where they are (the previous
//! stage's ring, the image or the octave's input plane) and emits output row y once input row
//! min(y + 2, h − 1) has arrived (reflect-101 at both ends), with the planar engine's formula
//! (`pyramid::blur_output_row`), so the bands are bit-identical. Every row is held in the
//! lane-interleaved layout of [`crate::cpu::lanes`] (the image's rows are transposed into it after
//! the first vertical pass), which the sums read without transposing and in which E_{o+1} is
//! every other vector of H_o. Rows go through the chain a block at a time ([`BLOCK`] input rows:
//! each stage makes every row the block allows, then the next stage), so that a blur's five
//! input rows stay in L1 from one output row to the next; rings of [`stage::CAP`] rows suffice.
//!
//! The octaves run one after the other: octave o streams its input through its stages and
//! writes E_{o+1} (a quarter of its size) to a plane the next octave reads. Each octave is cut
//! into a fixed number of horizontal stripes ([`stripe_count`]) that run on the thread pool:
//! each reads the input rows its stages need (a halo of ~10 rows, reflect-101 only at the
//! image's own edges), sums its share of the octave's bands' reference rows and writes its
//! share of E_{o+1}; the stripes' sums are added in order. An octave wider than 5/4 of
//! [`STRIP`] columns is also cut into column strips ([`column_strips`]), so that a row of every
//! stage stays a few KB: each strip reads its columns with a halo (each blur spoils the two
//! outermost columns of a strip cut inside the image, a band's windows reach r further), sums
//! only the reference points of the columns it owns, and writes its even columns of E_{o+1},
//! which is then row-major; the next octave copies its rows into its own lanes
//! ([`stage::Kind::Copy`]). A stripe runs its strips in turn, on one set of rings.
//!
//! Octave spacing (SPEC §2.1) runs through the same machinery with one band per level G_k and
//! the stages G_k (copied in), B ∗ G_k (its even rows and columns are G_{k+1}, the sink),
//! G_{k+1} expanded as `pyrUp` does ([`stage::Kind::Expand`]) and pyrUp's vertical pass
//! ([`stage::Kind::Up`]); every level is handed on row-major.

use crate::config::{Border, FeatureConfig, FeatureKind, Filter, Intensity, ScaleDist};
use crate::cpu::autocorr::{Kernels, MaskPlan, RowSums};
use crate::cpu::lanes::{Lanes, MarginRow, MARGIN};
use crate::cpu::simd::{align64, Real};
use crate::cpu::team::Team;
use crate::frame::Frame;
use stage::{Kind, Stage, LINE};
use std::ops::Range;
use stripe::{input_rows, Stripe};

mod stage;
mod stripe;

/// Input rows a stripe takes in per step: each stage in turn makes all the rows they allow
/// (see [`Stripe::run`]).
const BLOCK: usize = 16;

/// The element type the streamed engine computes in: f64 (the reference, bit-identical bands
/// to the planar engine) or f32 (`[features] precision = "f32"`): how the image's rows reach it.
pub(crate) trait Element: Kernels {
    /// The image's rows read in place, when its pixels are this type's gray values.
    fn in_place<'a>(image: Image<'a>, width: usize, height: usize) -> Option<Rows<'a, Self>>;
    /// Row `y` of the base image (from column `x0`), converted: the f64 gray values
    /// ([`Frame::gray_row`], into `gray` first where this type is not f64) rounded to this type.
    fn gray_row(image: Image<'_>, y: usize, gray: &mut [f64], out: &mut [Self]);
}

impl Element for f64 {
    fn in_place<'a>(image: Image<'a>, width: usize, height: usize) -> Option<Rows<'a, f64>> {
        let (f, x0, y0) = (image.frame, image.x0, image.y0);
        f.f64_row(y0, x0, width)?;
        let (s, end) = (
            y0 * f.stride() + x0,
            (y0 + height - 1) * f.stride() + x0 + width,
        );
        let data = match f.pixels() {
            crate::frame::Pixels::F64(p) => &p[s..end],
            _ => unreachable!("f64_row is Some for f64 pixels only"),
        };
        Some(Rows {
            data,
            stride: f.stride(),
            width,
        })
    }

    #[inline(always)]
    fn gray_row(image: Image<'_>, y: usize, _gray: &mut [f64], out: &mut [f64]) {
        image.frame.gray_row(image.y0 + y, image.x0, out);
    }
}

impl Element for f32 {
    fn in_place<'a>(_: Image<'a>, _: usize, _: usize) -> Option<Rows<'a, f32>> {
        None
    }

    /// A camera byte v becomes (v / 255 in f64) as f32, the GPU engine's value.
    #[inline(always)]
    fn gray_row(image: Image<'_>, y: usize, gray: &mut [f64], out: &mut [f32]) {
        image.frame.gray_row_f32(image.y0 + y, image.x0, out, gray);
    }
}

/// An octave's input rows: the image, or E_{o+1} as the octave before wrote it.
pub(crate) struct Rows<'a, E> {
    data: &'a [E],
    stride: usize,
    width: usize,
}

impl<E> Clone for Rows<'_, E> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<E> Copy for Rows<'_, E> {}

impl<'a, E: 'static> Rows<'a, E> {
    const EMPTY: Rows<'static, E> = Rows {
        data: &[],
        stride: 0,
        width: 0,
    };

    #[inline(always)]
    fn row(self, y: usize) -> &'a [E] {
        &self.data[y * self.stride..y * self.stride + self.width]
    }

    /// Columns `x0 .. x0 + width` of every row.
    fn columns(self, x0: usize, width: usize) -> Rows<'a, E> {
        assert!(x0 + width <= self.width);
        Rows {
            data: &self.data[x0..],
            stride: self.stride,
            width,
        }
    }
}

/// The base image of a frame: `width` x `height` pixels of `frame` from column `x0` and row
/// `y0` (a crop is only an offset). f64 gray rows are read in place; other pixels (camera
/// bytes, 16-bit, f32) are converted a row at a time into each stripe's ring of
/// [`CONVERTED`] rows, once per row, as the first blur takes them in.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Image<'a> {
    pub frame: Frame<'a>,
    pub x0: usize,
    pub y0: usize,
}

/// Converted image rows a stripe keeps: a blur's output row y is made once input row y + 2 has
/// arrived and reads rows y − 2 ..= y + 2, so the newest five rows are ever read.
const CONVERTED: usize = 8;

/// E_{o+1}, the next octave's input. When both octaves are streamed whole it is in the next
/// octave's lanes: rows on whole 64-byte lines, so that the next octave's blurs read them in
/// place as aligned vectors (a stage copying them into a ring was ~2% of a 640x480 frame).
/// After an octave cut into column strips it is row-major (each strip writes its columns),
/// and the next octave copies rows into its lanes ([`Kind::Copy`]).
#[derive(Clone, Debug)]
struct NextInput<E> {
    data: Vec<E>,
    /// Values per row: the lanes' length, or the width.
    stride: usize,
    height: usize,
}

impl<E: Real> NextInput<E> {
    fn lanes(lanes: Lanes<E>, height: usize) -> NextInput<E> {
        Self::row_major(lanes.len(), height)
    }

    fn row_major(stride: usize, height: usize) -> NextInput<E> {
        NextInput {
            data: vec![E::ZERO; stride * height + LINE],
            stride,
            height,
        }
    }

    fn stride(&self) -> usize {
        self.stride
    }

    /// The rows, from the first line-aligned value.
    fn start(&self) -> usize {
        align64(&self.data)
    }

    fn rows(&self) -> Rows<'_, E> {
        Rows {
            data: &self.data[self.start()..],
            stride: self.stride(),
            width: self.stride(),
        }
    }

    fn rows_mut(&mut self) -> &mut [E] {
        let (s, len) = (self.start(), self.stride() * self.height);
        &mut self.data[s..s + len]
    }
}

/// Where a band's rows come from: `left` − `right` (laplace) or `left` alone (gauss).
#[derive(Clone, Copy, Debug)]
struct Tap {
    left: usize,
    right: Option<usize>,
}

/// Most stripes an octave is cut into.
const MAX_STRIPES: usize = 16;

/// Columns of a column strip in f64: an octave wider than 5/4 of this is cut into strips of
/// about this many columns ([`column_strips`]), so that a blur's five input rows and a band's
/// window rows stay in L1 (48 KB here): at 1280 and 1920 columns they did not, and a pixel
/// cost 1.3–1.7 times one of a 640-wide frame. f32 rows of the same bytes hold twice the
/// columns: its strips are 1280 columns (1.15–1.2x the 640-column ones at 1280x960 and
/// 1920x1080, which repeated their halos twice as often).
pub(crate) const STRIP: usize = 640;

/// Column strips for an octave `width` columns wide, with strips of about `strip` columns:
/// fixed by the size alone, like [`stripe_count`].
pub(crate) fn column_strips(width: usize, strip: usize) -> usize {
    if width <= strip + strip / 4 {
        1
    } else {
        width.div_ceil(strip)
    }
}

/// Stripes for an octave whose input is `height` rows: fixed by the size alone, never by the
/// thread count, so the summation order (and every bit of the result) does not depend on
/// `--threads`. Two stripes from 96 rows (so two cores share even a 320x240 frame), then one
/// more pair per 480 rows; each stripe also makes the ~10 halo rows its octave's windows need.
pub fn stripe_count(height: usize) -> usize {
    if height < 96 {
        1
    } else {
        (2 * (height / 480).max(1)).min(MAX_STRIPES)
    }
}

/// Whether this engine computes a configuration for base images `width` wide: half-octave
/// spacing at any size, octave spacing where every level is wide enough for its lanes.
pub fn supports(cfg: &FeatureConfig, width: usize) -> bool {
    match cfg.scale_dist {
        ScaleDist::HalfOctave => true,
        // Every level laplace expands must have a half row of 3 columns or more (the
        // margins' reflections); smaller ones go to the planar engine.
        ScaleDist::Octave => {
            let levels = cfg.scales as usize;
            let laplace = cfg.filter == Filter::Laplace;
            let mut w = width;
            (0..levels).all(|_| {
                let ok = w >= 3 && (!laplace || w.div_ceil(2) >= 3);
                w = w.div_ceil(2);
                ok
            })
        }
    }
}

/// A pass through the chain: the bands' sums, or (acv, first) only their totals.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Pass {
    Means,
    Sums,
}

/// What every stripe of an octave is given for a pass.
struct Work<'a> {
    plan: &'a MaskPlan,
    taps: &'a [Tap],
    triggers: &'a [Vec<usize>],
    pass: Pass,
    /// The octave's bands' means, subtracted in the sums pass (acv).
    means: Option<&'a [f64]>,
    /// The stage whose even rows make E_{o+1} ([`Octave::sink_stage`]).
    sink: usize,
}

/// A stripe's work in one frame: the stripe's column strips, their partial sums and its rows
/// of E_{o+1} (taken by the member of the team that runs it).
type StripeJob<'a, E> = Option<(&'a mut [Stripe<E>], &'a mut [f64], &'a mut [E])>;

/// One octave o of the chain: stages E_o, O_o, T_o, H_o (as many as the bands need), bands 2o
/// and 2o + 1 (octave spacing: level G_o's stages and its one band, see the module docs), and
/// (when a further octave is needed) E_{o+1} = H_o decimated, written to a
/// plane that the next octave reads. The octaves run one after the other; within an octave the
/// stripes run in parallel, each with a halo of only ~10 rows (a stripe of the whole chain would
/// need ~50 at six scales).
#[derive(Clone, Debug)]
struct Octave<E> {
    /// The octave's size, and its column strips.
    size: (usize, usize),
    columns: usize,
    /// Band taps, as local stage indices, and the bands' global indices.
    taps: Vec<Tap>,
    bands: Range<usize>,
    /// Per local stage: the (local) bands whose rows it completes.
    triggers: Vec<Vec<usize>>,
    /// Per stripe, its column strips, left to right.
    stripes: Vec<Stripe<E>>,
    /// The stage whose even rows, decimated, are E_{o+1}: H_o (3), or B ∗ G_k (1).
    sink_stage: usize,
    /// E_{o+1}, when a further octave is needed.
    next: Option<NextInput<E>>,
    /// Per stripe and band: its sums (the stripes are added in order).
    partial: Vec<f64>,
}

/// The streamed pyramid + sums for one base size, computing in `E` (f64 or f32).
#[derive(Clone, Debug)]
pub struct Streamed<E> {
    width: usize,
    height: usize,
    octaves: Vec<Octave<E>>,
    /// `features = "acv"`: a first pass through the chain takes each band's mean, a second
    /// sums the centred bands (the pyramid is made twice; nothing full-size is stored).
    acv: bool,
    /// Per band: its mean (acv), or 0, and its pixel count.
    means: Vec<f64>,
    pixels: Vec<usize>,
}

impl<E: Element> Streamed<E> {
    /// The engine for `scales` bands (half-octave or octave spacing, see [`supports`]) of
    /// `width` x `height` base images (sizes are checked by [`crate::FeatureSpec`]: every band
    /// is wider and taller than the window).
    pub fn new(cfg: &FeatureConfig, width: usize, height: usize, plan: &MaskPlan) -> Streamed<E> {
        Self::with_strips(cfg, width, height, plan, STRIP * E::LANES / f64::LANES)
    }

    /// [`Self::new`] with column strips of about `strip` columns ([`column_strips`]; the tests
    /// cut small frames into many).
    pub(crate) fn with_strips(
        cfg: &FeatureConfig,
        width: usize,
        height: usize,
        plan: &MaskPlan,
        strip: usize,
    ) -> Streamed<E> {
        let (filter, scales, border) = (cfg.filter, cfg.scales as usize, cfg.border);
        let squares = cfg.intensity == Intensity::Rms;
        assert!(supports(cfg, width) && scales >= 1);
        let r = plan.radius();
        // The sums' row index is the band row + pad: with the zero border, r zero rows come
        // first (and r after), and every band row is a reference row.
        let zero = border == Border::Zero;
        let pad = if zero { r } else { 0 };
        let laplace = filter == Filter::Laplace;
        let stride = plan.len() + 1;
        // Octave spacing (SPEC §2.1): one band per level G_k, from stages G_k (copied in),
        // B ∗ G_k (whose even rows and columns are G_{k+1}), G_{k+1} expanded and pyrUp(G_{k+1});
        // band k = G_k − pyrUp(G_{k+1}) or G_k. Every level is handed on row-major.
        let octave = cfg.scale_dist == ScaleDist::Octave;
        let count = if octave { scales } else { scales.div_ceil(2) };
        // The layout of an octave streamed whole, when the octave before it was too (E_o in
        // lanes, every other vector of H_{o−1}).
        let mut whole: Option<Lanes<E>> = None;
        let (mut w, mut h) = (width, height);
        let mut octaves = Vec::with_capacity(count);
        for o in 0..count {
            let more = o + 1 < count;
            let (bands, taps, kinds, sink_stage) = if octave {
                let kinds = [Kind::Copy, Kind::Blur, Kind::Expand, Kind::Up];
                let used = match (laplace, more) {
                    (true, _) => 4,
                    (false, true) => 2,
                    (false, false) => 1,
                };
                let tap = Tap {
                    left: 0,
                    right: laplace.then_some(3),
                };
                (o..o + 1, vec![tap], kinds[..used].to_vec(), 1)
            } else {
                let bands = 2 * o..(2 * o + 2).min(scales);
                let taps: Vec<Tap> = bands
                    .clone()
                    .map(|k| {
                        let odd = k % 2 == 1;
                        Tap {
                            left: odd as usize,
                            right: laplace.then_some(if odd { 3 } else { 1 }),
                        }
                    })
                    .collect();
                // Stage 0 is E_o: a blur of the image for o = 0; otherwise the plane E_o, read
                // in place when it is in this octave's lanes, else copied into them.
                let first = match (o, whole) {
                    (0, _) => Kind::Blur,
                    (_, Some(_)) => Kind::Source,
                    (_, None) => Kind::Copy,
                };
                let used = if more {
                    4
                } else {
                    1 + taps
                        .iter()
                        .map(|t| t.right.unwrap_or(t.left))
                        .max()
                        .unwrap_or(0)
                };
                let mut kinds = vec![first];
                kinds.resize(used, Kind::Blur);
                (bands, taps, kinds, 3)
            };
            let (first, used) = (kinds[0], kinds.len());
            let columns = column_strips(w, strip);
            // The lanes of an octave streamed whole: even at every octave decimated in lanes.
            // A striped octave writes E_{o+1} row-major (its strips' columns), so the next
            // octave starts a layout of its own; so does every octave-spacing level, whose m is
            // only even (and at least 4, for the half row's margins).
            let lanes_whole = (columns == 1).then(|| match (octave, whole) {
                (true, _) => Lanes::new(w, w.div_ceil(E::LANES).max(4).next_multiple_of(2)),
                (false, Some(lanes)) => lanes,
                (false, None) => Lanes::new(w, Lanes::<E>::first_octave(w, count - o)),
            });
            let row_major_sink = columns > 1 || octave;
            let mut triggers = vec![Vec::new(); used];
            for (b, t) in taps.iter().enumerate() {
                triggers[t.right.unwrap_or(t.left)].push(b);
            }
            // A strip reads `halo` columns either side of the ones it owns: each blur spoils
            // its 2 outermost columns (reflected at the strip's cut, not the image's edge),
            // pyrUp's column c reads the blur's columns c − 2 ..= c + 2 (2 more), and a band's
            // windows reach r further. Even, so that the strip's columns keep their parity
            // (E_{o+1} takes the even ones).
            let blurs = kinds.iter().filter(|&&k| k == Kind::Blur).count();
            let up = if kinds.contains(&Kind::Up) { 2 } else { 0 };
            let halo = (2 * blurs + up + r).next_multiple_of(2);
            let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
            let n = stripe_count(h);
            let mut stripes = Vec::with_capacity(n * columns);
            let strip_lanes = |j: usize| {
                // Owned columns [c_j, c_j+1), cut at even columns; read with the halo.
                let cut = |j: usize| (w * j / columns) & !1;
                let own = match j + 1 == columns {
                    true => cut(j)..w,
                    false => cut(j)..cut(j + 1),
                };
                let (x0, end) = (own.start.saturating_sub(halo), (own.end + halo).min(w));
                // A strip's m is even: E_{o+1} is made from its even vectors (and at least 4
                // for octave spacing's half rows).
                let lanes = lanes_whole.unwrap_or_else(|| {
                    let least = if octave { 4 } else { MARGIN };
                    let m = (end - x0).div_ceil(E::LANES).max(least).next_multiple_of(2);
                    Lanes::new(end - x0, m)
                });
                (own, x0, lanes)
            };
            let widest = (0..columns)
                .map(|j| strip_lanes(j).2.len())
                .max()
                .unwrap_or(0);
            for i in 0..n {
                // Reference rows [r, h + 2 pad − r) of the sums (band rows [r, h − r), or all
                // with the zero border) and next-input rows [0, nh), cut proportionally.
                let refs: Vec<Range<usize>> = taps
                    .iter()
                    .map(|_| {
                        let v = h + 2 * pad - 2 * r;
                        r + v * i / n..r + v * (i + 1) / n
                    })
                    .collect();
                // The sums' rows of each band's windows, and of those the zero rows above and
                // below the band.
                let window = |rows: &Range<usize>| rows.start - r..rows.end + r;
                let lead = refs.iter().map(|rows| match rows.is_empty() {
                    true => 0..0,
                    false => window(rows).start..pad.max(window(rows).start),
                });
                let lead: Vec<Range<usize>> = lead.collect();
                let trail = refs.iter().map(|rows| match rows.is_empty() {
                    true => 0..0,
                    false => (h + pad).min(window(rows).end)..window(rows).end,
                });
                let trail: Vec<Range<usize>> = trail.collect();
                // The band rows whose sum this stripe adds to the band's mean (acv): the
                // stripes' reference rows, the first and last stretched to the band's ends.
                let mean_rows: Vec<Range<usize>> = refs
                    .iter()
                    .map(|rows| match (i == 0, i + 1 == n) {
                        (true, true) => 0..h,
                        (true, false) => 0..rows.end - pad,
                        (false, true) => rows.start - pad..h,
                        (false, false) => rows.start - pad..rows.end - pad,
                    })
                    .collect();
                let sink = if more {
                    nh * i / n..nh * (i + 1) / n
                } else {
                    0..0
                };
                let input = input_rows(&taps, &refs, &sink, &kinds, sink_stage, r, pad, h);
                for j in 0..columns {
                    let (own, x0, lanes) = strip_lanes(j);
                    // The stripe's first strip holds rings for the widest (see Stage::lend).
                    let len = match j {
                        0 => widest,
                        _ => 0,
                    };
                    let stages: Vec<Stage<E>> = kinds
                        .iter()
                        .map(|&kind| match kind {
                            Kind::Expand => Stage::new(kind, lanes, nh, len),
                            _ => Stage::new(kind, lanes, h, len),
                        })
                        .collect();
                    // The reference columns this strip sums, in its own columns.
                    let cols = match zero {
                        true => own.clone(),
                        false => own.start.max(r)..own.end.min(w - r),
                    };
                    let cols = cols.start - x0..cols.end - x0;
                    stripes.push(Stripe {
                        stages,
                        margin: MarginRow::new(lanes.m),
                        flat: match first {
                            Kind::Source => Vec::new(),
                            _ => vec![E::ZERO; crate::cpu::lanes::flat_len(lanes)],
                        },
                        converted: match o {
                            0 => vec![E::ZERO; CONVERTED * lanes.w],
                            _ => Vec::new(),
                        },
                        gray: match (o, E::WIDE) {
                            (0, false) => vec![0.0; lanes.w],
                            _ => Vec::new(),
                        },
                        sums: taps
                            .iter()
                            .map(|_| {
                                let mut s = RowSums::for_lanes(plan, lanes, squares, zero);
                                s.restrict(cols.clone());
                                s
                            })
                            .collect(),
                        zeros: match zero {
                            true => vec![E::ZERO; lanes.len()],
                            false => Vec::new(),
                        },
                        pad,
                        lead: lead.clone(),
                        trail: trail.clone(),
                        mean_rows: mean_rows.clone(),
                        input: input.clone(),
                        refs: refs.clone(),
                        sink: sink.clone(),
                        x0,
                        own: own.start - x0..own.end - x0,
                        sink_stride: row_major_sink.then_some(nw),
                        half: match row_major_sink && more {
                            true => vec![E::ZERO; crate::cpu::lanes::half_len(lanes)],
                            false => Vec::new(),
                        },
                    });
                }
            }
            octaves.push(Octave {
                partial: vec![0.0; n * columns * taps.len() * stride],
                size: (w, h),
                columns,
                taps,
                bands,
                triggers,
                stripes,
                next: more.then(|| match (lanes_whole, row_major_sink) {
                    (Some(lanes), false) => NextInput::lanes(lanes.half(), nh),
                    _ => NextInput::row_major(nw, nh),
                }),
                sink_stage,
            });
            whole = lanes_whole
                .filter(|_| more && !row_major_sink)
                .map(Lanes::half);
            (w, h) = (nw, nh);
        }
        let bands = octaves.iter().map(|o| o.taps.len()).sum();
        let mut streamed = Streamed {
            width,
            height,
            octaves,
            acv: cfg.features == FeatureKind::Acv,
            means: vec![0.0; bands],
            pixels: Vec::new(),
        };
        streamed.pixels = streamed.band_sizes().iter().map(|(w, h)| w * h).collect();
        streamed
    }

    /// Band sizes, finest first.
    pub fn band_sizes(&self) -> Vec<(usize, usize)> {
        self.octaves
            .iter()
            .flat_map(|o| o.taps.iter().map(|_| o.size))
            .collect()
    }

    /// Number of stripes of the first (full-size) octave (see [`stripe_count`]).
    #[cfg(test)]
    pub fn stripes(&self) -> usize {
        self.octaves[0].stripes.len() / self.octaves[0].columns
    }

    /// Column strips of each octave (see [`column_strips`]).
    #[cfg(test)]
    pub fn columns(&self) -> Vec<usize> {
        self.octaves.iter().map(|o| o.columns).collect()
    }

    /// Streams `image` through the chain, octave by octave, each octave's stripes spread over
    /// `team` when there is one; `band_sums` receives, per band, `plan.len() + 1` values: the
    /// raw mask sums, then Σ b² (0 when not kept) — the planar engine's layout.
    pub fn run(
        &mut self,
        image: Image<'_>,
        plan: &MaskPlan,
        band_sums: &mut [f64],
        team: Option<&Team>,
    ) {
        assert!(
            image.x0 + self.width <= image.frame.width()
                && image.y0 + self.height <= image.frame.height()
        );
        let stride = plan.len() + 1;
        assert_eq!(band_sums.len(), self.means.len() * stride);
        if self.acv {
            // Each band's sum lands where its order-0 mask sum goes; then the means.
            self.pass(image, plan, band_sums, team, Pass::Means);
            for (b, (mean, n)) in self.means.iter_mut().zip(&self.pixels).enumerate() {
                *mean = band_sums[b * stride] / *n as f64;
            }
        }
        self.pass(image, plan, band_sums, team, Pass::Sums);
    }

    /// One pass through the chain: the bands' sums (centred by `self.means` for acv), or
    /// their plain totals.
    fn pass(
        &mut self,
        image: Image<'_>,
        plan: &MaskPlan,
        band_sums: &mut [f64],
        team: Option<&Team>,
        pass: Pass,
    ) {
        let stride = plan.len() + 1;
        band_sums.fill(0.0);
        let acv = self.acv;
        for o in 0..self.octaves.len() {
            let (done, rest) = self.octaves.split_at_mut(o);
            let oct = &mut rest[0];
            // Octave 0 reads the image (in place when its rows are f64, else converted by each
            // stripe), the later ones E_o as the octave before wrote it.
            let (input, convert) = match o {
                0 => match E::in_place(image, self.width, self.height) {
                    Some(rows) => (rows, None),
                    None => (Rows::EMPTY, Some(image)),
                },
                _ => (
                    done[o - 1]
                        .next
                        .as_ref()
                        .expect("an octave before another writes E_o+1")
                        .rows(),
                    None,
                ),
            };
            let per = oct.taps.len() * stride;
            // One job per stripe: the stripe, its partial sums and its rows of E_{o+1}, split so
            // the stripes write them in parallel (an array, not a Vec: nothing is allocated per
            // frame).
            let next_stride = oct.next.as_ref().map_or(0, |p| p.stride());
            let mut rest: &mut [E] = oct.next.as_mut().map_or(&mut [], |p| p.rows_mut());
            let columns = oct.columns;
            let n = oct.stripes.len() / columns;
            let mut parts = oct.partial.chunks_mut(per * columns);
            let mut jobs: [StripeJob<E>; MAX_STRIPES] = std::array::from_fn(|_| None);
            for (job, strips) in jobs.iter_mut().zip(oct.stripes.chunks_mut(columns)) {
                let len = strips[0].sink.len() * next_stride;
                let (sink, after) = std::mem::take(&mut rest).split_at_mut(len);
                rest = after;
                let part = parts.next().expect("a partial sum per stripe");
                *job = Some((strips, part, sink));
            }
            let jobs = &mut jobs[..n];
            let (taps, triggers, sink_stage) = (&oct.taps, &oct.triggers, oct.sink_stage);
            let means = match (pass, acv) {
                (Pass::Sums, true) => Some(&self.means[oct.bands.clone()]),
                _ => None,
            };
            let job = |job: &mut StripeJob<E>| {
                let (strips, out, sink) = job.take().expect("each stripe runs once");
                let work = Work {
                    plan,
                    taps,
                    triggers,
                    pass,
                    means,
                    sink: sink_stage,
                };
                // The column strips one after the other (they share the stripe's rows of
                // E_{o+1}, each writing its columns), on the first one's rings.
                let (first, rest) = strips.split_first_mut().expect("a column strip");
                let mut outs = out.chunks_mut(per);
                first.run(
                    input,
                    convert,
                    &work,
                    outs.next().expect("sums"),
                    sink,
                    stride,
                );
                for (strip, out) in rest.iter_mut().zip(outs) {
                    strip.lend(first);
                    strip.run(input, convert, &work, out, sink, stride);
                    strip.lend(first);
                }
            };
            match team {
                Some(team) => team.for_each_mut(jobs, job),
                None => jobs.iter_mut().for_each(job),
            }
            let sums = &mut band_sums[oct.bands.start * stride..oct.bands.end * stride];
            for part in oct.partial.chunks(per) {
                for (o, p) in sums.iter_mut().zip(part) {
                    *o += p;
                }
            }
        }
    }
}
