//! Configuration (SPEC §8): the modern TOML form and the thesis's legacy `recog.cfg` form
//! (`legacy.rs`). Every key is optional; defaults are the SPEC's.
//!
//! ```toml
//! preset = "default"      # default | thesis: the starting point the keys below override
//!
//! [features]      # SPEC §1-§3: what a feature vector is
//! features = "acf"        # acf | acv
//! grid = "3x3"            # 3x3 | 5x5
//! scales = 6              # 1..12
//! scale_dist = "half_octave"  # octave | half_octave
//! filter = "laplace"      # laplace | gauss
//! orders = [0, 1, 2]      # any non-empty ascending subset of 0, 1, 2
//! border = "valid"        # valid | zero
//! normalize = "mean"      # mean | sum
//! intensity = "none"      # none | rms
//! band_norm = "none"      # none | l2: each band's vector to unit norm before combining
//! combine = "concat"      # add | concat (thesis: add)
//! crop = [0, 0, 0, 0]     # pixels removed: left, right, top, bottom
//! subsample = 0           # pyr_down halvings before the pyramid
//! stereo = "mono"         # mono | add | concat | pair
//! precision = "f64"       # f64 | f32: the CPU engine's arithmetic (f32: within SPEC §3's tolerance)
//!
//! [classifier]    # SPEC §4
//! mode = "transformed"    # transformed | complete | euclidean
//! priors = "empirical"    # empirical | uniform
//! shrinkage = "auto"      # 0 <= alpha < 1, or "auto" (OAS on the correlation scale; thesis: 0)
//! epsilon = 1.0           # rank tolerance, a multiple of numpy's D·2⁻⁵² (SPEC §4.2)
//! max_classes = 42        # 2..200
//! scale_shifts = 2        # band-shift training (SPEC §9.1): k extra shifted samples per image (thesis: 0)
//! power = 0.5             # signed power of the features before the classifier (1 = off; thesis: 1)
//!
//! [cluster]       # SPEC §5
//! border = "between"      # none | between | within | novelty
//! within_sigmas = 2.0
//! update = "all"          # all | new
//!
//! [novelty]       # SPEC §5.1: the novelty test of classify --reject and border = "novelty"
//! calibrate = "blocks"    # blocks (held-out stretches of each class) | gaussian (F quantile)
//! blocks = 5              # 2..100 held-out blocks per class
//! margin = 0.5            # threshold = margin x the largest held-out score (thesis: 1)
//! covariance = "pooled"   # pooled | class (each class's own, shrunk toward the pooled)
//! retain = 256            # training vectors kept per class for calibration (0..65536)
//! false_alarm = 0.01      # 0 < rate < 1: known-class samples called novel (gaussian)
//! persist = 3             # consecutive novel frames that found a class
//! shrinkage = 0.05        # alpha of the covariance the test uses
//! hold = 2.0              # a continuous stream stays in its class up to hold x threshold
//! merge = false           # a class founded in a stretch that returns to an older class merges
//! train_within = 0.5      # a known frame trains its class only within train_within x threshold
//! hold_frames = 12        # at most this many consecutive frames held
//!
//! [stabilize]     # SPEC §6, for streams: beta, or tau_filter with dt
//! beta = 0.2              # 0 < beta <= 1
//!
//! [input]         # every image read (command line and service)
//! max_pixels = 16777216   # 4096 x 4096, checked from the header before decoding
//! max_image_bytes = 67108864  # files (regular files only) and raw frames
//! lenient = false         # true: decode truncated images instead of refusing them
//!
//! [service]       # vctx serve: limits and file access
//! root = "frames"         # image paths resolve inside this folder (default: none)
//! allow_any_path = false  # without a root: read any path the client names
//! max_line_bytes = 33554432
//! # max_image_bytes, max_pixels: the service's own caps (default: [input]'s)
//! max_connections = 64
//! idle_timeout = 300      # seconds of silence before a connection is closed
//! request_timeout = 10    # seconds a request may take to arrive once it has begun
//! workers = 0             # extractors serving requests at once (0: one per two cores)
//!
//! [ros2]          # vctx ros2 (built with the `ros2` feature); the command line overrides
//! image_topic = "/camera/image_raw"   # sensor_msgs/msg/Image in
//! namespace = "/"         # the node's namespace; its topics are ~/context, ~/context_json, ...
//! node_name = "vctx"
//! reliable = false        # false: the sensor-data QoS (best effort); true: reliable
//! depth = 5               # 1..100: history kept per topic (keep last)
//! mode = "classify"       # classify | cluster (on-line learning, [cluster] border)
//! reject = false          # classify: the novelty test; a novel frame is class "unknown"
//!
//! [files]         # the legacy file keys; only from a configuration the operator passes,
//! use_classifier = "model.vctx"   # never from a model file
//! ```
//!
//! The clustering border lives in `[cluster]` so that it cannot be confused with the feature
//! border (`[features] border`), which is a different thing with the same name in the SPEC.

