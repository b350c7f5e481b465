"""vctx: visual context classification from camera frames.

Band-pass pyramids and autocorrelation features (``Extractor``), a Fisher LDA classifier with
a calibrated novelty test that learns on-line (``Model``), in Rust, over numpy arrays. Models
are the same files as the ``vctx`` command line's.

    >>> import numpy as np, vctx
    >>> ex = vctx.Extractor()                       # the default configuration
    >>> ex.extract(np.full((48, 64), 128, np.uint8)).shape
    (35,)
"""
from ._vctx import Classification, Config, Extractor, Model, VctxError, __version__

#: The feature part of a configuration is a ``Config`` too (its ``[features]`` section).
FeatureConfig = Config

__all__ = ["Classification", "Config", "FeatureConfig", "Extractor", "Model", "VctxError", "__version__"]
