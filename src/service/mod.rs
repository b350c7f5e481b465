//! The recognition service (the thesis's `recog_module`): JSON-lines requests from a robot's
//! control software, one per frame, to classify, cluster, train and save.
//!
//! Request: `{"id":..,"mode":"classify"|"cluster"|"train"|"train_new"|"save"|"stats",
//! "image":PATH,"right":PATH?,"class":NAME?}`. Response: `{"id":..,"ok":true,..}` with `class`,
//! `new`, `distances` (class name → distance), `stable_class` for frames, or
//! `{"id":..,"ok":false,"error":".."}`. A bad request changes nothing and the service goes on.
//!
//! Each stream (stdin, or one socket connection) has its own [`Stabilizer`]: `classify` and
//! `cluster` feed it. A class founded by `cluster` enters the filter from the next frame on, with
//! its distance then (SPEC §6), so one outlier frame that founds a class does not flip the stable
//! class by itself.

use crate::classify::Model;
use crate::config::{ClusterConfig, Mode, StabilizeConfig, Stereo};
use crate::engine::{Backend, Extractor};
use crate::error::{Error, Result};
use crate::image::load_gray;
pub mod logs;

use crate::stabilize::Stabilizer;
use logs::Logs;
use serde::Deserialize;
use serde_json::{json, Map, Value};
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// One request line.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Request {
    #[serde(default)]
    id: Value,
    mode: String,
    image: Option<PathBuf>,
    right: Option<PathBuf>,
    class: Option<String>,
}

/// The modes a request may name.
pub const MODES: &[&str] = &["classify", "cluster", "train", "train_new", "save", "stats"];

/// The service state shared by all streams: the model, where it is saved, the extractor.
pub struct Service {
    model: Model,
    save_path: PathBuf,
    extractor: Extractor,
    mode: Mode,
    cluster: ClusterConfig,
    stabilize: StabilizeConfig,
    logs: Logs,
    /// Trained since the last save.
    dirty: bool,
}

