//! Configuration (SPEC §8): the modern TOML form and the thesis's legacy `recog.cfg` form.
//!
//! TOML layout (every key optional; defaults are SPEC's):
//!
//! ```toml
//! [features]      # SPEC §1-§3: what a feature vector is
//! features = "acf"        # acf | acv
//! grid = "3x3"            # 3x3 | 5x5
//! scales = 6              # 1..12
//! scale_dist = "half_octave"  # octave | half_octave
//! filter = "laplace"      # laplace | gauss
//! orders = [0, 1, 2]      # any non-empty subset of 0, 1, 2
//! border = "valid"        # valid | zero
//! normalize = "mean"      # mean | sum
//! intensity = "none"      # none | rms
//! combine = "add"         # add | concat
//! crop = [0, 0, 0, 0]     # pixels removed: left, right, top, bottom
//! subsample = 0           # pyr_down halvings before the pyramid
//! stereo = "mono"         # mono | add | concat | pair
//!
//! [classifier]    # SPEC §4
//! mode = "transformed"    # transformed | complete | euclidean
//! priors = "empirical"    # empirical | uniform
//! shrinkage = 0.0         # 0 <= alpha < 1
//! epsilon = 1e-10         # relative eigenvalue cut-off of the whitening
//! max_classes = 42        # 2..200
//!
//! [cluster]       # SPEC §5
//! border = "between"      # none | between | within
//! within_sigmas = 2.0
//! update = "all"          # all | new
//!
//! [stabilize]     # SPEC §6, for streams: beta, or tau_filter with dt
//! beta = 0.2              # 0 < beta <= 1
//!
//! [files]         # the legacy file keys
//! use_classifier = "model.vctx"
//! ```
//!
//! The clustering border lives in `[cluster]` so that it cannot be confused with the feature
//! border (`[features] border`), which is a different thing with the same name in the SPEC.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

macro_rules! string_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $var:ident = $s:literal),+ $(,)? } default $def:ident) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
        pub enum $name { $($(#[$vm])* #[serde(rename = $s)] $var),+ }
        impl Default for $name { fn default() -> Self { $name::$def } }
        impl $name {
            /// The accepted spellings, as the configuration and CLI write them.
            pub const NAMES: &'static [&'static str] = &[$($s),+];
            /// The configuration spelling of this value.
            pub fn as_str(self) -> &'static str { match self { $($name::$var => $s),+ } }
            /// Parses a configuration spelling; `key` names the setting in the error.
            pub fn parse(key: &str, s: &str) -> Result<Self> {
                match s { $($s => Ok($name::$var),)+
                    _ => Err(Error::invalid(key, s, Self::NAMES.join(" | "))) }
            }
        }
        impl std::fmt::Display for $name {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result { f.write_str(self.as_str()) }
        }
        impl std::str::FromStr for $name {
            type Err = Error;
            fn from_str(s: &str) -> Result<Self> { Self::parse(stringify!($name), s) }
        }
    };
}

string_enum!(
    /// Autocorrelation of the band as it is, or of the band minus its mean (SPEC §3.2).
    FeatureKind { Acf = "acf", Acv = "acv" } default Acf);
string_enum!(
    /// Displacement window: radius 1 or 2 (SPEC §3.1).
    Grid { G3x3 = "3x3", G5x5 = "5x5" } default G3x3);
string_enum!(
    /// Pyramid spacing (SPEC §2).
    ScaleDist { Octave = "octave", HalfOctave = "half_octave" } default HalfOctave);
string_enum!(
    /// Band-pass (difference of levels) or low-pass (the levels) bands (SPEC §2).
    Filter { Laplace = "laplace", Gauss = "gauss" } default Laplace);
string_enum!(
    /// Reference points of the sums: valid interior or zero outside the band (SPEC §3.2).
    Border { Valid = "valid", Zero = "zero" } default Valid);
string_enum!(
    /// Per-band mean, or raw sum over the band divided by the base image's pixel count (SPEC §3.2).
    Normalize { Mean = "mean", Sum = "sum" } default Mean);
string_enum!(
    /// Optional contrast invariance: divide order-k features by rms^(k+1) (SPEC §3.2).
    Intensity { None = "none", Rms = "rms" } default None);
string_enum!(
    /// Sum the band vectors (Kreutz) or concatenate them finest first (Otsu) (SPEC §3.3).
    Combine { Add = "add", Concat = "concat" } default Add);
string_enum!(
    /// How a left/right pair becomes samples (SPEC §1).
    Stereo { Mono = "mono", Add = "add", Concat = "concat", Pair = "pair" } default Mono);
