//! A validated feature configuration for one input size: it knows the base size after crop and
//! subsampling, every band's size, the mask table and the descriptor length (SPEC §1-§3).

use crate::config::{Combine, FeatureConfig, Stereo};
use crate::error::{Error, Result};
use crate::masks::{mask_table, Mask};
use crate::pyramid::{band_sizes, halvings_to_last_band, min_size_for};

/// A [`FeatureConfig`] checked against an input size.
#[derive(Clone, Debug)]
pub struct FeatureSpec {
    pub config: FeatureConfig,
    /// Input image size (width, height), before crop and subsampling.
    pub input: (usize, usize),
    /// Base image size after crop and subsampling: the pyramid's level 0.
    pub base: (usize, usize),
    /// Band sizes (width, height), finest first.
    pub bands: Vec<(usize, usize)>,
    pub masks: Vec<Mask>,
}

impl FeatureSpec {
    /// Validates `config` for `width` x `height` input images. An image too small for the
    /// pyramid is an error naming its size and the smallest accepted size.
    pub fn new(config: &FeatureConfig, width: usize, height: usize) -> Result<FeatureSpec> {
        config.validate()?;
        let [l, r, t, b] = config.crop.map(|v| v as usize);
        let (min_w, min_h) = Self::min_input_size(config);
        if width < min_w || height < min_h {
            return Err(Error::ImageTooSmall {
                source_name: "image".into(),
                width,
                height,
                min_width: min_w,
                min_height: min_h,
                what: config.summary(),
            });
        }
        let mut base = (width - l - r, height - t - b);
        for _ in 0..config.subsample {
            base = (base.0.div_ceil(2), base.1.div_ceil(2));
        }
        let bands = band_sizes(config.scale_dist, config.scales as usize, base.0, base.1);
        Ok(FeatureSpec {
            config: config.clone(),
            input: (width, height),
            base,
            bands,
            masks: mask_table(config.grid, &config.orders),
        })
    }

    /// The smallest input (width, height) the configuration accepts: every band at least
    /// (2r+1) x (2r+1), after crop and subsampling.
    pub fn min_input_size(config: &FeatureConfig) -> (usize, usize) {
        let side = 2 * config.grid.radius() + 1;
        let halvings = halvings_to_last_band(config.scale_dist, config.scales.max(1) as usize)
            + config.subsample;
        let m = min_size_for(side, halvings);
        let [l, r, t, b] = config.crop.map(|v| v as usize);
        (m + l + r, m + t + b)
    }

    /// Features per band (the mask count).
    pub fn masks_len(&self) -> usize {
        self.masks.len()
    }

    /// Length of one image's feature vector: masks, times scales with `combine = "concat"`.
    pub fn image_len(&self) -> usize {
        let per_band = self.masks.len();
        match self.config.combine {
            Combine::Add => per_band,
            Combine::Concat => per_band * self.bands.len(),
        }
    }

    /// Length of one sample's feature vector: twice [`Self::image_len`] for `stereo = "concat"`.
    pub fn descriptor_len(&self) -> usize {
        descriptor_len(&self.config)
    }

    /// Column names of a feature vector: `f{i}`, `s{band}_f{i}` (combine concat), with `l_`/`r_`
    /// prefixes for stereo concat.
    pub fn feature_names(&self) -> Vec<String> {
        feature_names(&self.config)
    }
}

/// Descriptor length of a configuration (independent of the image size).
pub fn descriptor_len(config: &FeatureConfig) -> usize {
    let per_band = mask_table(config.grid, &config.orders).len();
    let image = match config.combine {
        Combine::Add => per_band,
        Combine::Concat => per_band * config.scales as usize,
    };
    match config.stereo {
        Stereo::Concat => 2 * image,
        _ => image,
    }
}

/// Column names of a configuration's feature vector (see [`FeatureSpec::feature_names`]).
pub fn feature_names(config: &FeatureConfig) -> Vec<String> {
    let per_band = mask_table(config.grid, &config.orders).len();
    let image: Vec<String> = match config.combine {
        Combine::Add => (0..per_band).map(|i| format!("f{i}")).collect(),
        Combine::Concat => (0..config.scales as usize)
            .flat_map(|s| (0..per_band).map(move |i| format!("s{s}_f{i}")))
            .collect(),
    };
    match config.stereo {
        Stereo::Concat => image
            .iter()
            .map(|n| format!("l_{n}"))
            .chain(image.iter().map(|n| format!("r_{n}")))
            .collect(),
        _ => image,
    }
}
