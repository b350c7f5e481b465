//! Behaviour dynamics (SPEC §7, thesis §2.1): competitive activation n, refractory r and memory m
//! per behaviour, coupled by the competition matrix γ and the activation (presupposition)
//! matrix A, integrated with Euler–Maruyama under a seeded noise source.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Time constants, noise and step (SPEC §7 defaults: the door scenario runs in about 20 s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DynamicsConfig {
    /// τ of the activation dynamics, seconds.
    pub tau: f64,
    /// Refractory fall (input off) and recovery (input on) times, τ_r1 ≪ τ_r2.
    pub tau_r1: f64,
    /// Slow refractory time constant τ_r2 (s): recovery once the input is on.
    pub tau_r2: f64,
    /// Memory rise (behaviour on) and decay (off) times, τ_m1 ≪ τ_m2.
    pub tau_m1: f64,
    /// Slow memory time constant τ_m2 (s): how long a behaviour is remembered.
    pub tau_m2: f64,
    /// Steepness c ≫ 1 of the presupposition gate tanh(c m).
    pub c: f64,
    /// Noise strength σ.
    pub sigma: f64,
    /// Integration step Δt ≤ τ/10, seconds.
    pub dt: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for DynamicsConfig {
    fn default() -> Self {
        DynamicsConfig {
            tau: 0.2,
            tau_r1: 0.05,
            tau_r2: 1.0,
            tau_m1: 0.1,
            tau_m2: 20.0,
            c: 20.0,
            sigma: 0.01,
            dt: 0.01,
            seed: 1,
        }
    }
}

impl DynamicsConfig {
    /// Checks ranges, the time-scale orderings and the step size.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("dynamics.tau", self.tau),
            ("dynamics.tau_r1", self.tau_r1),
            ("dynamics.tau_r2", self.tau_r2),
            ("dynamics.tau_m1", self.tau_m1),
            ("dynamics.tau_m2", self.tau_m2),
            ("dynamics.c", self.c),
            ("dynamics.dt", self.dt),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(k, v, "a finite number > 0"));
            }
        }
        if !(self.sigma.is_finite() && self.sigma >= 0.0) {
            return Err(Error::invalid(
                "dynamics.sigma",
                self.sigma,
                "a finite number >= 0",
            ));
        }
        if self.tau_r1 >= self.tau_r2 {
            return Err(Error::invalid(
                "dynamics.tau_r1",
                self.tau_r1,
                format!(
                    "a time shorter than tau_r2 = {} (the refractory fall must be faster than its recovery)",
                    self.tau_r2
                ),
            ));
        }
        if self.tau_m1 >= self.tau_m2 {
            return Err(Error::invalid(
                "dynamics.tau_m1",
                self.tau_m1,
                format!(
                    "a time shorter than tau_m2 = {} (memory must build faster than it fades)",
                    self.tau_m2
                ),
            ));
        }
        // SPEC: Δt ≤ τ/10; the explicit refractory and memory updates also need Δt well below
        // their fast time constants (Euler diverges at 2τ, and is inaccurate long before).
        let fast = self.tau_r1.min(self.tau_m1);
        let limit = (self.tau / 10.0).min(fast / 2.0);
        if self.dt > limit * (1.0 + 1e-12) {
            return Err(Error::invalid(
                "dynamics.dt",
                self.dt,
                format!(
                    "a step <= {limit} s for stability (<= tau/10 = {} and <= min(tau_r1, tau_m1)/2 = {})",
                    self.tau / 10.0,
                    fast / 2.0
                ),
            ));
        }
        Ok(())
    }
}

/// Seeded Gaussian noise (splitmix64 and Box–Muller): the same seed gives the same run on every
/// platform.
#[derive(Clone, Debug)]
pub struct Noise {
    state: u64,
    spare: Option<f64>,
}

impl Noise {
    /// A seeded generator.
    pub fn new(seed: u64) -> Noise {
        Noise {
            state: seed,
            spare: None,
        }
    }

