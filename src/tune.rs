//! `vctx tune`: the configuration chosen on the user's own labelled frames (issue 34).
//!
//! A documented set of candidates (feature configurations x classifier settings, [`candidates`])
//! is scored by cross-validation that respects a stream: within each class the frames, in their
//! given (time) order, are cut into `folds` contiguous blocks, and fold f holds out block f of
//! every class, so later frames are validated against earlier ones as a robot meets them (random
//! folds would reward configurations that only match a frame's neighbours).
//!
//! Each feature configuration's vectors are extracted once and reused by every classifier
//! setting on it; each (class, block) gets its sufficient statistics once (SPEC §4.1), and a
//! fold's model is the sum of the other blocks' statistics, so a classifier candidate costs
//! only its LDA fits. `objective = "distance"` scores each held-out frame's view two
//! half-octave bands down (SPEC §9.1: the view from 2x the distance) instead of the frame itself;
//! `"both"` averages the two. Everything is deterministic.

use crate::classify::lda::{signed_power, Lda};
use crate::classify::stats::{ClassStats, Stats};
use crate::config::{
    BandNorm, ClassifierConfig, Combine, FeatureConfig, Filter, Grid, Intensity, ScaleDist,
    Shrinkage,
};
use crate::cpu::CpuExtractor;
use crate::error::{Error, Result};
use crate::image::{load_gray_with, Limits};
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// What a candidate is scored on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// The held-out frames as they are (the robot meets a context as it was taught).
    Same,
    /// The held-out frames' views from 2x the distance (two half-octave bands down).
    Distance,
    /// The mean of the two.
    Both,
}

impl Objective {
    /// The name the command line and the report use.
    pub fn as_str(self) -> &'static str {
        match self {
            Objective::Same => "same",
            Objective::Distance => "distance",
            Objective::Both => "both",
        }
    }

    /// The objective a name ([`Objective::as_str`]) names.
    pub fn parse(name: &str) -> Result<Objective> {
        [Objective::Same, Objective::Distance, Objective::Both]
            .into_iter()
            .find(|o| o.as_str() == name)
            .ok_or_else(|| Error::invalid("objective", name, "same | distance | both"))
    }
}

/// One configuration to score.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// A short name: the settings that differ from the defaults.
    pub name: String,
    /// The feature configuration.
    pub features: FeatureConfig,
    /// The classifier settings.
    pub classifier: ClassifierConfig,
}

/// The feature configurations of [`candidates`], named by how they differ from the thesis
/// preset's ([`FeatureConfig::thesis`]: 6 half-octave Laplace bands, 3x3, added).
pub fn feature_candidates() -> Vec<(String, FeatureConfig)> {
    let t = FeatureConfig::thesis;
    let concat = || FeatureConfig {
        combine: Combine::Concat,
        ..t()
    };
    vec![
        ("6 bands added (thesis)".into(), t()),
        ("6 bands concatenated".into(), concat()),
        (
            "concatenated, band_norm l2".into(),
            FeatureConfig {
                band_norm: BandNorm::L2,
                ..concat()
            },
        ),
        (
            "concatenated, intensity rms".into(),
            FeatureConfig {
                intensity: Intensity::Rms,
                ..concat()
            },
        ),
        (
            "added, band_norm l2".into(),
            FeatureConfig {
                band_norm: BandNorm::L2,
                ..t()
            },
        ),
        (
            "added, intensity rms".into(),
            FeatureConfig {
                intensity: Intensity::Rms,
                ..t()
            },
        ),
        ("1 band".into(), FeatureConfig { scales: 1, ..t() }),
        (
            "3 Gauss octaves added".into(),
            FeatureConfig {
                filter: Filter::Gauss,
                scales: 3,
                scale_dist: ScaleDist::Octave,
                ..t()
            },
        ),
        (
            "5x5, 6 bands added".into(),
            FeatureConfig {
                grid: Grid::G5x5,
                ..t()
            },
        ),
    ]
}

/// The classifier settings every feature configuration is scored with, named.
pub fn classifier_candidates() -> Vec<(String, ClassifierConfig)> {
    let d = ClassifierConfig::default;
    let mut out = Vec::new();
    for (pn, power) in [("", 1.0), ("power 0.5", 0.5)] {
        for (sn, shrinkage) in [
            ("", Shrinkage::Fixed(0.0)),
            ("shrinkage auto", Shrinkage::Auto),
        ] {
            for (kn, shifts) in [("", 0), ("scale_shifts 2", 2)] {
                let name = [pn, sn, kn]
                    .iter()
                    .filter(|s| !s.is_empty())
                    .copied()
                    .collect::<Vec<_>>()
                    .join(", ");
                out.push((
                    name,
                    ClassifierConfig {
                        power,
                        shrinkage,
                        scale_shifts: shifts,
                        ..d()
                    },
                ));
            }
        }
    }
    out
}

