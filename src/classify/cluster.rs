//! On-line unsupervised learning (SPEC §5): each sample either joins the nearest class or, when
//! it lies beyond that class's border, founds a new one.
//!
//! Choices where the SPEC is open (also in the README):
//! - A new class is named by the next free id: the smallest integer n ≥ (number of classes)
//!   whose decimal form is not yet a class name, so the first clustered class of an empty
//!   model is "0".
//! - The bootstrap (fewer than two classes) measures Mahalanobis distances under the class's
//!   covariance shrunk with α = max(α, 0.1) and applies the `within` border whatever `border`
//!   says. While no covariance exists at all (every class holds a single sample, or all samples
//!   of the classes are identical) distances and borders are taken in the raw feature space;
//!   a one-sample class has zero spread, so its `within` border is 0.
//! - Reaching `max_classes` does not fail (SPEC §5.1): a sample beyond its nearest class's
//!   border is then assigned to that class, not trained, and flagged `capped`.

use super::lda::{argmin, Lda, Space};
use super::model::Model;
use crate::config::{ClusterBorder, ClusterConfig, Update};
use crate::error::{Error, Result};

/// SPEC §5 `α = max(α, 0.1)` of the one-class bootstrap.
pub const BOOTSTRAP_SHRINKAGE: f64 = 0.1;

/// What clustering one sample did.
#[derive(Clone, Debug, PartialEq)]
pub struct Clustered {
    /// The class (index into [`Model::class_names`]) the sample was assigned to or founded.
    pub class: usize,
    /// Whether the sample founded a new class.
    pub new: bool,
    /// Distances to the classes that existed before the sample (inf for classes without samples).
    pub distances: Vec<f64>,
    /// Distance to the nearest existing class (inf for the first sample of an empty model).
    pub distance: f64,
    /// The border of the nearest class the distance was compared with.
    pub border: f64,
    /// Whether the sample was trained into its class.
    pub trained: bool,
    /// The space distances were measured in.
    pub space: Space,
    /// The sample lay beyond the border but the model already has `max_classes` classes: it
    /// was assigned to the nearest class, not trained.
    pub capped: bool,
}

impl Model {
    /// The name a new clustered class gets: the next free id.
    pub fn next_class_name(&self) -> String {
        let mut n = self.stats.classes.len();
        while self.stats.class_index(&n.to_string()).is_some() {
            n += 1;
        }
        n.to_string()
    }

    /// Trains a sample into an existing class by index (e.g. the extra views of a new class).
    pub fn train_index(&mut self, class: usize, x: &[f64], source: &str) -> Result<()> {
        if class >= self.stats.classes.len() {
            return Err(Error::Classifier(format!(
                "class index {class} out of range: the model has {} classes",
                self.stats.classes.len()
            )));
        }
        let x = self.prepared(x).into_owned();
        self.train_into(class, &x, source)
    }

    /// Trains a sample into a new class (named `name` or the next free id), as clustering does
    /// when a sample lies beyond every border; returns its index.
    pub fn train_new(&mut self, name: Option<&str>, x: &[f64], source: &str) -> Result<usize> {
        let name = match name {
            Some(n) => {
                if self.stats.class_index(n).is_some() {
                    return Err(Error::Classifier(format!(
                        "cannot create class {n:?}: the model already has a class of that name"
                    )));
                }
                n.to_string()
            }
            None => self.next_class_name(),
        };
        self.train_as(&name, x, source, true)
    }

