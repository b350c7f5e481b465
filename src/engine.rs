//! One feature-engine interface over the backends, chosen when the extractor is built.
//!
//! `Backend::Gpu` needs an adapter (no adapter is an error, never a silent CPU substitute);
//! `Backend::Auto` uses the GPU when an adapter exists and otherwise the CPU, logging why.

use crate::config::FeatureConfig;
use crate::cpu::CpuExtractor;
use crate::error::{Error, Result};
use crate::frame::AsFrame;
#[cfg(feature = "gpu")]
use crate::gpu::GpuExtractor;

/// Which engine computes the features.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Backend {
    /// The f64 CPU engine.
    Cpu,
    /// The WGSL engine (needs the `gpu` feature and an adapter).
    Gpu,
    /// The GPU when an adapter exists, else the CPU (the reason is logged).
    Auto,
}

impl std::str::FromStr for Backend {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            "auto" => Ok(Backend::Auto),
            _ => Err(Error::invalid("backend", s, "cpu | gpu | auto")),
        }
    }
}

/// A feature extractor on the backend chosen at construction.
#[non_exhaustive]
pub enum Extractor {
    /// The CPU engine.
    Cpu(CpuExtractor),
    /// The GPU engine.
    #[cfg(feature = "gpu")]
    Gpu(Box<GpuExtractor>),
}

macro_rules! each {
    ($self:expr, $e:ident => $body:expr) => {
        match $self {
            Extractor::Cpu($e) => $body,
            #[cfg(feature = "gpu")]
            Extractor::Gpu($e) => $body,
        }
    };
}

impl Extractor {
    /// Builds the extractor; `threads` = 0 uses every core (CPU backend).
    pub fn new(config: &FeatureConfig, backend: Backend, threads: usize) -> Result<Extractor> {
        let cpu = || Ok(Extractor::Cpu(CpuExtractor::with_threads(config, threads)?));
        match backend {
            Backend::Cpu => cpu(),
            #[cfg(feature = "gpu")]
            Backend::Gpu => Ok(Extractor::Gpu(Box::new(GpuExtractor::new(config)?))),
            #[cfg(feature = "gpu")]
            Backend::Auto => match GpuExtractor::new(config) {
                Ok(g) => Ok(Extractor::Gpu(Box::new(g))),
                Err(e @ Error::Gpu(_)) => {
                    log::warn!("backend auto: using the CPU ({e})");
                    cpu()
                }
                Err(e) => Err(e),
            },
            #[cfg(not(feature = "gpu"))]
            Backend::Gpu => Err(Error::Unsupported {
                what: "backend gpu".into(),
                why: "this vctx was built without the `gpu` feature".into(),
            }),
            #[cfg(not(feature = "gpu"))]
            Backend::Auto => {
                log::info!("backend auto: using the CPU (built without the `gpu` feature)");
                cpu()
            }
        }
    }

    /// Name of the backend in use (`"cpu"` or `"gpu"`).
    pub fn backend_name(&self) -> &'static str {
        match self {
            Extractor::Cpu(_) => "cpu",
            #[cfg(feature = "gpu")]
            Extractor::Gpu(_) => "gpu",
        }
    }

    /// The GPU adapter in use (None on the CPU).
    pub fn adapter(&self) -> Option<&str> {
        match self {
            Extractor::Cpu(_) => None,
            #[cfg(feature = "gpu")]
            Extractor::Gpu(g) => Some(g.adapter()),
        }
    }

    /// The feature configuration.
    pub fn config(&self) -> &FeatureConfig {
        each!(self, e => e.config())
    }

    /// Worker threads of the CPU engine (1 for the GPU engine's host side).
    pub fn threads(&self) -> usize {
        match self {
            Extractor::Cpu(e) => e.threads(),
            #[cfg(feature = "gpu")]
            Extractor::Gpu(_) => 1,
        }
    }

    /// No frame follows soon: see [`CpuExtractor::rest`] (the GPU engine has no spinning
    /// threads).
    pub fn rest(&self) {
        match self {
            Extractor::Cpu(e) => e.rest(),
            #[cfg(feature = "gpu")]
            Extractor::Gpu(_) => {}
        }
    }

    /// Length of one sample's feature vector.
    pub fn descriptor_len(&self) -> usize {
        each!(self, e => e.descriptor_len())
    }

    /// Whether a frame of the last call had a band without contrast (a constant frame, e.g.
    /// a black camera frame): see [`CpuExtractor::degenerate`].
    pub fn degenerate(&self) -> bool {
        each!(self, e => e.degenerate())
    }

    /// The feature vector of one mono image: an f64 [`crate::Plane`] or a camera [`crate::Frame`].
    pub fn extract<F: AsFrame + Sync>(&mut self, image: &F) -> Result<Vec<f64>> {
        each!(self, e => e.extract(image))
    }

    /// The feature vector of one mono image into `out`.
    pub fn extract_into<F: AsFrame + Sync>(&mut self, image: &F, out: &mut [f64]) -> Result<()> {
        each!(self, e => e.extract_into(image, out))
    }

    /// Band-shift training samples of one mono image (SPEC §9.1; see
    /// [`CpuExtractor::extract_shifts`]): the CPU engine computes them (on the GPU backend too).
    pub fn extract_shifts<F: AsFrame + Sync>(
        &mut self,
        image: &F,
        shifts: usize,
    ) -> Result<Vec<Vec<f64>>> {
        each!(self, e => e.extract_shifts(image, shifts))
    }

    /// The samples of a stereo pair under the configured stereo mode.
    pub fn extract_pair<F: AsFrame + Sync>(
        &mut self,
        left: &F,
        right: &F,
    ) -> Result<Vec<Vec<f64>>> {
        each!(self, e => e.extract_pair(left, right))
    }

    /// Feature vectors of a batch of equally sized mono images.
    pub fn extract_batch<F: AsFrame + Sync>(
        &mut self,
        images: &[F],
        out: &mut [f64],
    ) -> Result<()> {
        each!(self, e => e.extract_batch(images, out))
    }
}