mod legacy;

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// An enumerated setting: serde and clap spell it as the configuration does.
macro_rules! string_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $var:ident = $s:literal),+ $(,)? } default $def:ident) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
        pub enum $name { $($(#[$vm])* #[serde(rename = $s)] #[cfg_attr(feature = "cli", value(name = $s))] $var),+ }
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
    FeatureKind {
        /// Autocorrelation: the band as it is.
        Acf = "acf",
        /// Autocovariance: the band minus its mean.
        Acv = "acv",
    } default Acf);
string_enum!(
    /// Displacement window: radius 1 or 2 (SPEC §3.1).
    Grid {
        /// Radius 1: 35 masks.
        G3x3 = "3x3",
        /// Radius 2: 219 masks.
        G5x5 = "5x5",
    } default G3x3);
string_enum!(
    /// The CPU engine's arithmetic: f64 (the reference) or f32 (twice the values per vector
    /// register; features within SPEC §3's GPU tolerance of the f64 ones). The GPU engine
    /// always computes in f32.
    Precision {
        /// f64 throughout: the reference.
        F64 = "f64",
        /// Pyramid and products in f32, each reference row's sums added in f64.
        F32 = "f32",
    } default F64);
string_enum!(
    /// Pyramid spacing (SPEC §2).
    ScaleDist {
        /// Burt & Adelson octaves (OpenCV `pyrDown` / `pyrUp`).
        Octave = "octave",
        /// Half octaves: a cascade of binomial blurs, decimated every two levels.
        HalfOctave = "half_octave",
    } default HalfOctave);
string_enum!(
    /// Band-pass (difference of levels) or low-pass (the levels) bands (SPEC §2).
    Filter {
        /// Band-pass: each level minus the next.
        Laplace = "laplace",
        /// Low-pass: the levels themselves.
        Gauss = "gauss",
    } default Laplace);
string_enum!(
    /// Reference points of the sums: valid interior or zero outside the band (SPEC §3.2).
    Border {
        /// The points whose window lies inside the band.
        Valid = "valid",
        /// Every point, the band zero outside.
        Zero = "zero",
    } default Valid);
string_enum!(
    /// Per-band mean, or raw sum over the band divided by the base image's pixel count (SPEC §3.2).
    Normalize {
        /// Per-band mean (views filled by the context).
        Mean = "mean",
        /// Raw sums over the base image's pixel count (isolated objects).
        Sum = "sum",
    } default Mean);
string_enum!(
    /// Optional contrast invariance: divide order-k features by rms^(k+1) (SPEC §3.2).
    Intensity {
        /// As computed.
        None = "none",
        /// Divided by the band's rms to the power k + 1.
        Rms = "rms",
    } default None);
string_enum!(
    /// Per-band normalisation before the bands are combined (SPEC §9.2).
    BandNorm {
        /// The band vectors as they are.
        None = "none",
        /// Each band's vector divided by its Euclidean norm: its shape only.
        L2 = "l2",
    } default None);
string_enum!(
    /// Sum the band vectors (Kreutz) or concatenate them finest first (Otsu) (SPEC §3.3).
    Combine {
        /// The band vectors added.
        Add = "add",
        /// The band vectors concatenated, finest first.
        Concat = "concat",
    } default Add);
string_enum!(
    /// How a left/right pair becomes samples (SPEC §1).
    Stereo {
        /// The left image only.
        Mono = "mono",
        /// The two vectors added.
        Add = "add",
        /// The two vectors concatenated, left first.
        Concat = "concat",
        /// Two samples, left and right.
        Pair = "pair",
    } default Mono);
string_enum!(
    /// Distance used by the classifier (SPEC §4.3).
    Mode {
        /// Euclidean in the discriminant (Fisher LDA) space.
        Transformed = "transformed",
        /// Mahalanobis under the pooled covariance (whitened space).
        Complete = "complete",
        /// Euclidean in the raw feature space (the thesis's comparison).
        Euclidean = "euclidean",
    } default Transformed);
string_enum!(
    /// Class priors of the posterior (SPEC §4.3).
    Priors {
        /// N_k / N.
        Empirical = "empirical",
        /// 1 / M.
        Uniform = "uniform",
    } default Empirical);
string_enum!(
    /// Border of the nearest class in on-line clustering (SPEC §5).
    ClusterBorder {
        /// No border: always the nearest class.
        None = "none",
        /// The mean distance from the nearest prototype to the others.
        Between = "between",
        /// The nearest class's spread plus `within_sigmas` standard deviations.
        Within = "within",
        /// The calibrated novelty test, for a persistent run of frames (SPEC §5.1).
        Novelty = "novelty",
    } default Between);
string_enum!(
    /// Which classes clustering trains (SPEC §5).
    Update {
        /// Every assigned sample is trained.
        All = "all",
        /// Only samples assigned to classes that clustering created.
        New = "new",
    } default All);
string_enum!(
    /// A named starting point for `[features]`, `[classifier]` and `[novelty] margin`
    /// (`preset = "..."` at the top of a TOML file): the keys a file gives override it.
    Preset {
        /// The defaults: 6 half-octave Laplace bands concatenated, shrinkage "auto", a signed
        /// square root, two band shifts (chosen by `vctx tune`'s candidates on every set).
        Default = "default",
        /// The thesis's pipeline (the defaults up to version 0.4): 6 half-octave Laplace bands
        /// added, no shrinkage, no power, no band shifts, novelty margin 1. Legacy `recog.cfg`
        /// files start here.
        Thesis = "thesis",
    } default Default);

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
    /// acf or acv (SPEC §3.2).
    pub features: FeatureKind,
    /// 3x3 or 5x5 displacements (SPEC §3.1).
    pub grid: Grid,
    /// Number of bands, 1 to 12 (SPEC §2).
    pub scales: u32,
    /// Octave or half-octave spacing (SPEC §2).
    pub scale_dist: ScaleDist,
    /// Band-pass or low-pass bands (SPEC §2).
    pub filter: Filter,
    /// Mask orders summed (SPEC §3.1).
    pub orders: Vec<u32>,
    /// Reference points of the sums (SPEC §3.2).
    pub border: Border,
    /// Per-band normalisation (SPEC §3.2).
    pub normalize: Normalize,
    /// Contrast normalisation (SPEC §3.2).
    pub intensity: Intensity,
    /// Per-band normalisation before combining (SPEC §9.2).
    pub band_norm: BandNorm,
    /// How bands combine (SPEC §3.3).
    pub combine: Combine,
    /// Pixels removed from the left, right, top and bottom, before subsampling.
    pub crop: [u32; 4],
    /// Number of `pyr_down` halvings applied after cropping.
    pub subsample: u32,
    /// How a stereo pair becomes samples (SPEC §1).
    pub stereo: Stereo,
    /// The CPU engine's arithmetic; models record it.
    pub precision: Precision,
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
            band_norm: BandNorm::None,
            combine: Combine::Concat,
            crop: [0; 4],
            subsample: 0,
            stereo: Stereo::Mono,
            precision: Precision::F64,
        }
    }
}

