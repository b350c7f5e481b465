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
use super::stats::Stats;
use crate::config::{ClassifierConfig, NoveltyConfig};
use crate::error::{Error, Result};
use faer::Mat;
use statrs::distribution::{ContinuousCDF, FisherSnedecor};

/// The test's verdict on one sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Novelty {
    /// T²(x) = min_k T²_k(x).
    pub statistic: f64,
    /// The threshold τ of the configured false-alarm rate.
    pub threshold: f64,
    /// The class of the smallest T²_k (index into the model's classes).
    pub nearest: usize,
    /// T²(x) > τ.
    pub novel: bool,
}

/// The novelty test derived from training statistics (recomputed after training, like the LDA).
#[derive(Clone, Debug)]
pub struct NoveltyTest {
    shift: Vec<f64>,
    power: f64,
    /// The whitening of W_α: D x p.
    whiten: Mat<f64>,
    /// Per class with samples: its index in the statistics, Pᵀ(μ_k − c) and 1 + 1/N_k.
    classes: Vec<(usize, Vec<f64>, f64)>,
    /// The threshold τ.
    pub threshold: f64,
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
    /// Derives the test (module docs). It needs within-class spread: some class with two or
    /// more samples (an error says so otherwise).
    pub fn fit(stats: &Stats, classifier: &ClassifierConfig, cfg: &NoveltyConfig) -> Result<Self> {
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
        let threshold = p * (nu + nu0) / nu_pred * f.inverse_cdf(1.0 - cfg.false_alarm);
        let shift = stats
            .reference()
            .map_or_else(|| vec![0.0; stats.dim()], <[f64]>::to_vec);
        let per_class = classes
            .iter()
            .map(|&k| {
                let n = stats.classes[k].count as f64;
                let mean: Vec<f64> = stats.sum_about(k, &shift).iter().map(|t| t / n).collect();
                (k, project(&whiten, &mean), 1.0 + 1.0 / n)
            })
            .collect();
        Ok(NoveltyTest {
            shift,
            power: classifier.power,
            whiten,
            classes: per_class,
            threshold,
            dims: p as usize,
            dof: nu,
            prior_dof: nu0,
            shrinkage: alpha,
        })
    }

    /// A sample in the test's whitened space: powered, shifted, projected.
    fn whitened(&self, x: &[f64]) -> Vec<f64> {
        let y: Vec<f64> = x
            .iter()
            .zip(&self.shift)
            .map(|(&v, c)| signed_power(v, self.power) - c)
            .collect();
        project(&self.whiten, &y)
    }

    /// T²_k(x) of every class with samples, as (index into the statistics' classes, T²_k).
    pub fn statistics(&self, x: &[f64]) -> Vec<(usize, f64)> {
        let z = self.whitened(x);
        self.classes
            .iter()
            .map(|(k, zk, inflate)| {
                let d2: f64 = z.iter().zip(zk).map(|(a, b)| (a - b) * (a - b)).sum();
                (*k, d2 / inflate)
            })
            .collect()
    }

    /// (a − b)ᵀ W_α⁻¹ (a − b) / 2: the statistic of two samples of one class.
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
