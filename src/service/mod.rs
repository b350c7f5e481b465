//! The recognition service (the thesis's `recog_module`): JSON-lines requests from a robot's
//! control software, one per frame, to classify, cluster, train and save (the protocol is in
//! [`protocol`]; the transports in [`server`]).
//!
//! A request's frame is read, decoded and its features extracted on a bounded pool of workers
//! ([`pool`]), outside the model's lock; the lock covers only the model step, so one slow
//! request delays nobody else's. A bad request changes nothing and is answered `ok: false`.
//!
//! Each stream (stdin, or one connection) has its own [`Stabilizer`] and clusterer: `classify`
//! and `cluster` feed the filter (a class founded by `cluster` enters it from the next frame
//! on, with its distance then, SPEC §6), and with `border = "novelty"` each stream has its own
//! runs of novel frames (SPEC §5.1).

pub mod input;
pub mod logs;
pub mod pool;
pub mod protocol;
pub mod server;

use crate::classify::{Clusterer, Decided, Model, Status};
use crate::config::{ClusterConfig, Config, Mode, NoveltyConfig, ServiceConfig, Stereo};
use crate::engine::Extractor;
use crate::error::{Error, Result};
use crate::stabilize::Stabilizer;
use input::{Files, OwnedFrame};
use logs::Logs;
use protocol::{FrameSpec, Request};
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// The model and what goes with it, behind the service's lock.
pub struct State {
    model: Model,
    save_path: PathBuf,
    mode: Mode,
    cluster: ClusterConfig,
    novelty: NoveltyConfig,
    logs: Logs,
    /// Trained since the last save.
    dirty: bool,
    requests: u64,
}

impl State {
    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Whether the model changed since it was last saved.
    pub fn dirty(&self) -> bool {
        self.dirty
    }

    /// Saves the model atomically to its save path.
    pub fn save(&mut self) -> Result<&Path> {
        self.model.save(&self.save_path)?;
        self.dirty = false;
        Ok(&self.save_path)
    }
}

/// One stream's own state: its stabiliser and its clusterer.
pub struct Stream {
    stab: Stabilizer,
    clusterer: Clusterer<Value>,
}

/// What a request's frame is, before the workers read it.
enum Source {
    File(String),
    Frame(FrameSpec, Option<Vec<u8>>),
}

impl Source {
    fn name(&self) -> String {
        match self {
            Source::File(p) => p.clone(),
            Source::Frame(f, _) => format!("{}x{} {} frame", f.width, f.height, f.encoding),
        }
    }
}

/// The service: shared state, workers and limits. Cheap to share between connection threads
/// (`Arc<Service>`).
pub struct Service {
    state: Mutex<State>,
    pool: pool::Pool,
    files: Files,
    limits: ServiceConfig,
    image_limits: crate::image::Limits,
    stabilize: crate::config::StabilizeConfig,
    features: crate::config::FeatureConfig,
}

impl Service {
    /// A service over `model`, saved to `save_path`, with `settings` (the operator's
    /// configuration, or the model's own for what it has none of: see the CLI) and `logs`.
    pub fn new(model: Model, save_path: PathBuf, settings: &Config, logs: Logs) -> Result<Service> {
        settings.validate()?;
        settings.stabilize.stabilizer()?;
        let limits = settings.service.clone();
        let image_limits = limits.limits(&settings.input);
        let features = model.config.features.clone();
        let pool = pool::Pool::new(&features, limits.workers as usize, 0)?;
        Ok(Service {
            state: Mutex::new(State {
                mode: model.config.classifier.mode,
                model,
                save_path,
                cluster: settings.cluster.clone(),
                novelty: settings.novelty.clone(),
                logs,
                dirty: false,
                requests: 0,
            }),
            pool,
            files: Files::new(&limits, image_limits.max_bytes)?,
            limits,
            image_limits,
            stabilize: settings.stabilize.clone(),
            features,
        })
    }

    /// The limits.
    pub fn limits(&self) -> &ServiceConfig {
        &self.limits
    }

    /// The limits images and frames are read under (the service's caps, else `[input]`'s).
    pub fn image_limits(&self) -> &crate::image::Limits {
        &self.image_limits
    }

    /// Workers and threads per worker.
    pub fn workers(&self) -> (usize, usize) {
        (self.pool.workers, self.pool.threads)
    }