impl FeatureConfig {
    /// The thesis preset's features: the 6 half-octave bands added (35 features on 3x3).
    pub fn thesis() -> Self {
        FeatureConfig {
            combine: Combine::Add,
            ..Self::default()
        }
    }

    /// The features of a preset.
    pub fn preset(p: Preset) -> Self {
        match p {
            Preset::Default => Self::default(),
            Preset::Thesis => Self::thesis(),
        }
    }
}

/// Largest number of scales accepted (with band shifts: scales + shifts).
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

    /// The configuration with `extra` more bands (band-shift training, SPEC §9.1).
    pub fn with_extra_bands(&self, extra: u32) -> Result<FeatureConfig> {
        let total = self.scales + extra;
        if total > MAX_SCALES {
            return Err(Error::invalid(
                "classifier.scale_shifts",
                extra,
                format!(
                    "at most {} with {} scales (scales + scale_shifts <= {MAX_SCALES})",
                    MAX_SCALES - self.scales.min(MAX_SCALES),
                    self.scales
                ),
            ));
        }
        Ok(FeatureConfig {
            scales: total,
            ..self.clone()
        })
    }
}

/// Shrinkage of the pooled covariance (SPEC §4.2): a fixed α, or estimated from the training
/// statistics (`"auto"`: the Oracle Approximating Shrinkage of the correlation matrix).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shrinkage {
    /// W ← (1 − α) W + α (tr W / D) I, 0 ≤ α < 1 (SPEC §4.2, scikit-learn's float shrinkage).
    Fixed(f64),
    /// α estimated by OAS from the statistics alone, applied to the correlation matrix
    /// (C ← (1 − α) C + α I), as scikit-learn's `shrinkage="auto"` standardises first.
    Auto,
}

impl Default for Shrinkage {
    fn default() -> Self {
        Shrinkage::Fixed(0.0)
    }
}

impl Serialize for Shrinkage {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            Shrinkage::Fixed(a) => s.serialize_f64(*a),
            Shrinkage::Auto => s.serialize_str("auto"),
        }
    }
}

impl<'de> Deserialize<'de> for Shrinkage {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Number(f64),
            Text(String),
        }
        match Raw::deserialize(d)? {
            Raw::Number(a) => Ok(Shrinkage::Fixed(a)),
            Raw::Text(t) if t == "auto" => Ok(Shrinkage::Auto),
            Raw::Text(t) => Err(serde::de::Error::custom(format!(
                "invalid shrinkage {t:?}: accepted a number 0 <= alpha < 1 or \"auto\""
            ))),
        }
    }
}

impl std::str::FromStr for Shrinkage {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        let bad = || Error::invalid("shrinkage", s, "a number 0 <= alpha < 1, or auto");
        match s {
            "auto" => Ok(Shrinkage::Auto),
            _ => {
                let a: f64 = s.parse().map_err(|_| bad())?;
                if (0.0..1.0).contains(&a) {
                    Ok(Shrinkage::Fixed(a))
                } else {
                    Err(bad())
                }
            }
        }
    }
}

/// numpy's `matrix_rank` tolerance unit: eigenvalues up to D · 2⁻⁵² of the largest cannot be
/// told from zero by rounding.
pub const RANK_EPSILON: f64 = f64::EPSILON;

