"""vctx: visual context classification from camera frames.

Band-pass pyramids and autocorrelation features (``Extractor``), a Fisher LDA classifier with
a calibrated novelty test that learns on-line (``Model``), in Rust, over numpy arrays. Models
are the same files as the ``vctx`` command line's.

    >>> import numpy as np, vctx
    >>> ex = vctx.Extractor()                       # the default configuration
    >>> ex.extract(np.full((48, 64), 128, np.uint8)).shape
    (210,)
"""
import csv
import json
import os

from ._vctx import Classification, Config, Extractor, Model, VctxError, __version__, _tune

#: The feature part of a configuration is a ``Config`` too (its ``[features]`` section).
FeatureConfig = Config

#: File extensions read as images in a class folder (as the command line's).
IMAGE_EXTENSIONS = {"png", "jpg", "jpeg", "pgm", "ppm", "pnm", "pbm", "bmp", "tif", "tiff", "webp"}


def labelled(source):
    """(path, label) pairs of a label source, as ``vctx train --labels`` reads it: a manifest
    CSV with ``path`` and ``label`` columns (relative paths from the manifest's folder), or a
    folder ``DIR/<label>/<images>`` (labels and files sorted by name; hidden files and
    non-images skipped)."""
    source = os.fspath(source)
    if os.path.isdir(source):
        items = []
        for label in sorted(os.listdir(source)):
            d = os.path.join(source, label)
            if label.startswith(".") or not os.path.isdir(d):
                continue
            for f in sorted(os.listdir(d)):
                ext = f.rsplit(".", 1)[-1].lower() if "." in f else ""
                if not f.startswith(".") and ext in IMAGE_EXTENSIONS:
                    items.append((os.path.join(d, f), label))
        return items
    base = os.path.dirname(source)
    with open(source, newline="") as fh:
        rows = csv.DictReader(fh)
        if not rows.fieldnames or "path" not in rows.fieldnames or "label" not in rows.fieldnames:
            raise VctxError(f"{source}: a manifest needs a header with path and label columns")
        return [(os.path.join(base, r["path"]), r["label"]) for r in rows]


def tune(train, objective="same", folds=5, budget=None, threads=0):
    """``vctx tune``: every candidate configuration scored on your labelled frames by
    cross-validation over contiguous blocks of each class's frames, in their (time) order.

    ``train``: a manifest CSV or a class folder (see :func:`labelled`), or a list of
    (image path, label) pairs in time order. ``objective``: "same" (the held-out frames as
    they are), "distance" (their views from 2x the distance) or "both". ``budget``: seconds
    after which the remaining feature configurations are not scored.

    Returns a dict: ``rows`` (best first; each with ``name``, ``accuracy``, ``spread``,
    ``folds``, ``features_per_second``, ``note``, ``features``, ``classifier``), ``best``
    (the best row's name), ``best_toml`` (the best configuration with the table as
    comments, what ``vctx tune -o`` writes), ``table`` (the table as text), and ``objective``,
    ``folds``, ``frames``, ``classes``, ``seconds``."""
    items = labelled(train) if isinstance(train, (str, os.PathLike)) else [(os.fspath(p), str(l)) for p, l in train]
    report, best_toml, table = _tune(items, objective, folds, budget, threads)
    report = json.loads(report)
    for row in report["rows"]:
        c = row.pop("candidate")
        row["name"], row["features"], row["classifier"] = c["name"], c["features"], c["classifier"]
    report["best"] = report["rows"][0]["name"]
    report["best_toml"], report["table"] = best_toml, table
    return report


__all__ = ["Classification", "Config", "FeatureConfig", "Extractor", "Model", "VctxError", "__version__", "labelled", "tune"]
