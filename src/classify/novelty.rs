//! The novelty test (SPEC §5.1): does a sample belong to any known class? Calibrated from the
//! training statistics alone, with the false-alarm rate as its parameter. The contract, in
//! full, is `docs/NOVELTY.md`; in short:
//!
//! - **Model.** Gaussian classes with a common covariance Σ, estimated by the pooled within-
//!   class covariance W (ν = N − M degrees of freedom), shrunk toward its diagonal T with ν₀
//!   pseudo-samples: W_α = (ν W + ν₀ T) / (ν + ν₀), α = ν₀ / (ν + ν₀) — the posterior of Σ
//!   under an inverse-Wishart prior centred on T (a conjugate Normal–inverse-Wishart model).
//!   ν₀ = max(α₀ ν / (1 − α₀), p − ν + 2), α₀ = `novelty.shrinkage`: the configured shrinkage,
//!   raised when there are too few samples for p dimensions (the predictive distribution below
//!   then stays proper, with ν' ≥ 3).
//! - **Statistic.** T²_k(x) = (x − μ̂_k)ᵀ W_α⁻¹ (x − μ̂_k) / (1 + 1/N_k) for every known class k,
//!   over the p features with within-class spread (on the rank numpy's tolerance keeps), and
//!   T²(x) = min_k T²_k(x).
//! - **Calibration.** A new sample of class k is multivariate-t distributed around μ̂_k
//!   (the posterior predictive), so T²_k · ν' / (p (ν + ν₀)) ~ F(p, ν') with
//!   ν' = ν + ν₀ − p + 1. The threshold τ = p (ν + ν₀) / ν' · F⁻¹(1 − `false_alarm`; p, ν'),
//!   and x is novel when T²(x) > τ. With ν₀ = 0 (α₀ = 0 and ν ≥ p + 2) this is Hotelling's
//!   T² test, exact for Gaussian classes; with shrinkage it is at most as often wrong on
//!   known-class samples (shrinkage toward the diagonal makes T² smaller; tests pin both).

use super::lda::signed_power;
use super::scatter::{Correlation, Scatter};
use super::stats::{ClassStats, Stats};
use crate::config::{Calibrate, ClassifierConfig, Covariance, NoveltyConfig};
use crate::error::{Error, Result};
use faer::Mat;
use statrs::distribution::{ContinuousCDF, FisherSnedecor};

/// The test's verdict on one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Novelty {
    /// T²(x) = min_k T²_k(x).
    pub statistic: f64,
    /// The threshold τ.
    pub threshold: f64,
    /// The class of the smallest T²_k (index into the model's classes).
    pub nearest: usize,
    /// T²(x) > τ.
    pub novel: bool,
}

/// How the threshold was set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Calibration {
    /// The F quantile of the configured false-alarm rate.
    Gaussian,
    /// `calibrate = "blocks"` asked, but no class kept 4 training vectors (two blocks of two):
    /// the F quantile stands in.
    GaussianFallback,
    /// Held-out blocks: `scores` held-out frames of `classes` classes; τ = margin × `max`.
    Blocks {
        /// Held-out frames scored.
        scores: usize,
        /// Classes that were held out block by block.
        classes: usize,
        /// The largest held-out score.
        max: f64,
        /// The class (index into the statistics) whose held-out frame scored `max`.
        by: usize,
        /// The largest held-out score of every other class (None with one class held out):
        /// far below `max`, the class `by` alone sets τ, for every class.
        others: Option<f64>,
    },
}

/// One class's term of the statistic.
#[derive(Clone, Debug)]
struct Term {
    /// Index of the class in the statistics.
    class: usize,
    /// The class mean projected by the pooled whitening, Pᵀ(μ_k − r).
    pooled_mean: Vec<f64>,
    /// With `covariance = "class"`: the class's own whitening and its projected mean.
    own: Option<(Mat<f64>, Vec<f64>)>,
    /// 1 + 1/N_k: the class mean's own uncertainty.
    inflate: f64,
}