/// Classifier settings (SPEC §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassifierConfig {
    /// The distance classification uses (SPEC §4.3).
    pub mode: Mode,
    /// Class priors of the posterior (SPEC §4.3).
    pub priors: Priors,
    /// Shrinkage of the pooled covariance: a fixed α ∈ [0, 1) or `"auto"`.
    pub shrinkage: Shrinkage,
    /// Rank tolerance of the whitening, as a multiple of numpy's: eigenvalues of the
    /// correlation matrix at or below `epsilon` · D · 2⁻⁵² · λ_max are dropped (SPEC §4.2).
    pub epsilon: f64,
    /// Most classes a model may hold (legacy `Classes`).
    pub max_classes: u32,
    /// Band-shift training (SPEC §9.1): each training image also gives the samples of its bands
    /// shifted by 1 ..= k half-octave steps (0 = off).
    pub scale_shifts: u32,
    /// Signed power p applied to each feature before the classifier, sign(x)·|x|^p (1 = off).
    pub power: f64,
}

impl Default for ClassifierConfig {
    fn default() -> Self {
        ClassifierConfig {
            mode: Mode::Transformed,
            priors: Priors::Empirical,
            shrinkage: Shrinkage::Auto,
            epsilon: 1.0,
            max_classes: 42,
            scale_shifts: 2,
            power: 0.5,
        }
    }
}

impl ClassifierConfig {
    /// The thesis preset's classifier: no shrinkage, no power, no band shifts.
    pub fn thesis() -> Self {
        ClassifierConfig {
            shrinkage: Shrinkage::Fixed(0.0),
            scale_shifts: 0,
            power: 1.0,
            ..Self::default()
        }
    }

    /// The classifier of a preset.
    pub fn preset(p: Preset) -> Self {
        match p {
            Preset::Default => Self::default(),
            Preset::Thesis => Self::thesis(),
        }
    }
}

impl ClassifierConfig {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<()> {
        if let Shrinkage::Fixed(a) = self.shrinkage {
            if !(0.0..1.0).contains(&a) {
                return Err(Error::invalid(
                    "classifier.shrinkage",
                    a,
                    "a number 0 <= alpha < 1, or \"auto\"",
                ));
            }
        }
        if !(self.epsilon.is_finite() && self.epsilon >= 0.0) {
            return Err(Error::invalid(
                "classifier.epsilon",
                self.epsilon,
                "a finite multiple >= 0 of the rank tolerance D * 2^-52 (1 = numpy's)",
            ));
        }
        if !(2..=200).contains(&self.max_classes) {
            return Err(Error::invalid(
                "classifier.max_classes",
                self.max_classes,
                "an integer from 2 to 200",
            ));
        }
        if self.scale_shifts >= MAX_SCALES {
            return Err(Error::invalid(
                "classifier.scale_shifts",
                self.scale_shifts,
                format!("0 to {} extra half-octave shifts", MAX_SCALES - 1),
            ));
        }
        if !(self.power.is_finite() && self.power > 0.0 && self.power <= 1.0) {
            return Err(Error::invalid(
                "classifier.power",
                self.power,
                "a number 0 < p <= 1 (1 = off)",
            ));
        }
        Ok(())
    }
}

/// On-line clustering settings (SPEC §5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClusterConfig {
    /// The border a sample must cross to found a class.
    pub border: ClusterBorder,
    /// Standard deviations of the `within` border.
    pub within_sigmas: f64,
    /// Which classes assigned samples are trained into.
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

string_enum!(
    /// How the novelty test's threshold is set (SPEC §5.1).
    Calibrate {
        /// Held-out blocks: each class's training frames, in time order, cut into blocks; each
        /// block scored by the test fitted without it; the threshold is the largest score
        /// times `margin` (right for camera streams, whose later frames drift).
        Blocks = "blocks",
        /// The F quantile of the configured false-alarm rate (exact for Gaussian classes).
        Gaussian = "gaussian",
    } default Blocks);
string_enum!(
    /// The covariance the novelty statistic measures with (SPEC §5.1).
    Covariance {
        /// The pooled within-class covariance, shrunk toward its diagonal.
        Pooled = "pooled",
        /// Each class's own covariance, shrunk toward the pooled one (Ledoit-Wolf).
        Class = "class",
    } default Pooled);

/// The novelty test (SPEC §5.1; its contract is in `docs/NOVELTY.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoveltyConfig {
    /// How the threshold is set: held-out `blocks` (default) or the `gaussian` quantile.
    pub calibrate: Calibrate,
    /// Blocks per class of the held-out calibration (2 to 100).
    pub blocks: u32,
    /// Factor on the largest held-out score (> 0).
    pub margin: f64,
    /// The covariance of the statistic: `pooled` (default) or per `class`.
    pub covariance: Covariance,
    /// Training vectors kept per class for calibration (0: none; then the test is calibrated
    /// `gaussian`). Set when a model is trained: it bounds the model file.
    pub retain: u32,
    /// The rate at which samples of a known class are called novel, 0 < rate < 1.
    pub false_alarm: f64,
    /// Consecutive novel frames before clustering founds a class (`border = "novelty"`).
    pub persist: u32,
    /// Shrinkage α of the covariance the test measures with (0 ≤ α < 1).
    pub shrinkage: f64,
    /// `border = "novelty"`: a novel frame continuous with the previous frame stays in that
    /// frame's class while its statistic is at most `hold` times the threshold (1: off).
    pub hold: f64,
    /// `border = "novelty"`: a class founded in a continuous stretch of frames that then
    /// returns within an older class for `persist` frames is merged into that class.
    pub merge: bool,
    /// `border = "novelty"`: a known frame trains its class only when its statistic is at
    /// most `train_within` times the threshold (> 0; at `hold` or above, every known and held
    /// frame trains).
    pub train_within: f64,
    /// `border = "novelty"`: at most this many consecutive frames are held (1 to 10^6).
    pub hold_frames: u32,
}

