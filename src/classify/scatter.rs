//! The steps the LDA (SPEC §4.2) and the novelty test (SPEC §5.1) share: the within- and
//! between-class scatter from the sufficient statistics, the within-class correlation matrix of
//! the features with spread, its shrinkage toward I, and the rank-truncated whitening
//! P = Σ⁻¹ Γ_r Λ_r^(−1/2) with numpy's rank tolerance.

use super::stats::{packed_index, Stats};
use crate::config::RANK_EPSILON;
use crate::error::{Error, Result};
use faer::{Mat, Side};

/// The scatter of the classes with samples.
pub(super) struct Scatter {
    /// S_w = Σ_k (R_k − s_k s_kᵀ / N_k).
    pub sw: Mat<f64>,
    /// S_b = Σ_k t_k t_kᵀ / N_k − t tᵀ / N, with the classes' sums t_k about one origin.
    pub sb: Mat<f64>,
    /// Degrees of freedom of the pooled covariance: N − M (N − 1 for one class).
    pub dof: f64,
    /// Per feature, the second moment about the classes' shifts over the degrees of freedom
    /// (the scale against which a variance is rounding noise).
    pub moment: Vec<f64>,
}

fn sym_from_packed(d: usize, packed: &[f64]) -> Mat<f64> {
    Mat::from_fn(d, d, |i, j| {
        let (a, b) = if i <= j { (i, j) } else { (j, i) };
        packed[packed_index(d, a, b)]
    })
}

impl Scatter {
    /// The scatter of `classes` (indices into the statistics, each with samples); needs N > M.
    pub fn new(stats: &Stats, classes: &[usize]) -> Scatter {
        let d = stats.dim();
        let m = classes.len();
        let n: f64 = classes.iter().map(|&k| stats.classes[k].count as f64).sum();
        // R = Σ_k R_k (packed, element-wise), then with A = [s_k / √N_k] (D x M):
        // S_w = R − A Aᵀ and S_b = A Aᵀ − s sᵀ / N, one matrix product for all classes.
        let mut r_total = vec![0.0; d * (d + 1) / 2];
        for &k in classes {
            for (t, v) in r_total.iter_mut().zip(&stats.classes[k].scatter) {
                *t += v;
            }
        }
        // Each R_k − s_k s_kᵀ / N_k is about the class's own shift (S_w does not depend on
        // it); S_b takes the classes' sums about one common origin r, t_k = N_k (c_k − r) + s_k.
        let a = Mat::from_fn(d, m, |i, j| {
            let c = &stats.classes[classes[j]];
            c.sum[i] / (c.count as f64).sqrt()
        });
        let r = stats
            .reference()
            .map_or_else(|| vec![0.0; d], <[f64]>::to_vec);
        let t: Vec<Vec<f64>> = classes.iter().map(|&k| stats.sum_about(k, &r)).collect();
        let b = Mat::from_fn(d, m, |i, j| {
            t[j][i] / (stats.classes[classes[j]].count as f64).sqrt()
        });
        let total = Mat::from_fn(d, 1, |i, _| {
            t.iter().map(|tk| tk[i]).sum::<f64>() / n.sqrt()
        });
        let aat = &a * a.transpose();
        let dof = if m >= 2 { n - m as f64 } else { n - 1.0 };
        Scatter {
            sw: sym_from_packed(d, &r_total) - &aat,
            sb: &b * b.transpose() - &total * total.transpose(),
            dof,
            moment: (0..d)
                .map(|i| r_total[packed_index(d, i, i)] / dof)
                .collect(),
        }
    }
}

/// The correlation matrix C = Σ⁻¹ W Σ⁻¹ of a covariance W over its features with spread.
pub(super) struct Correlation {
    /// The features with spread (indices into the D features).
    pub spread: Vec<usize>,
    /// Their standard deviations σ_j = sqrt(W_jj).
    pub sigma: Vec<f64>,
    /// C over them.
    pub c: Mat<f64>,
}

impl Correlation {
    /// The correlations of `w`. A variance at the rounding level of the feature's second moment
    /// (`moment`) is no spread: such a feature is constant within each class and left out
    /// (SPEC §4.2). None when no feature has spread.
    pub fn new(w: &Mat<f64>, moment: &[f64]) -> Option<Correlation> {
        let d = w.nrows();
        let spread: Vec<usize> = (0..d)
            .filter(|&i| w[(i, i)] > 4.0 * d as f64 * RANK_EPSILON * moment[i])
            .collect();
        if spread.is_empty() {
            return None;
        }
        let sigma: Vec<f64> = spread.iter().map(|&i| w[(i, i)].sqrt()).collect();
        let c = Mat::from_fn(spread.len(), spread.len(), |a, b| {
            w[(spread[a], spread[b])] / (sigma[a] * sigma[b])
        });
        Some(Correlation { spread, sigma, c })
    }

    /// C ← (1 − α) C + α I: shrinking W toward its diagonal.
    pub fn shrink(&mut self, alpha: f64) {
        if alpha > 0.0 {
            self.c *= faer::Scale(1.0 - alpha);
            for i in 0..self.c.nrows() {
                self.c[(i, i)] += alpha;
            }
        }
    }

    /// The whitening P = Σ⁻¹ Γ_r Λ_r^(−1/2) (D x r, zero rows for the features without spread),
    /// keeping the eigenvalues λ > `epsilon` · d · 2⁻⁵² · λ_max of C (numpy's `matrix_rank`
    /// tolerance for `epsilon` = 1).
    pub fn whitening(&self, d: usize, epsilon: f64) -> Result<Mat<f64>> {
        let ds = self.c.nrows();
        let evd = self
            .c
            .self_adjoint_eigen(Side::Lower)
            .map_err(|e| Error::NonFinite {
                source_name: "classifier".into(),
                message: format!("eigendecomposition of the within correlations failed: {e:?}"),
            })?;
        let (lam, gam) = (evd.S(), evd.U());
        let lmax = (0..ds).map(|i| lam[i]).fold(0.0, f64::max);
        if lmax.is_nan() || lmax <= 0.0 {
            return Err(zero_within());
        }
        let tol = epsilon * ds as f64 * RANK_EPSILON * lmax;
        let keep: Vec<usize> = (0..ds).rev().filter(|&i| lam[i] > tol).collect();
        let mut p = Mat::zeros(d, keep.len());
        for (a, &i) in self.spread.iter().enumerate() {
            for (j, &k) in keep.iter().enumerate() {
                p[(i, j)] = gam[(a, k)] / (lam[k].sqrt() * self.sigma[a]);
            }
        }
        Ok(p)
    }
}

/// The error of a model whose classes have no within-class spread at all.
pub(super) fn zero_within() -> Error {
    Error::NonFinite {
        source_name: "classifier".into(),
        message: "the within-class covariance is zero: every class's samples are identical (add samples or shrinkage)".into(),
    }
}
