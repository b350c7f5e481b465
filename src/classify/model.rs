//! Model files (SPEC §4.4): format version, the full configuration, class names and training
//! statistics, checksummed, written atomically (temporary file, then rename).
//!
//! Layout: magic `VCTXMDL\0`, u32 version, u64 header length, header (JSON: configuration,
//! dimension, class names and counts), u64 data length, data (little-endian f64, bit-exact: per
//! class its shift, sum and packed scatter; a class without samples has a zero shift), u64
//! FNV-1a checksum of everything before. Versions 1 and 2 stored one shift for all classes,
//! before the classes; they are read into the same per-class form.

use super::lda::{Decision, Lda};
use super::novelty::{Novelty, NoveltyTest};
use super::stats::{packed_index, ClassStats, Stats};
use crate::config::{Config, Mode, NoveltyConfig};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

const MAGIC: &[u8; 8] = b"VCTXMDL\0";
/// Model format version. Version 3 stores a shift per class; version 2 decides the
/// whitening rank on the correlation scale (`classifier.epsilon` is a multiple of numpy's
/// tolerance); version 1 files are read with the default tolerance.
pub const VERSION: u32 = 3;
/// Longest class name accepted, in bytes.
pub const MAX_NAME_BYTES: usize = 256;

#[derive(Serialize, Deserialize)]
struct Header {
    config: Config,
    dim: usize,
    /// Versions 1 and 2: whether the model's one shift is stored (absent from version 3).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    has_shift: Option<bool>,
    classes: Vec<ClassStats>,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A classifier: its configuration, training statistics and the lazily derived transform.
#[derive(Clone, Debug)]
pub struct Model {
    /// The configuration the model was made with (its features are fixed).
    pub config: Config,
    pub(super) stats: Stats,
    /// Recomputed only after training changed the statistics (the thesis's MODIFIED flag).
    pub(super) lda: Option<Lda>,
    /// The novelty test, and the settings it was derived with (recomputed likewise).
    pub(super) novelty: Option<(NoveltyConfig, NoveltyTest)>,
    /// The last held-out calibration: its settings, test, and the samples and classes it saw.
    pub(super) calibrated: Option<(NoveltyConfig, NoveltyTest, u64, usize)>,
}

/// A held-out calibration (SPEC §5.1) is redone when the model has grown by this many samples
/// or by a tenth, whichever is more, since the last one, or when its classes changed; in
/// between a stream's test is refitted (one fit) with the last threshold.
pub const RECALIBRATE_SAMPLES: u64 = 32;

impl Model {
    /// An empty model for a configuration.
    pub fn new(config: Config) -> Model {
        let dim = crate::spec::descriptor_len(&config.features);
        Model {
            config,
            stats: Stats::new(dim),
            lda: None,
            novelty: None,
            calibrated: None,
        }
    }

    /// Feature dimension.
    pub fn dim(&self) -> usize {
        self.stats.dim()
    }

    /// The training statistics.
    pub fn stats(&self) -> &Stats {
        &self.stats
    }

    /// Class names in model order.
    pub fn class_names(&self) -> Vec<String> {
        self.stats.classes.iter().map(|c| c.name.clone()).collect()
    }

    /// Trains one sample into class `name` (created if new).
    pub fn train(&mut self, name: &str, x: &[f64], source: &str) -> Result<usize> {
        self.train_as(name, x, source, false)
    }

    /// Trains one sample; `clustered` marks a class created by on-line clustering.
    pub fn train_as(
        &mut self,
        name: &str,
        x: &[f64],
        source: &str,
        clustered: bool,
    ) -> Result<usize> {
        super::stats::check_sample(x, self.stats.dim(), source)?;
        let max = self.config.classifier.max_classes as usize;
        if self.stats.class_index(name).is_none() {
            check_name(name)?;
        }
        if self.stats.class_index(name).is_none() && self.stats.classes.len() >= max {
            return Err(Error::Classifier(format!(
                "cannot add class {name:?}: the model already has max_classes = {max} classes"
            )));
        }
        let existed = self.stats.class_index(name).is_some();
        let k = self.stats.class_or_new(name, clustered);
        let x = self.prepared(x).into_owned();
        if let Err(e) = self.train_into(k, &x, source) {
            if !existed {
                self.stats.classes.pop();
            }
            return Err(e);
        }
        Ok(k)
    }

