//! The SPEC §3 tolerance of f32 features against the f64 reference: what the GPU tests,
//! `vctx verify-gpu` and the f32 CPU engine's tests (`precision = "f32"`) hold them to.

use crate::config::{BandNorm, Border, Combine, FeatureConfig, FeatureKind, Intensity, Normalize};
use crate::error::Result;
use crate::plane::Plane;
use rayon::prelude::*;

/// The SPEC §3 tolerance of every output feature: per band and mask
/// 1e-4 · Σ_t |b(t) b(t+a_1)...| / n + 1e-7, carried through the normalisation and summed over
/// the bands that add into the feature.
pub fn tolerance(cfg: &FeatureConfig, img: &Plane) -> Result<Vec<f64>> {
    let r = cfg.grid.radius() as isize;
    let masks = crate::masks::mask_table(cfg.grid, &cfg.orders);
    let spec = crate::FeatureSpec::new(cfg, img.width, img.height)?;
    let [cl, cr, ct, cb] = cfg.crop.map(|v| v as usize);
    let mut base = Plane::default();
    base.copy_rect_from(img, cl, ct, img.width - cl - cr, img.height - ct - cb);
    for _ in 0..cfg.subsample {
        let (mut d, mut t) = (Plane::default(), Plane::default());
        crate::pyramid::pyr_down(&base, &mut d, &mut t);
        base = d;
    }
    let mut pyr = crate::pyramid::Pyramid::new(
        cfg.scale_dist,
        cfg.filter,
        cfg.scales as usize,
        base.width,
        base.height,
    );
    pyr.build(&base);
    let base_px = (spec.base.0 * spec.base.1) as f64;
    let mut out = vec![0.0; spec.image_len()];
    for (bi, b) in pyr.bands.iter().enumerate() {
        let (w, h) = (b.width as isize, b.height as isize);
        let mean = match cfg.features {
            FeatureKind::Acv => b.data.iter().sum::<f64>() / (w * h) as f64,
            FeatureKind::Acf => 0.0,
        };
        // |b − mean| with a zero margin of r: reads outside the band are 0 (the zero border;
        // the valid border never reads there).
        let pw = (w + 2 * r) as usize;
        let mut abs = vec![0.0; pw * (h + 2 * r) as usize];
        let mut signed = vec![0.0; pw * (h + 2 * r) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                let i = (y + r as usize) * pw + x + r as usize;
                signed[i] = b.at(y, x) - mean;
                abs[i] = signed[i].abs();
            }
        }
        let at = |y: isize, x: isize| abs[(y + r) as usize * pw + (x + r) as usize];
        let at_signed = |y: isize, x: isize| signed[(y + r) as usize * pw + (x + r) as usize];
        let (y0, y1, x0, x1) = match cfg.border {
            Border::Valid => (r, h - r, r, w - r),
            Border::Zero => (0, h, 0, w),
        };
        let n = ((y1 - y0) * (x1 - x0)) as f64;
        // Σ b² and every mask's Σ |products|, row by row in parallel.
        // Per mask: Σ |products| then (after Σ b²) the signed Σ products, for band_norm.
        let zero = || vec![0.0; 2 * masks.len() + 1];
        let sums = (y0..y1)
            .into_par_iter()
            .fold(zero, |mut acc, y| {
                for x in x0..x1 {
                    let v = at(y, x);
                    acc[masks.len()] += v * v;
                    let vs = at_signed(y, x);
                    for (mi, m) in masks.iter().enumerate() {
                        let (mut p, mut q) = (v, vs);
                        for d in &m.disps {
                            p *= at(y + d.0 as isize, x + d.1 as isize);
                            q *= at_signed(y + d.0 as isize, x + d.1 as isize);
                        }
                        acc[mi] += p;
                        acc[masks.len() + 1 + mi] += q;
                    }
                }
                acc
            })
            .reduce(zero, |mut a, b| {
                a.iter_mut().zip(&b).for_each(|(a, b)| *a += b);
                a
            });
        let rms = (sums[masks.len()] / n).sqrt();
        // Each feature's tolerance and reference value, through the normalisation.
        let (mut tols, mut vals) = (Vec::new(), Vec::new());
        for (mi, m) in masks.iter().enumerate() {
            let s = sums[mi];
            let mut tol = 1e-4 * s / n + 1e-7;
            let mut val = sums[masks.len() + 1 + mi] / n;
            if cfg.normalize == Normalize::Sum {
                tol *= n / base_px;
                val *= n / base_px;
            }
            if cfg.intensity == Intensity::Rms {
                tol /= rms.powi(m.order() as i32 + 1);
                val /= rms.powi(m.order() as i32 + 1);
            }
            tols.push(tol);
            vals.push(val);
        }
        if cfg.band_norm == BandNorm::L2 {
            // v / |v| moves by at most δv / |v| + |v| |δv| / |v|²: each feature's own error,
            // and its share of the norm's.
            let norm = vals.iter().map(|v| v * v).sum::<f64>().sqrt();
            let tnorm = tols.iter().map(|t| t * t).sum::<f64>().sqrt();
            if norm > 0.0 {
                for (t, v) in tols.iter_mut().zip(&vals) {
                    *t = *t / norm + v.abs() * tnorm / (norm * norm);
                }
            }
        }
        for (mi, tol) in tols.into_iter().enumerate() {
            let idx = match cfg.combine {
                Combine::Add => mi,
                Combine::Concat => bi * masks.len() + mi,
            };
            out[idx] += tol;
        }
    }
    Ok(out)
}

/// The worst feature of an f32/f64 (GPU/CPU) pair: its index, |gpu − cpu| and the tolerance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Worst {
    /// Index in the feature vector.
    pub index: usize,
    /// |gpu − cpu|.
    pub difference: f64,
    /// The SPEC §3 tolerance of that feature.
    pub tolerance: f64,
}

impl Worst {
    /// |gpu − cpu| / tolerance: at most 1 where the engines agree.
    pub fn ratio(&self) -> f64 {
        self.difference / self.tolerance
    }
}

/// The feature with the largest |gpu − cpu| / tolerance (None for empty vectors).
pub fn worst(gpu: &[f64], cpu: &[f64], tolerance: &[f64]) -> Option<Worst> {
    gpu.iter()
        .zip(cpu)
        .zip(tolerance)
        .enumerate()
        .map(|(index, ((g, c), t))| Worst {
            index,
            difference: (g - c).abs(),
            tolerance: *t,
        })
        .max_by(|a, b| a.ratio().total_cmp(&b.ratio()))
}
