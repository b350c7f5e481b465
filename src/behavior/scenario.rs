//! Scenarios: a behaviour system, a scripted timeline of sensor events, the recognition module
//! and a classification source, simulated into a trace (CSV) and a plot like the thesis's
//! figure 6.3.

use super::dynamics::{BehaviorSystem, DynamicsConfig};
use super::recognition::{FrameClassifier, RecognitionConfig, RecognitionModule};
use crate::config::StabilizeConfig;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

/// The built-in door scenario (the right door, scripted classification).
pub const DOOR_SCENARIO: &str = include_str!("door.toml");

/// The behaviours and their couplings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BehaviorsConfig {
    /// Behaviour names, in matrix order.
    pub names: Vec<String>,
    /// γ, B x B: `competition[i][j]` is how strongly an active j suppresses i.
    pub competition: Vec<Vec<f64>>,
    /// A, B x B of 0/1: `activation[i][j]` = 1 when j must be active before i.
    pub activation: Vec<Vec<u8>>,
    /// C at t = 0, B values in [0, 1].
    pub contexts: Vec<f64>,
}

/// A sensor event: from `t` on, the context of `behavior` is `context`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Event {
    /// Time (s).
    pub t: f64,
    /// The behaviour whose context changes.
    pub behavior: String,
    /// Its new context C.
    pub context: f64,
}

/// Scripted classification: from `t` on, the frames show `class`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScriptedClass {
    /// Time (s).
    pub t: f64,
    /// The class the scripted classifier reports from then on.
    pub class: String,
}

/// The timeline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Timeline {
    /// Simulated seconds.
    pub duration: f64,
    /// Context changes.
    pub events: Vec<Event>,
    /// Scripted classifications.
    pub classes: Vec<ScriptedClass>,
}

impl Default for Timeline {
    fn default() -> Self {
        Timeline {
            duration: 30.0,
            events: Vec::new(),
            classes: Vec::new(),
        }
    }
}

/// A whole scenario file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    #[serde(default)]
    /// Integration and time constants.
    pub dynamics: DynamicsConfig,
    /// The behaviours and their matrices.
    pub behaviors: BehaviorsConfig,
    /// The recognition module; absent: no module (pure dynamics).
    pub recognition: Option<RecognitionConfig>,
    #[serde(default)]
    /// The recognition module's stabiliser.
    pub stabilize: StabilizeConfig,
    #[serde(default)]
    /// The timeline.
    pub scenario: Timeline,
}

impl ScenarioConfig {
    /// Parses a scenario TOML (`name` labels errors).
    pub fn from_toml(text: &str, name: &str) -> Result<ScenarioConfig> {
        let cfg: ScenarioConfig = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].lines().count().max(1));
            Error::Config {
                file: name.to_string(),
                line,
                message: e.message().to_string(),
            }
        })?;
        cfg.system()?;
        Ok(cfg)
    }

    /// Reads a scenario file.
    pub fn from_file(path: &Path) -> Result<ScenarioConfig> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let name = path.display().to_string();
        ScenarioConfig::from_toml(&text, &name).map_err(|e| match e {
            Error::InvalidValue {
                name: key,
                value,
                accepted,
            } => Error::Config {
                file: name.clone(),
                line: None,
                message: format!("invalid {key} = {value}: accepted {accepted}"),
            },
            other => other,
        })
    }

    /// The built-in door scenario.
    pub fn door() -> ScenarioConfig {
        ScenarioConfig::from_toml(DOOR_SCENARIO, "built-in door scenario")
            .expect("the built-in scenario is valid")
    }

    /// The behaviour system in its initial state (validating everything).
    pub fn system(&self) -> Result<BehaviorSystem> {
        let b = &self.behaviors;
        let sys = BehaviorSystem::new(
            b.names.clone(),
            b.competition.clone(),
            b.activation.clone(),
            b.contexts.clone(),
            self.dynamics.clone(),
        )?;
        if !(self.scenario.duration.is_finite() && self.scenario.duration > 0.0) {
            return Err(Error::invalid(
                "scenario.duration",
                self.scenario.duration,
                "a number of seconds > 0",
            ));
        }
        for (i, e) in self.scenario.events.iter().enumerate() {
            sys.index(&e.behavior).map_err(|_| {
                Error::invalid(
                    format!("scenario.events[{i}].behavior"),
                    &e.behavior,
                    format!("a behaviour: {}", b.names.join(", ")),
                )
            })?;
            if !(0.0..=1.0).contains(&e.context) || !e.t.is_finite() {
                return Err(Error::invalid(
                    format!("scenario.events[{i}]"),
                    format!("t = {}, context = {}", e.t, e.context),
                    "a finite time and a context from 0 to 1",
                ));
            }
        }
        if let Some(r) = &self.recognition {
            RecognitionModule::new(r.clone(), &sys, self.stabilize.stabilizer()?)?;
        }
        Ok(sys)
    }
}