string_enum!(
    /// Distance used by the classifier (SPEC §4.3).
    Mode { Transformed = "transformed", Complete = "complete", Euclidean = "euclidean" } default Transformed);
string_enum!(
    /// Class priors of the posterior (SPEC §4.3).
    Priors { Empirical = "empirical", Uniform = "uniform" } default Empirical);
string_enum!(
    /// Border of the nearest class in on-line clustering (SPEC §5).
    ClusterBorder { None = "none", Between = "between", Within = "within" } default Between);
string_enum!(
    /// Which classes clustering trains (SPEC §5).
    Update { All = "all", New = "new" } default All);

impl Grid {
    /// Window radius r.
    pub fn radius(self) -> usize {
        match self {
            Grid::G3x3 => 1,
            Grid::G5x5 => 2,
        }
    }
}

/// What a feature vector is: SPEC §1-§3. Plain data; [`crate::FeatureSpec`] validates it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureConfig {
    pub features: FeatureKind,
    pub grid: Grid,
    pub scales: u32,
    pub scale_dist: ScaleDist,
    pub filter: Filter,
    pub orders: Vec<u32>,
    pub border: Border,
    pub normalize: Normalize,
    pub intensity: Intensity,
    pub combine: Combine,
    /// Pixels removed from the left, right, top and bottom, before subsampling.
    pub crop: [u32; 4],
    /// Number of `pyr_down` halvings applied after cropping.
    pub subsample: u32,
    pub stereo: Stereo,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        FeatureConfig {
            features: FeatureKind::Acf,
            grid: Grid::G3x3,
            scales: 6,
            scale_dist: ScaleDist::HalfOctave,
            filter: Filter::Laplace,
            orders: vec![0, 1, 2],
            border: Border::Valid,
            normalize: Normalize::Mean,
            intensity: Intensity::None,
            combine: Combine::Add,
            crop: [0; 4],
            subsample: 0,
            stereo: Stereo::Mono,
        }
    }
}

/// Largest number of scales accepted.
pub const MAX_SCALES: u32 = 12;
/// Largest mask order supported.
pub const MAX_ORDER: u32 = 2;

impl FeatureConfig {
    /// Checks every value's range; the error names the key and what is accepted.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_SCALES).contains(&self.scales) {
            return Err(Error::invalid(
                "features.scales",
                self.scales,
                format!("an integer from 1 to {MAX_SCALES}"),
            ));
        }
        let orders_ok = !self.orders.is_empty()
            && self.orders.iter().all(|&o| o <= MAX_ORDER)
            && self.orders.windows(2).all(|w| w[0] < w[1]);
        if !orders_ok {
            return Err(Error::invalid(
                "features.orders",
                format!("{:?}", self.orders),
                "a non-empty ascending list of distinct orders from {0, 1, 2}",
            ));
        }
        if self.subsample > 16 {
            return Err(Error::invalid(
                "features.subsample",
                self.subsample,
                "0 to 16 halvings",
            ));
        }
        Ok(())
    }

    /// One line naming the settings that decide the pyramid's size, for error messages.
    pub fn summary(&self) -> String {
        format!(
            "{} {} scales, {}, {} border, crop {:?}, subsample {}",
            self.scales, self.scale_dist, self.grid, self.border, self.crop, self.subsample
        )
    }
}

/// Classifier settings (SPEC §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassifierConfig {
    pub mode: Mode,
    pub priors: Priors,
    /// Shrinkage α ∈ [0, 1) of the pooled covariance towards tr(W)/D · I.
    pub shrinkage: f64,
    /// Eigenvalues λ ≤ ε·λ_max of the pooled covariance are dropped (rank decomposition).
    pub epsilon: f64,
    /// Most classes a model may hold (legacy `Classes`).
    pub max_classes: u32,
}

impl Default for ClassifierConfig {
    fn default() -> Self {
        ClassifierConfig {
            mode: Mode::Transformed,
            priors: Priors::Empirical,
            shrinkage: 0.0,
            epsilon: 1e-10,
            max_classes: 42,
        }
    }
}

impl ClassifierConfig {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<()> {
        if !(self.shrinkage >= 0.0 && self.shrinkage < 1.0) {
            return Err(Error::invalid(
                "classifier.shrinkage",
                self.shrinkage,
                "a number 0 <= alpha < 1",
            ));
        }
        if !(self.epsilon >= 0.0 && self.epsilon < 1.0) {
            return Err(Error::invalid(
                "classifier.epsilon",
                self.epsilon,
                "a number 0 <= epsilon < 1",
            ));
        }
        if !(2..=200).contains(&self.max_classes) {
            return Err(Error::invalid(
                "classifier.max_classes",
                self.max_classes,
                "an integer from 2 to 200",
            ));
        }
        Ok(())
    }
}

