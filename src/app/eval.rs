//! Recognition rates: accuracy, per-class rates and the confusion matrix (thesis table 5.4).

use crate::classify::Model;
use crate::config::Mode;
use crate::error::Result;
use serde::Serialize;
use std::collections::BTreeMap;

/// The result of classifying a labelled test set.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// Fraction of the test samples classified as their label.
    pub accuracy: f64,
    /// Per label: the fraction of its samples classified as it.
    pub per_class: BTreeMap<String, f64>,
    /// `confusion[true][predicted]`, over `classes` (the model's classes, then unknown test labels).
    pub confusion: Vec<Vec<u64>>,
    /// The class names of the confusion matrix.
    pub classes: Vec<String>,
    /// The classification mode.
    pub mode: Mode,
}

/// Classifies every sample and tallies the results.
pub fn evaluate(
    model: &mut Model,
    samples: &[(String, Vec<f64>)],
    labels: &[String],
    mode: Mode,
) -> Result<EvalReport> {
    let mut classes = model.class_names();
    for l in labels {
        if !classes.contains(l) {
            classes.push(l.clone());
        }
    }
    let n = classes.len();
    let mut confusion = vec![vec![0u64; n]; n];
    let mut correct = 0u64;
    for ((name, x), label) in samples.iter().zip(labels) {
        let d = model.classify(x, mode, name)?;
        let t = classes
            .iter()
            .position(|c| c == label)
            .expect("label listed");
        confusion[t][d.class] += 1;
        if d.class == t {
            correct += 1;
        }
    }
    let mut per_class = BTreeMap::new();
    for (i, c) in classes.iter().enumerate() {
        let total: u64 = confusion[i].iter().sum();
        if total > 0 {
            per_class.insert(c.clone(), confusion[i][i] as f64 / total as f64);
        }
    }
    Ok(EvalReport {
        accuracy: correct as f64 / samples.len().max(1) as f64,
        per_class,
        confusion,
        classes,
        mode,
    })
}

impl EvalReport {
    /// A plain-text table: accuracy, per-class rates and the confusion matrix.
    pub fn table(&self) -> String {
        let mut s = format!(
            "mode {}: accuracy {:.2}%\n",
            self.mode,
            100.0 * self.accuracy
        );
        let w = self
            .classes
            .iter()
            .map(|c| c.len())
            .max()
            .unwrap_or(4)
            .max(6);
        // One column per predicted class, headed by its name, as wide as the widest name.
        let cw = self
            .classes
            .iter()
            .map(|c| c.len())
            .chain(self.confusion.iter().flatten().map(|v| v.to_string().len()))
            .max()
            .unwrap_or(1)
            + 1;
        s.push_str(&format!(
            "confusion: rows are the true class, columns the predicted class\n{:>w$}  {:>7}  ",
            "class", "rate"
        ));
        for c in &self.classes {
            s.push_str(&format!("{c:>cw$}"));
        }
        s.push('\n');
        for (i, c) in self.classes.iter().enumerate() {
            let rate = self
                .per_class
                .get(c)
                .map_or("-".to_string(), |r| format!("{:.1}%", 100.0 * r));
            let row: String = self.confusion[i]
                .iter()
                .map(|v| format!("{v:>cw$}"))
                .collect();
            s.push_str(&format!("{c:>w$}  {rate:>7}  {row}\n"));
        }
        s
    }
}

/// How the novelty test (SPEC §5.1) fares on a labelled test set: samples whose label the
/// model has should be accepted, samples of labels it lacks rejected.
#[derive(Clone, Debug, Serialize)]
pub struct RejectionReport {
    /// The false-alarm rate the test was calibrated for.
    pub false_alarm: f64,
    /// Fraction of the samples of known labels accepted.
    pub accepted_known: f64,
    /// Fraction of the samples of unknown labels rejected (null when there are none).
    pub rejected_unknown: Option<f64>,
    /// Samples of known and of unknown labels.
    pub known: usize,
    /// See [`RejectionReport::known`].
    pub unknown: usize,
    /// Accuracy over all samples when rejected ones count as `unknown` (correct for samples
    /// of unknown labels).
    pub open_set_accuracy: f64,
}

/// Runs the novelty test under `cfg` on every sample (module docs of [`RejectionReport`]).
pub fn rejection(
    model: &mut Model,
    samples: &[(String, Vec<f64>)],
    labels: &[String],
    cfg: &crate::config::NoveltyConfig,
) -> Result<RejectionReport> {
    let names = model.class_names();
    let (mut known, mut unknown, mut acc_known, mut rej_unknown, mut correct) = (0, 0, 0, 0, 0);
    for ((name, x), label) in samples.iter().zip(labels) {
        let v = model.novelty(x, Some(cfg), name)?;
        let d = model.classify(x, model.config.classifier.mode, name)?;
        if names.contains(label) {
            known += 1;
            acc_known += (!v.novel) as usize;
            correct += (!v.novel && names[d.class] == *label) as usize;
        } else {
            unknown += 1;
            rej_unknown += v.novel as usize;
            correct += v.novel as usize;
        }
    }
    Ok(RejectionReport {
        false_alarm: cfg.false_alarm,
        accepted_known: acc_known as f64 / known.max(1) as f64,
        rejected_unknown: (unknown > 0).then(|| rej_unknown as f64 / unknown as f64),
        known,
        unknown,
        open_set_accuracy: correct as f64 / samples.len().max(1) as f64,
    })
}

impl RejectionReport {
    /// A plain-text summary.
    pub fn table(&self) -> String {
        format!(
            "novelty test (false_alarm {}): known labels accepted {:.1}% of {}, unknown labels rejected {} of {}, open-set accuracy {:.2}%\n",
            self.false_alarm,
            100.0 * self.accepted_known,
            self.known,
            self.rejected_unknown
                .map_or("-".to_string(), |r| format!("{:.1}%", 100.0 * r)),
            self.unknown,
            100.0 * self.open_set_accuracy
        )
    }
}
