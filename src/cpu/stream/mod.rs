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
//! share of E_{o+1}; the stripes' sums are added in order.

use crate::config::{Border, FeatureConfig, FeatureKind, Filter, Intensity, ScaleDist};
use crate::cpu::autocorr::{MaskPlan, RowSums};
use crate::cpu::lanes::{Lanes, MarginRow};
use crate::cpu::simd::align64;
use crate::cpu::team::Team;
use crate::frame::Frame;
use stage::{Kind, Stage, LINE};
use std::ops::Range;

mod stage;

/// Input rows a stripe takes in per step: each stage in turn makes all the rows they allow
/// (see [`Stripe::run`]).
const BLOCK: usize = 16;

/// An octave's input rows: the image, or E_{o+1} as the octave before wrote it.
#[derive(Clone, Copy)]
struct Rows<'a> {
    data: &'a [f64],
    stride: usize,
    width: usize,
}

impl<'a> Rows<'a> {
    const EMPTY: Rows<'static> = Rows {
        data: &[],
        stride: 0,
        width: 0,
    };

    #[inline(always)]
    fn row(self, y: usize) -> &'a [f64] {
        &self.data[y * self.stride..y * self.stride + self.width]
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

/// E_{o+1}, the next octave's input, in its lanes: rows on whole 64-byte lines, so that the
/// next octave's blurs read them in place as aligned vectors (a stage copying them into a ring
/// was ~2% of a 640x480 frame).
#[derive(Clone, Debug)]
struct NextInput {
    data: Vec<f64>,
    lanes: Lanes,
    height: usize,
}

impl NextInput {
    fn new(lanes: Lanes, height: usize) -> NextInput {
        NextInput {
            data: vec![0.0; lanes.len() * height + LINE],
            lanes,
            height,
        }
    }

    fn stride(&self) -> usize {
        self.lanes.len()
    }

    /// The rows, from the first line-aligned value.
    fn start(&self) -> usize {
        align64(&self.data)
    }

    fn rows(&self) -> Rows<'_> {
        Rows {
            data: &self.data[self.start()..],
            stride: self.stride(),
            width: self.stride(),
        }
    }

    fn rows_mut(&mut self) -> &mut [f64] {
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
}

/// One horizontal stripe of an octave: its own stages and sums, the input rows it reads, per
/// band the reference rows it sums, and the rows of the next octave's input it writes (the
/// stripes partition each band's valid rows and the next input's rows).
#[derive(Clone, Debug)]
struct Stripe {
    stages: Vec<Stage>,
    /// The blurs' vertical pass: in lanes with margins, and (octave 0, whose input is the
    /// image) row-major first.
    margin: MarginRow,
    flat: Vec<f64>,
    /// Octave 0, an image whose rows are converted: the last [`CONVERTED`] rows, row-major.
    converted: Vec<f64>,
    sums: Vec<RowSums>,
    /// A zero row (zero border only), the sums' row index of band row 0, and per band the
    /// sums' zero rows above and below the band that this stripe's windows reach.
    zeros: Vec<f64>,
    pad: usize,
    lead: Vec<Range<usize>>,
    trail: Vec<Range<usize>>,
    /// Per band, the rows it sums for the band's mean (acv; the stripes partition the band).
    mean_rows: Vec<Range<usize>>,
    input: Range<usize>,
    refs: Vec<Range<usize>>,
    sink: Range<usize>,
}

/// A stripe's work in one frame: the stripe, its partial sums and its rows of E_{o+1} (taken
/// by the member of the team that runs it).
type StripeJob<'a> = Option<(&'a mut Stripe, &'a mut [f64], &'a mut [f64])>;

/// One octave o of the chain: stages E_o, O_o, T_o, H_o (as many as the bands need), bands 2o
/// and 2o + 1, and (when a further octave is needed) E_{o+1} = H_o decimated, written to a
/// plane that the next octave reads. The octaves run one after the other; within an octave the
/// stripes run in parallel, each with a halo of only ~10 rows (a stripe of the whole chain would
/// need ~50 at six scales).
#[derive(Clone, Debug)]
struct Octave {
    /// Band taps, as local stage indices, and the bands' global indices.
    taps: Vec<Tap>,
    bands: Range<usize>,
    /// Per local stage: the (local) bands whose rows it completes.
    triggers: Vec<Vec<usize>>,
    stripes: Vec<Stripe>,
    /// E_{o+1}, when a further octave is needed.
    next: Option<NextInput>,
    /// Per stripe and band: its sums (the stripes are added in order).
    partial: Vec<f64>,
}

