//! The derived transform of the linear Bayesian classifier (SPEC §4.2-§4.3): Fisher LDA by
//! rank-truncated whitening of the pooled within-class covariance and an eigendecomposition of
//! the between-class scatter in the whitened space, both with faer's symmetric solver.

use super::scatter::{zero_within, Correlation, Scatter};
use super::stats::{check_sample, packed_index, Stats};
use crate::config::{ClassifierConfig, Mode, Priors, Shrinkage};
use crate::error::{Error, Result};
use faer::{Mat, Side};

/// What a classification returns: the class, its distance, and all distances and posteriors.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The class with the smallest distance.
    pub class: usize,
    /// Distances to every class.
    pub distances: Vec<f64>,
    /// Posterior of every class.
    pub posteriors: Vec<f64>,
}

/// The transform derived from [`Stats`].
#[derive(Clone, Debug)]
pub struct Lda {
    dim: usize,
    shift: Vec<f64>,
    /// Indices (into Stats::classes) of the classes with samples.
    classes: Vec<usize>,
    log_priors: Vec<f64>,
    /// Class means minus the shift, D values each.
    means: Vec<Vec<f64>>,
    /// Whitening P = Γ_r Λ_r^(−1/2), D x r (None with fewer than two classes).
    whiten: Option<Mat<f64>>,
    /// Discriminant axes T = P Γ_b, D x q.
    axes: Option<Mat<f64>>,
    /// Pᵀ (μ_k − c) and Tᵀ (μ_k − c).
    whitened_means: Vec<Vec<f64>>,
    prototypes: Vec<Vec<f64>>,
    /// Eigenvalues of Pᵀ S_b P on the kept axes (descending).
    pub discriminant_values: Vec<f64>,
    /// Rank r kept by the whitening.
    pub rank: usize,
    /// The shrinkage α applied on the correlation scale (`shrinkage = "auto"`; 0 otherwise).
    pub shrinkage: f64,
    /// The signed power applied to queries (`classifier.power`).
    power: f64,
}

/// sign(x)·|x|^p (x itself for p = 1): the feature scaling of `classifier.power`.
#[inline]
pub fn signed_power(x: f64, p: f64) -> f64 {
    if p == 1.0 {
        x
    } else {
        x.signum() * x.abs().powf(p)
    }
}

impl Lda {
    /// Class means and priors only: the raw feature space (euclidean mode), defined for any
    /// number of samples. The SPEC §5 bootstrap falls back to it while no covariance exists.
    pub fn raw(stats: &Stats, cfg: &ClassifierConfig) -> Lda {
        let d = stats.dim();
        let classes: Vec<usize> = (0..stats.classes.len())
            .filter(|&k| stats.classes[k].count > 0)
            .collect();
        let m = classes.len();
        let n: f64 = classes.iter().map(|&k| stats.classes[k].count as f64).sum();
        // The space's origin is one class's shift; each class's mean relative to it.
        let shift = stats
            .reference()
            .map_or_else(|| vec![0.0; d], <[f64]>::to_vec);
        let means: Vec<Vec<f64>> = classes
            .iter()
            .map(|&k| {
                let nk = stats.classes[k].count as f64;
                stats.sum_about(k, &shift).iter().map(|t| t / nk).collect()
            })
            .collect();
        let log_priors = classes
            .iter()
            .map(|&k| match cfg.priors {
                Priors::Empirical => (stats.classes[k].count as f64 / n).ln(),
                Priors::Uniform => -(m as f64).ln(),
            })
            .collect();
        Lda {
            dim: d,
            shift,
            classes,
            log_priors,
            means,
            whiten: None,
            axes: None,
            whitened_means: Vec::new(),
            prototypes: Vec::new(),
            discriminant_values: Vec::new(),
            rank: 0,
            shrinkage: 0.0,
            power: cfg.power,
        }
    }