/// The documented candidate set: every feature configuration of [`feature_candidates`] with
/// every classifier setting of [`classifier_candidates`] (9 x 8 = 72); the default
/// configuration's is named "(default)".
pub fn candidates() -> Vec<Candidate> {
    let mut out = Vec::new();
    for (fname, features) in feature_candidates() {
        for (cname, classifier) in classifier_candidates() {
            let mut name = match cname.is_empty() {
                true => fname.clone(),
                false => format!("{fname}; {cname}"),
            };
            if features == FeatureConfig::default() && classifier == ClassifierConfig::default() {
                name.push_str(" (default)");
            }
            out.push(Candidate {
                name,
                features: features.clone(),
                classifier,
            });
        }
    }
    out
}

/// How `tune` runs.
#[derive(Clone, Debug)]
pub struct Settings {
    /// What the candidates are scored on.
    pub objective: Objective,
    /// Contiguous blocks per class (folds), 2 to 20.
    pub folds: usize,
    /// Stop scoring candidates after this long (the rest are reported as not scored); the
    /// first feature configuration's candidates are always scored, so `Duration::ZERO` scores
    /// exactly those.
    pub budget: Option<Duration>,
    /// The candidates (None: the documented set, [`candidates`]).
    pub candidates: Option<Vec<Candidate>>,
    /// Worker threads of the extraction (0: every core).
    pub threads: usize,
    /// The limits the images are read under.
    pub limits: Limits,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            objective: Objective::Same,
            folds: 5,
            budget: None,
            candidates: None,
            threads: 0,
            limits: Limits::default(),
        }
    }
}

/// One candidate's scores.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// The candidate.
    pub candidate: Candidate,
    /// Mean accuracy over the folds (None: not scored, see `note`).
    pub accuracy: Option<f64>,
    /// Standard deviation of the folds' accuracies.
    pub spread: Option<f64>,
    /// Each fold's accuracy.
    pub folds: Vec<f64>,
    /// Frames per second of the feature extraction (one thread per frame, this machine).
    pub features_per_second: Option<f64>,
    /// Why a candidate was not scored, or what limited it.
    pub note: Option<String>,
}

/// The scores of every candidate, best first.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    /// The objective.
    pub objective: Objective,
    /// Folds per class.
    pub folds: usize,
    /// Frames and classes scored.
    pub frames: usize,
    /// See [`Report::frames`].
    pub classes: usize,
    /// The candidates, the best first (unscored ones last).
    pub rows: Vec<Row>,
    /// Seconds spent.
    pub seconds: f64,
}

impl Report {
    /// The best candidate (the first row), when any was scored.
    pub fn best(&self) -> Option<&Row> {
        self.rows.first().filter(|r| r.accuracy.is_some())
    }

    /// The best configuration as TOML, with a comment table of every candidate.
    pub fn best_toml(&self) -> Result<String> {
        let best = self.best().ok_or_else(|| {
            Error::Classifier("no candidate could be scored on these frames".into())
        })?;
        #[derive(Serialize)]
        struct Best<'a> {
            features: &'a FeatureConfig,
            classifier: &'a ClassifierConfig,
        }
        let body = toml::to_string(&Best {
            features: &best.candidate.features,
            classifier: &best.candidate.classifier,
        })
        .map_err(|e| Error::Classifier(format!("cannot write the configuration: {e}")))?;
        let mut s = format!(
            "# vctx tune: {} frames of {} classes, {} contiguous blocks per class, objective {}.\n# Best: {}\n#\n",
            self.frames,
            self.classes,
            self.folds,
            self.objective.as_str(),
            best.candidate.name
        );
        for line in self.table().lines() {
            s.push_str("# ");
            s.push_str(line);
            s.push('\n');
        }
        s.push('\n');
        s.push_str(&body);
        Ok(s)
    }

    /// The table of every candidate: accuracy, its spread over the folds, features/s.
    pub fn table(&self) -> String {
        let w = self
            .rows
            .iter()
            .map(|r| r.candidate.name.len())
            .max()
            .unwrap_or(10);
        let mut s = format!(
            "{:<w$}  {:>8}  {:>7}  {:>10}\n",
            "candidate", "accuracy", "spread", "features/s"
        );
        for r in &self.rows {
            match r.accuracy {
                Some(a) => s.push_str(&format!(
                    "{:<w$}  {:>7.1}%  {:>6.1}%  {:>10.0}\n",
                    r.candidate.name,
                    100.0 * a,
                    100.0 * r.spread.unwrap_or(0.0),
                    r.features_per_second.unwrap_or(0.0)
                )),
                None => s.push_str(&format!(
                    "{:<w$}  {:>8}  {:>7}  {:>10}  {}\n",
                    r.candidate.name,
                    "-",
                    "-",
                    "-",
                    r.note.as_deref().unwrap_or("")
                )),
            }
        }
        s
    }
}