    fn uniform(&mut self) -> f64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        // 53 random bits in (0, 1].
        (((z ^ (z >> 31)) >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    /// A standard normal sample.
    pub fn normal(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let (u, v) = (self.uniform(), self.uniform());
        let r = (-2.0 * u.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * v).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// A behaviour system: names, couplings, parameters and state.
#[derive(Clone, Debug)]
pub struct BehaviorSystem {
    names: Vec<String>,
    /// γ_ij: how strongly an active j suppresses i (γ_ii = 0).
    gamma: Vec<Vec<f64>>,
    /// A_ij = 1: j must have been active before i.
    activation: Vec<Vec<u8>>,
    params: DynamicsConfig,
    noise: Noise,
    /// Activation n, refractory r, memory m, sensor context C.
    pub n: Vec<f64>,
    /// Refractory state r_i.
    pub r: Vec<f64>,
    /// Memory state m_i.
    pub m: Vec<f64>,
    /// Sensor contexts C_i.
    pub context: Vec<f64>,
    /// Simulated time, seconds.
    pub t: f64,
}

fn square_check<T: Copy>(what: &str, m: &[Vec<T>], b: usize) -> Result<()> {
    if m.len() != b {
        return Err(Error::invalid(
            what,
            format!("{} rows", m.len()),
            format!("{b} rows, one per behaviour"),
        ));
    }
    for (i, row) in m.iter().enumerate() {
        if row.len() != b {
            return Err(Error::invalid(
                format!("{what} row {i}"),
                format!("{} columns", row.len()),
                format!("{b} columns, one per behaviour"),
            ));
        }
    }
    Ok(())
}

impl BehaviorSystem {
    /// A system in the SPEC's initial state n = 0, r = 1, m = −1, with contexts `context`.
    pub fn new(
        names: Vec<String>,
        gamma: Vec<Vec<f64>>,
        activation: Vec<Vec<u8>>,
        context: Vec<f64>,
        params: DynamicsConfig,
    ) -> Result<BehaviorSystem> {
        params.validate()?;
        let b = names.len();
        if b == 0 {
            return Err(Error::invalid(
                "behaviors.names",
                "[]",
                "at least one behaviour",
            ));
        }
        for (i, n) in names.iter().enumerate() {
            if n.is_empty() || names[..i].contains(n) {
                return Err(Error::invalid(
                    "behaviors.names",
                    format!("{n:?}"),
                    "distinct non-empty names",
                ));
            }
        }
        square_check("behaviors.competition", &gamma, b)?;
        square_check("behaviors.activation", &activation, b)?;
        for i in 0..b {
            for j in 0..b {
                let g = gamma[i][j];
                if !(g.is_finite() && g >= 0.0) || (i == j && g != 0.0) {
                    return Err(Error::invalid(
                        format!(
                            "behaviors.competition[{i}][{j}] ({} by {})",
                            names[i], names[j]
                        ),
                        g,
                        "a finite number >= 0, and 0 on the diagonal",
                    ));
                }
                let a = activation[i][j];
                if a > 1 || (i == j && a != 0) {
                    return Err(Error::invalid(
                        format!(
                            "behaviors.activation[{i}][{j}] ({} after {})",
                            names[i], names[j]
                        ),
                        a,
                        "0 or 1, and 0 on the diagonal",
                    ));
                }
            }
        }
        if context.len() != b {
            return Err(Error::invalid(
                "behaviors.contexts",
                format!("{} values", context.len()),
                format!("{b} values, one per behaviour"),
            ));
        }
        for (i, &c) in context.iter().enumerate() {
            check_context(&names[i], c)?;
        }
        Ok(BehaviorSystem {
            noise: Noise::new(params.seed),
            params,
            n: vec![0.0; b],
            r: vec![1.0; b],
            m: vec![-1.0; b],
            context,
            gamma,
            activation,
            names,
            t: 0.0,
        })
    }

    /// Behaviour names in order.
    pub fn names(&self) -> &[String] {
        &self.names
    }

    /// The parameters.
    pub fn params(&self) -> &DynamicsConfig {
        &self.params
    }

    /// Index of a behaviour by name.
    pub fn index(&self, name: &str) -> Result<usize> {
        self.names.iter().position(|n| n == name).ok_or_else(|| {
            Error::invalid(
                "behaviour",
                name,
                format!("one of {}", self.names.join(", ")),
            )
        })
    }

    /// Sets a sensor context C_i ∈ [0, 1] (the host does this each step).
    pub fn set_context(&mut self, i: usize, value: f64) -> Result<()> {
        check_context(&self.names[i], value)?;
        self.context[i] = value;
        Ok(())
    }

    /// The activity |n_i| (the dynamics are symmetric under n → −n).
    pub fn activity(&self, i: usize) -> f64 {
        self.n[i].abs()
    }

    /// The input I_i = C_i Π_j (1 + A_ij (tanh(c m_j) − 1) / 2).
    pub fn input(&self, i: usize) -> f64 {
        let c = self.params.c;
        let gate: f64 = self.activation[i]
            .iter()
            .zip(&self.m)
            .filter(|(a, _)| **a == 1)
            .map(|(_, m)| 1.0 + ((c * m).tanh() - 1.0) / 2.0)
            .product();
        self.context[i] * gate
    }

    /// One Euler–Maruyama step of Δt.
    pub fn step(&mut self) {
        let p = &self.params;
        let (dt, tau) = (p.dt, p.tau);
        let b = self.names.len();
        let sq: Vec<f64> = self.n.iter().map(|n| n * n).collect();
        let inputs: Vec<f64> = (0..b).map(|i| self.input(i)).collect();
        let noise_scale = p.sigma / tau * dt.sqrt();
        for i in 0..b {
            let (n, r, m, inp) = (self.n[i], self.r[i], self.m[i], inputs[i]);
            let a = 2.0 * r * inp - 1.0;
            let competition: f64 = (0..b)
                .filter(|&j| j != i)
                .map(|j| self.gamma[i][j] * sq[j])
                .sum();
            let drift = a * n - a.abs() * n * n * n - competition * n;
            let xi = self.noise.normal();
            self.n[i] = n + drift / tau * dt + noise_scale * xi;
            self.r[i] = r + dt * ((1.0 - r) * inp / p.tau_r2 + r * (inp - 1.0) / p.tau_r1);
            self.m[i] =
                m + dt * ((1.0 - m) * sq[i] / p.tau_m1 + (1.0 + m) * (sq[i] - 1.0) / p.tau_m2);
        }
        self.t += dt;
    }
}

fn check_context(name: &str, c: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&c) {
        return Err(Error::invalid(
            format!("context of {name}"),
            c,
            "a number from 0 to 1",
        ));
    }
    Ok(())
}