    /// Derives the transform. With fewer than two trained classes only the euclidean mode is
    /// available (the whitening is left out); `min_shrinkage` raises α (the SPEC §5 bootstrap).
    pub fn fit(stats: &Stats, cfg: &ClassifierConfig, min_shrinkage: f64) -> Result<Lda> {
        let mut lda = Lda::raw(stats, cfg);
        let d = lda.dim;
        let classes = lda.classes.clone();
        let m = classes.len();
        let n: f64 = classes.iter().map(|&k| stats.classes[k].count as f64).sum();
        // The pooled covariance needs N > M; with one class it is that class's covariance.
        if m == 0 {
            return Ok(lda);
        }
        if (n as usize) <= m {
            if m >= 2 {
                return Err(Error::Classifier(format!(
                    "need more samples than classes for the pooled covariance: have N = {n} samples in M = {m} classes"
                )));
            }
            return Ok(lda);
        }
        let sc = Scatter::new(stats, &classes);
        let mut w = &sc.sw * faer::Scale(1.0 / sc.dof);
        if let Shrinkage::Fixed(a) = cfg.shrinkage {
            let alpha = a.max(min_shrinkage);
            if alpha > 0.0 {
                let tr: f64 = (0..d).map(|i| w[(i, i)]).sum::<f64>() / d as f64;
                w *= faer::Scale(1.0 - alpha);
                for i in 0..d {
                    w[(i, i)] += alpha * tr;
                }
            }
        }
        // The rank is decided on the correlation scale (SPEC §4.2).
        let mut corr = Correlation::new(&w, &sc.moment).ok_or_else(zero_within)?;
        let alpha = match cfg.shrinkage {
            Shrinkage::Auto => super::shrinkage::oas(&corr.c, n).max(min_shrinkage),
            Shrinkage::Fixed(_) => 0.0,
        };
        corr.shrink(alpha);
        lda.shrinkage = alpha;
        let p = corr.whitening(d, cfg.epsilon)?;
        let r = p.ncols();
        let sb = sc.sb;
        lda.rank = r;
        lda.whitened_means = lda.means.iter().map(|mu| project(&p, mu)).collect();
        if m >= 2 {
            let b = p.transpose() * &sb * &p;
            let evd_b = b
                .self_adjoint_eigen(Side::Lower)
                .map_err(|e| Error::NonFinite {
                    source_name: "classifier".into(),
                    message: format!("eigendecomposition of the between scatter failed: {e:?}"),
                })?;
            let (mu, gb) = (evd_b.S(), evd_b.U());
            let bmax = (0..r).map(|i| mu[i]).fold(0.0, f64::max);
            let q = (m - 1).min(r);
            let idx: Vec<usize> = (0..r)
                .rev()
                .filter(|&i| mu[i] > 1e-12 * bmax)
                .take(q)
                .collect();
            let t = &p * Mat::from_fn(r, idx.len(), |i, j| gb[(i, idx[j])]);
            lda.discriminant_values = idx.iter().map(|&i| mu[i]).collect();
            lda.prototypes = lda.means.iter().map(|mu| project(&t, mu)).collect();
            lda.axes = Some(t);
        }
        lda.whiten = Some(p);
        Ok(lda)
    }

    /// Indices (into the statistics' classes) of the classes this transform knows.
    pub fn classes(&self) -> &[usize] {
        &self.classes
    }

    /// The discriminant axes T (D x q), if there are two or more classes.
    pub fn axes(&self) -> Option<&Mat<f64>> {
        self.axes.as_ref()
    }

    /// Projects a raw feature vector into the LDA space: Tᵀ (x − c).
    pub fn transform(&self, x: &[f64]) -> Result<Vec<f64>> {
        let t = self
            .axes
            .as_ref()
            .ok_or_else(|| too_few(self.classes.len()))?;
        Ok(project(t, &self.shifted(x)))
    }

    /// Spreads values in the order of [`Lda::classes`] over all `n_classes` classes of the
    /// statistics, `fill` for the classes without samples.
    pub fn by_model_class(&self, local: &[f64], n_classes: usize, fill: f64) -> Vec<f64> {
        let mut out = vec![fill; n_classes];
        for (&c, v) in self.classes.iter().zip(local) {
            out[c] = *v;
        }
        out
    }

    /// Prototypes m_k in the LDA space, in the order of [`Lda::classes`].
    pub fn prototypes(&self) -> &[Vec<f64>] {
        &self.prototypes
    }