impl Default for NoveltyConfig {
    fn default() -> Self {
        NoveltyConfig {
            calibrate: Calibrate::Blocks,
            blocks: 5,
            margin: 0.5,
            covariance: Covariance::Pooled,
            retain: 256,
            false_alarm: 0.01,
            persist: 3,
            shrinkage: 0.05,
            hold: 2.0,
            merge: false,
            train_within: 0.5,
            hold_frames: 12,
        }
    }
}

impl NoveltyConfig {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<()> {
        if !(self.false_alarm > 0.0 && self.false_alarm < 1.0) {
            return Err(Error::invalid(
                "novelty.false_alarm",
                self.false_alarm,
                "a rate 0 < false_alarm < 1",
            ));
        }
        if !(1..=1000).contains(&self.persist) {
            return Err(Error::invalid(
                "novelty.persist",
                self.persist,
                "1 to 1000 consecutive frames",
            ));
        }
        if !(0.0..1.0).contains(&self.shrinkage) {
            return Err(Error::invalid(
                "novelty.shrinkage",
                self.shrinkage,
                "a number 0 <= alpha < 1",
            ));
        }
        if !(1.0..=1e6).contains(&self.hold) {
            return Err(Error::invalid(
                "novelty.hold",
                self.hold,
                "a factor 1 <= hold <= 1e6 of the threshold (1: off)",
            ));
        }
        if !(self.train_within.is_finite() && self.train_within > 0.0 && self.train_within <= 1e6) {
            return Err(Error::invalid(
                "novelty.train_within",
                self.train_within,
                "a factor 0 < train_within <= 1e6 of the threshold",
            ));
        }
        if !(1..=1_000_000).contains(&self.hold_frames) {
            return Err(Error::invalid(
                "novelty.hold_frames",
                self.hold_frames,
                "1 to 1000000 consecutive frames",
            ));
        }
        if !(2..=100).contains(&self.blocks) {
            return Err(Error::invalid(
                "novelty.blocks",
                self.blocks,
                "2 to 100 blocks per class",
            ));
        }
        if !(self.margin.is_finite() && self.margin > 0.0 && self.margin <= 1e6) {
            return Err(Error::invalid(
                "novelty.margin",
                self.margin,
                "a factor 0 < margin <= 1e6 of the largest held-out score",
            ));
        }
        if self.retain > 65536 {
            return Err(Error::invalid(
                "novelty.retain",
                self.retain,
                "0 to 65536 vectors per class",
            ));
        }
        if self.covariance == Covariance::Class && self.calibrate == Calibrate::Gaussian {
            return Err(Error::Unsupported {
                what: "novelty.covariance = \"class\" with calibrate = \"gaussian\"".into(),
                why: "per-class covariances have no F quantile here: use calibrate = \"blocks\""
                    .into(),
            });
        }
        Ok(())
    }
}

/// Temporal stabilisation of a frame stream (SPEC §6): `beta` directly, or `tau_filter`
/// seconds with frames `dt` seconds apart (β = dt / tau_filter clamped to (0, 1]); neither
/// gives β = 0.2.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StabilizeConfig {
    /// The filter gain β directly.
    pub beta: Option<f64>,
    /// The filter's time constant (s), with `dt`.
    pub tau_filter: Option<f64>,
    /// Seconds between frames, with `tau_filter`.
    pub dt: Option<f64>,
}

impl StabilizeConfig {
    /// The filter these settings describe (errors name the key and what is accepted).
    pub fn stabilizer(&self) -> Result<crate::Stabilizer> {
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

/// Limits on every image read, by the command line and the service alike (SPEC §8): files
/// must be regular files of at most `max_image_bytes`, images at most `max_pixels` (checked
/// from the header before anything is allocated), and a truncated image is an error unless
/// `lenient`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputConfig {
    /// Most pixels of a decoded image or frame (default 4096 x 4096).
    pub max_pixels: u64,
    /// Largest image file, and largest raw frame of a service request, in bytes (64 MiB).
    pub max_image_bytes: u64,
    /// Decode truncated images (the missing part comes out gray) instead of refusing them.
    pub lenient: bool,
}

impl Default for InputConfig {
    fn default() -> Self {
        InputConfig {
            max_pixels: crate::image::DEFAULT_MAX_PIXELS,
            max_image_bytes: crate::image::DEFAULT_MAX_BYTES,
            lenient: false,
        }
    }
}

/// Largest `max_pixels` accepted: 2^32 pixels (a 65536 x 65536 image, 32 GiB as f64 planes).
pub const MAX_PIXELS_LIMIT: u64 = 1 << 32;
/// Largest `max_image_bytes` / `max_line_bytes` accepted: 16 GiB.
pub const MAX_BYTES_LIMIT: u64 = 16 << 30;

impl InputConfig {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<()> {
        check_range("input.max_pixels", self.max_pixels, 1, MAX_PIXELS_LIMIT)?;
        check_range(
            "input.max_image_bytes",
            self.max_image_bytes,
            1,
            MAX_BYTES_LIMIT,
        )
    }

