#![doc = include_str!("../README.md")]

pub mod autocorr;
pub mod behavior;
pub mod bench;
pub mod classify;
pub mod config;
pub mod cpu;
pub mod dataset;
pub mod demo;
pub mod engine;
pub mod error;
pub mod eval;
pub mod gpu;
pub mod image;
pub mod io;
pub mod isa;
mod lanes;
pub mod logs;
pub mod masks;
pub mod plane;
pub mod plot;
pub mod pyramid;
pub mod service;
pub mod spec;
pub mod stabilize;
pub mod stream;
pub mod team;

pub use classify::{Lda, Model, Space};
pub use config::{Config, FeatureConfig};
pub use cpu::CpuExtractor;
pub use engine::{Backend, Extractor};
pub use error::{Error, Result};
pub use gpu::{GpuContext, GpuExtractor};
pub use plane::Plane;
pub use spec::FeatureSpec;
pub use stabilize::Stabilizer;
