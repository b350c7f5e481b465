//! Sufficient statistics of the training samples (SPEC §4.1): per class the count N_k, the sum
//! s_k = Σ (x − c_k) and the scatter R_k = Σ (x − c_k)(x − c_k)ᵀ about a fixed shift c_k (the
//! class's first sample), in f64, so features of any magnitude keep their precision, and
//! classes far apart keep theirs too. Training costs O(D²) per sample and stores no samples;
//! two states merge by adding their statistics.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Index of (i, j), i ≤ j, in a packed upper triangle of a D x D matrix.
#[inline]
pub fn packed_index(d: usize, i: usize, j: usize) -> usize {
    debug_assert!(i <= j && j < d);
    i * (2 * d - i + 1) / 2 + (j - i)
}

/// A class's training vectors kept for calibration (SPEC §5.1): at most a cap, in time order,
/// spread evenly over the class's history. Every `stride`-th sample is kept; when the cap is
/// reached, every second vector kept is dropped and the stride doubles, so the vectors kept
/// always sample the whole history at one spacing (a merge appends the other side's vectors
/// after these, then thins the same way).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Retained {
    /// The vectors, flat: `len() / D` of them, oldest first.
    #[serde(skip)]
    pub vectors: Vec<f64>,
    /// One sample in `stride` is kept.
    pub stride: u64,
    /// Samples offered (the next is kept when this is a multiple of `stride`).
    pub seen: u64,
    /// How many vectors are stored (the header's copy of `vectors.len() / D`).
    pub kept: u64,
}

impl Retained {
    /// The vectors kept, each D values.
    pub fn iter(&self, dim: usize) -> std::slice::ChunksExact<'_, f64> {
        self.vectors.chunks_exact(dim.max(1))
    }

    /// Offers one sample under `cap` (0: keep none).
    fn offer(&mut self, x: &[f64], cap: usize) {
        if cap == 0 {
            return;
        }
        let stride = self.stride.max(1);
        if self.seen.is_multiple_of(stride) {
            self.vectors.extend_from_slice(x);
            self.kept += 1;
        }
        self.seen += 1;
        self.stride = stride;
        self.thin(x.len(), cap);
    }

    /// Appends another class's vectors (after these), then thins to `cap`.
    fn append(&mut self, other: &Retained, dim: usize, cap: usize) {
        if cap == 0 {
            return;
        }
        self.vectors.extend_from_slice(&other.vectors);
        self.kept += other.kept;
        self.seen += other.seen;
        self.stride = self.stride.max(other.stride).max(1);
        self.thin(dim, cap);
    }

    /// While more than `cap` are kept: keep every second one (the oldest first), double the
    /// stride.
    fn thin(&mut self, dim: usize, cap: usize) {
        while self.kept as usize > cap && dim > 0 {
            let kept: Vec<f64> = self
                .vectors
                .chunks_exact(dim)
                .step_by(2)
                .flatten()
                .copied()
                .collect();
            self.vectors = kept;
            self.kept = (self.vectors.len() / dim) as u64;
            self.stride = self.stride.max(1) * 2;
        }
    }
}

/// One class's statistics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClassStats {
    /// Class name.
    pub name: String,
    /// Number of samples N_k.
    pub count: u64,
    /// Created by on-line clustering rather than explicit training (SPEC §5 `update = "new"`).
    pub clustered: bool,
    /// Training vectors kept for the novelty test's calibration.
    #[serde(default)]
    pub retained: Retained,
    /// The class's shift c_k: its first sample (empty while the class has none). A shift per
    /// class keeps every class's scatter about a point among its own samples, so its rounding
    /// is relative to its own spread even when classes lie far apart (SPEC §4.1).
    #[serde(skip)]
    pub shift: Vec<f64>,
    /// s_k = Σ (x − c_k), D values.
    #[serde(skip)]
    pub sum: Vec<f64>,
    /// R_k = Σ (x − c_k)(x − c_k)ᵀ, packed upper triangle, D(D+1)/2 values.
    #[serde(skip)]
    pub scatter: Vec<f64>,
}

impl ClassStats {
    /// An empty class of D-dimensional samples.
    pub fn empty(name: &str, dim: usize, clustered: bool) -> ClassStats {
        ClassStats {
            name: name.to_string(),
            count: 0,
            clustered,
            retained: Retained::default(),
            shift: Vec::new(),
            sum: vec![0.0; dim],
            scatter: vec![0.0; dim * (dim + 1) / 2],
        }
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.sum.len()
    }

    /// The class mean c_k + s_k / N_k (empty without samples).
    pub fn mean(&self) -> Vec<f64> {
        let n = self.count as f64;
        self.shift
            .iter()
            .zip(&self.sum)
            .map(|(c, s)| c + s / n)
            .collect()
    }

    /// Adds one sample (finite, D values; the caller checks), keeping it for calibration
    /// under `retain` ([`Retained`]).
    fn add(&mut self, x: &[f64], retain: usize) {
        self.retained.offer(x, retain);
        if self.count == 0 {
            self.shift = x.to_vec();
        }
        let d = self.dim();
        let y: Vec<f64> = x.iter().zip(&self.shift).map(|(a, c)| a - c).collect();
        self.count += 1;
        for (s, v) in self.sum.iter_mut().zip(&y) {
            *s += v;
        }
        let mut off = 0;
        for i in 0..d {
            let yi = y[i];
            let row = &mut self.scatter[off..off + d - i];
            for (r, yj) in row.iter_mut().zip(&y[i..]) {
                *r += yi * yj;
            }
            off += d - i;
        }
    }