    /// The limits images are read under.
    pub fn limits(&self) -> crate::image::Limits {
        crate::image::Limits {
            max_pixels: self.max_pixels,
            max_bytes: self.max_image_bytes,
            lenient: self.lenient,
        }
    }
}

/// `key`'s value must be in `lo ..= hi`.
fn check_range(key: &str, v: u64, lo: u64, hi: u64) -> Result<()> {
    if !(lo..=hi).contains(&v) {
        return Err(Error::invalid(
            key,
            v,
            format!("an integer from {lo} to {hi}"),
        ));
    }
    Ok(())
}

/// Longest duration accepted for a timeout: 30 days (a `Duration` of it never overflows).
pub const MAX_SECONDS: f64 = 30.0 * 86400.0;
/// Shortest idle timeout accepted: 10 ms (shorter drops every connection before it can speak).
pub const MIN_IDLE_SECONDS: f64 = 0.01;

/// A duration setting in seconds, checked: finite, in `lo ..= MAX_SECONDS`.
pub fn check_seconds(key: &str, v: f64, lo: f64) -> Result<std::time::Duration> {
    if !(v.is_finite() && (lo..=MAX_SECONDS).contains(&v)) {
        return Err(Error::invalid(
            key,
            v,
            format!("a number of seconds from {lo} to {MAX_SECONDS} (30 days)"),
        ));
    }
    Ok(std::time::Duration::from_secs_f64(v))
}

/// The recognition service's limits and file access (see `vctx serve`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServiceConfig {
    /// Image paths in requests resolve inside this folder (after `..` and symlinks).
    pub root: Option<PathBuf>,
    /// Without a root, read any path a client names (off: paths are refused).
    pub allow_any_path: bool,
    /// Longest request line in bytes (inline base64 frames count).
    pub max_line_bytes: u64,
    /// The service's own cap on image files and raw frames (default: `[input]
    /// max_image_bytes`).
    pub max_image_bytes: Option<u64>,
    /// The service's own pixel cap (default: `[input] max_pixels`).
    pub max_pixels: Option<u64>,
    /// Most connections served at once (socket and TCP); more are told so and closed.
    pub max_connections: u32,
    /// Seconds a connection may stay silent (before its next request's first byte) before it
    /// is closed.
    pub idle_timeout: f64,
    /// Seconds a request may take to arrive once its first byte has (its line and raw bytes):
    /// a client sending a byte at a time cannot hold a connection.
    pub request_timeout: f64,
    /// Extractors serving requests at once (0: one per two cores, each of two threads).
    pub workers: u32,
}

impl Default for ServiceConfig {
    fn default() -> Self {
        ServiceConfig {
            root: None,
            allow_any_path: false,
            max_line_bytes: 32 << 20,
            max_image_bytes: None,
            max_pixels: None,
            max_connections: 64,
            idle_timeout: 300.0,
            request_timeout: 10.0,
            workers: 0,
        }
    }
}

impl ServiceConfig {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<()> {
        check_range(
            "service.max_line_bytes",
            self.max_line_bytes,
            1,
            MAX_BYTES_LIMIT,
        )?;
        if let Some(v) = self.max_image_bytes {
            check_range("service.max_image_bytes", v, 1, MAX_BYTES_LIMIT)?;
        }
        if let Some(v) = self.max_pixels {
            check_range("service.max_pixels", v, 1, MAX_PIXELS_LIMIT)?;
        }
        if !(1..=100_000).contains(&self.max_connections) {
            return Err(Error::invalid(
                "service.max_connections",
                self.max_connections,
                "1 to 100000",
            ));
        }
        check_seconds("service.idle_timeout", self.idle_timeout, MIN_IDLE_SECONDS)?;
        check_seconds(
            "service.request_timeout",
            self.request_timeout,
            MIN_IDLE_SECONDS,
        )?;
        if self.workers > 1024 {
            return Err(Error::invalid("service.workers", self.workers, "0 to 1024"));
        }
        Ok(())
    }

    /// The limits the service reads images and frames under: its own caps where set, else
    /// `input`'s.
    pub fn limits(&self, input: &InputConfig) -> crate::image::Limits {
        crate::image::Limits {
            max_pixels: self.max_pixels.unwrap_or(input.max_pixels),
            max_bytes: self.max_image_bytes.unwrap_or(input.max_image_bytes),
            lenient: input.lenient,
        }
    }

    /// `idle_timeout` as a duration (validated).
    pub fn idle(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(self.idle_timeout.clamp(MIN_IDLE_SECONDS, MAX_SECONDS))
    }

