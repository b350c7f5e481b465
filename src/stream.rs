//! The streamed CPU engine for half-octave pyramids with ACF features and the valid border
//! (the default family): the pyramid is built a row at a time and every band row goes straight
//! into its [`RowSums`], so no plane is ever stored. The planar engine writes and re-reads about
//! ten full-size f64 planes per frame (2.4 MB each at 640x480, more than a core's L2); here the
//! working set is a few rows per stage and stays in cache, which is what made the frame
//! memory-bound before.
//!
//! The chain (SPEC §2.2), per octave o with E_0 = B∗I and E_{o+1} = decimate(H_o):
//! O_o = B∗E_o, T_o = B∗O_o, H_o = B∗T_o; laplace bands 2o = E_o − O_o and 2o+1 = O_o − H_o,
//! gauss bands E_o and O_o. Each blur stage keeps its horizontally blurred input rows in a
//! ring of 5 and emits output row y once input row min(y + 2, h − 1) has arrived (reflect-101
//! at both ends), with exactly the planar engine's arithmetic, so the bands are bit-identical.
//! Rows are pushed depth-first: a stage's new row is handed on before the next is made, so
//! rings of [`CAP`] rows suffice.
//!
//! Tall frames are cut into a fixed number of horizontal stripes ([`stripe_count`]) that run on
//! the thread pool: each reads the image rows its bands' windows need (reflect-101 only at the
//! image's own edges) and sums its share of every band's reference rows; the stripes' sums are
//! added in order.

use crate::autocorr::{MaskPlan, RowSums};
use crate::config::{Border, FeatureConfig, FeatureKind, Filter, ScaleDist};
use crate::plane::Plane;
use crate::pyramid::{blur_column, blur_row, reflect101};
use std::ops::Range;

/// Output rows a stage keeps: a band's minuend is read at most 4 rows after it was made, and
/// rows are made one at a time, each handed on (depth-first) before the next is made.
const CAP: usize = 5;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    /// B ∗ input, same size.
    Blur,
    /// Even rows and columns of the input.
    Decimate,
}

/// One stage of the chain: its output size, its rings and the next row it will emit.
#[derive(Clone, Debug)]
struct Stage {
    kind: Kind,
    w: usize,
    h: usize,
    /// Horizontally blurred input rows (blur stages), slot = row % 5.
    hring: Vec<f64>,
    /// The last `CAP` output rows, slot = row % CAP.
    out: Vec<f64>,
    /// The next row to make (`usize::MAX` before the first input row).
    next: usize,
}

impl Stage {
    fn new(kind: Kind, w: usize, h: usize) -> Stage {
        Stage {
            kind,
            w,
            h,
            hring: if kind == Kind::Blur {
                vec![0.0; 5 * w]
            } else {
                Vec::new()
            },
            out: vec![0.0; CAP * w],
            next: usize::MAX,
        }
    }

    fn row(&self, y: usize) -> &[f64] {
        let s = (y % CAP) * self.w;
        &self.out[s..s + self.w]
    }