    /// Re-expresses the statistics about a new shift `c2` (SPEC §4.1):
    /// s' = s + N·δ, R' = R + δ sᵀ + s δᵀ + N δ δᵀ with δ = c_old − c2.
    pub fn reshift(&mut self, c2: &[f64]) {
        if self.count == 0 {
            return;
        }
        let d = self.dim();
        let delta: Vec<f64> = self.shift.iter().zip(c2).map(|(a, b)| a - b).collect();
        let n = self.count as f64;
        let mut off = 0;
        for i in 0..d {
            for j in i..d {
                self.scatter[off + j - i] +=
                    delta[i] * self.sum[j] + self.sum[i] * delta[j] + n * delta[i] * delta[j];
            }
            off += d - i;
        }
        for (s, dl) in self.sum.iter_mut().zip(&delta) {
            *s += n * dl;
        }
        self.shift = c2.to_vec();
    }

    /// Adds another class's samples: counts, sums and scatters add, the other's first
    /// re-expressed about this class's shift (both are samples of one class, so the move is
    /// short and loses nothing); its kept vectors follow this class's (thinned to `retain`).
    /// The class stays `clustered` only if both were.
    pub fn absorb(&mut self, other: &ClassStats, retain: usize) {
        self.clustered &= other.clustered;
        let dim = self.dim();
        self.retained.append(&other.retained, dim, retain);
        if other.count == 0 {
            return;
        }
        if self.count == 0 {
            self.shift = other.shift.clone();
            self.sum = other.sum.clone();
            self.scatter = other.scatter.clone();
            self.count = other.count;
            return;
        }
        let mut o = other.clone();
        o.reshift(&self.shift);
        self.count += o.count;
        for (a, b) in self.sum.iter_mut().zip(&o.sum) {
            *a += b;
        }
        for (a, b) in self.scatter.iter_mut().zip(&o.scatter) {
            *a += b;
        }
    }
}

/// The training state of a classifier over D-dimensional features.
#[derive(Clone, Debug, PartialEq)]
pub struct Stats {
    dim: usize,
    /// Per class, in model order.
    pub classes: Vec<ClassStats>,
}

impl Stats {
    /// Empty statistics for D-dimensional features.
    pub fn new(dim: usize) -> Stats {
        Stats {
            dim,
            classes: Vec::new(),
        }
    }

    /// Feature dimension D.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Total sample count N.
    pub fn total(&self) -> u64 {
        self.classes.iter().map(|c| c.count).sum()
    }

    /// The common origin the derived spaces work about: the shift of the first class with
    /// samples (None without samples).
    pub fn reference(&self) -> Option<&[f64]> {
        self.classes
            .iter()
            .find(|c| c.count > 0)
            .map(|c| c.shift.as_slice())
    }

    /// Class `k`'s sum about `r`: t_k = N_k (c_k − r) + s_k, so that t_k / N_k is its mean
    /// relative to `r`.
    pub fn sum_about(&self, k: usize, r: &[f64]) -> Vec<f64> {
        let c = &self.classes[k];
        let n = c.count as f64;
        c.shift
            .iter()
            .zip(r)
            .zip(&c.sum)
            .map(|((ck, rk), s)| n * (ck - rk) + s)
            .collect()
    }

    /// Index of the class called `name`.
    pub fn class_index(&self, name: &str) -> Option<usize> {
        self.classes.iter().position(|c| c.name == name)
    }

    /// Index of the class called `name`, created (empty) if missing.
    pub fn class_or_new(&mut self, name: &str, clustered: bool) -> usize {
        match self.class_index(name) {
            Some(i) => i,
            None => {
                self.classes
                    .push(ClassStats::empty(name, self.dim, clustered));
                self.classes.len() - 1
            }
        }
    }

    /// Adds one sample to class `class`, kept for calibration under `retain` ([`Retained`]).
    /// A sample with NaN or ±inf is an error naming `source`.
    pub fn train(&mut self, class: usize, x: &[f64], source: &str, retain: usize) -> Result<()> {
        check_sample(x, self.dim, source)?;
        self.classes[class].add(x, retain);
        Ok(())
    }

    /// Adds another state's statistics (classes matched by name, new names appended; kept
    /// vectors under `retain`).
    pub fn merge(&mut self, other: &Stats, retain: usize) -> Result<()> {
        if other.dim != self.dim {
            return Err(Error::invalid(
                "merged model dimension",
                other.dim,
                format!("{} features like the first model", self.dim),
            ));
        }
        for oc in &other.classes {
            let i = self.class_or_new(&oc.name, oc.clustered);
            self.classes[i].absorb(oc, retain);
        }
        Ok(())
    }
}

/// Largest feature magnitude a sample may have (SPEC §4.3): its squares and their sums over
/// any number of samples stay far inside f64's range (1e100² · 2⁶⁴ ≈ 2e219), so no statistic
/// a sample adds can overflow.
pub const MAX_FEATURE: f64 = 1e100;

/// Checks a sample's length, finiteness and magnitude (at most [`MAX_FEATURE`]).
pub fn check_sample(x: &[f64], dim: usize, source: &str) -> Result<()> {
    if x.len() != dim {
        return Err(Error::Length {
            what: format!("feature vector of {source}"),
            expected: dim,
            got: x.len(),
        });
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            source_name: source.to_string(),
            message: format!("feature {i} is {} (features must be finite)", x[i]),
        });
    }
    if let Some(i) = x.iter().position(|v| v.abs() > MAX_FEATURE) {
        return Err(Error::NonFinite {
            source_name: source.to_string(),
            message: format!(
                "feature {i} is {:e}, beyond ±1e100 (its statistics would leave f64's range)",
                x[i]
            ),
        });
    }
    Ok(())
}
