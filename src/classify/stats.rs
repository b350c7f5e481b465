//! Sufficient statistics of the training samples (SPEC §4.1): per class the count N_k, the sum
//! s_k = Σ (x − c) and the scatter R_k = Σ (x − c)(x − c)ᵀ about one fixed shift c (the first
//! sample), in f64, so features of any magnitude keep their precision. Training costs O(D²) per
//! sample and stores no samples; two states merge by adding their statistics.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Index of (i, j), i ≤ j, in a packed upper triangle of a D x D matrix.
#[inline]
pub fn packed_index(d: usize, i: usize, j: usize) -> usize {
    debug_assert!(i <= j && j < d);
    i * (2 * d - i + 1) / 2 + (j - i)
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
    /// s_k = Σ (x − c), D values.
    #[serde(skip)]
    pub sum: Vec<f64>,
    /// R_k = Σ (x − c)(x − c)ᵀ, packed upper triangle, D(D+1)/2 values.
    #[serde(skip)]
    pub scatter: Vec<f64>,
}

impl ClassStats {
    /// Adds another class's samples (statistics about the same shift): counts, sums and
    /// scatters add; the class stays `clustered` only if both were.
    pub fn absorb(&mut self, other: &ClassStats) {
        self.count += other.count;
        self.clustered &= other.clustered;
        for (a, b) in self.sum.iter_mut().zip(&other.sum) {
            *a += b;
        }
        for (a, b) in self.scatter.iter_mut().zip(&other.scatter) {
            *a += b;
        }
    }
}

/// The training state of a classifier over D-dimensional features.
#[derive(Clone, Debug, PartialEq)]
pub struct Stats {
    dim: usize,
    /// The shift c (empty until the first sample).
    pub shift: Vec<f64>,
    /// Per class, in model order.
    pub classes: Vec<ClassStats>,
}

impl Stats {
    /// Empty statistics for D-dimensional features.
    pub fn new(dim: usize) -> Stats {
        Stats {
            dim,
            shift: Vec::new(),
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

    /// Index of the class called `name`.
    pub fn class_index(&self, name: &str) -> Option<usize> {
        self.classes.iter().position(|c| c.name == name)
    }

    /// Index of the class called `name`, created (empty) if missing.
    pub fn class_or_new(&mut self, name: &str, clustered: bool) -> usize {
        match self.class_index(name) {
            Some(i) => i,
            None => {
                let d = self.dim;
                self.classes.push(ClassStats {
                    name: name.to_string(),
                    count: 0,
                    clustered,
                    sum: vec![0.0; d],
                    scatter: vec![0.0; d * (d + 1) / 2],
                });
                self.classes.len() - 1
            }
        }
    }

    /// Adds one sample to class `class`. A sample with NaN or ±inf is an error naming `source`.
    pub fn train(&mut self, class: usize, x: &[f64], source: &str) -> Result<()> {
        check_sample(x, self.dim, source)?;
        if self.shift.is_empty() {
            self.shift = x.to_vec();
        }
        let d = self.dim;
        let y: Vec<f64> = x.iter().zip(&self.shift).map(|(a, c)| a - c).collect();
        let cls = &mut self.classes[class];
        cls.count += 1;
        for (s, v) in cls.sum.iter_mut().zip(&y) {
            *s += v;
        }
        let mut off = 0;
        for i in 0..d {
            let yi = y[i];
            let row = &mut cls.scatter[off..off + d - i];
            for (r, yj) in row.iter_mut().zip(&y[i..]) {
                *r += yi * yj;
            }
            off += d - i;
        }
        Ok(())
    }

    /// Re-expresses the statistics about a new shift `c2` (SPEC §4.1):
    /// s' = s + N·δ, R' = R + δ sᵀ + s δᵀ + N δ δᵀ with δ = c_old − c2.
    pub fn reshift(&mut self, c2: &[f64]) {
        if self.shift.is_empty() {
            self.shift = c2.to_vec();
            return;
        }
        let d = self.dim;
        let delta: Vec<f64> = self.shift.iter().zip(c2).map(|(a, b)| a - b).collect();
        for cls in &mut self.classes {
            let n = cls.count as f64;
            let mut off = 0;
            for i in 0..d {
                for j in i..d {
                    cls.scatter[off + j - i] +=
                        delta[i] * cls.sum[j] + cls.sum[i] * delta[j] + n * delta[i] * delta[j];
                }
                off += d - i;
            }
            for (s, dl) in cls.sum.iter_mut().zip(&delta) {
                *s += n * dl;
            }
        }
        self.shift = c2.to_vec();
    }

    /// Adds another state's statistics (classes matched by name, new names appended).
    pub fn merge(&mut self, other: &Stats) -> Result<()> {
        if other.dim != self.dim {
            return Err(Error::invalid(
                "merged model dimension",
                other.dim,
                format!("{} features like the first model", self.dim),
            ));
        }
        if other.shift.is_empty() {
            return Ok(());
        }
        let mut other = other.clone();
        if self.shift.is_empty() {
            self.shift = other.shift.clone();
        } else {
            other.reshift(&self.shift);
        }
        for oc in &other.classes {
            let i = self.class_or_new(&oc.name, oc.clustered);
            self.classes[i].absorb(oc);
        }
        Ok(())
    }
}

/// Checks a sample's length and finiteness.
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
    Ok(())
}
