//! One feature-engine interface over the backends, chosen when the extractor is built.
//!
//! `Backend::Gpu` needs an adapter (no adapter is an error, never a silent CPU substitute);
//! `Backend::Auto` uses the GPU when an adapter exists and otherwise the CPU, logging why.

use crate::config::FeatureConfig;
use crate::cpu::CpuExtractor;
use crate::error::{Error, Result};
use crate::gpu::GpuExtractor;
use crate::plane::Plane;

/// Which engine computes the features.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Cpu,
    Gpu,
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
pub enum Extractor {
    Cpu(CpuExtractor),
    Gpu(Box<GpuExtractor>),
}

macro_rules! each {
    ($self:expr, $e:ident => $body:expr) => {
        match $self {
            Extractor::Cpu($e) => $body,
            Extractor::Gpu($e) => $body,
        }
    };
}

impl Extractor {
    /// Builds the extractor; `threads` = 0 uses every core (CPU backend).
    pub fn new(config: &FeatureConfig, backend: Backend, threads: usize) -> Result<Extractor> {
        match backend {
            Backend::Cpu => Ok(Extractor::Cpu(CpuExtractor::with_threads(config, threads)?)),
            Backend::Gpu => Ok(Extractor::Gpu(Box::new(GpuExtractor::new(config)?))),
            Backend::Auto => match GpuExtractor::new(config) {
                Ok(g) => Ok(Extractor::Gpu(Box::new(g))),
                Err(e @ Error::Gpu(_)) => {
                    eprintln!("vctx: backend auto: using the CPU ({e})");
                    Ok(Extractor::Cpu(CpuExtractor::with_threads(config, threads)?))
                }
                Err(e) => Err(e),
            },
        }
    }

    /// Name of the backend in use (`"cpu"` or `"gpu"`).
    pub fn backend_name(&self) -> &'static str {
        match self {
            Extractor::Cpu(_) => "cpu",
            Extractor::Gpu(_) => "gpu",
        }
    }

    /// The GPU adapter in use (None on the CPU).
    pub fn adapter(&self) -> Option<&str> {
        match self {
            Extractor::Cpu(_) => None,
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
            Extractor::Gpu(_) => 1,
        }
    }

    /// Length of one sample's feature vector.
    pub fn descriptor_len(&self) -> usize {
        each!(self, e => e.descriptor_len())
    }

    /// The feature vector of one mono image.
    pub fn extract(&mut self, image: &Plane) -> Result<Vec<f64>> {
        each!(self, e => e.extract(image))
    }

    /// The feature vector of one mono image into `out`.
    pub fn extract_into(&mut self, image: &Plane, out: &mut [f64]) -> Result<()> {
        each!(self, e => e.extract_into(image, out))
    }

    /// The samples of a stereo pair under the configured stereo mode.
    pub fn extract_pair(&mut self, left: &Plane, right: &Plane) -> Result<Vec<Vec<f64>>> {
        each!(self, e => e.extract_pair(left, right))
    }

    /// Feature vectors of a batch of equally sized mono images.
    pub fn extract_batch(&mut self, images: &[Plane], out: &mut [f64]) -> Result<()> {
        each!(self, e => e.extract_batch(images, out))
    }
}
