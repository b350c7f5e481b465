"""scikit-learn estimators over vctx.

``VctxClassifier`` is vctx's linear Bayesian classifier (SPEC §4) on feature vectors: it drops
into pipelines, grid searches and cross-validation. ``VctxFeatures`` turns frames (2-D or
colour arrays) into vctx feature vectors, so ``make_pipeline(VctxFeatures(), VctxClassifier())``
classifies images.
"""
import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, TransformerMixin
from sklearn.utils.validation import check_is_fitted

from . import Extractor, Model


class VctxFeatures(TransformerMixin, BaseEstimator):
    """Frames to feature vectors. ``config``: TOML text (None: the defaults)."""

    def __init__(self, config=None, encoding=None, threads=0):
        self.config = config
        self.encoding = encoding
        self.threads = threads

    def fit(self, X, y=None):
        self.extractor_ = Extractor(self.config, threads=self.threads)
        return self

    def transform(self, X):
        check_is_fitted(self, "extractor_")
        return np.vstack([self.extractor_.extract(f, encoding=self.encoding) for f in X])


class VctxClassifier(ClassifierMixin, BaseEstimator):
    """vctx's Fisher LDA classifier on feature vectors (rows of X).

    ``config``: TOML text of the classifier settings (and the feature configuration the
    vectors were made with; its descriptor length must match X's columns). ``mode``:
    transformed, complete or euclidean (None: the configuration's)."""

    def __init__(self, config=None, mode=None):
        self.config = config
        self.mode = mode

    def fit(self, X, y):
        X = np.ascontiguousarray(X, dtype=np.float64)
        y = np.asarray(y)
        self.classes_ = np.unique(y)
        self.model_ = Model(self.config)
        if X.shape[1] != self.model_.config.descriptor_len:
            raise ValueError(
                f"X has {X.shape[1]} features; the configuration gives {self.model_.config.descriptor_len}"
            )
        self.model_.train(X, [str(v) for v in y])
        self._names = [str(c) for c in self.classes_]
        return self

    def _classify(self, X):
        check_is_fitted(self, "model_")
        return self.model_.classify(np.ascontiguousarray(X, dtype=np.float64), mode=self.mode)

    def _reorder(self, a):
        names = self.model_.classes
        return a[:, [names.index(n) for n in self._names]]

    def predict(self, X):
        names = self._classify(X).classes
        lookup = dict(zip(self._names, self.classes_))
        return np.array([lookup[n] for n in names])

    def predict_proba(self, X):
        return self._reorder(self._classify(X).posteriors)

    def decision_function(self, X):
        """Minus the distance to each class (larger is nearer), in ``classes_`` order."""
        return -self._reorder(self._classify(X).distances)

    def transform(self, X):
        """The rows of X in the LDA space (the first M - 1 discriminant axes)."""
        check_is_fitted(self, "model_")
        return self.model_.transform(np.ascontiguousarray(X, dtype=np.float64))
