//! One piece of an octave's work ([`Stripe`]): a horizontal stripe of the octave, or of one of
//! its column strips, streamed through its own stages into its own sums (module docs of
//! [`super`]).

use super::stage::{Kind, Stage};
use super::Element;
use super::{Image, Pass, Rows, Tap, Work, BLOCK, CONVERTED};
use crate::cpu::autocorr::RowSums;
use crate::cpu::lanes::MarginRow;
use crate::cpu::simd::Real;
use std::ops::Range;

/// One piece of an octave, a horizontal stripe (of one column strip, for a wide octave): its
/// own stages and sums, the input rows and columns it reads, per band the reference rows it
/// sums, and the rows of the next octave's input it writes (the pieces partition each band's
/// valid rows and columns and the next input's rows and columns).
#[derive(Clone, Debug)]
pub(super) struct Stripe<E> {
    pub(super) stages: Vec<Stage<E>>,
    /// The blurs' vertical pass: in lanes with margins, and (octave 0, whose input is the
    /// image) row-major first.
    pub(super) margin: MarginRow<E>,
    pub(super) flat: Vec<E>,
    /// Octave 0, an image whose rows are converted: the last [`CONVERTED`] rows, row-major
    /// (and, in f32, one row in f64 first: the gray values as the f64 engine takes them).
    pub(super) converted: Vec<E>,
    pub(super) gray: Vec<f64>,
    pub(super) sums: Vec<RowSums<E>>,
    /// A zero row (zero border only), the sums' row index of band row 0, and per band the
    /// sums' zero rows above and below the band that this stripe's windows reach.
    pub(super) zeros: Vec<E>,
    pub(super) pad: usize,
    pub(super) lead: Vec<Range<usize>>,
    pub(super) trail: Vec<Range<usize>>,
    /// Per band, the rows it sums for the band's mean (acv; the stripes partition the band).
    pub(super) mean_rows: Vec<Range<usize>>,
    pub(super) input: Range<usize>,
    pub(super) refs: Vec<Range<usize>>,
    pub(super) sink: Range<usize>,
    /// The first of the octave's columns the stripe reads (its lanes' column 0), and the
    /// columns it owns (in its lanes' columns): their reference points, their share of a
    /// band's mean and their even columns of E_{o+1}.
    pub(super) x0: usize,
    pub(super) own: Range<usize>,
    /// E_{o+1} row-major, `sink_stride` values per row (a striped octave), or in lanes (None),
    /// and scratch for its rows ([`crate::cpu::lanes::decimate_row_major`]).
    pub(super) sink_stride: Option<usize>,
    pub(super) half: Vec<E>,
}

/// Stage `i`'s row `y`: its ring's, or for a source stage the octave's input row.
#[inline(always)]
fn stage_row<'a, E: Real>(
    stages: &'a [Stage<E>],
    input: Rows<'a, E>,
    i: usize,
    y: usize,
) -> &'a [E] {
    match stages[i].kind {
        Kind::Source => input.row(y),
        _ => stages[i].row(y),
    }
}

/// The input rows a stripe reads: back from the band rows its sums need (`refs`, in the
/// sums' rows) and the rows of E_{o+1} it writes (`sink`), through every stage (a blur needs
/// two rows either side of each output row).
#[allow(clippy::too_many_arguments)]
pub(super) fn input_rows(
    taps: &[Tap],
    refs: &[Range<usize>],
    sink: &Range<usize>,
    kinds: &[Kind],
    sink_stage: usize,
    r: usize,
    pad: usize,
    h: usize,
) -> Range<usize> {
    let used = kinds.len();
    let mut need: Vec<Option<Range<usize>>> = vec![None; used];
    let widen = |need: &mut Vec<Option<Range<usize>>>, s: usize, rows: Range<usize>| {
        if rows.is_empty() {
            return;
        }
        need[s] = Some(match need[s].take() {
            Some(old) => old.start.min(rows.start)..old.end.max(rows.end),
            None => rows,
        });
    };
    for (t, rows) in taps.iter().zip(refs) {
        if rows.is_empty() {
            continue;
        }
        let band = (rows.start - r).saturating_sub(pad)..(rows.end + r - pad).min(h);
        widen(&mut need, t.left, band.clone());
        if let Some(right) = t.right {
            widen(&mut need, right, band);
        }
    }
    if !sink.is_empty() {
        widen(
            &mut need,
            sink_stage,
            2 * sink.start..(2 * sink.end - 1).min(h),
        );
    }
    let mut input = 0..0;
    for t in (0..used).rev() {
        let Some(rows) = need[t].clone() else {
            continue;
        };
        // The rows of stage t − 1 (or of the input) that stage t's rows need.
        let want = match kinds[t] {
            Kind::Source | Kind::Copy => rows,
            Kind::Blur => rows.start.saturating_sub(2)..(rows.end + 2).min(h),
            // Expanded row i is the blur's row 2i.
            Kind::Expand => 2 * rows.start..(2 * rows.end - 1).min(h),
            // Row y needs expanded rows y/2 − 1 ..= y/2 + 1 (row 1 for row 0's reflection).
            Kind::Up => {
                let half = h.div_ceil(2);
                (rows.start / 2).saturating_sub(1)..((rows.end - 1) / 2 + 2).min(half)
            }
        };
        match t {
            0 => input = want,
            _ => widen(&mut need, t - 1, want),
        }
    }
    input
}

