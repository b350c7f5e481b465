//! Behaviour dynamics (SPEC §7) and the recognition behaviours that couple the classifier to
//! them: the thesis's dynamical-systems behaviour architecture.

pub mod dynamics;
pub mod recognition;
pub mod scenario;

pub use dynamics::{BehaviorSystem, DynamicsConfig};
pub use recognition::{
    FrameClassifier, ModelFrames, RecognitionConfig, RecognitionModule, Scripted,
};
pub use scenario::{simulate, ScenarioConfig, Trace};
