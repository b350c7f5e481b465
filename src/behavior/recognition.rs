//! The recognition module (SPEC §7, thesis §6.2): while the Recognition behaviour is active it
//! classifies the current frame, stabilises the class over frames (SPEC §6) and sets the
//! contexts of TargetRecognized, TargetNotRecognized and NotActive.

use super::dynamics::BehaviorSystem;
use crate::classify::Model;
use crate::config::Mode;
use crate::engine::{Backend, Extractor};
use crate::error::{Error, Result};
use crate::stabilize::Stabilizer;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Settings of the recognition module.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecognitionConfig {
    /// The class of the target (the right door).
    pub target: String,
    /// The classifier runs while the activity of `recognition` exceeds this.
    pub threshold: f64,
    /// Seconds between classified frames (the camera's frame interval).
    pub frame_interval: f64,
    /// Names of the module's behaviours in the system.
    pub recognition: String,
    /// The behaviour set when the stable class is the target.
    pub recognized: String,
    /// The behaviour set when the stable class is another class.
    pub not_recognized: String,
    /// The optional NotActive behaviour ("" = none).
    pub not_active: String,
}

impl Default for RecognitionConfig {
    fn default() -> Self {
        RecognitionConfig {
            target: "door1".into(),
            threshold: 0.5,
            frame_interval: 0.1,
            recognition: "Recognition".into(),
            recognized: "TargetRecognized".into(),
            not_recognized: "TargetNotRecognized".into(),
            not_active: "NotActive".into(),
        }
    }
}

/// Where the module's classifications come from.
pub trait FrameClassifier {
    /// Classifies the frame at time `t`: class names and the distance vector.
    fn classify(&mut self, t: f64) -> Result<(Vec<String>, Vec<f64>)>;
}

/// Scripted classification: from each `(t, class)` on, frames are of that class (distance 0 to
/// it, 1 to every other class named in the script or the target).
pub struct Scripted {
    schedule: Vec<(f64, String)>,
    names: Vec<String>,
}

impl Scripted {
    /// A schedule of (time, class) from `schedule`, classifying toward `target`.
    pub fn new(mut schedule: Vec<(f64, String)>, target: &str) -> Result<Scripted> {
        if schedule.is_empty() {
            return Err(Error::invalid(
                "scenario.classes",
                "[]",
                "at least one { t, class } entry for scripted classification (or --model with frames)",
            ));
        }
        schedule.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut names: Vec<String> = Vec::new();
        for n in schedule
            .iter()
            .map(|(_, c)| c.as_str())
            .chain(std::iter::once(target))
        {
            if !names.iter().any(|x| x == n) {
                names.push(n.to_string());
            }
        }
        Ok(Scripted { schedule, names })
    }
}

impl FrameClassifier for Scripted {
    fn classify(&mut self, t: f64) -> Result<(Vec<String>, Vec<f64>)> {
        let current = self
            .schedule
            .iter()
            .rev()
            .find(|(t0, _)| *t0 <= t + 1e-9)
            .unwrap_or(&self.schedule[0]);
        let d = self
            .names
            .iter()
            .map(|n| if *n == current.1 { 0.0 } else { 1.0 })
            .collect();
        Ok((self.names.clone(), d))
    }
}

/// Classification of real frames with a model: each call takes the next frame; after the last,
/// the last frame is seen again (the robot stands still).
pub struct ModelFrames {
    model: Model,
    extractor: Extractor,
    mode: Mode,
    frames: Vec<PathBuf>,
    next: usize,
    last: Option<Vec<f64>>,
}

impl ModelFrames {
    /// Classifies `frames` in turn with `model`.
    pub fn new(model: Model, frames: Vec<PathBuf>) -> Result<ModelFrames> {
        if frames.is_empty() {
            return Err(Error::invalid("frames", "none", "at least one frame"));
        }
        let extractor = Extractor::new(&model.config.features, Backend::Cpu, 1)?;
        Ok(ModelFrames {
            mode: model.config.classifier.mode,
            model,
            extractor,
            frames,
            next: 0,
            last: None,
        })
    }
}