/// Where image row `r`, `w` columns converted, is in a stripe's ring of [`CONVERTED`] rows.
#[inline(always)]
fn converted_slot(w: usize, r: usize) -> Range<usize> {
    let s = (r % CONVERTED) * w;
    s..s + w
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

impl<E: Element> Stripe<E> {
    /// Swaps the stages' rings with `other`'s (see [`Stage::lend`]).
    pub(super) fn lend(&mut self, other: &mut Stripe<E>) {
        for (a, b) in self.stages.iter_mut().zip(&mut other.stages) {
            a.lend(b);
        }
    }

    /// Streams the stripe's input rows through its stages: per band, the sums (`out`, the
    /// planar engine's layout) or, in the means pass, the band's total over this stripe's
    /// [`Stripe::mean_rows`] (in `out`'s first value per band); and its rows of E_{o+1}.
    pub(super) fn run(
        &mut self,
        input: Rows<E>,
        convert: Option<Image<'_>>,
        work: &Work,
        out: &mut [f64],
        sink: &mut [E],
        stride: usize,
    ) {
        let plan = work.plan;
        for s in &mut self.stages {
            s.next = usize::MAX;
        }
        // This strip's columns of the octave's input, when its rows are row-major (the image,
        // or E_o after a striped octave); an input in lanes is the octave's, streamed whole.
        let lanes = self.stages[0].lanes;
        let (input, convert) = match (self.stages[0].kind, convert) {
            (Kind::Source, _) => (input, None),
            (_, Some(im)) => (
                input,
                Some(Image {
                    x0: im.x0 + self.x0,
                    ..im
                }),
            ),
            (_, None) => (input.columns(self.x0, lanes.w), None),
        };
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
                let lo: &[Stage<E>] = lo;
                let mut next = 0..0;
                for y in made {
                    if let (0, Some(im)) = (i, convert) {
                        let slot = converted_slot(hi[0].lanes.w, y);
                        E::gray_row(im, y, &mut self.gray, &mut self.converted[slot]);
                    }
                    let rows = hi[0].accept(y);
                    match hi[0].kind {
                        Kind::Copy if convert.is_some() => {
                            // Octave spacing's G_0: the converted image row.
                            let row = &self.converted[converted_slot(hi[0].lanes.w, y)];
                            hi[0].make_copy(y, row, &mut self.flat, &mut self.margin);
                        }
                        Kind::Copy => {
                            hi[0].make_copy(y, input.row(y), &mut self.flat, &mut self.margin)
                        }
                        Kind::Expand => {
                            for i2 in rows.clone() {
                                hi[0].make_expand(i2, lo[i - 1].row(2 * i2), &mut self.margin);
                            }
                        }
                        Kind::Up => {
                            let half = lo[i - 1].h;
                            for y2 in rows.clone() {
                                hi[0].make_up(y2, half, |r| lo[i - 1].row(r));
                            }
                        }
                        Kind::Blur => {
                            // Two calls, so each gets its own reader inlined.
                            for y2 in rows.clone() {
                                match i {
                                    // Octave 0's first stage: B ∗ the image.
                                    0 if convert.is_some() => {
                                        let (conv, w) = (&self.converted, hi[0].lanes.w);
                                        hi[0].make_from_image(
                                            y2,
                                            |r| &conv[converted_slot(w, r)],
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
                        Kind::Source => {}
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
        input: Rows<E>,
        work: &Work,
        out: &mut [f64],
        stride: usize,
        sink: &mut [E],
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
                    let own = self.own.clone();
                    out[b * stride] += crate::cpu::lanes::row_sum(lanes, left, right, own);
                }
                Pass::Means => {}
            }
        }
        if i == work.sink && y.is_multiple_of(2) && self.sink.contains(&(y / 2)) {
            // E_{o+1} row y / 2: the even columns of H_o row y (octave spacing: of B ∗ G_k).
            let lanes = self.stages[i].lanes;
            let row = self.stages[i].row(y);
            match self.sink_stride {
                None => {
                    let n = lanes.half().len();
                    let at = (y / 2 - self.sink.start) * n;
                    crate::cpu::lanes::decimate(row, &mut sink[at..at + n]);
                }
                Some(n) => {
                    let at = (y / 2 - self.sink.start) * n;
                    let dst = &mut sink[at..at + n];
                    let (own, x0, half) = (self.own.clone(), self.x0, &mut self.half);
                    crate::cpu::lanes::decimate_row_major(lanes, row, own, x0, half, dst);
                }
            }
        }
    }
}