/// On-line clustering settings (SPEC §5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClusterConfig {
    pub border: ClusterBorder,
    pub within_sigmas: f64,
    pub update: Update,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig {
            border: ClusterBorder::Between,
            within_sigmas: 2.0,
            update: Update::All,
        }
    }
}

/// Temporal stabilisation of a frame stream (SPEC §6): `beta` directly, or `tau_filter`
/// seconds with frames `dt` seconds apart (β = dt / tau_filter clamped to (0, 1]); neither
/// gives β = 0.2.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StabilizeConfig {
    pub beta: Option<f64>,
    pub tau_filter: Option<f64>,
    pub dt: Option<f64>,
}

impl StabilizeConfig {
    /// The filter these settings describe (errors name the key and what is accepted).
    pub fn stabilizer(&self) -> Result<crate::stabilize::Stabilizer> {
        use crate::stabilize::{Stabilizer, DEFAULT_BETA};
        let named = |e: Error, key: &str| match e {
            Error::InvalidValue {
                value, accepted, ..
            } => Error::InvalidValue {
                name: format!("stabilize.{key}"),
                value,
                accepted,
            },
            other => other,
        };
        match (self.beta, self.tau_filter, self.dt) {
            (Some(b), None, None) => Stabilizer::new(b).map_err(|e| named(e, "beta")),
            (None, Some(tau), Some(dt)) => Stabilizer::from_time(dt, tau).map_err(|e| match &e {
                Error::InvalidValue { name, .. } if name == "dt" => named(e, "dt"),
                _ => named(e, "tau_filter"),
            }),
            (None, None, None) => Stabilizer::new(DEFAULT_BETA),
            _ => Err(Error::invalid(
                "stabilize",
                format!(
                    "beta = {:?}, tau_filter = {:?}, dt = {:?}",
                    self.beta, self.tau_filter, self.dt
                ),
                "either beta alone, or tau_filter together with dt",
            )),
        }
    }
}

/// The legacy file keys: model to load / save, append-only logs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilesConfig {
    pub use_classifier: Option<PathBuf>,
    pub save_classifier: Option<PathBuf>,
    pub logfile: Option<PathBuf>,
    pub save_distances: Option<PathBuf>,
    pub save_features: Option<PathBuf>,
}

/// A whole configuration file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub features: FeatureConfig,
    pub classifier: ClassifierConfig,
    pub cluster: ClusterConfig,
    pub stabilize: StabilizeConfig,
    pub files: FilesConfig,
}

impl Config {
    /// Reads a `.toml` (modern) or `.cfg` (legacy `recog.cfg`) file, told apart by extension.
    pub fn from_file(path: &Path) -> Result<Config> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let name = path.display().to_string();
        match path.extension().and_then(|e| e.to_str()) {
            Some("toml") => Config::from_toml(&text, &name),
            Some("cfg") => Config::from_legacy(&text, &name),
            _ => Err(Error::Config {
                file: name,
                line: None,
                message:
                    "unknown configuration format: accepted a .toml file or a legacy .cfg file"
                        .into(),
            }),
        }
    }

    /// Parses the TOML form; `name` is used in errors.
    pub fn from_toml(text: &str, name: &str) -> Result<Config> {
        let cfg: Config = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
            Error::Config {
                file: name.to_string(),
                line,
                message: e.message().trim().to_string(),
            }
        })?;
        cfg.validate().map_err(|e| Error::Config {
            file: name.to_string(),
            line: None,
            message: e.to_string(),
        })?;
        Ok(cfg)
    }

    /// Checks all sections.
    pub fn validate(&self) -> Result<()> {
        self.features.validate()?;
        self.classifier.validate()?;
        if !(self.cluster.within_sigmas.is_finite() && self.cluster.within_sigmas >= 0.0) {
            return Err(Error::invalid(
                "cluster.within_sigmas",
                self.cluster.within_sigmas,
                "a finite number >= 0",
            ));
        }
        self.stabilize.stabilizer()?;
        Ok(())
    }

    /// Serialises to the TOML form (the inverse of [`Config::from_toml`]).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Config always serialises")
    }

    /// Parses the legacy `Key=Value` form of the thesis's §9.3 (table in SPEC §8).
    ///
    /// Keys and values are matched case-insensitively; blank lines and lines starting with `#`
    /// are skipped; a key given twice is an error (the thesis does not say which one wins).
    pub fn from_legacy(text: &str, name: &str) -> Result<Config> {
        let mut cfg = Config::default();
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
