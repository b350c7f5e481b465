//! One feature-engine interface over the backends, chosen when the extractor is built.
//!
//! This build has the CPU reference engine only; `Backend::Gpu` is an error that says so and
//! `Backend::Auto` resolves to the CPU with the reason logged, never a silent substitute inside
//! an explicit `Gpu` request.

use crate::config::FeatureConfig;
use crate::cpu::CpuExtractor;
use crate::error::{Error, Result};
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
}

impl Extractor {
    /// Builds the extractor; `threads` = 0 uses every core (CPU backend).
    pub fn new(config: &FeatureConfig, backend: Backend, threads: usize) -> Result<Extractor> {
        match backend {
            Backend::Cpu => Ok(Extractor::Cpu(CpuExtractor::with_threads(config, threads)?)),
            Backend::Gpu => Err(Error::invalid(
                "backend",
                "gpu",
                "cpu or auto: this build has no GPU feature engine yet",
            )),
            Backend::Auto => {
                eprintln!(
                    "vctx: backend auto: using the CPU (this build has no GPU feature engine)"
                );
                Ok(Extractor::Cpu(CpuExtractor::with_threads(config, threads)?))
            }
        }
    }

    /// Name of the backend in use (`"cpu"`).
    pub fn backend_name(&self) -> &'static str {
        match self {
            Extractor::Cpu(_) => "cpu",
        }
    }

    /// The feature configuration.
    pub fn config(&self) -> &FeatureConfig {
        match self {
            Extractor::Cpu(e) => e.config(),
        }
    }

    /// Worker threads of the CPU engine.
    pub fn threads(&self) -> usize {
        match self {
            Extractor::Cpu(e) => e.threads(),
        }
    }

    /// Length of one sample's feature vector.
    pub fn descriptor_len(&self) -> usize {
        match self {
            Extractor::Cpu(e) => e.descriptor_len(),
        }
    }

    /// The feature vector of one mono image.
    pub fn extract(&mut self, image: &Plane) -> Result<Vec<f64>> {
        match self {
            Extractor::Cpu(e) => e.extract(image),
        }
    }

    /// The feature vector of one mono image into `out`.
    pub fn extract_into(&mut self, image: &Plane, out: &mut [f64]) -> Result<()> {
        match self {
            Extractor::Cpu(e) => e.extract_into(image, out),
        }
    }

    /// The samples of a stereo pair under the configured stereo mode.
    pub fn extract_pair(&mut self, left: &Plane, right: &Plane) -> Result<Vec<Vec<f64>>> {
        match self {
            Extractor::Cpu(e) => e.extract_pair(left, right),
        }
    }

    /// Feature vectors of a batch of equally sized mono images.
    pub fn extract_batch(&mut self, images: &[Plane], out: &mut [f64]) -> Result<()> {
        match self {
            Extractor::Cpu(e) => e.extract_batch(images, out),
        }
    }
}