/// The streamed pyramid + sums for one base size.
#[derive(Clone, Debug)]
pub struct Streamed {
    width: usize,
    height: usize,
    octaves: Vec<Octave>,
    /// `features = "acv"`: a first pass through the chain takes each band's mean, a second
    /// sums the centred bands (the pyramid is made twice; nothing full-size is stored).
    acv: bool,
    /// Per band: its mean (acv), or 0, and its pixel count.
    means: Vec<f64>,
    pixels: Vec<usize>,
}

impl Streamed {
    /// The engine for `scales` half-octave bands of `width` x `height` base images (sizes are
    /// checked by [`crate::FeatureSpec`]: every band is wider and taller than the window).
    pub fn new(cfg: &FeatureConfig, width: usize, height: usize, plan: &MaskPlan) -> Streamed {
        let (filter, scales, border) = (cfg.filter, cfg.scales as usize, cfg.border);
        let squares = cfg.intensity == Intensity::Rms;
        assert!(Self::supports(cfg) && scales >= 1);
        let r = plan.radius();
        // The sums' row index is the band row + pad: with the zero border, r zero rows come
        // first (and r after), and every band row is a reference row.
        let zero = border == Border::Zero;
        let pad = if zero { r } else { 0 };
        let laplace = filter == Filter::Laplace;
        let stride = plan.len() + 1;
        let count = scales.div_ceil(2);
        let mut lanes = Lanes::new(width, Lanes::first_octave(width, count));
        let (mut w, mut h) = (width, height);
        let mut octaves = Vec::with_capacity(count);
        for o in 0..count {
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
            let more = o + 1 < count;
            // Stage 0 is E_o: a blur of the image for o = 0, the plane E_o otherwise.
            let used = if more {
                4
            } else {
                1 + taps
                    .iter()
                    .map(|t| t.right.unwrap_or(t.left))
                    .max()
                    .unwrap_or(0)
            };
            let stages: Vec<Stage> = (0..used)
                .map(|t| {
                    let kind = if t == 0 && o > 0 {
                        Kind::Source
                    } else {
                        Kind::Blur
                    };
                    Stage::new(kind, lanes, h)
                })
                .collect();
            let mut triggers = vec![Vec::new(); used];
            for (b, t) in taps.iter().enumerate() {
                triggers[t.right.unwrap_or(t.left)].push(b);
            }
            let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
            let n = stripe_count(h);
            let stripes = (0..n)
                .map(|i| {
                    // Reference rows [r, h + 2 pad − r) of the sums (band rows [r, h − r), or
                    // all with the zero border) and next-input rows [0, nh), cut
                    // proportionally.
                    let refs: Vec<Range<usize>> = taps
                        .iter()
                        .map(|_| {
                            let v = h + 2 * pad - 2 * r;
                            r + v * i / n..r + v * (i + 1) / n
                        })
                        .collect();
                    // The sums' rows of each band's windows, and of those the zero rows above
                    // and below the band.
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
                    let mean_rows = refs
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
                    // The rows each stage must make, back from the bands and the sink.
                    let mut need: Vec<Option<Range<usize>>> = vec![None; used];
                    let widen =
                        |need: &mut Vec<Option<Range<usize>>>, s: usize, rows: Range<usize>| {
                            if rows.is_empty() {
                                return;
                            }
                            need[s] = Some(match need[s].take() {
                                Some(old) => old.start.min(rows.start)..old.end.max(rows.end),
                                None => rows,
                            });
                        };
                    for (t, rows) in taps.iter().zip(&refs) {
                        if rows.is_empty() {
                            continue;
                        }
                        let band =
                            (rows.start - r).saturating_sub(pad)..(rows.end + r - pad).min(h);
                        widen(&mut need, t.left, band.clone());
                        if let Some(right) = t.right {
                            widen(&mut need, right, band);
                        }
                    }
                    if !sink.is_empty() {
                        widen(&mut need, 3, 2 * sink.start..(2 * sink.end - 1).min(h));
                    }
                    let mut input = 0..0;
                    for t in (0..used).rev() {
                        let Some(rows) = need[t].clone() else {
                            continue;
                        };
                        let want = match stages[t].kind {
                            Kind::Blur => rows.start.saturating_sub(2)..(rows.end + 2).min(h),
                            Kind::Source => rows,
                        };
                        match t {
                            0 => input = want,
                            _ => widen(&mut need, t - 1, want),
                        }
                    }
                    Stripe {
                        stages: stages.clone(),
                        margin: MarginRow::new(lanes.m),
                        flat: match o {
                            0 => vec![0.0; crate::cpu::lanes::flat_len(lanes)],
                            _ => Vec::new(),
                        },
                        converted: match o {
                            0 => vec![0.0; CONVERTED * w],
                            _ => Vec::new(),
                        },
                        sums: taps
                            .iter()
                            .map(|_| RowSums::for_lanes(plan, lanes, squares, zero))
                            .collect(),
                        zeros: match zero {
                            true => vec![0.0; lanes.len()],
                            false => Vec::new(),
                        },
                        pad,
                        lead,
                        trail,
                        mean_rows,
                        input,
                        refs,
                        sink,
                    }
                })
                .collect();
            octaves.push(Octave {
                partial: vec![0.0; n * taps.len() * stride],
                taps,
                bands,
                triggers,
                stripes,
                next: more.then(|| NextInput::new(lanes.half(), nh)),
            });
            (w, h) = (nw, nh);
            if more {
                lanes = lanes.half();
            }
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

    /// Whether a configuration is one this engine computes: half-octave spacing (octave
    /// spacing uses the planar engine).
    pub fn supports(cfg: &FeatureConfig) -> bool {
        cfg.scale_dist == ScaleDist::HalfOctave
    }

    /// Band sizes, finest first.
    pub fn band_sizes(&self) -> Vec<(usize, usize)> {
        self.octaves
            .iter()
            .flat_map(|o| {
                let s = &o.stripes[0].stages;
                o.taps.iter().map(|t| (s[t.left].lanes.w, s[t.left].h))
            })
            .collect()
    }

    /// Number of stripes of the first (full-size) octave (see [`stripe_count`]).
    #[cfg(test)]
    pub fn stripes(&self) -> usize {
        self.octaves[0].stripes.len()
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
                0 => {
                    let (f, x0, y0) = (image.frame, image.x0, image.y0);
                    match f.f64_row(y0, x0, self.width) {
                        Some(_) => {
                            let (s, end) = (
                                y0 * f.stride() + x0,
                                (y0 + self.height - 1) * f.stride() + x0 + self.width,
                            );
                            let data = match f.pixels() {
                                crate::frame::Pixels::F64(p) => &p[s..end],
                                _ => unreachable!("f64_row is Some for f64 pixels only"),
                            };
                            (
                                Rows {
                                    data,
                                    stride: f.stride(),
                                    width: self.width,
                                },
                                None,
                            )
                        }
                        None => (Rows::EMPTY, Some(image)),
                    }
                }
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
            let mut rest: &mut [f64] = oct.next.as_mut().map_or(&mut [], |p| p.rows_mut());
            let n = oct.stripes.len();
            let mut parts = oct.partial.chunks_mut(per);
            let mut jobs: [StripeJob; MAX_STRIPES] = std::array::from_fn(|_| None);
            for (job, stripe) in jobs.iter_mut().zip(&mut oct.stripes) {
                let len = stripe.sink.len() * next_stride;
                let (sink, after) = std::mem::take(&mut rest).split_at_mut(len);
                rest = after;
                let part = parts.next().expect("a partial sum per stripe");
                *job = Some((stripe, part, sink));
            }
            let jobs = &mut jobs[..n];
            let (taps, triggers) = (&oct.taps, &oct.triggers);
            let means = match (pass, acv) {
                (Pass::Sums, true) => Some(&self.means[oct.bands.clone()]),
                _ => None,
            };
            let job = |job: &mut StripeJob| {
                let (stripe, out, sink) = job.take().expect("each stripe runs once");
                let work = Work {
                    plan,
                    taps,
                    triggers,
                    pass,
                    means,
                };
                stripe.run(input, convert, &work, out, sink, stride)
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

/// Stage `i`'s row `y`: its ring's, or for a source stage the octave's input row.
#[inline(always)]
fn stage_row<'a>(stages: &'a [Stage], input: Rows<'a>, i: usize, y: usize) -> &'a [f64] {
    match stages[i].kind {
        Kind::Blur => stages[i].row(y),
        Kind::Source => input.row(y),
    }
}

/// Rows `a` then rows `b`, which follow them.
fn join(a: Range<usize>, b: Range<usize>) -> Range<usize> {
    match (a.is_empty(), b.is_empty()) {
        (true, _) => b,
        (false, true) => a,
        (false, false) => {
            assert_eq!(a.end, b.start);
            a.start..b.end
        }
    }
}

impl Stripe {
    /// Streams the stripe's input rows through its stages: per band, the sums (`out`, the
    /// planar engine's layout) or, in the means pass, the band's total over this stripe's
    /// [`Stripe::mean_rows`] (in `out`'s first value per band); and its rows of E_{o+1}.
    fn run(
        &mut self,
        input: Rows,
        convert: Option<Image<'_>>,
        work: &Work,
        out: &mut [f64],
        sink: &mut [f64],
        stride: usize,
    ) {
        let plan = work.plan;
        for s in &mut self.stages {
            s.next = usize::MAX;
        }
        out.fill(0.0);
        let sums = work.pass == Pass::Sums;
        if sums {
            for (b, (s, refs)) in self.sums.iter_mut().zip(&self.refs).enumerate() {
                s.reset(refs.clone());
                for y in self.lead[b].clone() {
                    s.push_lanes(plan, y, &self.zeros, None, 0.0);
                }
            }
        }
        let mut k = self.input.start;
        while k < self.input.end {
            let block = k..(k + BLOCK).min(self.input.end);
            k = block.end;
            // Stage 0 takes a block of input rows, then every later stage the rows the one
            // before it made: a blur's five input rows stay in L1 from one output row to the
            // next (row by row through the whole chain, every ring row was evicted before it
            // was read again: ~170 KB of rows and sums per step at 640 wide).
            let mut made = block;
            for i in 0..self.stages.len() {
                // Stage 0 reads the octave's input, every later stage the one before it.
                let (lo, hi) = self.stages.split_at_mut(i);
                let lo: &[Stage] = lo;
                let mut next = 0..0;
                for y in made {
                    if let (0, Some(im)) = (i, convert) {
                        let w = hi[0].lanes.w;
                        let slot = (y % CONVERTED) * w;
                        im.frame
                            .gray_row(im.y0 + y, im.x0, &mut self.converted[slot..slot + w]);
                    }
                    let rows = hi[0].accept(y);
                    if hi[0].kind == Kind::Blur {
                        // Two calls, so each gets its own reader inlined.
                        for y2 in rows.clone() {
                            match i {
                                // Octave 0's first stage: B ∗ the image.
                                0 if convert.is_some() => {
                                    let (conv, w) = (&self.converted, hi[0].lanes.w);
                                    hi[0].make_from_image(
                                        y2,
                                        |r| &conv[(r % CONVERTED) * w..(r % CONVERTED + 1) * w],
                                        &mut self.flat,
                                        &mut self.margin,
                                    )
                                }
                                0 => hi[0].make_from_image(
                                    y2,
                                    |r| input.row(r),
                                    &mut self.flat,
                                    &mut self.margin,
                                ),
                                _ => hi[0].make(
                                    y2,
                                    |r| stage_row(lo, input, i - 1, r),
                                    &mut self.margin,
                                ),
                            }
                        }
                    }
                    next = join(next, rows);
                }
                made = next;
                // The bands this stage completes, once its rows are made: a band's sums
                // (~20 KB at 640 wide) and a blur's window do not fit L1 together.
                for y in made.clone() {
                    self.complete(i, y, input, work, out, stride, sink);
                }
            }
        }
        if !sums {
            return;
        }
        for (s, trail) in self.sums.iter_mut().zip(&self.trail) {
            for y in trail.clone() {
                s.push_lanes(plan, y, &self.zeros, None, 0.0);
            }
        }
        for (sums, out) in self.sums.iter().zip(out.chunks_mut(stride)) {
            let n = plan.len() + sums.squares() as usize;
            sums.finish(plan, &mut out[..n]);
        }
    }

    /// Stage `i` has made row `y`: feed the bands it completes (their sums, or in the means
    /// pass their totals) and (from H_o) the next octave's input.
    #[allow(clippy::too_many_arguments)]
    fn complete(
        &mut self,
        i: usize,
        y: usize,
        input: Rows,
        work: &Work,
        out: &mut [f64],
        stride: usize,
        sink: &mut [f64],
    ) {
        for &b in &work.triggers[i] {
            let tap = work.taps[b];
            let left = stage_row(&self.stages, input, tap.left, y);
            let right = tap.right.map(|r| stage_row(&self.stages, input, r, y));
            match work.pass {
                Pass::Sums => {
                    let mean = work.means.map_or(0.0, |m| m[b]);
                    self.sums[b].push_lanes(work.plan, y + self.pad, left, right, mean);
                }
                Pass::Means if self.mean_rows[b].contains(&y) => {
                    let lanes = self.stages[tap.left].lanes;
                    out[b * stride] += crate::cpu::lanes::row_sum(lanes, left, right);
                }
                Pass::Means => {}
            }
        }
        if i == 3 && y.is_multiple_of(2) && self.sink.contains(&(y / 2)) {
            // E_{o+1} row y / 2: the even columns of H_o row y.
            let n = self.stages[3].lanes.half().len();
            let at = (y / 2 - self.sink.start) * n;
            crate::cpu::lanes::decimate(self.stages[3].row(y), &mut sink[at..at + n]);
        }
    }
}
