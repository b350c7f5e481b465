//! On-line clustering of a frame stream (SPEC §5, §5.1): [`Clusterer`] takes the frames in
//! order and decides, for each, the class it joins or founds.
//!
//! With the borders of SPEC §5 (`none`, `between`, `within`) each frame is decided at once
//! ([`Model::cluster`]). With `border = "novelty"` a class is founded only by a *persistent*
//! run: `novelty.persist` consecutive frames that fail the novelty test (SPEC §5.1,
//! [`super::novelty`]) found a class together, and are its first samples. A frame that passes
//! the test ends the run; the run's frames then stay unassigned novel frames (reported with
//! their nearest class, not trained). While a run is open its frames are [`Status::Pending`]:
//! a caller that answers each frame at once (the service) reports them pending and later
//! reports how they were resolved; the CLI writes every frame's final status.
//!
//! Frames of a stream are alike from one to the next; the novelty border uses that
//! (*continuity*, [`super::novelty::NoveltyTest::pair`]: two consecutive frames pass the test as two samples
//! of one class):
//!
//! - **hold**: a novel frame continuous with the previous frame stays in that frame's class
//!   ([`Status::Held`]) while its statistic is at most `novelty.hold` times the threshold — a
//!   context drifts as the camera moves, without becoming another — for at most
//!   `novelty.hold_frames` consecutive frames (a stretch that stays beyond its class is a new
//!   context);
//! - **merge**: a class founded within a continuous stretch of frames that then returns
//!   within an older class (passing the test against it for `persist` consecutive frames)
//!   was an unseen part of that class's context: it is merged into it (`novelty.merge`;
//!   [`Decided::merged`] says so, and [`relabel`] rewrites earlier decisions).
//!
//! A known or held frame trains its class only within `novelty.train_within` times the
//! threshold (so a held one, beyond the threshold, only if `train_within` > 1): a frame
//! trained at a class's border widens it toward whatever comes next (docs/NOVELTY.md).
//!
//! `extra` frames after each founding are trained into the new class (the thesis trained 5
//! views per new class). Reaching `max_classes` never fails: a run that would found a class
//! is assigned to the nearest class instead, not trained, flagged [`Status::Capped`].
//!
//! While the test is undefined (no class has two samples yet, e.g. an empty model) every frame
//! is novel, and the first run needs at least two frames, so the class it founds has spread.

use super::model::Model;
use crate::config::{ClusterBorder, ClusterConfig, NoveltyConfig, Update};
use crate::error::{Error, Result};

/// How a frame was decided.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Within the border (or passing the novelty test): assigned to its nearest class.
    Known,
    /// Founded a class (SPEC §5 borders), or was one of the run that founded it (novelty).
    Founded,
    /// Trained into the class just founded (`extra`).
    Extra,
    /// Novel, in a run not yet long enough (only until the run is resolved).
    Pending,
    /// Novel, in a run that ended before it was long enough: reported with its nearest class,
    /// not trained.
    Novel,
    /// Novel, but continuous with the previous frame and within `novelty.hold` times the
    /// threshold of that frame's class: kept in it (trained only within
    /// `novelty.train_within` times the threshold, so never at the default 0.5).
    Held,
    /// Founded a class (or was trained into it as `extra`) that was later merged into the
    /// class it names.
    Merged,
    /// Would have founded a class but the model has `max_classes`: assigned to the nearest
    /// class, not trained.
    Capped,
    /// A frame without contrast (a black frame, a covered lens): reported with its nearest
    /// class, never trained, and no part of a run (it neither extends nor ends one).
    Degenerate,
}

impl Status {
    /// The name the CSV and JSON write.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Known => "known",
            Status::Founded => "founded",
            Status::Extra => "extra",
            Status::Pending => "pending",
            Status::Novel => "novel",
            Status::Held => "held",
            Status::Merged => "merged",
            Status::Capped => "capped",
            Status::Degenerate => "degenerate",
        }
    }
}

/// The decision on one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Decided<Id> {
    /// The caller's id of the frame.
    pub id: Id,
    /// The class it joined or founded, or (pending, novel, capped) its nearest class; None
    /// for a pending frame of a model without classes.
    pub class: Option<usize>,
    /// How it was decided.
    pub status: Status,
    /// Whether this frame is the first of a class it founded.
    pub new: bool,
    /// Whether it was trained into its class.
    pub trained: bool,
    /// Distances to the classes that existed when it came, in the configured space
    /// (inf for classes without samples).
    pub distances: Vec<f64>,
    /// Distance to the nearest class (inf without classes).
    pub distance: f64,
    /// The border the distance was compared with (SPEC §5 borders).
    pub border: Option<f64>,
    /// The novelty statistic T² and its threshold (novelty border, while the test is defined).
    pub novelty: Option<(f64, f64)>,
    /// The merge this frame decided: earlier decisions of the merged class now name the
    /// class it was merged into ([`relabel`]).
    pub merged: Option<Merged>,
}

