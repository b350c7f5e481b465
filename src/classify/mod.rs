//! The linear Bayesian classifier (SPEC §4): sufficient statistics, the Fisher LDA transform,
//! model files.

pub mod cluster;
pub mod lda;
pub mod model;
pub mod novelty;
pub mod online;
mod scatter;
pub mod shrinkage;
pub mod stats;

pub use cluster::Clustered;
pub use lda::{Decision, Lda, Space};
pub use model::Model;
pub use novelty::{Novelty, NoveltyTest};
pub use online::{record, relabel, Clusterer, Decided, Merged, Status};
pub use stats::Stats;