    /// Distances and the space they live in, for clustering: the configured mode's space with
    /// two or more classes, the bootstrap otherwise (module docs).
    fn cluster_space(&mut self) -> Result<(Lda, Space)> {
        let cfg = self.config.classifier.clone();
        let populated = self.stats.classes.iter().filter(|c| c.count > 0).count();
        let n = self.stats.total() as usize;
        if populated >= 2 && n > populated {
            let space = Space::of(cfg.mode);
            match self.lda() {
                Ok(l) if l.has_space(space) => return Ok((l.clone(), space)),
                Ok(_) | Err(Error::NonFinite { .. }) | Err(Error::Classifier(_)) => {}
                Err(e) => return Err(e),
            }
        } else if populated == 1 && n > 1 {
            match Lda::fit(&self.stats, &cfg, BOOTSTRAP_SHRINKAGE) {
                Ok(l) if l.has_space(Space::Whitened) => return Ok((l, Space::Whitened)),
                Ok(_) | Err(Error::NonFinite { .. }) | Err(Error::Classifier(_)) => {}
                Err(e) => return Err(e),
            }
        }
        Ok((Lda::raw(&self.stats, &cfg), Space::Raw))
    }

    /// Distances of a sample to every class (inf for classes without samples) in the space
    /// clustering measures them in, without training anything.
    pub fn cluster_distances(&mut self, x: &[f64], source: &str) -> Result<Vec<f64>> {
        super::stats::check_sample(x, self.dim(), source)?;
        let n = self.stats.classes.len();
        if self.stats.total() == 0 {
            return Ok(vec![f64::INFINITY; n]);
        }
        let (lda, space) = self.cluster_space()?;
        let local = lda.space_distances(x, space, source)?;
        Ok(lda.by_model_class(&local, n, f64::INFINITY))
    }

    /// Clusters one sample under `cfg` (SPEC §5): distances to all classes, the border of the
    /// nearest, then a new class or an assignment (trained per `cfg.update`).
    pub fn cluster(&mut self, x: &[f64], cfg: &ClusterConfig, source: &str) -> Result<Clustered> {
        super::stats::check_sample(x, self.dim(), source)?;
        let n_classes = self.stats.classes.len();
        let populated = self.stats.classes.iter().filter(|c| c.count > 0).count();
        if populated == 0 {
            let class = self.train_new(None, x, source)?;
            return Ok(Clustered {
                class,
                new: true,
                distances: vec![f64::INFINITY; n_classes],
                distance: f64::INFINITY,
                border: 0.0,
                trained: true,
                space: Space::Raw,
                capped: false,
            });
        }
        let (lda, space) = self.cluster_space()?;
        let local = lda.space_distances(x, space, source)?;
        let nearest = argmin(&local);
        let k = lda.classes()[nearest];
        let distances = lda.by_model_class(&local, n_classes, f64::INFINITY);
        // Fewer than two classes: the bootstrap's within rule, whatever the configured border.
        let rule = if populated < 2 {
            ClusterBorder::Within
        } else {
            cfg.border
        };
        let border = match rule {
            ClusterBorder::Within => {
                lda.within_border(&self.stats, nearest, space, cfg.within_sigmas)?
            }
            ClusterBorder::Between => lda.between_border(nearest, space),
            ClusterBorder::None => f64::INFINITY,
            ClusterBorder::Novelty => {
                return Err(Error::invalid(
                    "cluster.border",
                    "novelty",
                    "none | between | within for one sample at a time (border novelty needs a stream: classify::online::Clusterer)",
                ))
            }
        };
        let distance = local[nearest];
        let full = self.stats.classes.len() >= self.config.classifier.max_classes as usize;
        if distance > border && full {
            return Ok(Clustered {
                class: k,
                new: false,
                distances,
                distance,
                border,
                trained: false,
                space,
                capped: true,
            });
        }
        if distance > border {
            let class = self.train_new(None, x, source)?;
            return Ok(Clustered {
                class,
                new: true,
                distances,
                distance,
                border,
                trained: true,
                space,
                capped: false,
            });
        }
        let trained = match cfg.update {
            Update::All => true,
            Update::New => self.stats.classes[k].clustered,
        };
        if trained {
            self.train_index(k, x, source)?;
        }
        Ok(Clustered {
            class: k,
            new: false,
            distances,
            distance,
            border,
            trained,
            space,
            capped: false,
        })
    }
}