/// The novelty test derived from training statistics (recomputed after training, like the LDA).
#[derive(Clone, Debug)]
pub struct NoveltyTest {
    shift: Vec<f64>,
    power: f64,
    /// The whitening of W_α: D x p.
    whiten: Mat<f64>,
    /// Per class with samples.
    terms: Vec<Term>,
    /// The threshold τ.
    pub threshold: f64,
    /// How τ was set.
    pub calibration: Calibration,
    /// The threshold of [`Self::pair`], the continuity of two consecutive frames: the F
    /// quantile of the pooled statistic at the configured false-alarm rate, whatever the
    /// calibration (consecutive frames of one context are far more alike than its frames
    /// overall; a held-out threshold, set for a context's drift, would pass a jump between
    /// contexts as continuous).
    pub pair_threshold: f64,
    /// Dimensions p measured.
    pub dims: usize,
    /// Degrees of freedom ν = N − M of the pooled covariance.
    pub dof: f64,
    /// Pseudo-samples ν₀ of the diagonal prior, and the shrinkage α = ν₀ / (ν + ν₀) they give.
    pub prior_dof: f64,
    /// See [`Self::prior_dof`].
    pub shrinkage: f64,
}

impl NoveltyTest {
    /// Derives the test (module docs): the statistic, and its threshold by `cfg.calibrate`.
    /// It needs within-class spread: some class with two or more samples (an error says so
    /// otherwise).
    pub fn fit(stats: &Stats, classifier: &ClassifierConfig, cfg: &NoveltyConfig) -> Result<Self> {
        let mut t = Self::fit_statistic(stats, classifier, cfg)?;
        if cfg.calibrate == Calibrate::Blocks {
            match held_out(stats, classifier, cfg)? {
                Some(h) => {
                    t.threshold = cfg.margin * h.max;
                    t.calibration = Calibration::Blocks {
                        scores: h.scores,
                        classes: h.classes,
                        max: h.max,
                        by: h.by,
                        others: h.others,
                    };
                }
                None if cfg.covariance == Covariance::Class => {
                    return Err(Error::Classifier(
                        "novelty.covariance = \"class\" is calibrated on held-out blocks: it needs a class with 4 kept training vectors (novelty.retain)".into(),
                    ))
                }
                None => t.calibration = Calibration::GaussianFallback,
            }
        }
        Ok(t)
    }

    /// The statistic fitted anew, with the threshold of `previous` (a test of the same
    /// settings fitted on fewer samples): the held-out calibration costs a fit per block and
    /// class, so a stream recalibrates only now and then (see `Model::novelty_test`).
    pub fn refit_keeping_threshold(
        stats: &Stats,
        classifier: &ClassifierConfig,
        cfg: &NoveltyConfig,
        previous: &NoveltyTest,
    ) -> Result<Self> {
        let mut t = Self::fit_statistic(stats, classifier, cfg)?;
        if previous.calibration != Calibration::Gaussian {
            t.threshold = previous.threshold;
            t.calibration = previous.calibration;
        }
        Ok(t)
    }

