//! The planar CPU engine (octave spacing with a level too narrow for the streamed engine, and
//! the reference the streamed engine is tested against): every pyramid band as a plane, then the sums over
//! fixed row blocks of each band in parallel, added in block order (so the result does not
//! depend on the thread count). acv bands are centred (their mean is the rows' sums added in
//! row order) and zero-border bands padded into work planes first.

use super::autocorr::{block_sum_squares, block_sums, row_blocks, MaskPlan, RowBlock};
use super::pyramid::Pyramid;
use crate::config::{Border, FeatureConfig, FeatureKind, Intensity};
use crate::plane::Plane;
use crate::spec::FeatureSpec;
use rayon::prelude::*;

/// Pixels per row block: large enough to amortise a task, small enough to balance two cores.
const BLOCK_PIXELS: usize = 8192;

/// Pyramid planes, then the sums over fixed row blocks of each band.
#[derive(Debug, Clone)]
pub(super) struct Planar {
    pyramid: Pyramid,
    /// The planes the sums read: the band itself, centred (acv) and/or zero-padded.
    work: Vec<Plane>,
    /// (band, block) of every task, in the fixed summation order.
    tasks: Vec<(usize, RowBlock)>,
    /// Per task: the mask sums then Σ b².
    partial: Vec<f64>,
    /// Per row of the tallest band: its sum (for acv's means).
    row_sums: Vec<f64>,
}

impl Planar {
    pub(super) fn new(spec: &FeatureSpec) -> Planar {
        let cfg = &spec.config;
        let r = cfg.grid.radius();
        let pyramid = Pyramid::new(
            cfg.scale_dist,
            cfg.filter,
            cfg.scales as usize,
            spec.base.0,
            spec.base.1,
        );
        let mut tasks = Vec::new();
        let mut work = Vec::new();
        for (b, &(w, h)) in spec.bands.iter().enumerate() {
            let blocks = match cfg.border {
                Border::Valid => {
                    let direct = cfg.features == FeatureKind::Acf;
                    work.push(if direct {
                        Plane::default()
                    } else {
                        Plane::zeros(w, h)
                    });
                    row_blocks(r, h - r, r, w - 2 * r, BLOCK_PIXELS)
                }
                Border::Zero => {
                    work.push(Plane::zeros(w + 2 * r, h + 2 * r));
                    row_blocks(r, h + r, r, w, BLOCK_PIXELS)
                }
            };
            tasks.extend(blocks.into_iter().map(|blk| (b, blk)));
        }
        Planar {
            partial: vec![0.0; tasks.len() * (spec.masks_len() + 1)],
            row_sums: vec![0.0; spec.bands.iter().map(|b| b.1).max().unwrap_or(0)],
            pyramid,
            work,
            tasks,
        }
    }

    /// The raw sums (then Σ b²) of every band of `base` into `band_sums`.
    pub(super) fn run(
        &mut self,
        cfg: &FeatureConfig,
        base: &Plane,
        masks: &MaskPlan,
        pool: Option<&rayon::ThreadPool>,
        band_sums: &mut [f64],
    ) {
        // One hand-off into the pool per frame: each `install` from outside it parks this
        // thread and wakes a worker (~30 µs here), and a frame has a parallel section per blur,
        // per band copy and for the sums.
        match pool {
            Some(p) => p.install(|| self.sections(cfg, base, masks, true, band_sums)),
            None => self.sections(cfg, base, masks, false, band_sums),
        }
    }

    /// [`Self::run`]'s work, its sections in parallel on the current pool when `parallel`.
    fn sections(
        &mut self,
        cfg: &FeatureConfig,
        base: &Plane,
        masks: &MaskPlan,
        parallel: bool,
        band_sums: &mut [f64],
    ) {
        let r = cfg.grid.radius();
        let stride = masks.len() + 1;
        let pyramid = &mut self.pyramid;
        pyramid.parallel = parallel;
        pyramid.build(base);

        // The planes the sums read: the bands themselves for acf with the valid border, else
        // centred and/or zero-padded copies. Both passes run over rows on the pool: serial,
        // they were a fifth of an acv frame on two threads, with the other core idle.
        let direct = cfg.features == FeatureKind::Acf && cfg.border == Border::Valid;
        for (band, work) in pyramid.bands.iter().zip(self.work.iter_mut()) {
            if direct {
                break;
            }
            let mean = match cfg.features {
                FeatureKind::Acf => 0.0,
                FeatureKind::Acv => {
                    let rows = &mut self.row_sums[..band.height];
                    let sum_rows = |(s, row): (&mut f64, &[f64])| *s = row.iter().sum::<f64>();
                    match parallel {
                        true => rows
                            .par_iter_mut()
                            .zip(band.data.par_chunks(band.width))
                            .for_each(sum_rows),
                        false => rows
                            .iter_mut()
                            .zip(band.data.chunks(band.width))
                            .for_each(sum_rows),
                    }
                    // Rows added in order: the bits do not depend on the thread count.
                    rows.iter().sum::<f64>() / band.data.len() as f64
                }
            };
            // Work row y + pad (from column pad) = band row y − mean.
            let pad = match cfg.border {
                Border::Valid => 0,
                Border::Zero => r,
            };
            let ww = work.width;
            let rows = &mut work.data[pad * ww..(pad + band.height) * ww];
            let centre = |(dst, src): (&mut [f64], &[f64])| {
                for (w, b) in dst[pad..pad + src.len()].iter_mut().zip(src) {
                    *w = b - mean;
                }
            };
            match parallel {
                true => rows
                    .par_chunks_mut(ww)
                    .zip(band.data.par_chunks(band.width))
                    .for_each(centre),
                false => rows
                    .chunks_mut(ww)
                    .zip(band.data.chunks(band.width))
                    .for_each(centre),
            }
        }

        // Sums over fixed row blocks, in parallel, then added in block order.
        let rms = cfg.intensity == Intensity::Rms;
        let planes = if direct { &pyramid.bands } else { &self.work };
        let job = |(&(b, blk), part): (&(usize, RowBlock), &mut [f64])| {
            part.fill(0.0);
            let plane = &planes[b];
            block_sums(
                masks,
                &plane.data,
                plane.width,
                blk,
                &mut part[..stride - 1],
            );
            if rms {
                part[stride - 1] = block_sum_squares(&plane.data, plane.width, blk);
            }
        };
        match parallel && self.tasks.len() > 1 {
            true => self
                .tasks
                .par_iter()
                .zip(self.partial.par_chunks_mut(stride))
                .for_each(job),
            false => self
                .tasks
                .iter()
                .zip(self.partial.chunks_mut(stride))
                .for_each(job),
        }
        band_sums.fill(0.0);
        for (&(b, _), part) in self.tasks.iter().zip(self.partial.chunks(stride)) {
            for (acc, v) in band_sums[b * stride..(b + 1) * stride].iter_mut().zip(part) {
                *acc += v;
            }
        }
    }
}