    /// Trains a prepared sample into class `k`, and checks the class's statistics as a model
    /// file's loader would: an update that would leave statistics the loader refuses (a
    /// sample so large that its scatter overflows, or whose rounding breaks positive
    /// semi-definiteness) is undone and an error: the model stays as it was, and every save
    /// stays loadable.
    pub(super) fn train_into(&mut self, k: usize, x: &[f64], source: &str) -> Result<()> {
        let before = self.stats.classes[k].clone();
        let retain = self.config.novelty.retain as usize;
        self.stats.train(k, x, source, retain)?;
        if let Err(why) = check_class(self.stats.dim(), &self.stats.classes[k]) {
            self.stats.classes[k] = before;
            return Err(Error::NonFinite {
                source_name: source.to_string(),
                message: format!(
                    "training it would leave {why}: the sample is refused and the model unchanged"
                ),
            });
        }
        self.changed();
        Ok(())
    }

    /// Runs `update` on the statistics; if they then fail the loader's checks, they are put
    /// back as they were and the error says why.
    fn update_checked(&mut self, update: impl FnOnce(&mut Stats) -> Result<()>) -> Result<()> {
        let before = self.stats.clone();
        let result = update(&mut self.stats).and_then(|()| {
            validate(&self.stats, self.config.classifier.max_classes)
                .map_err(|why| Error::Classifier(format!("the result would not load ({why})")))
        });
        if result.is_err() {
            self.stats = before;
        }
        self.changed();
        result
    }

