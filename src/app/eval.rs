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
        s.push_str(&format!(
            "{:>w$}  {:>7}  confusion (rows: true, columns: predicted)\n",
            "class", "rate"
        ));
        for (i, c) in self.classes.iter().enumerate() {
            let rate = self
                .per_class
                .get(c)
                .map_or("-".to_string(), |r| format!("{:.1}%", 100.0 * r));
            let row: Vec<String> = self.confusion[i]
                .iter()
                .map(|v| format!("{v:>4}"))
                .collect();
            s.push_str(&format!("{c:>w$}  {rate:>7}  {}\n", row.join("")));
        }
        s
    }
}