/// One recorded step.
#[derive(Clone, Debug, PartialEq)]
pub struct TraceRow {
    /// Time (s).
    pub t: f64,
    /// Activity |n|, refractory r, memory m, context C per behaviour.
    pub n: Vec<f64>,
    /// Refractory state r per behaviour.
    pub r: Vec<f64>,
    /// Memory state m per behaviour.
    pub m: Vec<f64>,
    /// Context C per behaviour.
    pub c: Vec<f64>,
    /// The stable class while the recognition module runs.
    pub class: Option<String>,
}

/// A simulated run.
#[derive(Clone, Debug, PartialEq)]
pub struct Trace {
    /// Behaviour names.
    pub names: Vec<String>,
    /// One row per step.
    pub rows: Vec<TraceRow>,
}

/// Runs a scenario: each step applies the timeline's events due, runs the recognition module,
/// records the state, then integrates one step.
pub fn simulate(cfg: &ScenarioConfig, source: &mut dyn FrameClassifier) -> Result<Trace> {
    let mut sys = cfg.system()?;
    let mut module = match &cfg.recognition {
        Some(r) => Some(RecognitionModule::new(
            r.clone(),
            &sys,
            cfg.stabilize.stabilizer()?,
        )?),
        None => None,
    };
    let mut events: Vec<(f64, usize, f64)> = cfg
        .scenario
        .events
        .iter()
        .map(|e| Ok((e.t, sys.index(&e.behavior)?, e.context)))
        .collect::<Result<_>>()?;
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    let dt = cfg.dynamics.dt;
    let steps = (cfg.scenario.duration / dt).round() as usize;
    let mut next_event = 0;
    let mut rows = Vec::with_capacity(steps + 1);
    for step in 0..=steps {
        let t = step as f64 * dt;
        sys.t = t;
        while next_event < events.len() && events[next_event].0 <= t + dt * 1e-6 {
            let (_, i, c) = events[next_event];
            sys.set_context(i, c)?;
            next_event += 1;
        }
        if let Some(m) = module.as_mut() {
            m.update(&mut sys, source)?;
        }
        rows.push(TraceRow {
            t,
            n: sys.n.iter().map(|v| v.abs()).collect(),
            r: sys.r.clone(),
            m: sys.m.clone(),
            c: sys.context.clone(),
            class: module.as_ref().and_then(|m| m.stable.clone()),
        });
        if step < steps {
            sys.step();
        }
    }
    Ok(Trace {
        names: sys.names().to_vec(),
        rows,
    })
}

impl Trace {
    /// Index of a behaviour.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// The first time at or after `from` that behaviour `name`'s activity exceeds `level`.
    pub fn first_active(&self, name: &str, level: f64, from: f64) -> Option<f64> {
        let i = self.index(name)?;
        self.rows
            .iter()
            .find(|r| r.t >= from && r.n[i] > level)
            .map(|r| r.t)
    }

    /// Writes `t, n_<B>..., r_<B>..., m_<B>..., C_<B>..., class` (activities |n|).
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        let mut text = String::from("t");
        for prefix in ["n", "r", "m", "C"] {
            for n in &self.names {
                text.push_str(&format!(",{prefix}_{n}"));
            }
        }
        text.push_str(",class\n");
        for r in &self.rows {
            text.push_str(&format!("{:.4}", r.t));
            for v in r.n.iter().chain(&r.r).chain(&r.m).chain(&r.c) {
                text.push(',');
                text.push_str(&format!("{v:.6}"));
            }
            text.push(',');
            text.push_str(&crate::service::logs::csv_field(
                r.class.as_deref().unwrap_or(""),
            ));
            text.push('\n');
        }
        let tmp = path.with_extension("csv.tmp");
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        f.write_all(text.as_bytes())
            .map_err(|e| Error::io(&tmp, e))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    }
}
