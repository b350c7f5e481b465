//! The linear Bayesian classifier (SPEC §4): sufficient statistics, the Fisher LDA transform,
//! model files.

pub mod lda;
pub mod model;
pub mod stats;

pub use lda::{Decision, Lda};
pub use model::Model;
pub use stats::Stats;
