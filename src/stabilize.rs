//! Temporal stabilisation (SPEC §6): a first-order low-pass filter on the distance vectors of a
//! frame stream, d̄_t = d̄_{t−1} + β (d_t − d̄_{t−1}); the stable class is argmin d̄_t.
//!
//! A sudden change of the nearest class needs n frames to flip the stable class, the smallest n
//! with (1 − β)^n < 1/2 when the two distances swap (see [`Stabilizer::flip_delay`]); with
//! β < 1/2 a single outlier frame never flips it.

use crate::error::{Error, Result};

/// Default β (flip after 4 frames of a sustained swap; one outlier frame is ignored).
pub const DEFAULT_BETA: f64 = 0.2;

/// The low-pass filter over a stream of distance vectors.
#[derive(Clone, Debug, PartialEq)]
pub struct Stabilizer {
    beta: f64,
    filtered: Vec<f64>,
}

impl Stabilizer {
    /// A filter with gain β ∈ (0, 1] (1 = no filtering).
    pub fn new(beta: f64) -> Result<Stabilizer> {
        if !(beta > 0.0 && beta <= 1.0) {
            return Err(Error::invalid("beta", beta, "a number 0 < beta <= 1"));
        }
        Ok(Stabilizer {
            beta,
            filtered: Vec::new(),
        })
    }

    /// A filter for frames `dt` seconds apart and a filter time constant `tau` seconds:
    /// β = Δt / τ clamped to (0, 1].
    pub fn from_time(dt: f64, tau: f64) -> Result<Stabilizer> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::invalid("dt", dt, "a time step > 0 seconds"));
        }
        if !(tau > 0.0 && tau.is_finite()) {
            return Err(Error::invalid(
                "tau_filter",
                tau,
                "a time constant > 0 seconds",
            ));
        }
        Stabilizer::new((dt / tau).min(1.0))
    }

    /// The gain β.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The filtered distances d̄ (one per class seen so far).
    pub fn filtered(&self) -> &[f64] {
        &self.filtered
    }

    /// Forgets the stream.
    pub fn reset(&mut self) {
        self.filtered.clear();
    }

    /// Feeds one frame's distance vector (it may hold more classes than the last one: a class
    /// that appears mid-stream, or whose distance was inf, starts at its current distance) and
    /// returns the stable class, or None while every distance is inf.
    pub fn update(&mut self, d: &[f64]) -> Option<usize> {
        if d.len() > self.filtered.len() {
            self.filtered.resize(d.len(), f64::INFINITY);
        }
        for (f, &x) in self.filtered.iter_mut().zip(d) {
            *f = if f.is_finite() && x.is_finite() {
                *f + self.beta * (x - *f)
            } else {
                x
            };
        }
        self.stable()
    }

    /// The stable class: argmin d̄ (the first on ties), None while every d̄ is inf.
    pub fn stable(&self) -> Option<usize> {
        let mut best: Option<usize> = None;
        for (i, &v) in self.filtered.iter().enumerate() {
            if v.is_finite() && best.is_none_or(|b| v < self.filtered[b]) {
                best = Some(i);
            }
        }
        best
    }

    /// Frames a sustained swap of the two nearest distances needs to flip the stable class:
    /// the smallest n with (1 − β)^n < 1/2.
    pub fn flip_delay(beta: f64) -> usize {
        if beta > 0.5 {
            return 1;
        }
        let n = 0.5f64.ln() / (1.0 - beta).ln();
        // Strict inequality: an exact integer ratio needs one frame more.
        if (n - n.round()).abs() < 1e-12 {
            n.round() as usize + 1
        } else {
            n.ceil() as usize
        }
    }
}