impl Service {
    /// A service over `model`, saved to `save_path`; `cluster`, `stabilize` and `logs` come from
    /// the service's configuration (the model's own settings when the caller has none).
    pub fn new(
        model: Model,
        save_path: PathBuf,
        cluster: ClusterConfig,
        stabilize: StabilizeConfig,
        logs: Logs,
        threads: usize,
    ) -> Result<Service> {
        stabilize.stabilizer()?;
        let extractor = Extractor::new(&model.config.features, Backend::Cpu, threads)?;
        Ok(Service {
            mode: model.config.classifier.mode,
            model,
            save_path,
            extractor,
            cluster,
            stabilize,
            logs,
            dirty: false,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Whether the model changed since it was last saved.
    pub fn dirty(&self) -> bool {
        self.dirty
    }

    /// A fresh stabiliser for a new stream.
    pub fn stabilizer(&self) -> Stabilizer {
        self.stabilize
            .stabilizer()
            .expect("validated when the service was built")
    }

    /// Saves the model atomically to its save path.
    pub fn save(&mut self) -> Result<&Path> {
        self.model.save(&self.save_path)?;
        self.dirty = false;
        Ok(&self.save_path)
    }

    /// Answers one request line (never fails: errors become `ok: false` responses).
    pub fn handle_line(&mut self, line: &str, stab: &mut Stabilizer) -> Value {
        let req: Request = match serde_json::from_str(line) {
            Ok(r) => r,
            Err(e) => {
                // Echo the id when the line is JSON with an id but otherwise wrong.
                let id = serde_json::from_str::<Value>(line)
                    .ok()
                    .and_then(|v| v.get("id").cloned())
                    .unwrap_or(Value::Null);
                return json!({"id": id, "ok": false, "error": format!("malformed request: {e}")});
            }
        };
        let id = req.id.clone();
        match self.handle(&req, stab) {
            Ok(Value::Object(mut m)) => {
                let mut out = Map::new();
                out.insert("id".into(), id);
                out.insert("ok".into(), Value::Bool(true));
                out.append(&mut m);
                Value::Object(out)
            }
            Ok(other) => json!({"id": id, "ok": true, "result": other}),
            Err(e) => json!({"id": id, "ok": false, "error": e.to_string()}),
        }
    }

    /// The feature vector(s) of a request's frame: one, or two with `stereo = "pair"`.
    fn features(&mut self, req: &Request) -> Result<(String, Vec<Vec<f64>>)> {
        let image = req.image.as_ref().ok_or_else(|| {
            Error::invalid(
                "image",
                "missing",
                format!("an image path for mode {:?}", req.mode),
            )
        })?;
        let name = image.display().to_string();
        let left = load_gray(image)?;
        let stereo = self.model.config.features.stereo;
        match (&req.right, stereo) {
            (None, Stereo::Mono) => {
                let v = self
                    .extractor
                    .extract(&left)
                    .map_err(|e| e.for_source(&name))?;
                Ok((name, vec![v]))
            }
            (Some(r), Stereo::Mono) => Err(Error::invalid(
                "right",
                r.display(),
                "no right image: the model's features are mono (stereo = \"mono\")",
            )),
            (None, s) => Err(Error::invalid(
                "right",
                "missing",
                format!("a right image path: the model's features are stereo = \"{s}\""),
            )),
            (Some(r), _) => {
                let right = load_gray(r)?;
                let v = self
                    .extractor
                    .extract_pair(&left, &right)
                    .map_err(|e| e.for_source(&format!("{name} / {}", r.display())))?;
                Ok((name, v))
            }
        }
    }

    /// The single sample of a frame; `stereo = "pair"` gives two and only trains.
    fn one_sample(&mut self, req: &Request) -> Result<(String, Vec<f64>)> {
        let (name, mut v) = self.features(req)?;
        if v.len() != 1 {
            return Err(Error::invalid(
                "mode",
                &req.mode,
                "train or train_new: with stereo = \"pair\" a frame gives two samples, which classify and cluster do not take (use stereo = \"add\" or \"concat\")",
            ));
        }
        Ok((name, v.remove(0)))
    }

    fn named_distances(&self, d: &[f64]) -> Value {
        let names = self.model.class_names();
        let m: Map<String, Value> = names
            .iter()
            .zip(d)
            .filter(|(_, v)| v.is_finite())
            .map(|(n, v)| (n.clone(), json!(v)))
            .collect();
        Value::Object(m)
    }

    fn handle(&mut self, req: &Request, stab: &mut Stabilizer) -> Result<Value> {
        if req.class.is_some() && !matches!(req.mode.as_str(), "train" | "train_new") {
            return Err(Error::invalid(
                "class",
                req.class.as_deref().unwrap_or_default(),
                format!(
                    "no class with mode {:?} (only train and train_new take one)",
                    req.mode
                ),
            ));
        }
        match req.mode.as_str() {
            "classify" => {
                let (name, x) = self.one_sample(req)?;
                let d = self.model.classify(&x, self.mode, &name)?;
                let names = self.model.class_names();
                let stable = stab.update(&d.distances).map(|k| names[k].clone());
                self.logs.features(&name, &x)?;
                self.logs.distances(&name, &names, &d.distances)?;
                self.logs.decision(
                    "classify",
                    &name,
                    &names[d.class],
                    false,
                    d.distances[d.class],
                )?;
                Ok(json!({
                    "class": names[d.class],
                    "new": false,
                    "distance": d.distances[d.class],
                    "posterior": d.posteriors[d.class],
                    "distances": self.named_distances(&d.distances),
                    "stable_class": stable,
                }))
            }
            "cluster" => {
                let (name, x) = self.one_sample(req)?;
                let cfg = self.cluster.clone();
                let c = self.model.cluster(&x, &cfg, &name)?;
                self.dirty |= c.trained;
                let names = self.model.class_names();
                let stable = stab.update(&c.distances).map(|k| names[k].clone());
                self.logs.features(&name, &x)?;
                self.logs.distances(&name, &names, &c.distances)?;
                self.logs
                    .decision("cluster", &name, &names[c.class], c.new, c.distance)?;
                Ok(json!({
                    "class": names[c.class],
                    "new": c.new,
                    "distance": if c.distance.is_finite() { json!(c.distance) } else { Value::Null },
                    "border": if c.border.is_finite() { json!(c.border) } else { Value::Null },
                    "trained": c.trained,
                    "distances": self.named_distances(&c.distances),
                    "stable_class": stable,
                }))
            }
            "train" | "train_new" => {
                let (name, samples) = self.features(req)?;
                let new = req.mode == "train_new";
                let class =
                    match (&req.class, new) {
                        (Some(c), _) => Some(c.clone()),
                        (None, true) => None,
                        (None, false) => return Err(Error::invalid(
                            "class",
                            "missing",
                            "a class name for mode \"train\" (train_new picks the next free id)",
                        )),
                    };
                let mut k = 0;
                for (i, x) in samples.iter().enumerate() {
                    k = if new && i == 0 {
                        self.model.train_new(class.as_deref(), x, &name)?
                    } else {
                        let cname = class
                            .clone()
                            .unwrap_or_else(|| self.model.class_names()[k].clone());
                        self.model.train(&cname, x, &name)?
                    };
                    self.logs.features(&name, x)?;
                }
                self.dirty = true;
                let names = self.model.class_names();
                self.logs.decision(&req.mode, &name, &names[k], new, 0.0)?;
                Ok(
                    json!({"class": names[k], "new": new, "samples": self.model.stats().classes[k].count}),
                )
            }
            "save" => {
                if req.image.is_some() {
                    return Err(Error::invalid(
                        "image",
                        "given",
                        "no image for mode \"save\"",
                    ));
                }
                let path = self.save()?.display().to_string();
                Ok(json!({"saved": path}))
            }
            "stats" => {
                let classes: Vec<Value> = self
                    .model
                    .stats()
                    .classes
                    .iter()
                    .map(|c| json!({"name": c.name, "samples": c.count, "clustered": c.clustered}))
                    .collect();
                Ok(json!({
                    "classes": classes,
                    "samples": self.model.stats().total(),
                    "features": self.model.dim(),
                    "config": self.model.config.features.summary(),
                    "mode": self.mode.as_str(),
                    "model": self.save_path.display().to_string(),
                    "unsaved": self.dirty,
                }))
            }
            other => Err(Error::invalid("mode", other, MODES.join(" | "))),
        }
    }
}

/// Serves one stream of request lines until EOF: one response line per request, flushed at
/// once. Blank lines are skipped. Only I/O errors on the stream end it early.
pub fn serve_stream<R: BufRead, W: Write>(
    service: &Mutex<Service>,
    input: R,
    mut output: W,
) -> std::io::Result<()> {
    let mut stab = service
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .stabilizer();
    for line in input.lines() {
        let line = line?;
        if line.trim().is_empty() {
            continue;
        }
        let resp = {
            let mut s = service.lock().unwrap_or_else(|e| e.into_inner());
            s.handle_line(&line, &mut stab)
        };
        writeln!(output, "{resp}")?;
        output.flush()?;
    }
    Ok(())
}