    /// The query in the statistics' space: the configured signed power, minus the shift.
    fn shifted(&self, x: &[f64]) -> Vec<f64> {
        let p = self.power;
        x.iter()
            .zip(&self.shift)
            .map(|(&a, c)| signed_power(a, p) - c)
            .collect()
    }

    /// Distances d_k(x) to every known class under `mode` (SPEC §4.3).
    pub fn distances(&self, x: &[f64], mode: Mode, source: &str) -> Result<Vec<f64>> {
        if mode == Mode::Complete && self.classes.len() < 2 {
            check_sample(x, self.dim, source)?;
            return Err(too_few(self.classes.len()));
        }
        self.space_distances(x, Space::of(mode), source)
    }

    /// Mahalanobis distances under the (shrunk) covariance, for any class count ≥ 1 with N > M:
    /// the SPEC §5 bootstrap metric (None while no covariance exists).
    pub fn whitened_distances(&self, x: &[f64], source: &str) -> Result<Option<Vec<f64>>> {
        if self.whiten.is_none() {
            check_sample(x, self.dim, source)?;
            return Ok(None);
        }
        self.space_distances(x, Space::Whitened, source).map(Some)
    }

    /// The projection of a space (None: the identity of the raw space).
    fn projection(&self, space: Space) -> Result<Option<&Mat<f64>>> {
        let n = self.classes.len();
        match space {
            Space::Raw => Ok(None),
            Space::Whitened => self.whiten.as_ref().map(Some).ok_or_else(|| too_few(n)),
            Space::Discriminant => self.axes.as_ref().map(Some).ok_or_else(|| too_few(n)),
        }
    }

    /// The class prototypes in a space (order of [`Lda::classes`]).
    fn space_prototypes(&self, space: Space) -> &[Vec<f64>] {
        match space {
            Space::Raw => &self.means,
            Space::Whitened => &self.whitened_means,
            Space::Discriminant => &self.prototypes,
        }
    }

    /// Whether a space is defined for the current statistics.
    pub fn has_space(&self, space: Space) -> bool {
        !self.classes.is_empty() && self.projection(space).is_ok()
    }

    /// Dimension q of a space: D, the whitening rank r, or the number of discriminant axes.
    pub fn space_dim(&self, space: Space) -> Result<usize> {
        Ok(self.projection(space)?.map_or(self.dim, |p| p.ncols()))
    }

    /// Euclidean distances to every prototype in a space.
    pub fn space_distances(&self, x: &[f64], space: Space, source: &str) -> Result<Vec<f64>> {
        check_sample(x, self.dim, source)?;
        if self.classes.is_empty() {
            return Err(too_few(0));
        }
        let y = self.shifted(x);
        let z = match self.projection(space)? {
            Some(p) => project(p, &y),
            None => y,
        };
        Ok(self
            .space_prototypes(space)
            .iter()
            .map(|m| euclid(&z, m))
            .collect())
    }

    /// SPEC §5 `between` border of class `i` (index into [`Lda::classes`]): the mean distance
    /// from its prototype to the other prototypes (inf with a single class).
    pub fn between_border(&self, i: usize, space: Space) -> f64 {
        let protos = self.space_prototypes(space);
        if protos.len() < 2 {
            return f64::INFINITY;
        }
        let sum: f64 = protos
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, m)| euclid(&protos[i], m))
            .sum();
        sum / (protos.len() - 1) as f64
    }

    /// The rms distance ρ_k = sqrt(tr(Qᵀ S_k Q) / N_k) of class `i`'s samples to its prototype
    /// in a space with projection Q, from the sufficient statistics (S_k = R_k − s_k s_kᵀ / N_k).
    pub fn class_rms(&self, stats: &Stats, i: usize, space: Space) -> Result<f64> {
        let c = &stats.classes[self.classes[i]];
        let nk = c.count as f64;
        let d = self.dim;
        let tr = match self.projection(space)? {
            None => {
                let diag: f64 = (0..d).map(|a| c.scatter[packed_index(d, a, a)]).sum();
                diag - dot(&c.sum, &c.sum) / nk
            }
            Some(q) => {
                let mut tr = 0.0;
                let mut rq = vec![0.0; d];
                for j in 0..q.ncols() {
                    let col = q
                        .col(j)
                        .try_as_col_major()
                        .expect("owned Mat columns are contiguous");
                    let v = col.as_slice();
                    packed_mul(d, &c.scatter, v, &mut rq);
                    let qs = dot(v, &c.sum);
                    tr += dot(v, &rq) - qs * qs / nk;
                }
                tr
            }
        };
        // Rounding can leave a zero-spread class (one sample) slightly negative.
        Ok((tr.max(0.0) / nk).sqrt())
    }

    /// SPEC §5 `within` border of class `i`: ρ_k (1 + within_sigmas / sqrt(2q)), the mean plus
    /// `sigmas` standard deviations of a χ_q distance with rms ρ_k.
    pub fn within_border(&self, stats: &Stats, i: usize, space: Space, sigmas: f64) -> Result<f64> {
        let rho = self.class_rms(stats, i, space)?;
        let q = self.space_dim(space)?.max(1) as f64;
        Ok(rho * (1.0 + sigmas / (2.0 * q).sqrt()))
    }

    /// Classifies: argmin distance, with posteriors p(k | x) ∝ π_k exp(−d_k² / 2).
    pub fn decide(&self, x: &[f64], mode: Mode, source: &str) -> Result<Decision> {
        let distances = self.distances(x, mode, source)?;
        let class = argmin(&distances);
        Ok(Decision {
            class,
            posteriors: posteriors(&distances, &self.log_priors),
            distances,
        })
    }
}