    /// The statistic, with the Gaussian threshold (NaN for `covariance = "class"`, which has
    /// none).
    fn fit_statistic(
        stats: &Stats,
        classifier: &ClassifierConfig,
        cfg: &NoveltyConfig,
    ) -> Result<Self> {
        cfg.validate()?;
        let d = stats.dim();
        let classes: Vec<usize> = (0..stats.classes.len())
            .filter(|&k| stats.classes[k].count > 0)
            .collect();
        let m = classes.len();
        let n: u64 = classes.iter().map(|&k| stats.classes[k].count).sum();
        if m == 0 || n as usize <= m {
            return Err(Error::Classifier(format!(
                "the novelty test needs within-class spread: a class with two or more samples (have {n} samples in {m} classes)"
            )));
        }
        let sc = Scatter::new(stats, &classes);
        let nu = sc.dof;
        let w = &sc.sw * faer::Scale(1.0 / nu);
        let mut corr = Correlation::new(&w, &sc.moment).ok_or_else(|| {
            Error::Classifier(
                "the novelty test needs within-class spread: every class's samples are identical"
                    .into(),
            )
        })?;
        let spread = corr.spread.len() as f64;
        let a0 = cfg.shrinkage;
        let nu0 = (a0 * nu / (1.0 - a0)).max(spread - nu + 2.0).max(0.0);
        let alpha = nu0 / (nu + nu0);
        corr.shrink(alpha);
        let whiten = corr.whitening(d, classifier.epsilon)?;
        let p = whiten.ncols() as f64;
        let nu_pred = nu + nu0 - p + 1.0;
        let f = FisherSnedecor::new(p, nu_pred).map_err(|e| {
            Error::Classifier(format!(
                "novelty calibration F({p}, {nu_pred}) is undefined: {e}"
            ))
        })?;
        let gaussian = p * (nu + nu0) / nu_pred * f.inverse_cdf(1.0 - cfg.false_alarm);
        let threshold = match cfg.covariance {
            Covariance::Class => f64::NAN,
            Covariance::Pooled => gaussian,
        };
        let shift = stats
            .reference()
            .map_or_else(|| vec![0.0; d], <[f64]>::to_vec);
        let terms = classes
            .iter()
            .map(|&k| {
                let c = &stats.classes[k];
                let n = c.count as f64;
                let mean: Vec<f64> = stats.sum_about(k, &shift).iter().map(|t| t / n).collect();
                let own = match cfg.covariance {
                    Covariance::Pooled => None,
                    Covariance::Class => {
                        let pk = class_whitening(c, &corr, d, classifier.epsilon)?;
                        let pm = project(&pk, &mean);
                        Some((pk, pm))
                    }
                };
                Ok(Term {
                    class: k,
                    pooled_mean: project(&whiten, &mean),
                    own,
                    inflate: 1.0 + 1.0 / n,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(NoveltyTest {
            shift,
            power: classifier.power,
            whiten,
            terms,
            threshold,
            calibration: Calibration::Gaussian,
            pair_threshold: gaussian,
            dims: p as usize,
            dof: nu,
            prior_dof: nu0,
            shrinkage: alpha,
        })
    }

    /// A sample relative to the test's origin: powered and shifted.
    fn centred(&self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(&self.shift)
            .map(|(&v, c)| signed_power(v, self.power) - c)
            .collect()
    }

    /// A sample in the test's (pooled) whitened space: powered, shifted, projected.
    fn whitened(&self, x: &[f64]) -> Vec<f64> {
        project(&self.whiten, &self.centred(x))
    }

    /// T²_k(x) of every class with samples, as (index into the statistics' classes, T²_k).
    pub fn statistics(&self, x: &[f64]) -> Vec<(usize, f64)> {
        self.statistics_of(self.centred(x))
    }

    /// [`Self::statistics`] of a vector as the statistics hold it (already powered: a kept
    /// training vector).
    fn statistics_prepared(&self, x: &[f64]) -> Vec<(usize, f64)> {
        self.statistics_of(x.iter().zip(&self.shift).map(|(v, c)| v - c).collect())
    }

    /// T²_k of a vector relative to the test's origin.
    fn statistics_of(&self, y: Vec<f64>) -> Vec<(usize, f64)> {
        let z = project(&self.whiten, &y);
        let dist =
            |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum() };
        self.terms
            .iter()
            .map(|t| {
                let d2 = match &t.own {
                    None => dist(&z, &t.pooled_mean),
                    Some((pk, mk)) => dist(&project(pk, &y), mk),
                };
                (t.class, d2 / t.inflate)
            })
            .collect()
    }

    /// (a − b)ᵀ W_α⁻¹ (a − b) / 2: the statistic of two samples of one class (compared with
    /// [`Self::pair_threshold`]).
    pub fn pair(&self, a: &[f64], b: &[f64]) -> f64 {
        let (za, zb) = (self.whitened(a), self.whitened(b));
        za.iter()
            .zip(&zb)
            .map(|(p, q)| (p - q) * (p - q))
            .sum::<f64>()
            / 2.0
    }

    /// The verdict on a sample (its length and finiteness checked by the caller).
    pub fn test(&self, x: &[f64]) -> Novelty {
        self.verdict(&self.statistics(x))
    }

    /// The verdict from a sample's [`Self::statistics`].
    pub fn verdict(&self, statistics: &[(usize, f64)]) -> Novelty {
        let (nearest, statistic) =
            statistics.iter().fold(
                (0, f64::INFINITY),
                |best, &(k, t)| {
                    if t < best.1 {
                        (k, t)
                    } else {
                        best
                    }
                },
            );
        Novelty {
            statistic,
            threshold: self.threshold,
            nearest,
            // NaN (a non-finite sample) counts as novel.
            novel: !matches!(
                statistic.partial_cmp(&self.threshold),
                Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
            ),
        }
    }
}

/// mᵀ y, column by column.
fn project(m: &Mat<f64>, y: &[f64]) -> Vec<f64> {
    (0..m.ncols())
        .map(|j| (0..m.nrows()).map(|i| m[(i, j)] * y[i]).sum())
        .collect()
}

/// The least number of kept vectors a class needs to be held out block by block: two blocks
/// of two.
pub const MIN_HELD_OUT: usize = 4;

/// Class `c`'s blocks: its kept vectors, in time order, cut into `blocks` contiguous runs of
/// nearly equal length (`blocks` is lowered to `kept / 2` so that every block has two; a class
/// of fewer than [`MIN_HELD_OUT`] has none).
pub fn block_ranges(kept: usize, blocks: usize) -> Vec<std::ops::Range<usize>> {
    if kept < MIN_HELD_OUT {
        return Vec::new();
    }
    let b = blocks.min(kept / 2);
    (0..b).map(|i| i * kept / b..(i + 1) * kept / b).collect()
}

/// A class's statistics from vectors (about `shift`), with the vectors kept.
fn class_of(name: &str, shift: &[f64], vectors: &[f64], dim: usize, clustered: bool) -> ClassStats {
    let mut c = ClassStats::empty(name, dim, clustered);
    c.shift = shift.to_vec();
    for x in vectors.chunks_exact(dim) {
        let y: Vec<f64> = x.iter().zip(shift).map(|(a, b)| a - b).collect();
        c.count += 1;
        for (s, v) in c.sum.iter_mut().zip(&y) {
            *s += v;
        }
        let mut off = 0;
        for i in 0..dim {
            for (r, yj) in c.scatter[off..off + dim - i].iter_mut().zip(&y[i..]) {
                *r += y[i] * yj;
            }
            off += dim - i;
        }
    }
    c.retained.vectors = vectors.to_vec();
    c.retained.kept = c.count;
    c
}

/// The held-out calibration (SPEC §5.1, `calibrate = "blocks"`): for every class with kept
/// vectors and every block of them, the statistic is fitted with that class's statistics
/// replaced by those of its kept vectors outside the block, and the block's vectors are
/// scored, T²(x) = min_j T²_j(x) as at test time. Returns the largest score, the scores' count
/// and the classes held out (None when no class has [`MIN_HELD_OUT`] kept vectors).
struct HeldOut {
    /// The largest held-out score, T²(x) = min_j T²_j(x).
    max: f64,
    scores: usize,
    classes: usize,
    /// The class whose frame scored `max`, and the largest score of the others.
    by: usize,
    others: Option<f64>,
}

fn held_out(
    stats: &Stats,
    classifier: &ClassifierConfig,
    cfg: &NoveltyConfig,
) -> Result<Option<HeldOut>> {
    let d = stats.dim();
    let mut work = stats.clone();
    let (mut scores, mut classes) = (0usize, 0usize);
    // Per class held out: its largest held-out score.
    let mut maxima: Vec<(usize, f64)> = Vec::new();
    for k in 0..stats.classes.len() {
        let c = &stats.classes[k];
        let kept = c.retained.kept as usize;
        let ranges = block_ranges(kept, cfg.blocks as usize);
        if ranges.is_empty() || c.shift.is_empty() {
            continue;
        }
        classes += 1;
        let mut max = f64::NEG_INFINITY;
        let vectors = &c.retained.vectors;
        for r in ranges {
            // The class without the block: its kept vectors before and after it.
            let rest: Vec<f64> = vectors[..r.start * d]
                .iter()
                .chain(&vectors[r.end * d..])
                .copied()
                .collect();
            work.classes[k] = class_of(&c.name, &c.shift, &rest, d, c.clustered);
            let t = match NoveltyTest::fit_statistic(&work, classifier, cfg) {
                Ok(t) => t,
                // Without the block no spread is left (e.g. every other class has one
                // sample): nothing to score against.
                Err(Error::Classifier(_)) => continue,
                Err(e) => return Err(e),
            };
            for x in vectors[r.start * d..r.end * d].chunks_exact(d) {
                // The kept vectors are as the statistics hold them (powered): scored in the
                // statistics' space, T²(x) = min_j T²_j(x) as at test time.
                let v = t.verdict(&t.statistics_prepared(x));
                max = max.max(v.statistic);
                scores += 1;
            }
        }
        work.classes[k] = c.clone();
        if max > f64::NEG_INFINITY {
            maxima.push((k, max));
        }
    }
    // The first class to reach the largest score sets it (f64::max above skips NaN scores).
    let Some(&(by, max)) = maxima.iter().reduce(|a, b| if b.1 > a.1 { b } else { a }) else {
        return Ok(None);
    };
    let others = maxima
        .iter()
        .filter(|(k, _)| *k != by)
        .map(|&(_, m)| m)
        .reduce(f64::max);
    // (A class's maximum is kept only once it scored a frame, so `scores` > 0 here.)
    Ok(max.is_finite().then_some(HeldOut {
        max,
        scores,
        classes,
        by,
        others,
    }))
}

/// Class `c`'s own whitening (`covariance = "class"`): its covariance on the correlation scale
/// of the pooled one, S̃_k = Σ⁻¹ S_k Σ⁻¹, shrunk toward the pooled (shrunk) correlation C with
/// the Ledoit-Wolf intensity estimated from its kept vectors, C_k = (1 − λ) S̃_k + λ C; then
/// whitened as the pooled one is (numpy's rank tolerance).
fn class_whitening(
    c: &ClassStats,
    pooled: &Correlation,
    d: usize,
    epsilon: f64,
) -> Result<Mat<f64>> {
    let sp = &pooled.spread;
    let ds = sp.len();
    let n = c.count as f64;
    let kept: Vec<&[f64]> = c.retained.iter(d).collect();
    let lambda = if c.count < 2 || kept.len() < 2 {
        1.0
    } else {
        // S̃_k from the statistics; the variance of its entries from the kept vectors.
        let s = Mat::from_fn(ds, ds, |a, b| {
            let (i, j) = (sp[a].min(sp[b]), sp[a].max(sp[b]));
            let r = c.scatter[super::stats::packed_index(d, i, j)];
            (r - c.sum[i] * c.sum[j] / n) / (n - 1.0) / (pooled.sigma[a] * pooled.sigma[b])
        });
        let mean = c.mean();
        let z: Vec<Vec<f64>> = kept
            .iter()
            .map(|x| {
                (0..ds)
                    .map(|a| (x[sp[a]] - mean[sp[a]]) / pooled.sigma[a])
                    .collect()
            })
            .collect();
        let nk = z.len() as f64;
        let (mut var, mut dist) = (0.0, 0.0);
        for a in 0..ds {
            for b in 0..ds {
                let sab = s[(a, b)];
                let v: f64 = z
                    .iter()
                    .map(|zt| (zt[a] * zt[b] - sab).powi(2))
                    .sum::<f64>()
                    / nk;
                var += v / nk;
                dist += (sab - pooled.c[(a, b)]).powi(2);
            }
        }
        match dist > 0.0 {
            true => (var / dist).clamp(0.0, 1.0),
            false => 1.0,
        }
    };
    let own = Correlation {
        spread: pooled.spread.clone(),
        sigma: pooled.sigma.clone(),
        c: Mat::from_fn(ds, ds, |a, b| {
            let pooled_ab = pooled.c[(a, b)];
            match c.count >= 2 {
                true => {
                    let (i, j) = (sp[a].min(sp[b]), sp[a].max(sp[b]));
                    let r = c.scatter[super::stats::packed_index(d, i, j)];
                    let sab = (r - c.sum[i] * c.sum[j] / n)
                        / (n - 1.0)
                        / (pooled.sigma[a] * pooled.sigma[b]);
                    (1.0 - lambda) * sab + lambda * pooled_ab
                }
                false => pooled_ab,
            }
        }),
    };
    own.whitening(d, epsilon)
}