/// Per class, its frames' indices in order, cut into `folds` contiguous blocks: block b of a
/// class of n frames is frames b·n/folds .. (b+1)·n/folds (empty blocks for classes with fewer
/// frames than folds).
fn blocks(labels: &[String], folds: usize) -> (Vec<String>, Vec<Vec<Vec<usize>>>) {
    let mut names: Vec<String> = Vec::new();
    let mut by_class: Vec<Vec<usize>> = Vec::new();
    for (i, l) in labels.iter().enumerate() {
        let k = match names.iter().position(|n| n == l) {
            Some(k) => k,
            None => {
                names.push(l.clone());
                by_class.push(Vec::new());
                names.len() - 1
            }
        };
        by_class[k].push(i);
    }
    let cut = by_class
        .iter()
        .map(|idx| {
            let n = idx.len();
            (0..folds)
                .map(|b| idx[b * n / folds..(b + 1) * n / folds].to_vec())
                .collect()
        })
        .collect();
    (names, cut)
}

/// The samples of one frame under one feature configuration: its vector and (when asked) its
/// views one and two half-octaves down.
type Views = Vec<Vec<f64>>;

/// Scores every candidate on `items` (image path, label), in order (module docs).
/// `progress(done, total)` is called as candidates are scored.
pub fn run(
    items: &[(PathBuf, String)],
    settings: &Settings,
    mut progress: impl FnMut(usize, usize),
) -> Result<Report> {
    let t0 = Instant::now();
    if !(2..=20).contains(&settings.folds) {
        return Err(Error::invalid(
            "folds",
            settings.folds,
            "2 to 20 contiguous blocks per class",
        ));
    }
    let labels: Vec<String> = items.iter().map(|(_, l)| l.clone()).collect();
    let (names, cut) = blocks(&labels, settings.folds);
    if names.len() < 2 {
        return Err(Error::invalid(
            "tune labels",
            names.len(),
            "frames of at least 2 classes",
        ));
    }
    let images = items
        .iter()
        .map(|(p, _)| load_gray_with(p, &settings.limits))
        .collect::<Result<Vec<_>>>()?;
    let all = settings.candidates.clone().unwrap_or_else(candidates);
    if all.is_empty() {
        return Err(Error::invalid(
            "tune candidates",
            0,
            "at least one candidate",
        ));
    }
    // The feature configurations, in the candidates' order: each is extracted once.
    let mut feature_set: Vec<FeatureConfig> = Vec::new();
    for c in &all {
        if !feature_set.contains(&c.features) {
            feature_set.push(c.features.clone());
        }
    }
    let total = all.len();
    let mut rows: Vec<Row> = Vec::with_capacity(total);
    let mut done = 0;
    for features in feature_set {
        let group: Vec<Candidate> = all
            .iter()
            .filter(|c| c.features == features)
            .cloned()
            .collect();
        let over_budget = done > 0 && settings.budget.is_some_and(|b| t0.elapsed() >= b);
        if over_budget {
            for c in group {
                rows.push(unscored(c, "not scored: the time budget was spent"));
                done += 1;
                progress(done, total);
            }
            continue;
        }
        // The views every candidate of this configuration needs: two bands down for band
        // shifts or the distance objective.
        let needs_shifts = settings.objective != Objective::Same
            || group.iter().any(|c| c.classifier.scale_shifts > 0);
        let t = Instant::now();
        let mut views = extract(&features, &images, 0, settings.threads);
        let fps = images.len() as f64 / t.elapsed().as_secs_f64().max(1e-9);
        // Frames too small for two more bands: only what needs no shifted view is scored.
        let mut no_shifts = None;
        if needs_shifts && views.is_ok() {
            match extract(&features, &images, 2, settings.threads) {
                Ok(v) => views = Ok(v),
                Err(e) => no_shifts = Some(format!("not scored: {e}")),
            }
        }
        let views = match views {
            Ok(v) => v,
            Err(e) => {
                let why = format!("not scored: {e}");
                for c in group {
                    rows.push(unscored(c, &why));
                    done += 1;
                    progress(done, total);
                }
                continue;
            }
        };
        for c in group {
            let shifted = c.classifier.scale_shifts > 0 || settings.objective != Objective::Same;
            let row = match (&no_shifts, shifted) {
                (Some(why), true) => unscored(c, why),
                _ => score(&c, &views, &cut, &names, settings.objective, fps),
            };
            rows.push(row);
            done += 1;
            progress(done, total);
        }
    }
    // Best first: accuracy, then its spread, then speed; unscored last; ties keep the
    // candidates' order (the simpler first).
    rows.sort_by(|a, b| {
        let key = |r: &Row| {
            (
                r.accuracy.map_or(f64::NEG_INFINITY, |a| a),
                -r.spread.unwrap_or(0.0),
            )
        };
        let (ka, kb) = (key(a), key(b));
        kb.0.total_cmp(&ka.0).then(kb.1.total_cmp(&ka.1))
    });
    Ok(Report {
        objective: settings.objective,
        folds: settings.folds,
        frames: items.len(),
        classes: names.len(),
        rows,
        seconds: t0.elapsed().as_secs_f64(),
    })
}