/// A class merged into an older one (`novelty.merge`). The merged class was the model's
/// newest; its index is free again afterwards.
#[derive(Clone, Debug, PartialEq)]
pub struct Merged {
    /// The merged class's index and name.
    pub class: usize,
    /// See [`Merged::class`].
    pub name: String,
    /// The class it was merged into.
    pub into: usize,
}

/// Rewrites an earlier decision after a merge: its class becomes the one merged into, and a
/// frame that founded the merged class or was trained into it as `extra` becomes
/// [`Status::Merged`].
pub fn relabel<Id>(d: &mut Decided<Id>, m: &Merged) {
    if d.class == Some(m.class) {
        d.class = Some(m.into);
        if matches!(d.status, Status::Founded | Status::Extra) {
            d.status = Status::Merged;
            d.new = false;
        }
    }
}

/// Stores decision `d` at its id among a caller's decisions of the stream (ids 0, 1, ...),
/// first rewriting the earlier ones ([`relabel`]) when it merged a class.
pub fn record(decided: &mut [Option<Decided<usize>>], d: Decided<usize>) {
    if let Some(m) = &d.merged {
        decided.iter_mut().flatten().for_each(|e| relabel(e, m));
    }
    let id = d.id;
    decided[id] = Some(d);
}

/// The class founded in the current continuous stretch of frames, and the older class the
/// stretch has returned within for `toward.1` consecutive frames.
#[derive(Clone, Copy, Debug)]
struct Stretch {
    class: usize,
    toward: Option<(usize, u32)>,
}

/// Clusters a stream of frames into a model (module docs).
#[derive(Clone, Debug)]
pub struct Clusterer<Id> {
    cluster: ClusterConfig,
    novelty: NoveltyConfig,
    extra: usize,
    /// The open run of novel frames: their decisions so far and samples.
    run: Vec<(Decided<Id>, Vec<f64>, String)>,
    /// The class just founded and the frames still to train into it.
    extra_left: Option<(usize, usize)>,
    /// Frames flagged capped so far.
    pub capped: usize,
    /// The previous frame's sample (novelty border: continuity is judged against it).
    last: Option<Vec<f64>>,
    /// The class the previous frame was decided into (known, held, founded or extra).
    last_class: Option<usize>,
    /// The class founded in the current continuous stretch.
    stretch: Option<Stretch>,
    /// Consecutive frames held so far (at `novelty.hold_frames`, holding stops until a frame
    /// passes the test).
    held_run: u32,
}

impl<Id: Clone> Clusterer<Id> {
    /// A clusterer under `cluster` (border, update) and `novelty` (the test and `persist`),
    /// training `extra` frames after each founding into the new class.
    pub fn new(cluster: ClusterConfig, novelty: NoveltyConfig, extra: usize) -> Result<Self> {
        novelty.validate()?;
        Ok(Clusterer {
            cluster,
            novelty,
            extra,
            run: Vec::new(),
            extra_left: None,
            capped: 0,
            last: None,
            last_class: None,
            stretch: None,
            held_run: 0,
        })
    }

    /// Frames in the open run of novel frames.
    pub fn pending(&self) -> usize {
        self.run.len()
    }

    /// Decides a degenerate frame (its extractor said a band had no contrast): its nearest
    /// class, [`Status::Degenerate`], nothing trained and the stream's state untouched (a
    /// black frame says nothing about a context, and training it would put a point far from
    /// every real frame into a class).
    pub fn degenerate(
        &mut self,
        model: &mut Model,
        id: Id,
        x: &[f64],
        source: &str,
    ) -> Result<Decided<Id>> {
        let distances = model.cluster_distances(x, source)?;
        let class = nearest(&distances);
        Ok(Decided {
            id,
            class,
            status: Status::Degenerate,
            new: false,
            trained: false,
            distance: class.map_or(f64::INFINITY, |k| distances[k]),
            distances,
            border: None,
            novelty: None,
            merged: None,
        })
    }