    /// Takes input row `k` (rows arrive in order) and returns the output rows it completed.
    fn accept(&mut self, k: usize, input: &[f64]) -> Range<usize> {
        match self.kind {
            Kind::Decimate => {
                if k % 2 == 1 {
                    return 0..0;
                }
                let y = k / 2;
                let s = (y % CAP) * self.w;
                for (o, v) in self.out[s..s + self.w]
                    .iter_mut()
                    .zip(input.iter().step_by(2))
                {
                    *o = *v;
                }
                y..y + 1
            }
            Kind::Blur => {
                #[cfg(target_arch = "x86_64")]
                match crate::isa::isa() {
                    // SAFETY: isa() only reports features detected on this CPU.
                    crate::isa::Isa::Avx512 => return unsafe { self.blur_avx512(k, input) },
                    crate::isa::Isa::Avx2 => return unsafe { self.blur_avx2(k, input) },
                    crate::isa::Isa::Baseline => {}
                }
                self.blur(k, input)
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn blur_avx512(&mut self, k: usize, input: &[f64]) -> Range<usize> {
        self.blur(k, input)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn blur_avx2(&mut self, k: usize, input: &[f64]) -> Range<usize> {
        self.blur(k, input)
    }

    #[inline(always)]
    fn blur(&mut self, k: usize, input: &[f64]) -> Range<usize> {
        let (w, h) = (self.w, self.h);
        if self.next == usize::MAX {
            // The first input row: from the image's top edge every row can be made (reflect-101),
            // from inside a stripe only rows with two real rows above.
            self.next = if k == 0 { 0 } else { k + 2 };
        }
        blur_row(input, &mut self.hring[(k % 5) * w..(k % 5 + 1) * w]);
        // Output row y needs input rows y − 2 ..= min(y + 2, h − 1); the rows are made one at a
        // time by `make`, each just before it is handed on.
        let end = if k + 1 == h {
            h
        } else {
            (k + 1).saturating_sub(2)
        };
        let start = self.next;
        self.next = end.max(start);
        start..self.next
    }

    /// Makes output row `y` of a blur stage (its input rows must be in the ring); a decimation
    /// stage made its row in `accept`.
    fn make(&mut self, y: usize) {
        if self.kind == Kind::Decimate {
            return;
        }
        #[cfg(target_arch = "x86_64")]
        match crate::isa::isa() {
            // SAFETY: isa() only reports features detected on this CPU.
            crate::isa::Isa::Avx512 => return unsafe { self.make_avx512(y) },
            crate::isa::Isa::Avx2 => return unsafe { self.make_avx2(y) },
            crate::isa::Isa::Baseline => {}
        }
        self.make_impl(y)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn make_avx512(&mut self, y: usize) {
        self.make_impl(y)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn make_avx2(&mut self, y: usize) {
        self.make_impl(y)
    }

    #[inline(always)]
    fn make_impl(&mut self, y: usize) {
        let (w, h) = (self.w, self.h);
        let hring = &self.hring;
        let r = |d: isize| {
            let s = reflect101(y as isize + d, h) % 5;
            &hring[s * w..(s + 1) * w]
        };
        let s = (y % CAP) * w;
        blur_column([r(-2), r(-1), r(0), r(1), r(2)], &mut self.out[s..s + w]);
    }
}

/// Where a band's rows come from: `left` − `right` (laplace) or `left` alone (gauss).
#[derive(Clone, Copy, Debug)]
struct Tap {
    left: usize,
    right: Option<usize>,
}

/// Full-size rows per stripe: a frame of at least twice this height is cut into horizontal
/// stripes that run in parallel. Each stripe also computes the halo rows its bands' windows
/// need (about 50 rows at six scales), so stripes are not made smaller than this.
const STRIPE_ROWS: usize = 240;

/// Stripes for a base image `height` rows tall: fixed by the size alone, never by the thread
/// count, so the summation order (and every bit of the result) does not depend on `--threads`.
pub fn stripe_count(height: usize) -> usize {
    (height / STRIPE_ROWS).clamp(1, 8)
}

/// One horizontal stripe: its own stages and sums, the image rows it reads and, per band, the
/// reference rows it sums (the stripes partition each band's valid rows).
#[derive(Clone, Debug)]
struct Stripe {
    stages: Vec<Stage>,
    sums: Vec<RowSums>,
    input: Range<usize>,
    refs: Vec<Range<usize>>,
}

/// The streamed pyramid + sums for one base size.
#[derive(Clone, Debug)]
pub struct Streamed {
    width: usize,
    height: usize,
    taps: Vec<Tap>,
    /// Per stage: the bands whose rows it completes.
    triggers: Vec<Vec<usize>>,
    stripes: Vec<Stripe>,
    /// Per stripe and band: its sums (the stripes are added in order).
    partial: Vec<f64>,
}

impl Streamed {
    /// The engine for `scales` half-octave bands of `width` x `height` base images (sizes are
    /// checked by [`crate::FeatureSpec`]: every band is wider and taller than the window).
    pub fn new(
        filter: Filter,
        scales: usize,
        width: usize,
        height: usize,
        plan: &MaskPlan,
        squares: bool,
    ) -> Streamed {
        assert!(scales >= 1);
        let r = plan.radius();
        let laplace = filter == Filter::Laplace;
        let last = scales - 1;
        // Stage 4o + {0, 1, 2, 3} = E_o, O_o, T_o, H_o.
        let needed = match (laplace, last % 2) {
            (true, 0) => 4 * (last / 2) + 2,
            (true, _) => 4 * (last / 2) + 4,
            (false, 0) => 4 * (last / 2) + 1,
            (false, _) => 4 * (last / 2) + 2,
        };
        let (mut w, mut h) = (width, height);
        let mut stages = Vec::with_capacity(needed);
        for i in 0..needed {
            let kind = if i > 0 && i % 4 == 0 {
                w = w.div_ceil(2);
                h = h.div_ceil(2);
                Kind::Decimate
            } else {
                Kind::Blur
            };
            stages.push(Stage::new(kind, w, h));
        }
        let taps: Vec<Tap> = (0..scales)
            .map(|k| {
                let (o, odd) = (k / 2, k % 2 == 1);
                let left = 4 * o + odd as usize;
                let right = laplace.then_some(if odd { 4 * o + 3 } else { 4 * o + 1 });
                Tap { left, right }
            })
            .collect();
        let mut triggers = vec![Vec::new(); needed];
        for (b, t) in taps.iter().enumerate() {
            triggers[t.right.unwrap_or(t.left)].push(b);
        }
        let count = stripe_count(height);
        let stripes = (0..count)
            .map(|i| {
                // Band k's valid reference rows [r, h_k − r), cut proportionally.
                let refs: Vec<Range<usize>> = taps
                    .iter()
                    .map(|t| {
                        let n = stages[t.left].h - 2 * r;
                        r + n * i / count..r + n * (i + 1) / count
                    })
                    .collect();
                // The rows each stage must make, back from the bands to the image.
                let mut need: Vec<Option<Range<usize>>> = vec![None; needed];
                let widen = |need: &mut Vec<Option<Range<usize>>>, s: usize, rows: Range<usize>| {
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
                    let band = rows.start - r..rows.end + r;
                    widen(&mut need, t.left, band.clone());
                    if let Some(right) = t.right {
                        widen(&mut need, right, band);
                    }
                }
                let mut input = 0..0;
                for s in (0..needed).rev() {
                    let Some(rows) = need[s].clone() else {
                        continue;
                    };
                    let (in_h, upstream) = match s {
                        0 => (height, None),
                        _ => (stages[s - 1].h, Some(s - 1)),
                    };
                    let want = match stages[s].kind {
                        Kind::Blur => rows.start.saturating_sub(2)..(rows.end + 2).min(in_h),
                        Kind::Decimate => 2 * rows.start..(2 * rows.end - 1).min(in_h),
                    };
                    match upstream {
                        Some(u) => widen(&mut need, u, want),
                        None => input = want,
                    }
                }
                Stripe {
                    stages: stages.clone(),
                    sums: taps
                        .iter()
                        .map(|t| RowSums::new(plan, stages[t.left].w, squares))
                        .collect(),
                    input,
                    refs,
                }
            })
            .collect();
        let stride = plan.len() + 1;
        Streamed {
            width,
            height,
            partial: vec![0.0; count * taps.len() * stride],
            taps,
            triggers,
            stripes,
        }
    }

    /// Whether a configuration is one this engine computes: half-octave spacing, `acf`,
    /// `border = "valid"` (acv needs each band's mean before its sums, the zero border a padded
    /// copy; those, and octave spacing, use the planar engine).
    pub fn supports(cfg: &FeatureConfig) -> bool {
        cfg.scale_dist == ScaleDist::HalfOctave
            && cfg.features == FeatureKind::Acf
            && cfg.border == Border::Valid
    }

    /// Band sizes, finest first.
    pub fn band_sizes(&self) -> Vec<(usize, usize)> {
        let stages = &self.stripes[0].stages;
        self.taps
            .iter()
            .map(|t| (stages[t.left].w, stages[t.left].h))
            .collect()
    }

    /// Number of stripes (see [`stripe_count`]).
    pub fn stripes(&self) -> usize {
        self.stripes.len()
    }

    /// Streams `image` through the chain, the stripes in parallel on the current rayon pool
    /// when `parallel`; `band_sums` receives, per band, `plan.len() + 1` values: the raw mask
    /// sums, then Σ b² (0 when not kept) — the planar engine's layout.
    pub fn run(&mut self, image: &Plane, plan: &MaskPlan, band_sums: &mut [f64], parallel: bool) {
        use rayon::prelude::*;
        assert_eq!((image.width, image.height), (self.width, self.height));
        let stride = plan.len() + 1;
        let per = self.taps.len() * stride;
        assert_eq!(band_sums.len(), per);
        let (taps, triggers) = (&self.taps, &self.triggers);
        let job = |(stripe, out): (&mut Stripe, &mut [f64])| {
            stripe.run(image, plan, taps, triggers, out, stride)
        };
        if parallel && self.stripes.len() > 1 {
            self.stripes
                .par_iter_mut()
                .zip(self.partial.par_chunks_mut(per))
                .for_each(job);
        } else {
            self.stripes
                .iter_mut()
                .zip(self.partial.chunks_mut(per))
                .for_each(job);
        }
        band_sums.fill(0.0);
        for part in self.partial.chunks(per) {
            for (o, p) in band_sums.iter_mut().zip(part) {
                *o += p;
            }
        }
    }
}

impl Stripe {
    fn run(
        &mut self,
        image: &Plane,
        plan: &MaskPlan,
        taps: &[Tap],
        triggers: &[Vec<usize>],
        out: &mut [f64],
        stride: usize,
    ) {
        for s in &mut self.stages {
            s.next = usize::MAX;
        }
        for (s, refs) in self.sums.iter_mut().zip(&self.refs) {
            s.reset(refs.clone());
        }
        for k in self.input.clone() {
            for y in self.stages[0].accept(k, image.row(k)) {
                self.stages[0].make(y);
                self.emit(0, y, plan, taps, triggers);
            }
        }
        out.fill(0.0);
        for (sums, out) in self.sums.iter().zip(out.chunks_mut(stride)) {
            let n = plan.len() + sums.squares() as usize;
            sums.finish(plan, &mut out[..n]);
        }
    }

    /// Stage `i` has made row `y`: feed the bands it completes and the next stage.
    fn emit(&mut self, i: usize, y: usize, plan: &MaskPlan, taps: &[Tap], triggers: &[Vec<usize>]) {
        for &b in &triggers[i] {
            let tap = taps[b];
            let left = self.stages[tap.left].row(y);
            let right = tap.right.map(|r| self.stages[r].row(y));
            self.sums[b].push(plan, y, left, right);
        }
        if i + 1 < self.stages.len() {
            let (lo, hi) = self.stages.split_at_mut(i + 1);
            for y2 in hi[0].accept(y, lo[i].row(y)) {
                self.stages[i + 1].make(y2);
                self.emit(i + 1, y2, plan, taps, triggers);
            }
        }
    }
}