    /// A sample as the statistics hold it: the configured signed power of each feature.
    pub(super) fn prepared<'a>(&self, x: &'a [f64]) -> std::borrow::Cow<'a, [f64]> {
        let p = self.config.classifier.power;
        match p == 1.0 {
            true => std::borrow::Cow::Borrowed(x),
            false => x.iter().map(|&v| super::lda::signed_power(v, p)).collect(),
        }
    }

    /// Trains the samples of one image into class `name` (created if new): one sample, or the
    /// k + 1 of band-shift training (SPEC §9.1). Returns the class index.
    pub fn train_samples(
        &mut self,
        name: &str,
        samples: &[Vec<f64>],
        source: &str,
    ) -> Result<usize> {
        let mut k = 0;
        for (i, x) in samples.iter().enumerate() {
            let src = match i {
                0 => source.to_string(),
                _ => format!("{source} (band shift {i})"),
            };
            k = self.train(name, x, &src)?;
        }
        Ok(k)
    }

    /// Adds another model's statistics; their feature configurations must be equal.
    pub fn merge(&mut self, other: &Model) -> Result<()> {
        if other.config.classifier.power != self.config.classifier.power {
            return Err(Error::Classifier(format!(
                "cannot merge models trained with different classifier.power ({} vs {}): their statistics are of different features",
                self.config.classifier.power, other.config.classifier.power
            )));
        }
        if other.config.features != self.config.features {
            return Err(Error::Classifier(format!(
                "cannot merge models with different feature configurations ({} vs {})",
                self.config.features.summary(),
                other.config.features.summary()
            )));
        }
        let retain = self.config.novelty.retain as usize;
        self.update_checked(|stats| stats.merge(&other.stats, retain))
    }

    /// Merges the newest class into the older class `into` (on-line clustering found them
    /// one context, `novelty.merge`): its samples join `into`'s, and it is removed.
    pub fn merge_newest_into(&mut self, into: usize) -> Result<()> {
        let n = self.stats.classes.len();
        if into + 1 >= n {
            return Err(Error::Classifier(format!(
                "cannot merge the newest class into class {into}: not an older class of the {n}"
            )));
        }
        let retain = self.config.novelty.retain as usize;
        self.update_checked(|stats| {
            if let Some(c) = stats.classes.pop() {
                stats.classes[into].absorb(&c, retain);
            }
            Ok(())
        })
    }

    /// Forgets what was derived from the statistics (they changed).
    pub(super) fn changed(&mut self) {
        self.lda = None;
        self.novelty = None;
    }

    /// The novelty test under `cfg` (derived now if training changed the statistics or the
    /// settings differ from the last call's).
    pub fn novelty_test(&mut self, cfg: &NoveltyConfig) -> Result<&NoveltyTest> {
        if self.novelty.as_ref().is_none_or(|(c, _)| c != cfg) {
            let total = self.stats.total();
            let classes = self.stats.classes.iter().filter(|c| c.count > 0).count();
            // The last held-out calibration serves while the model has not grown much.
            let reuse = self.calibrated.as_ref().filter(|(c, _, at, m)| {
                c == cfg
                    && *m == classes
                    && total >= *at
                    && total - at < RECALIBRATE_SAMPLES.max(at / 10)
            });
            let t = match reuse {
                Some((_, prev, _, _)) => NoveltyTest::refit_keeping_threshold(
                    &self.stats,
                    &self.config.classifier,
                    cfg,
                    prev,
                )?,
                None => {
                    let t = NoveltyTest::fit(&self.stats, &self.config.classifier, cfg)?;
                    self.calibrated = Some((cfg.clone(), t.clone(), total, classes));
                    t
                }
            };
            self.novelty = Some((cfg.clone(), t));
        }
        Ok(&self.novelty.as_ref().expect("just derived").1)
    }

    /// The novelty test's verdict on a sample (SPEC §5.1) under the model's `[novelty]`
    /// settings, or `cfg` when given. `nearest` indexes `class_names()`.
    pub fn novelty(
        &mut self,
        x: &[f64],
        cfg: Option<&NoveltyConfig>,
        source: &str,
    ) -> Result<Novelty> {
        super::stats::check_sample(x, self.stats.dim(), source)?;
        let cfg = cfg.cloned().unwrap_or_else(|| self.config.novelty.clone());
        Ok(self.novelty_test(&cfg)?.test(x))
    }

    /// The derived transform (computed now if training changed the statistics).
    pub fn lda(&mut self) -> Result<&Lda> {
        if self.lda.is_none() {
            self.lda = Some(Lda::fit(&self.stats, &self.config.classifier, 0.0)?);
        }
        Ok(self.lda.as_ref().expect("just computed"))
    }

    /// Classifies a feature vector under `mode`; the returned class indexes `class_names()`.
    pub fn classify(&mut self, x: &[f64], mode: Mode, source: &str) -> Result<Decision> {
        let n = self.stats.classes.len();
        let lda = self.lda()?;
        let mut d = lda.decide(x, mode, source)?;
        // Map transform-local indices back to model class indices (classes without samples
        // have no distance: they are absent from the decision).
        if lda.classes().len() != n {
            d = Decision {
                class: lda.classes()[d.class],
                distances: lda.by_model_class(&d.distances, n, f64::INFINITY),
                posteriors: lda.by_model_class(&d.posteriors, n, 0.0),
            };
        }
        Ok(d)
    }

    /// Serialises the model to bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut config = self.config.clone();
        // File paths, input limits and service settings are never stored in a model (see
        // `from_bytes`).
        config.files = Default::default();
        config.input = Default::default();
        config.service = Default::default();
        let d = self.stats.dim();
        let header = Header {
            config,
            dim: d,
            has_shift: None,
            classes: self.stats.classes.clone(),
        };
        let hjson = serde_json::to_vec(&header).expect("header serialises");
        let mut data = Vec::new();
        let zero = vec![0.0; d];
        for c in &self.stats.classes {
            let shift = match c.count {
                0 => &zero,
                _ => &c.shift,
            };
            let kept = &c.retained.vectors;
            for v in shift.iter().chain(&c.sum).chain(&c.scatter).chain(kept) {
                data.extend_from_slice(&v.to_le_bytes());
            }
        }
        let mut out = Vec::with_capacity(hjson.len() + data.len() + 40);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(hjson.len() as u64).to_le_bytes());
        out.extend_from_slice(&hjson);
        out.extend_from_slice(&(data.len() as u64).to_le_bytes());
        out.extend_from_slice(&data);
        let sum = fnv1a(&out);
        out.extend_from_slice(&sum.to_le_bytes());
        out
    }

    /// Parses a model from bytes; `path` names it in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Model> {
        let bad = |message: String| Error::Model {
            path: path.to_path_buf(),
            message,
        };
        if bytes.len() < 8 + 4 + 8 || &bytes[..8] != MAGIC {
            return Err(bad("not a vctx model file (bad magic)".into()));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if !(1..=VERSION).contains(&version) {
            return Err(bad(format!(
                "model format version {version}; this vctx reads versions 1 to {VERSION}"
            )));
        }
        let u64_at = |o: usize| -> Result<u64> {
            // Checked: a crafted length can put `o` within 8 of usize::MAX.
            o.checked_add(8)
                .and_then(|e| bytes.get(o..e))
                .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
                .ok_or_else(|| bad(format!("truncated: {} bytes", bytes.len())))
        };
        let hlen = u64_at(12)? as usize;
        let hstart = 20usize;
        let dlen_at = hstart
            .checked_add(hlen)
            .ok_or_else(|| bad("corrupt header length".into()))?;
        let dlen = u64_at(dlen_at)? as usize;
        let dstart = dlen_at + 8;
        let end = dstart
            .checked_add(dlen)
            .ok_or_else(|| bad("corrupt data length".into()))?;
        let stored = u64_at(end)?;
        if bytes.len() != end + 8 {
            return Err(bad(format!(
                "truncated or padded: {} bytes, expected {}",
                bytes.len(),
                end + 8
            )));
        }
        if fnv1a(&bytes[..end]) != stored {
            return Err(bad("checksum mismatch: the file is corrupted".into()));
        }
        let mut header: serde_json::Value = serde_json::from_slice(&bytes[hstart..dlen_at])
            .map_err(|e| bad(format!("corrupt header: {e}")))?;
        // A key a model file lacks was written before the key existed: it takes the value
        // that behaved as then, the thesis preset's (the defaults up to version 0.4).
        if let Some(cfg) = header.get_mut("config") {
            let mut base = serde_json::to_value(Config::thesis()).expect("a Config serialises");
            overlay_json(&mut base, std::mem::take(cfg));
            *cfg = base;
        }
        let mut header: Header =
            serde_json::from_value(header).map_err(|e| bad(format!("corrupt header: {e}")))?;
        if version == 1 {
            // Version 1's epsilon was relative to the largest raw eigenvalue.
            header.config.classifier.epsilon = crate::config::ClassifierConfig::default().epsilon;
        }
        // Paths, input limits and service settings are only taken from the operator, never
        // from a model.
        if header.config.files != Default::default()
            || header.config.service != Default::default()
            || header.config.input != Default::default()
        {
            log::info!(
                "{}: ignoring the [files] / [input] / [service] settings stored in the model",
                path.display()
            );
        }
        header.config.files = Default::default();
        header.config.input = Default::default();
        header.config.service = Default::default();
        header
            .config
            .validate()
            .map_err(|e| bad(format!("bad configuration: {e}")))?;
        let d = header.dim;
        if d != crate::spec::descriptor_len(&header.config.features) {
            return Err(bad(
                "dimension does not match the feature configuration".into()
            ));
        }
        let packed = d * (d + 1) / 2;
        // Version 3: per class a shift, the sums and the kept vectors; 1 and 2: one shift
        // (when set) before the classes, no vectors.
        let (global, per) = match version {
            3 => (0, 2 * d + packed),
            _ => (
                if header.has_shift.unwrap_or(false) {
                    d
                } else {
                    0
                },
                d + packed,
            ),
        };
        let cap = header.config.novelty.retain as u64;
        let mut kept_values: u64 = 0;
        for c in &header.classes {
            let r = &c.retained;
            if version < 3 && r != &Default::default() {
                return Err(bad("kept vectors in a model of format 1 or 2".into()));
            }
            if r.kept > cap.max(1) || r.stride > (1 << 62) {
                return Err(bad(format!(
                    "class {:?} keeps {} vectors (stride {}), beyond novelty.retain = {cap}",
                    c.name.chars().take(40).collect::<String>(),
                    r.kept,
                    r.stride
                )));
            }
            kept_values += r.kept * d as u64;
        }
        let expected = (global as u64 + header.classes.len() as u64 * per as u64)
            .checked_add(kept_values)
            .and_then(|v| v.checked_mul(8));
        let classes_need_shift = version < 3 && !header.classes.is_empty();
        if expected != Some(dlen as u64) || (classes_need_shift && global == 0) {
            return Err(bad("data length does not match the classes".into()));
        }
        let mut vals = bytes[dstart..end]
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")));
        let mut stats = Stats::new(d);
        let shared: Vec<f64> = vals.by_ref().take(global).collect();
        for mut c in header.classes {
            c.shift = match version {
                3 => vals.by_ref().take(d).collect(),
                _ => shared.clone(),
            };
            c.sum = vals.by_ref().take(d).collect();
            c.scatter = vals.by_ref().take(packed).collect();
            c.retained.vectors = vals.by_ref().take(c.retained.kept as usize * d).collect();
            if c.count == 0 {
                if c.shift.iter().any(|&v| v != 0.0) {
                    return Err(bad(format!(
                        "class {:?} has no samples but a shift",
                        c.name.chars().take(40).collect::<String>()
                    )));
                }
                c.shift.clear();
            }
            stats.classes.push(c);
        }
        validate(&stats, header.config.classifier.max_classes).map_err(bad)?;
        Ok(Model {
            config: header.config,
            stats,
            lda: None,
            novelty: None,
            calibrated: None,
        })
    }

    /// Reads a model file.
    pub fn load(path: &Path) -> Result<Model> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Model::from_bytes(&bytes, path)
    }

    /// Writes the model atomically (see [`crate::persist::write_atomic`]): a failed save
    /// leaves any previous file untouched. The bytes are read back as `load` would before
    /// anything is written: a file that would not load is never written.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes();
        Model::from_bytes(&bytes, path).map_err(|e| match e {
            Error::Model { path, message } => Error::Model {
                path,
                message: format!("not saved, the previous file is kept: {message}"),
            },
            other => other,
        })?;
        crate::persist::write_atomic(path, &bytes)
    }
}