    /// `request_timeout` as a duration (validated).
    pub fn request_deadline(&self) -> std::time::Duration {
        std::time::Duration::from_secs_f64(
            self.request_timeout.clamp(MIN_IDLE_SECONDS, MAX_SECONDS),
        )
    }
}

/// The legacy file keys: model to load / save, append-only logs. Taken only from a
/// configuration the operator passes (`--config`), never from a model file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilesConfig {
    /// The model to load.
    pub use_classifier: Option<PathBuf>,
    /// Where the model is saved (default: where it was loaded from).
    pub save_classifier: Option<PathBuf>,
    /// Decision log (`unix_time,mode,image,class,new,distance`).
    pub logfile: Option<PathBuf>,
    /// Distance-vector log.
    pub save_distances: Option<PathBuf>,
    /// Feature-vector log.
    pub save_features: Option<PathBuf>,
}

/// The ROS 2 node's settings (`vctx ros2`; the command line's options go over them).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Config {
    /// The `sensor_msgs/msg/Image` topic the node subscribes to.
    pub image_topic: String,
    /// The node's namespace (its own topics are `<namespace>/<node_name>/...`).
    pub namespace: String,
    /// The node's name.
    pub node_name: String,
    /// Reliable QoS for the image subscription (default: best effort, the sensor-data profile).
    pub reliable: bool,
    /// History depth (keep last) of every topic.
    pub depth: u32,
    /// `classify`, or `cluster` (on-line learning under `[cluster]`).
    pub mode: String,
    /// classify: apply the novelty test (SPEC §5.1).
    pub reject: bool,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Ros2Config {
            image_topic: "/camera/image_raw".into(),
            namespace: "/".into(),
            node_name: "vctx".into(),
            reliable: false,
            depth: 5,
            mode: "classify".into(),
            reject: false,
        }
    }
}

impl Ros2Config {
    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        if !(1..=100).contains(&self.depth) {
            return Err(Error::invalid("ros2.depth", self.depth, "1 to 100"));
        }
        if !["classify", "cluster"].contains(&self.mode.as_str()) {
            return Err(Error::invalid(
                "ros2.mode",
                &self.mode,
                "classify or cluster",
            ));
        }
        if self.reject && self.mode == "cluster" {
            return Err(Error::invalid(
                "ros2.reject",
                true,
                "reject with mode classify (cluster mode applies [cluster] border instead)",
            ));
        }
        let name_ok = |s: &str| {
            !s.is_empty()
                && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                && !s.starts_with(|c: char| c.is_ascii_digit())
        };
        if !name_ok(&self.node_name) {
            return Err(Error::invalid(
                "ros2.node_name",
                &self.node_name,
                "a ROS 2 name: letters, digits and _, not starting with a digit",
            ));
        }
        // Names separated by '/'.
        let tokens_ok = |s: &str| s.split('/').all(name_ok);
        let ns = &self.namespace;
        if !(ns == "/" || ns.strip_prefix('/').is_some_and(tokens_ok)) {
            return Err(Error::invalid(
                "ros2.namespace",
                ns,
                "an absolute ROS 2 namespace such as / or /robot1",
            ));
        }
        let topic = &self.image_topic;
        if !tokens_ok(topic.strip_prefix('/').unwrap_or(topic)) {
            return Err(Error::invalid(
                "ros2.image_topic",
                topic,
                "a ROS 2 topic name such as /camera/image_raw",
            ));
        }
        Ok(())
    }
}

/// A whole configuration file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The starting point the file's `[features]` and `[classifier]` keys override (read only:
    /// a parsed configuration holds every value, and writes none).
    #[serde(skip_serializing)]
    pub preset: Option<Preset>,
    /// What a feature vector is.
    pub features: FeatureConfig,
    /// The classifier.
    pub classifier: ClassifierConfig,
    /// On-line clustering.
    pub cluster: ClusterConfig,
    /// The novelty test.
    pub novelty: NoveltyConfig,
    /// Stream stabilisation.
    pub stabilize: StabilizeConfig,
    /// Limits on every image read.
    pub input: InputConfig,
    /// The recognition service.
    pub service: ServiceConfig,
    /// The ROS 2 node (an operator's setting: never from a model file).
    #[serde(skip_serializing)]
    pub ros2: Ros2Config,
    /// Files of the legacy keys.
    pub files: FilesConfig,
    /// Which sections the file gave (not part of the configuration's value).
    #[serde(skip)]
    pub given: Given,
}

/// Which parts of a configuration a file gave, so that a file that only sets, say, `[service]`
/// never contradicts a model's features. Not part of a configuration's value: it never
/// serialises, and any two compare equal.
#[derive(Clone, Debug, Default)]
pub struct Given {
    /// A TOML file's keys as it gave them, over its preset's where it names one (None: no TOML
    /// file).
    keys: Option<toml::Table>,
    /// A legacy `recog.cfg`: every value is given.
    all: bool,
}

impl Given {
    /// Every value (a legacy `recog.cfg`).
    fn all() -> Given {
        Given {
            keys: None,
            all: true,
        }
    }