    /// Decides one frame: returns its decision and those of earlier frames it resolved (a
    /// novelty run founding a class or ending), in stream order, this frame's last.
    pub fn push(
        &mut self,
        model: &mut Model,
        id: Id,
        x: Vec<f64>,
        source: &str,
    ) -> Result<Vec<Decided<Id>>> {
        super::stats::check_sample(&x, model.dim(), source)?;
        if let Some((k, left)) = self.extra_left.filter(|&(_, left)| left > 0) {
            let distances = model.cluster_distances(&x, source)?;
            model.train_index(k, &x, source)?;
            self.extra_left = Some((k, left - 1));
            self.last_class = Some(k);
            self.last = Some(x);
            return Ok(vec![Decided {
                id,
                class: Some(k),
                status: Status::Extra,
                new: false,
                trained: true,
                distance: distances[k],
                distances,
                border: None,
                novelty: None,
                merged: None,
            }]);
        }
        if self.cluster.border != ClusterBorder::Novelty {
            return self.classic(model, id, &x, source).map(|d| vec![d]);
        }
        self.novel_run(model, id, x, source)
    }

    /// The SPEC §5 borders: one frame at a time.
    fn classic(
        &mut self,
        model: &mut Model,
        id: Id,
        x: &[f64],
        source: &str,
    ) -> Result<Decided<Id>> {
        let c = model.cluster(x, &self.cluster, source)?;
        if c.new {
            self.extra_left = Some((c.class, self.extra));
        }
        if c.capped {
            self.capped += 1;
        }
        Ok(Decided {
            id,
            class: Some(c.class),
            status: match (c.new, c.capped) {
                (true, _) => Status::Founded,
                (_, true) => Status::Capped,
                _ => Status::Known,
            },
            new: c.new,
            trained: c.trained,
            distances: c.distances,
            distance: c.distance,
            border: Some(c.border),
            novelty: None,
            merged: None,
        })
    }

    /// The novelty border: runs of novel frames found classes; continuity holds and merges.
    fn novel_run(
        &mut self,
        model: &mut Model,
        id: Id,
        x: Vec<f64>,
        source: &str,
    ) -> Result<Vec<Decided<Id>>> {
        let distances = model.cluster_distances(&x, source)?;
        let nearest = nearest(&distances);
        let last = self.last.replace(x.clone());
        let last_class = self.last_class.take();
        let (verdict, held, older) = match model.novelty_test(&self.novelty) {
            Ok(t) => {
                let st = t.statistics(&x);
                let v = t.verdict(&st);
                let continuous = last
                    .as_ref()
                    .is_some_and(|l| t.pair(&x, l) <= t.pair_threshold);
                if !continuous {
                    self.stretch = None;
                }
                // Hold: T²_c within hold x the threshold, c the previous frame's class.
                let hold = self.novelty.hold * t.threshold;
                // A hold lasts at most hold_frames frames: a context that stays beyond its
                // class's threshold that long is a new one, not a drift.
                let held = last_class.filter(|&c| {
                    v.novel
                        && continuous
                        && self.novelty.hold > 1.0
                        && self.held_run < self.novelty.hold_frames
                        && st.iter().any(|&(k, s)| k == c && s <= hold)
                });
                if held.is_some() {
                    self.held_run += 1;
                } else if !v.novel {
                    self.held_run = 0;
                }
                let older = self
                    .stretch
                    .and_then(|s| older_class(&st, t.threshold, s.class));
                (Some(v), held, older)
            }
            // No class with spread yet: every frame is novel.
            Err(Error::Classifier(_)) | Err(Error::NonFinite { .. }) => {
                self.stretch = None;
                (None, None, None)
            }
            Err(e) => return Err(e),
        };
        let distance = nearest.map_or(f64::INFINITY, |k| distances[k]);
        let novelty = verdict.map(|v| (v.statistic, v.threshold));
        let decided = |class, status| Decided {
            id: id.clone(),
            class,
            status,
            new: false,
            trained: false,
            distances: distances.clone(),
            distance,
            border: None,
            novelty,
            merged: None,
        };
        // A held frame stays in its class; a known one joins the configured mode's nearest
        // class (the test's when that space is undefined).
        let decided_now = match (held, verdict.filter(|v| !v.novel)) {
            (Some(c), _) => Some((c, Status::Held)),
            (None, Some(v)) => Some((nearest.unwrap_or(v.nearest), Status::Known)),
            (None, None) => None,
        };
        if let Some((k, status)) = decided_now {
            // Known (or held): the open run ends, its frames stay novel.
            let mut out = self.end_run();
            // Only a frame well inside the threshold trains its class: one trained at the
            // border widens the class toward whatever comes next (docs/NOVELTY.md).
            let inside =
                verdict.is_none_or(|v| v.statistic <= self.novelty.train_within * v.threshold);
            let trained = inside
                && match self.cluster.update {
                    Update::All => true,
                    Update::New => model.stats().classes[k].clustered,
                };
            if trained {
                model.train_index(k, &x, source)?;
            }
            let mut d = decided(Some(k), status);
            d.trained = trained;
            // A held frame is no return within an older class.
            let older = older.filter(|_| status == Status::Known);
            d.merged = self.merge_toward(model, older)?;
            let k = match &d.merged {
                Some(m) if m.class == k => m.into,
                _ => k,
            };
            d.class = Some(k);
            self.last_class = Some(k);
            out.push(d);
            return Ok(out);
        }
        if let Some(s) = self.stretch.as_mut() {
            s.toward = None;
        }
        self.run
            .push((decided(nearest, Status::Pending), x, source.to_string()));
        let need = match verdict {
            Some(_) => self.novelty.persist as usize,
            None => (self.novelty.persist as usize).max(2),
        };
        if self.run.len() < need {
            let last = self.run.last().expect("just pushed");
            return Ok(vec![last.0.clone()]);
        }
        self.found(model)
    }