/// A new class's name: 1 to [`MAX_NAME_BYTES`] bytes, no control characters.
pub fn check_name(name: &str) -> Result<()> {
    if name.is_empty() || name.len() > MAX_NAME_BYTES || name.chars().any(char::is_control) {
        let shown: String = name.chars().take(40).collect();
        return Err(Error::invalid(
            "class name",
            format!("{shown:?} ({} bytes)", name.len()),
            format!("1 to {MAX_NAME_BYTES} bytes without control characters"),
        ));
    }
    Ok(())
}

/// What a model file's statistics must satisfy beyond its checksum (a file whose checksum was
/// recomputed after an edit is still refused): unique non-empty names of bounded length without
/// control characters, at most `max_classes` classes, counts that add up without overflow,
/// finite values, empty classes with zero sums, and per class a centred scatter
/// R_k − s_k s_kᵀ / N_k that is positive semi-definite within rounding (checked on its diagonal
/// and 2x2 minors: |S_ij| ≤ sqrt(S_ii S_jj)).
fn validate(stats: &Stats, max_classes: u32) -> std::result::Result<(), String> {
    let d = stats.dim();
    if stats.classes.len() > max_classes as usize {
        return Err(format!(
            "{} classes, more than its max_classes = {max_classes}",
            stats.classes.len()
        ));
    }
    let mut seen = std::collections::HashSet::new();
    let mut total: u64 = 0;
    for (k, c) in stats.classes.iter().enumerate() {
        let shown: String = c.name.chars().take(40).collect();
        if c.name.is_empty() || c.name.len() > MAX_NAME_BYTES {
            return Err(format!(
                "class {k} has a name of {} bytes (accepted: 1 to {MAX_NAME_BYTES})",
                c.name.len()
            ));
        }
        if c.name.chars().any(char::is_control) {
            return Err(format!(
                "class {k} ({shown:?}) has control characters in its name"
            ));
        }
        if !seen.insert(c.name.as_str()) {
            return Err(format!("class name {shown:?} appears twice"));
        }
        total = total
            .checked_add(c.count)
            .ok_or_else(|| format!("the class counts overflow (class {shown:?})"))?;
        check_class(d, c)?;
    }
    Ok(())
}