    fn section(&self, name: &str) -> bool {
        self.all || self.keys.as_ref().is_some_and(|k| k.contains_key(name))
    }

    /// The file gave `[features]` (or a preset, or is a legacy `recog.cfg`).
    pub fn features(&self) -> bool {
        self.section("features")
    }

    /// The file gave `[classifier]` (or a preset, or is a legacy `recog.cfg`).
    pub fn classifier(&self) -> bool {
        self.section("classifier")
    }
}

impl PartialEq for Given {
    fn eq(&self, _: &Self) -> bool {
        true
    }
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
        // The text parsed as a Config above, so it is a TOML table.
        let mut table: toml::Table = text.parse().unwrap_or_default();
        table.remove("preset");
        let (mut cfg, keys) = match cfg.preset {
            None => (cfg, table),
            Some(p) => {
                let preset = Config::preset(p);
                let full = toml::Table::try_from(&preset).expect("a Config serialises");
                // A preset gives its [features], [classifier] and novelty margin.
                let mut gives: toml::Table = ["features", "classifier"]
                    .into_iter()
                    .filter_map(|k| Some((k.to_string(), full.get(k)?.clone())))
                    .collect();
                let margin = toml::Value::Float(preset.novelty.margin);
                gives.insert(
                    "novelty".into(),
                    toml::Value::Table([("margin".to_string(), margin)].into_iter().collect()),
                );
                // The file's keys over the preset's values.
                let cfg: Config = toml::Value::Table(overlay_toml(full, table.clone()))
                    .try_into()
                    .map_err(|e: toml::de::Error| Error::Config {
                        file: name.to_string(),
                        line: None,
                        message: e.message().trim().to_string(),
                    })?;
                (cfg, overlay_toml(gives, table))
            }
        };
        let given = Given {
            keys: Some(keys),
            all: false,
        };
        cfg.given = given;
        cfg.validate().map_err(|e| Error::Config {
            file: name.to_string(),
            line: None,
            message: e.to_string(),
        })?;
        Ok(cfg)
    }

    /// The settings to run a model under: `base` (the model's configuration) with the keys this
    /// configuration's file gave over it, key by key; `[input]`, `[service]` and `[files]`
    /// always this configuration's (the operator's, never a model's). A configuration not
    /// read from a file gives nothing; a legacy `recog.cfg` gives every value.
    pub fn over(&self, base: &Config) -> Result<Config> {
        let bad = |e: String| Error::Config {
            file: "(the model's configuration under --config's keys)".into(),
            line: None,
            message: e,
        };
        let mut out = match (&self.given.keys, self.given.all) {
            (_, true) => self.clone(),
            (None, false) => base.clone(),
            (Some(keys), false) => {
                let b = toml::Table::try_from(base).map_err(|e| bad(e.to_string()))?;
                toml::Value::Table(overlay_toml(b, keys.clone()))
                    .try_into()
                    .map_err(|e: toml::de::Error| bad(e.message().trim().to_string()))?
            }
        };
        out.input = self.input.clone();
        out.service = self.service.clone();
        out.ros2 = self.ros2.clone();
        out.files = self.files.clone();
        out.given = self.given.clone();
        Ok(out)
    }

    /// A preset's configuration: its `[features]` and `[classifier]` and the novelty margin
    /// that suits them, the other settings' defaults.
    pub fn preset(p: Preset) -> Config {
        let mut cfg = Config {
            features: FeatureConfig::preset(p),
            classifier: ClassifierConfig::preset(p),
            ..Config::default()
        };
        if p == Preset::Thesis {
            // Without band shifts a class's held-out frames lie closer to its other frames:
            // the largest held-out score itself is the threshold (the default up to 0.4).
            cfg.novelty.margin = 1.0;
        }
        cfg
    }

    /// The thesis preset ([`Preset::Thesis`]).
    pub fn thesis() -> Config {
        Config::preset(Preset::Thesis)
    }

    /// Checks all sections.
    pub fn validate(&self) -> Result<()> {
        self.features.validate()?;
        self.classifier.validate()?;
        if self.classifier.scale_shifts > 0 {
            self.features
                .with_extra_bands(self.classifier.scale_shifts)?;
        }
        if !(self.cluster.within_sigmas.is_finite() && self.cluster.within_sigmas >= 0.0) {
            return Err(Error::invalid(
                "cluster.within_sigmas",
                self.cluster.within_sigmas,
                "a finite number >= 0",
            ));
        }
        self.novelty.validate()?;
        self.stabilize.stabilizer()?;
        self.input.validate()?;
        self.service.validate()?;
        self.ros2.validate()?;
        Ok(())
    }

    /// Serialises to the TOML form (the inverse of [`Config::from_toml`]).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Config always serialises")
    }
}

/// `over`'s keys replace `base`'s; tables present in both are merged key by key.
fn overlay_toml(mut base: toml::Table, over: toml::Table) -> toml::Table {
    for (k, v) in over {
        let merged = match (base.remove(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => {
                toml::Value::Table(overlay_toml(b, o))
            }
            (_, v) => v,
        };
        base.insert(k, merged);
    }
    base
}
