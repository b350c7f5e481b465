//! vctx tells a robot which *visual context* it is in (this room, that door, the corridor) from
//! a camera frame, fast enough to run on every frame: band-pass image pyramids,
//! second-order autocorrelation features added over scales, and a linear Bayesian (Fisher LDA)
//! classifier that learns incrementally, on-line and with a calibrated novelty test.
//!
//! The path of a frame: [`Frame`] (a camera buffer, borrowed) or [`Plane`] (an f64 image) →
//! an [`Extractor`] (the CPU engine, [`CpuExtractor`], or with the `gpu` feature the WGSL engine,
//! `GpuExtractor`) → a feature vector → a [`Model`] (train, classify, cluster, merge, save) →
//! optionally a [`Stabilizer`] over a stream, the [`service`] protocol, the [`behavior`]
//! dynamics.
//!
//! ```
//! use vctx::{CpuExtractor, FeatureConfig, Frame, Plane};
//!
//! // Build once, call per frame: plans per input size are kept and reused.
//! let config = FeatureConfig::default();
//! let mut extractor = CpuExtractor::with_threads(&config, 1)?;
//! let frame = Plane::from_u8(32, 24, &vec![128u8; 32 * 24])?;
//! let features = extractor.extract(&frame)?;
//! // The default: 35 features per band (3x3 grid), 6 bands concatenated.
//! assert_eq!(features.len(), 210);
//! // A uniform frame has no band-pass energy.
//! assert!(features.iter().all(|f| f.abs() < 1e-12));
//! // A camera buffer is taken as it is (u8 rows, any row stride), without a copy.
//! let pixels = vec![128u8; 40 * 24];
//! let camera = Frame::mono8(32, 24, 40, &pixels)?;
//! assert_eq!(extractor.extract_frame(&camera)?, features);
//! # Ok::<(), vctx::Error>(())
//! ```
//!
//! Cargo features: `gpu` (the wgpu engine) and `cli` (the `vctx` command line and its helpers in
//! `vctx::app`) are on by default; `cargo build --no-default-features` builds the CPU engine and the
//! classifier only. The method is specified in `docs/SPEC.md`, the engines' internals are
//! described in `docs/ARCHITECTURE.md`.

#![warn(missing_docs)]

#[cfg(feature = "cli")]
pub mod app;
pub mod behavior;
pub mod classify;
pub mod config;
mod cpu;
mod engine;
pub mod error;
mod frame;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod image;
pub mod masks;
mod persist;
mod plane;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod service;
pub mod spec;
mod stabilize;
pub mod tolerance;
pub mod tune;

pub use classify::{Clusterer, Decided, Decision, Lda, Model, Novelty, Space, Status};
pub use config::{Config, FeatureConfig};
pub use cpu::pyramid;
pub use cpu::{fma_rate, CpuExtractor, KernelSet};
pub use engine::{Backend, Extractor};
pub use error::{Error, Result};
pub use frame::{AsFrame, Encoding, Frame, Pixels};
#[cfg(feature = "gpu")]
pub use gpu::{GpuContext, GpuExtractor};
pub use persist::write_atomic;
pub use plane::Plane;
pub use spec::FeatureSpec;
pub use stabilize::{Stabilizer, DEFAULT_BETA};
/// The wgpu this crate is built on, for [`GpuContext::from_device`] (a device of the same
/// version).
#[cfg(feature = "gpu")]
pub use wgpu;

/// The README's Rust examples, run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
