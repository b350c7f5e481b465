//! The shrinkage α of `shrinkage = "auto"`: the Oracle Approximating Shrinkage estimate (Chen,
//! Wiesel, Eldar & Hero 2010), as scikit-learn's `covariance.OAS` computes it, of the within-
//! class correlation matrix C.
//!
//! Why OAS and not Ledoit–Wolf: the training state holds only the sufficient statistics
//! (N_k, s_k, R_k; SPEC §4.1). OAS needs only the sample covariance and N, which they give
//! exactly; Ledoit–Wolf's estimate needs Σ_i ‖x_i x_iᵀ − S‖², a fourth moment of the samples
//! that the statistics do not hold (and storing it would cost O(D⁴) per class). For Gaussian
//! data OAS has the lower mean squared error of the two (the paper's result).
//!
//! On the correlation scale, C has unit diagonal (μ = tr C / D = 1), so
//! α = min(1, (‖C‖²_F / D² + 1) / ((N + 1)(‖C‖²_F / D² − 1 / D))). Shrinking C toward I is
//! shrinking W toward its diagonal: features of very different scales (1e-8 .. 1e6) are not
//! pulled toward a common variance, which is what scikit-learn's `shrinkage="auto"` does too
//! by standardising first. The test pins it against scikit-learn on the same data.

use faer::Mat;

/// The OAS shrinkage of a correlation matrix `c` estimated from `n` samples (sklearn's
/// `OAS().fit(Z).shrinkage_` for standardised samples Z with `ZᵀZ / n = c`).
pub fn oas(c: &Mat<f64>, n: f64) -> f64 {
    let d = c.nrows();
    if d <= 1 {
        return 0.0;
    }
    let dd = d as f64;
    let mu = (0..d).map(|i| c[(i, i)]).sum::<f64>() / dd;
    let mut sq = 0.0;
    for j in 0..d {
        for i in 0..d {
            sq += c[(i, j)] * c[(i, j)];
        }
    }
    let alpha = sq / (dd * dd);
    let num = alpha + mu * mu;
    let den = (n + 1.0) * (alpha - mu * mu / dd);
    if den == 0.0 {
        1.0
    } else {
        (num / den).clamp(0.0, 1.0)
    }
}