fn unscored(candidate: Candidate, why: &str) -> Row {
    Row {
        candidate,
        accuracy: None,
        spread: None,
        folds: Vec::new(),
        features_per_second: None,
        note: Some(why.to_string()),
    }
}

/// Every frame's views under `features` (one vector, or 1 + `shifts` with band shifts).
fn extract(
    features: &FeatureConfig,
    images: &[crate::Plane],
    shifts: usize,
    threads: usize,
) -> Result<Vec<Views>> {
    let mut ex = CpuExtractor::with_threads(features, threads)?;
    images
        .iter()
        .map(|im| ex.extract_shifts(im, shifts))
        .collect()
}

/// One candidate's fold accuracies.
fn score(
    c: &Candidate,
    views: &[Views],
    cut: &[Vec<Vec<usize>>],
    names: &[String],
    objective: Objective,
    fps: f64,
) -> Row {
    let dim = views.first().map_or(0, |v| v[0].len());
    let folds = cut.first().map_or(0, Vec::len);
    let shifts = c.classifier.scale_shifts as usize;
    let p = c.classifier.power;
    // Per (class, block): the statistics of its training samples (each frame's vector and, with
    // band shifts, its shifted views), as the model would hold them (powered).
    let block_stats: Vec<Vec<ClassStats>> = cut
        .iter()
        .enumerate()
        .map(|(k, class_blocks)| {
            class_blocks
                .iter()
                .map(|idx| {
                    let mut s = Stats::new(dim);
                    let ci = s.class_or_new(&names[k], false);
                    for &i in idx {
                        for v in views[i].iter().take(shifts + 1) {
                            let x: Vec<f64> = v.iter().map(|&a| signed_power(a, p)).collect();
                            // Features are finite (the extractor checked the pixels); a failure
                            // here is a sample the statistics refuse: skip it.
                            let _ = s.train(ci, &x, "tune", 0);
                        }
                    }
                    s.classes.remove(ci)
                })
                .collect()
        })
        .collect();
    let mut accs = Vec::with_capacity(folds);
    let mut note = None;
    for f in 0..folds {
        // The fold's model: every class's blocks but f.
        let mut stats = Stats::new(dim);
        for (k, class_blocks) in block_stats.iter().enumerate() {
            let mut cls = ClassStats::empty(&names[k], dim, false);
            for (b, bs) in class_blocks.iter().enumerate() {
                if b != f {
                    cls.absorb(bs, 0);
                }
            }
            stats.classes.push(cls);
        }
        let lda = match Lda::fit(&stats, &c.classifier, 0.0) {
            Ok(l) => l,
            Err(e) => {
                note = Some(format!("fold {f}: {e}"));
                continue;
            }
        };
        let (mut right, mut tested) = (0usize, 0usize);
        for (k, class_blocks) in cut.iter().enumerate() {
            for &i in &class_blocks[f] {
                let tests: &[usize] = match objective {
                    Objective::Same => &[0],
                    Objective::Distance => &[2],
                    Objective::Both => &[0, 2],
                };
                for &t in tests {
                    let Some(x) = views[i].get(t) else { continue };
                    if let Ok(d) = lda.decide(x, c.classifier.mode, "tune") {
                        right += (lda.classes()[d.class] == k) as usize;
                    }
                    tested += 1;
                }
            }
        }
        if tested > 0 {
            accs.push(right as f64 / tested as f64);
        }
    }
    if accs.is_empty() {
        return unscored(
            c.clone(),
            &note.unwrap_or_else(|| "not scored: no fold could be fitted".into()),
        );
    }
    let mean = accs.iter().sum::<f64>() / accs.len() as f64;
    let var = accs.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / accs.len() as f64;
    Row {
        candidate: c.clone(),
        accuracy: Some(mean),
        spread: Some(var.sqrt()),
        folds: accs,
        features_per_second: Some(fps),
        note,
    }
}
