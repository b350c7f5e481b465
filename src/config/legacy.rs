//! The thesis's legacy `recog.cfg` form (SPEC §8): `Key=Value` lines mapped onto [`Config`].

use super::*;
use std::collections::HashMap;
use std::path::PathBuf;

impl Config {
    /// Parses the legacy `Key=Value` form of the thesis's §9.3 (table in SPEC §8).
    ///
    /// Keys and values are matched case-insensitively; blank lines and lines starting with `#`
    /// are skipped; a key given twice is an error (the thesis does not say which one wins).
    /// Keys a file does not give take the thesis preset's values ([`Config::thesis`]).
    pub fn from_legacy(text: &str, name: &str) -> Result<Config> {
        let mut cfg = Config::thesis();
        cfg.given = Given::all();
        let mut seen: HashMap<String, usize> = HashMap::new();
        let mut stereo_code: Option<u32> = None;
        let mut add_features = true;
        for (i, raw) in text.lines().enumerate() {
            let lineno = i + 1;
            let err = |message: String| Error::Config {
                file: name.to_string(),
                line: Some(lineno),
                message,
            };
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let Some((k, v)) = line.split_once('=') else {
                return Err(err(format!("malformed line {line:?}: expected Key=Value")));
            };
            let key = k.trim().to_ascii_lowercase();
            let key = key.split_whitespace().collect::<Vec<_>>().join(" ");
            let value = v.trim();
            if let Some(first) = seen.insert(key.clone(), lineno) {
                return Err(err(format!(
                    "key {:?} given twice (first on line {first})",
                    k.trim()
                )));
            }
            let bad = |accepted: &str| {
                err(format!(
                    "bad value {value:?} for {}: accepted {accepted}",
                    k.trim()
                ))
            };
            let uint = |lo: u32, hi: u32, accepted: &str| -> Result<u32> {
                value
                    .parse::<u32>()
                    .ok()
                    .filter(|n| (lo..=hi).contains(n))
                    .ok_or_else(|| bad(accepted))
            };
            let lower = value.to_ascii_lowercase();
            match key.as_str() {
                "features" => {
                    let (kind, grid) = match lower.as_str() {
                        "acf_3x3" => (FeatureKind::Acf, Grid::G3x3),
                        "acf_5x5" => (FeatureKind::Acf, Grid::G5x5),
                        "acv_3x3" => (FeatureKind::Acv, Grid::G3x3),
                        "acv_5x5" => (FeatureKind::Acv, Grid::G5x5),
                        _ => return Err(bad("ACF_3X3, ACF_5X5, ACV_3X3, ACV_5X5")),
                    };
                    cfg.features.features = kind;
                    cfg.features.grid = grid;
                }
                "scales" => cfg.features.scales = uint(1, MAX_SCALES, "an integer from 1 to 12")?,
                "scaledist" => {
                    cfg.features.scale_dist = match lower.as_str() {
                        "octave" => ScaleDist::Octave,
                        "half-octave" | "half_octave" => ScaleDist::HalfOctave,
                        _ => return Err(bad("OCTAVE, HALF-OCTAVE")),
                    }
                }
                "filtertype" => {
                    cfg.features.filter = match lower.as_str() {
                        "gauss" => Filter::Gauss,
                        "laplace" => Filter::Laplace,
                        _ => return Err(bad("GAUSS, LAPLACE")),
                    }
                }
                "classes" => cfg.classifier.max_classes = uint(2, 200, "an integer from 2 to 200")?,
                "stereo" => stereo_code = Some(uint(0, 2, "0, 1, 2")?),
                "addfeatures" => {
                    add_features = match lower.as_str() {
                        "yes" => true,
                        "no" => false,
                        _ => return Err(bad("yes, no")),
                    }
                }
                "mode" => {
                    cfg.classifier.mode = Mode::parse("Mode", &lower)
                        .map_err(|_| bad("complete, transformed, euclidean"))?
                }
                "border choice" => {
                    cfg.cluster.border = ClusterBorder::parse("Border Choice", &lower)
                        .map_err(|_| bad("none, between, within"))?
                }
                "update" => {
                    cfg.cluster.update =
                        Update::parse("Update", &lower).map_err(|_| bad("all, new"))?
                }
                "subsample" => {
                    let n = uint(0, 17, "0 or 1 (none), n >= 2 (n - 1 halvings, at most 17)")?;
                    cfg.features.subsample = n.saturating_sub(1);
                }
                "leftoffset" | "rightoffset" | "topoffset" | "bottomoffset" => {
                    let px = value
                        .parse::<u32>()
                        .map_err(|_| bad("a number of pixels (integer >= 0)"))?;
                    let idx = ["leftoffset", "rightoffset", "topoffset", "bottomoffset"]
                        .iter()
                        .position(|&s| s == key)
                        .unwrap_or(0);
                    cfg.features.crop[idx] = px;
                }
                "use_classifier" | "save_classifier" | "logfile" | "save_distances"
                | "save_features" => {
                    if value.is_empty() {
                        return Err(bad("a file path"));
                    }
                    let p = Some(PathBuf::from(value));
                    match key.as_str() {
                        "use_classifier" => cfg.files.use_classifier = p,
                        "save_classifier" => cfg.files.save_classifier = p,
                        "logfile" => cfg.files.logfile = p,
                        "save_distances" => cfg.files.save_distances = p,
                        _ => cfg.files.save_features = p,
                    }
                }
                _ => {
                    return Err(err(format!(
                        "unknown key {:?}: accepted Features, Scales, ScaleDist, FilterType, \
                         Classes, Stereo, AddFeatures, Mode, Border Choice, Update, Subsample, \
                         LeftOffset, RightOffset, TopOffset, BottomOffset, use_classifier, \
                         save_classifier, logfile, save_distances, save_features",
                        k.trim()
                    )))
                }
            }
        }
        cfg.features.stereo = match stereo_code {
            None | Some(0) => Stereo::Mono,
            Some(1) if add_features => Stereo::Add,
            Some(1) => Stereo::Concat,
            _ => Stereo::Pair,
        };
        cfg.validate().map_err(|e| Error::Config {
            file: name.to_string(),
            line: None,
            message: e.to_string(),
        })?;
        Ok(cfg)
    }
}