    /// A known frame of the stretch that founded a class passes the test against the older
    /// class `older` (if any): `persist` such frames in a row merge the founded class into it.
    fn merge_toward(&mut self, model: &mut Model, older: Option<usize>) -> Result<Option<Merged>> {
        let Some(stretch) = self.stretch.as_mut() else {
            return Ok(None);
        };
        // Only the newest class merges: no other class's index moves.
        let newest = model.stats().classes.len() - 1;
        let Some(j) = older.filter(|_| self.novelty.merge && stretch.class == newest) else {
            stretch.toward = None;
            return Ok(None);
        };
        let n = match stretch.toward {
            Some((k, n)) if k == j => n + 1,
            _ => 1,
        };
        stretch.toward = Some((j, n));
        if n < self.novelty.persist {
            return Ok(None);
        }
        let class = stretch.class;
        let name = model.class_names()[class].clone();
        model.merge_newest_into(j)?;
        self.stretch = None;
        if self.extra_left.is_some_and(|(k, _)| k == class) {
            self.extra_left = None;
        }
        Ok(Some(Merged {
            class,
            name,
            into: j,
        }))
    }

    /// The open run founds a class (or, at `max_classes`, is capped).
    fn found(&mut self, model: &mut Model) -> Result<Vec<Decided<Id>>> {
        let run = std::mem::take(&mut self.run);
        let full = model.stats().classes.len() >= model.config.classifier.max_classes as usize;
        let mut out = Vec::with_capacity(run.len());
        if full {
            for (mut d, _, _) in run {
                d.status = Status::Capped;
                self.capped += 1;
                out.push(d);
            }
            return Ok(out);
        }
        let mut class = None;
        for (i, (mut d, x, source)) in run.into_iter().enumerate() {
            let k = match class {
                None => model.train_new(None, &x, &source)?,
                Some(k) => {
                    model.train_index(k, &x, &source)?;
                    k
                }
            };
            class = Some(k);
            d.class = Some(k);
            d.status = Status::Founded;
            d.new = i == 0;
            d.trained = true;
            out.push(d);
        }
        if let Some(k) = class {
            self.extra_left = Some((k, self.extra));
            self.last_class = Some(k);
            self.held_run = 0;
            self.stretch = Some(Stretch {
                class: k,
                toward: None,
            });
        }
        Ok(out)
    }

    /// Ends the open run: its frames are novel, not trained.
    fn end_run(&mut self) -> Vec<Decided<Id>> {
        std::mem::take(&mut self.run)
            .into_iter()
            .map(|(mut d, _, _)| {
                d.status = Status::Novel;
                d
            })
            .collect()
    }

    /// The end of the stream: an open run's frames are novel.
    pub fn finish(&mut self) -> Vec<Decided<Id>> {
        self.end_run()
    }
}

/// The class other than `founded` whose test a sample with `statistics` passes (T²_k ≤
/// `threshold`) with the smallest statistic.
fn older_class(statistics: &[(usize, f64)], threshold: f64, founded: usize) -> Option<usize> {
    statistics
        .iter()
        .filter(|&&(k, s)| k != founded && s <= threshold)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|&(k, _)| k)
}

/// The nearest class with a finite distance.
fn nearest(d: &[f64]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (i, &v) in d.iter().enumerate() {
        if v.is_finite() && best.is_none_or(|b| v < d[b]) {
            best = Some(i);
        }
    }
    best
}