/// Index of the smallest value (the first on ties).
pub fn argmin(v: &[f64]) -> usize {
    let mut best = 0;
    for (i, x) in v.iter().enumerate() {
        if *x < v[best] {
            best = i;
        }
    }
    best
}

/// p_k ∝ exp(log π_k − d_k² / 2), computed stably.
pub fn posteriors(d: &[f64], log_priors: &[f64]) -> Vec<f64> {
    let logs: Vec<f64> = d
        .iter()
        .zip(log_priors)
        .map(|(d, lp)| lp - d * d / 2.0)
        .collect();
    let mx = logs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = logs.iter().map(|l| (l - mx).exp()).collect();
    let s: f64 = e.iter().sum();
    e.into_iter().map(|v| v / s).collect()
}

/// Which space distances are measured in: the raw features (euclidean mode), the whitened
/// space of the pooled covariance (complete mode, and the SPEC §5 one-class bootstrap), or the
/// discriminant axes (transformed mode).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Space {
    /// The raw feature space.
    Raw,
    /// The whitened space of the pooled covariance.
    Whitened,
    /// The discriminant axes.
    Discriminant,
}

impl Space {
    /// The space of a classification mode.
    pub fn of(mode: Mode) -> Space {
        match mode {
            Mode::Euclidean => Space::Raw,
            Mode::Complete => Space::Whitened,
            Mode::Transformed => Space::Discriminant,
        }
    }
}

fn euclid(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(u, v)| (u - v) * (u - v))
        .sum::<f64>()
        .sqrt()
}

/// out = R v for a symmetric R stored as a packed upper triangle.
fn packed_mul(d: usize, packed: &[f64], v: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|o| *o = 0.0);
    let mut off = 0;
    for i in 0..d {
        let row = &packed[off..off + d - i];
        // Diagonal once, then each off-diagonal entry for both (i, j) and (j, i).
        out[i] += row[0] * v[i];
        let mut acc = 0.0;
        for (r, (vj, oj)) in row[1..]
            .iter()
            .zip(v[i + 1..].iter().zip(out[i + 1..].iter_mut()))
        {
            acc += r * vj;
            *oj += r * v[i];
        }
        out[i] += acc;
        off += d - i;
    }
}

/// mᵀ y, column by column (faer stores columns contiguously).
fn project(m: &Mat<f64>, y: &[f64]) -> Vec<f64> {
    (0..m.ncols())
        .map(|j| {
            let col = m
                .col(j)
                .try_as_col_major()
                .expect("owned Mat columns are contiguous");
            dot(col.as_slice(), y)
        })
        .collect()
}

/// Dot product with eight independent accumulators (a single running sum is latency-bound).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7])) + tail
}

fn too_few(have: usize) -> Error {
    Error::Classifier(format!(
        "need at least 2 trained classes, have {have} (the transformed and complete modes need 2 or more classes and more samples than classes)"
    ))
}