    /// The state, locked (poisoning is ignored: every step leaves the model consistent).
    pub fn state(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Saves the model if it changed, waiting for the lock at most `budget` (a signal's save
    /// must end the process promptly): Ok(None) when unchanged.
    pub fn save_if_dirty(&self, budget: std::time::Duration) -> Result<Option<PathBuf>> {
        let t0 = std::time::Instant::now();
        loop {
            match self.state.try_lock() {
                Ok(mut s) => return save_dirty(&mut s),
                Err(std::sync::TryLockError::Poisoned(p)) => {
                    return save_dirty(&mut p.into_inner())
                }
                Err(std::sync::TryLockError::WouldBlock) if t0.elapsed() < budget => {
                    std::thread::sleep(std::time::Duration::from_millis(5))
                }
                Err(std::sync::TryLockError::WouldBlock) => {
                    return Err(Error::invalid(
                        "save",
                        "the model is busy",
                        format!("a model step ending within {budget:?}"),
                    ))
                }
            }
        }
    }

    /// A new stream's state.
    pub fn stream(&self) -> Stream {
        let s = self.state();
        Stream {
            stab: self.stabilize.stabilizer().unwrap_or_else(|_| {
                Stabilizer::new(crate::stabilize::DEFAULT_BETA).expect("the default beta is valid")
            }),
            clusterer: Clusterer::new(s.cluster.clone(), s.novelty.clone(), 0)
                .expect("validated when the service was built"),
        }
    }

    /// Answers one request line (never fails: errors become `ok: false` responses). `raw`
    /// holds the raw bytes that followed the line (frame, then right frame), if any.
    pub fn handle_line(&self, line: &[u8], raw: Option<Vec<u8>>, stream: &mut Stream) -> Value {
        match protocol::parse(line) {
            Ok(req) => self.handle(req, raw, stream),
            Err(b) => error_response(b.0, &b.1),
        }
    }

    /// Answers a parsed request.
    pub fn handle(&self, req: Request, raw: Option<Vec<u8>>, stream: &mut Stream) -> Value {
        let id = req.id.clone();
        match self.answer(req, raw, stream) {
            Ok(Value::Object(mut m)) => {
                let mut out = Map::new();
                out.insert("id".into(), id);
                out.insert("ok".into(), Value::Bool(true));
                out.append(&mut m);
                Value::Object(out)
            }
            Ok(other) => json!({"id": id, "ok": true, "result": other}),
            Err(e) => error_response(id, &e),
        }
    }

    /// The features of a request's frame(s), computed by a worker: one sample, or two with
    /// `stereo = "pair"`; and whether a frame was degenerate (a band without contrast, e.g. a
    /// black camera frame: answered, with `"degenerate": true`).
    fn features(
        &self,
        req: &Request,
        raw: Option<Vec<u8>>,
    ) -> Result<(String, Vec<Vec<f64>>, bool)> {
        let (mut left_raw, mut right_raw) = (None, None);
        if let Some(mut bytes) = raw {
            let n = req.frame.as_ref().and_then(|f| f.bytes).unwrap_or(0) as usize;
            right_raw = (n < bytes.len()).then(|| bytes.split_off(n));
            left_raw = req.frame.as_ref().and_then(|f| f.bytes).map(|_| bytes);
        }
        let source =
            |file: &Option<String>, frame: &Option<FrameSpec>, raw, what: &str| match (file, frame)
            {
                (Some(p), None) => Ok(Some(Source::File(p.clone()))),
                (None, Some(f)) => Ok(Some(Source::Frame(f.clone(), raw))),
                (None, None) => Ok(None),
                (Some(_), Some(_)) => Err(Error::invalid(
                    what,
                    "a path and a frame",
                    "either an image path or a frame",
                )),
            };
        let left = source(&req.image, &req.frame, left_raw, "image")?.ok_or_else(|| {
            Error::invalid(
                "image",
                "missing",
                format!("an image path or a frame for mode {:?}", req.mode),
            )
        })?;
        let right = source(&req.right, &req.right_frame, right_raw, "right")?;
        let stereo = self.features.stereo;
        match (&right, stereo) {
            (Some(r), Stereo::Mono) => {
                return Err(Error::invalid(
                    "right",
                    r.name(),
                    "no right image: the model's features are mono (stereo = \"mono\")",
                ))
            }
            (None, Stereo::Add | Stereo::Concat | Stereo::Pair) => {
                return Err(Error::invalid(
                    "right",
                    "missing",
                    format!("a right image: the model's features are stereo = \"{stereo}\""),
                ))
            }
            _ => {}
        }
        let name = left.name();
        let files = self.files.clone();
        let limits = self.image_limits;
        let shown = name.clone();
        self.pool
            .run(move |ex: &mut Extractor| {
                let l = load(&files, left, &limits)?;
                let samples = match right {
                    None => vec![extract(ex, &l, &shown)?],
                    Some(r) => {
                        let r = load(&files, r, &limits)?;
                        pair(ex, &l, &r, &shown)?
                    }
                };
                Ok((samples, ex.degenerate()))
            })
            .map(|(s, degenerate)| (name, s, degenerate))
    }

    fn answer(&self, req: Request, raw: Option<Vec<u8>>, stream: &mut Stream) -> Result<Value> {
        protocol::check_mode(&req.mode)?;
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
        if req.reject && req.mode != "classify" {
            return Err(Error::invalid(
                "reject",
                true,
                "reject with mode classify only",
            ));
        }
        match req.mode.as_str() {
            "save" | "stats" => {
                if req.image.is_some() || req.frame.is_some() {
                    return Err(Error::invalid(
                        "image",
                        "given",
                        format!("no image for mode {:?}", req.mode),
                    ));
                }
                let mut s = self.state();
                s.requests += 1;
                if req.mode == "save" {
                    let path = s.save()?.display().to_string();
                    return Ok(json!({"saved": path}));
                }
                Ok(self.stats(&s))
            }
            _ => {
                if req.mode == "train" {
                    // A mistyped class is an error before any work is done.
                    let s = self.state();
                    match &req.class {
                        None => return Err(Error::invalid(
                            "class",
                            "missing",
                            "a class name for mode \"train\" (train_new picks the next free id)",
                        )),
                        Some(c) if s.model.stats().class_index(c).is_none() => {
                            return Err(unknown_class(c, &s.model));
                        }
                        Some(_) => {}
                    }
                }
                let (name, samples, degenerate) = self.features(&req, raw)?;
                let mut s = self.state();
                s.requests += 1;
                let mut out = self.step(&mut s, &req, &name, samples, degenerate, stream)?;
                if degenerate {
                    out["degenerate"] = Value::Bool(true);
                }
                Ok(out)
            }
        }
    }

    fn stats(&self, s: &State) -> Value {
        let classes: Vec<Value> = s
            .model
            .stats()
            .classes
            .iter()
            .map(|c| json!({"name": c.name, "samples": c.count, "clustered": c.clustered}))
            .collect();
        let (workers, threads) = self.workers();
        json!({
            "classes": classes,
            "samples": s.model.stats().total(),
            "features": s.model.dim(),
            "config": s.model.config.features.summary(),
            "precision": s.model.config.features.precision.to_string(),
            "mode": s.mode.as_str(),
            "border": s.cluster.border.as_str(),
            "model": s.save_path.display().to_string(),
            "unsaved": s.dirty,
            "requests": s.requests,
            "workers": workers,
            "threads_per_worker": threads,
            "root": self.files.root().map(|r| r.display().to_string()),
            "limits": {
                "max_line_bytes": self.limits.max_line_bytes,
                "max_image_bytes": self.image_limits.max_bytes,
                "max_pixels": self.image_limits.max_pixels,
                "max_connections": self.limits.max_connections,
                "idle_timeout": self.limits.idle_timeout,
                "request_timeout": self.limits.request_timeout,
            },
        })
    }

    /// The model step of a frame request, under the lock.
    fn step(
        &self,
        s: &mut State,
        req: &Request,
        name: &str,
        samples: Vec<Vec<f64>>,
        degenerate: bool,
        stream: &mut Stream,
    ) -> Result<Value> {
        let one = |samples: &[Vec<f64>]| -> Result<Vec<f64>> {
            match samples {
                [x] => Ok(x.clone()),
                _ => Err(Error::invalid(
                    "mode",
                    &req.mode,
                    "train or train_new: with stereo = \"pair\" a frame gives two samples, which classify and cluster do not take (use stereo = \"add\" or \"concat\")",
                )),
            }
        };
        match req.mode.as_str() {
            "classify" => {
                let x = one(&samples)?;
                let mode = s.mode;
                let d = s.model.classify(&x, mode, name)?;
                let verdict = match req.reject {
                    true => {
                        let cfg = s.novelty.clone();
                        Some(s.model.novelty(&x, Some(&cfg), name)?)
                    }
                    false => None,
                };
                let names = s.model.class_names();
                let stable = stream.stab.update(&d.distances).map(|k| names[k].clone());
                let novel = verdict.is_some_and(|v| v.novel);
                let class = if novel {
                    "unknown"
                } else {
                    names[d.class].as_str()
                };
                let mut warnings = Warnings::default();
                warnings.note(s.logs.features(name, &x));
                warnings.note(s.logs.distances(name, &names, &d.distances));
                warnings.note(s.logs.decision(
                    "classify",
                    name,
                    class,
                    false,
                    d.distances[d.class],
                ));
                let mut out = json!({
                    "class": class,
                    "new": false,
                    "distance": d.distances[d.class],
                    "posterior": d.posteriors[d.class],
                    "distances": named_distances(&names, &d.distances),
                    "stable_class": stable,
                });
                if let Some(v) = verdict {
                    out["novel"] = json!(v.novel);
                    out["novelty"] = json!(v.statistic);
                    out["threshold"] = json!(v.threshold);
                }
                // Every class's posterior (SPEC §4.3), as ROS's Classification carries them.
                out["posteriors"] = named_distances(&names, &d.posteriors);
                warnings.into_answer(&mut out);
                Ok(out)
            }
            "cluster" => {
                let x = one(&samples)?;
                // A frame without contrast is answered, never trained nor part of a run.
                let decided = match degenerate {
                    true => {
                        vec![stream
                            .clusterer
                            .degenerate(&mut s.model, req.id.clone(), &x, name)?]
                    }
                    false => {
                        stream
                            .clusterer
                            .push(&mut s.model, req.id.clone(), x.clone(), name)?
                    }
                };
                let (this, earlier) = decided.split_last().expect("a decision per frame");
                s.dirty |= decided.iter().any(|d| d.trained || d.merged.is_some());
                let names = s.model.class_names();
                let stable = stream
                    .stab
                    .update(&this.distances)
                    .map(|k| names[k].clone());
                let mut warnings = Warnings::default();
                warnings.note(s.logs.features(name, &x));
                warnings.note(s.logs.distances(name, &names, &this.distances));
                let class = this.class.map(|k| names[k].clone());
                warnings.note(s.logs.decision(
                    "cluster",
                    name,
                    class.as_deref().unwrap_or(""),
                    this.new,
                    this.distance,
                ));
                let mut out = decision_json(this, &names);
                warnings.into_answer(&mut out);
                out["stable_class"] = json!(stable);
                out["pending"] = json!(stream.clusterer.pending());
                if let Some(m) = &this.merged {
                    // The stream's earlier frames of the merged class are of `into` now.
                    out["merged"] = json!({"class": m.name, "into": names[m.into]});
                }
                if !earlier.is_empty() {
                    out["resolved"] = Value::Array(
                        earlier
                            .iter()
                            .map(|d| {
                                json!({
                                    "id": d.id,
                                    "class": d.class.map(|k| names[k].clone()),
                                    "status": d.status.as_str(),
                                })
                            })
                            .collect(),
                    );
                }
                Ok(out)
            }
            _ => {
                if degenerate {
                    return Err(Error::invalid(
                        "frame",
                        "degenerate (a band without contrast, e.g. a black frame)",
                        "a frame with contrast for training: a constant frame says nothing about a class",
                    ));
                }
                let new = req.mode == "train_new";
                // A stereo pair trains two samples: both or neither (an answer of ok: false
                // means nothing changed).
                let before = (samples.len() > 1).then(|| s.model.clone());
                let mut k = 0;
                for (i, x) in samples.iter().enumerate() {
                    let trained = match (new && i == 0, &req.class) {
                        (true, c) => s.model.train_new(c.as_deref(), x, name),
                        (false, Some(c)) => s.model.train(c, x, name),
                        (false, None) => s.model.train_index(k, x, name).map(|_| k),
                    };
                    match (trained, &before) {
                        (Ok(class), _) => k = class,
                        (Err(e), Some(m)) => {
                            s.model = m.clone();
                            return Err(e);
                        }
                        (Err(e), None) => return Err(e),
                    }
                }
                s.dirty = true;
                let mut warnings = Warnings::default();
                for x in &samples {
                    warnings.note(s.logs.features(name, x));
                }
                let names = s.model.class_names();
                warnings.note(s.logs.decision(&req.mode, name, &names[k], new, 0.0));
                let mut out = json!({
                    "class": names[k],
                    "new": new,
                    "samples": s.model.stats().classes[k].count,
                });
                warnings.into_answer(&mut out);
                Ok(out)
            }
        }
    }
}

/// Failures of the logs (`[files]`) after a request's model step: the step stands (it was
/// applied), so they are warnings in the `ok: true` answer, and on stderr, not an `ok: false`
/// answer that would say nothing changed.
#[derive(Default)]
struct Warnings(Vec<String>);

impl Warnings {
    fn note(&mut self, r: Result<()>) {
        if let Err(e) = r {
            log::warn!("{e}");
            self.0.push(e.to_string());
        }
    }

    fn into_answer(self, out: &mut Value) {
        if !self.0.is_empty() {
            out["warnings"] = json!(self.0);
        }
    }
}

fn save_dirty(s: &mut State) -> Result<Option<PathBuf>> {
    if !s.dirty {
        return Ok(None);
    }
    s.save().map(|p| Some(p.to_path_buf()))
}

fn unknown_class(name: &str, model: &Model) -> Error {
    let names = model.class_names();
    Error::UnknownClass {
        name: name.to_string(),
        hint: match names.is_empty() {
            true => "the model has no classes yet: train_new creates one".into(),
            false => format!(
                "the model's classes are {}; train_new creates a new one",
                names.join(", ")
            ),
        },
    }
}

/// The pixels of a source: a file (read under the policy, decoded with the pixel cap) or a
/// frame (checked against the cap).
enum Loaded {
    Plane(crate::Plane),
    Frame(OwnedFrame),
}

fn load(files: &Files, source: Source, limits: &crate::image::Limits) -> Result<Loaded> {
    match source {
        Source::File(p) => {
            let bytes = files.read(&p)?;
            let plane =
                crate::image::decode_gray_with(&bytes, limits).map_err(|e| e.for_source(&p))?;
            Ok(Loaded::Plane(plane))
        }
        Source::Frame(spec, raw) => {
            let bytes = OwnedFrame::bytes_of(&spec, raw)?;
            Ok(Loaded::Frame(OwnedFrame::new(
                &spec,
                bytes,
                limits.max_pixels,
            )?))
        }
    }
}

fn extract(ex: &mut Extractor, im: &Loaded, name: &str) -> Result<Vec<f64>> {
    match im {
        Loaded::Plane(p) => ex.extract(p),
        Loaded::Frame(f) => ex.extract(&f.frame()?),
    }
    .map_err(|e| e.for_source(name))
}

fn pair(ex: &mut Extractor, l: &Loaded, r: &Loaded, name: &str) -> Result<Vec<Vec<f64>>> {
    let frame = |im: &Loaded| -> Result<crate::Plane> {
        Ok(match im {
            Loaded::Plane(p) => p.clone(),
            Loaded::Frame(f) => f.frame()?.to_plane(),
        })
    };
    let (l, r) = (frame(l)?, frame(r)?);
    ex.extract_pair(&l, &r).map_err(|e| e.for_source(name))
}

fn error_response(id: Value, e: &Error) -> Value {
    json!({"id": id, "ok": false, "error": e.to_string()})
}

fn named_distances(names: &[String], d: &[f64]) -> Value {
    Value::Object(
        names
            .iter()
            .zip(d)
            .filter(|(_, v)| v.is_finite())
            .map(|(n, v)| (n.clone(), json!(v)))
            .collect(),
    )
}

/// A clustering decision as the service answers it.
fn decision_json(d: &Decided<Value>, names: &[String]) -> Value {
    let finite = |v: f64| if v.is_finite() { json!(v) } else { Value::Null };
    let mut out = json!({
        "class": d.class.map(|k| names[k].clone()),
        "status": d.status.as_str(),
        "new": d.new,
        "distance": finite(d.distance),
        "trained": d.trained,
        "distances": named_distances(names, &d.distances),
    });
    if let Some(b) = d.border {
        out["border"] = finite(b);
    }
    if let Some((t, tau)) = d.novelty {
        out["novelty"] = finite(t);
        out["threshold"] = finite(tau);
    }
    if d.status == Status::Capped {
        out["capped"] = json!(true);
    }
    out
}

/// Serves one stream of request lines until its end (see [`server::serve_stream`]).
pub fn serve_stream<R: std::io::BufRead, W: std::io::Write>(
    service: &Arc<Service>,
    input: R,
    output: W,
) -> std::io::Result<()> {
    server::serve_stream(service, input, output)
}