impl FrameClassifier for ModelFrames {
    fn classify(&mut self, _t: f64) -> Result<(Vec<String>, Vec<f64>)> {
        let names = self.model.class_names();
        // Past the last frame (so after at least one classification): the last result again.
        if let Some(d) = self
            .last
            .as_ref()
            .filter(|_| self.next >= self.frames.len())
        {
            return Ok((names, d.clone()));
        }
        let path = &self.frames[self.next];
        let name = path.display().to_string();
        let img = crate::image::load_gray(path)?;
        let x = self
            .extractor
            .extract(&img)
            .map_err(|e| e.for_source(&name))?;
        let d = self.model.classify(&x, self.mode, &name)?;
        self.next += 1;
        self.last = Some(d.distances.clone());
        Ok((names, d.distances))
    }
}

/// The module's state.
pub struct RecognitionModule {
    cfg: RecognitionConfig,
    rec: usize,
    tr: usize,
    tnr: usize,
    na: Option<usize>,
    stabilizer: Stabilizer,
    last: Option<f64>,
    /// The stable class while the module runs.
    pub stable: Option<String>,
}

impl RecognitionModule {
    /// Binds the module to its behaviours in `sys` (each must exist).
    pub fn new(
        cfg: RecognitionConfig,
        sys: &BehaviorSystem,
        stabilizer: Stabilizer,
    ) -> Result<RecognitionModule> {
        if !(cfg.threshold > 0.0 && cfg.threshold < 1.0) {
            return Err(Error::invalid(
                "recognition.threshold",
                cfg.threshold,
                "a number 0 < threshold < 1 (an activity level)",
            ));
        }
        if !(cfg.frame_interval.is_finite() && cfg.frame_interval >= 0.0) {
            return Err(Error::invalid(
                "recognition.frame_interval",
                cfg.frame_interval,
                "a number of seconds >= 0",
            ));
        }
        let find = |key: &str, name: &str| {
            sys.index(name).map_err(|_| {
                Error::invalid(
                    format!("recognition.{key}"),
                    name,
                    format!("a behaviour of the system: {}", sys.names().join(", ")),
                )
            })
        };
        Ok(RecognitionModule {
            rec: find("recognition", &cfg.recognition)?,
            tr: find("recognized", &cfg.recognized)?,
            tnr: find("not_recognized", &cfg.not_recognized)?,
            na: if cfg.not_active.is_empty() {
                None
            } else {
                Some(find("not_active", &cfg.not_active)?)
            },
            cfg,
            stabilizer,
            last: None,
            stable: None,
        })
    }

    /// Runs the module for the current step: classifies when Recognition is active (at most one
    /// frame per `frame_interval`) and sets the three contexts.
    pub fn update(
        &mut self,
        sys: &mut BehaviorSystem,
        source: &mut dyn FrameClassifier,
    ) -> Result<()> {
        let active = sys.activity(self.rec) > self.cfg.threshold;
        if !active {
            // A later activation (a new door) starts a fresh stream.
            self.stabilizer.reset();
            self.last = None;
            self.stable = None;
        } else if self
            .last
            .is_none_or(|l| sys.t - l >= self.cfg.frame_interval - 1e-9)
        {
            let (names, d) = source.classify(sys.t)?;
            self.stable = self.stabilizer.update(&d).map(|k| names[k].clone());
            self.last = Some(sys.t);
        }
        let recognized = self.stable.as_deref() == Some(self.cfg.target.as_str());
        let running = self.stable.is_some();
        sys.set_context(self.tr, f64::from(u8::from(recognized)))?;
        sys.set_context(self.tnr, f64::from(u8::from(running && !recognized)))?;
        if let Some(na) = self.na {
            sys.set_context(na, f64::from(u8::from(!recognized)))?;
        }
        Ok(())
    }
}