/// One class's statistics, as [`validate`] checks them: finite, zero without samples, and a
/// centred scatter that is positive semi-definite within rounding.
fn check_class(d: usize, c: &ClassStats) -> std::result::Result<(), String> {
    let shown: String = c.name.chars().take(40).collect();
    if let Some(i) = c.shift.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "class {shown:?}: shift value {i} is {}",
            c.shift[i]
        ));
    }
    if let Some(i) = c.sum.iter().chain(&c.scatter).position(|v| !v.is_finite()) {
        return Err(format!("class {shown:?}: statistic {i} is not finite"));
    }
    let kept = &c.retained.vectors;
    if kept.len() != c.retained.kept as usize * d || c.retained.kept > c.count {
        return Err(format!(
            "class {shown:?}: {} kept vectors of {} samples",
            c.retained.kept, c.count
        ));
    }
    if let Some(i) = kept
        .iter()
        .position(|v| !(v.is_finite() && v.abs() <= super::stats::MAX_FEATURE))
    {
        return Err(format!(
            "class {shown:?}: kept vector value {i} is {:e} (finite, within ±1e100)",
            kept[i]
        ));
    }
    let n = c.count as f64;
    if c.count == 0 {
        if c.sum.iter().chain(&c.scatter).any(|&v| v != 0.0) {
            return Err(format!("class {shown:?} has no samples but nonzero sums"));
        }
        return Ok(());
    }
    let centred = |i: usize, j: usize| {
        c.scatter[packed_index(d, i.min(j), i.max(j))] - c.sum[i] * c.sum[j] / n
    };
    let scale = |i: usize| c.scatter[packed_index(d, i, i)].abs() + c.sum[i] * c.sum[i] / n;
    let tol = 1e-9;
    let diag: Vec<f64> = (0..d).map(|i| centred(i, i)).collect();
    for (i, &v) in diag.iter().enumerate() {
        if v < -tol * scale(i) - f64::MIN_POSITIVE {
            return Err(format!(
                "class {shown:?}: its scatter has a negative variance ({v:e}) at feature {i}"
            ));
        }
    }
    for i in 0..d {
        for j in i + 1..d {
            let bound = (diag[i].max(0.0) * diag[j].max(0.0)).sqrt()
                + tol * (scale(i) * scale(j)).sqrt()
                + f64::MIN_POSITIVE;
            if centred(i, j).abs() > bound {
                return Err(format!(
                        "class {shown:?}: its scatter is not positive semi-definite (features {i} and {j})"
                    ));
            }
        }
    }
    Ok(())
}

/// `over`'s keys replace `base`'s; objects present in both are merged key by key.
fn overlay_json(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => overlay_json(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}
