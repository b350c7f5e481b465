#!/usr/bin/env python3
"""Golden values for the ill-conditioned LDA test, computed once with scikit-learn and committed.

    cargo build --release && pip install numpy scikit-learn
    python3 tests/data/gen_lda_ill_golden.py      # writes tests/data/lda_ill_golden.json

Features: vctx's own (`vctx features`) of the eval images (tests/data/eval/same), under a
3-scale Gauss pyramid (raw within-class eigenvalues spread over > 1e13) and the default
configuration. Two training sets each: all 16 windows per context (N - M > D) and 3 per
context (N - M = 16 < D = 35, rank lost for lack of samples). The reference is
LinearDiscriminantAnalysis(solver="svd"), whose rank test works on the standardised
within-class data like SPEC 4.2; its `tol` is set between the singular values numpy's
matrix_rank tolerance keeps and drops, so both keep the same rank. Also the OAS shrinkage of
the standardised class-centred samples (sklearn.covariance.OAS), for shrinkage = "auto".
"""
import csv, io, json, os, subprocess

import numpy as np
import sklearn
from sklearn.covariance import OAS
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
EXE = os.path.join(ROOT, "target", "release", "vctx")
CONFIGS = {"gauss_3": '[features]\nfilter = "gauss"\nscales = 3\n', "default": ""}


def features(cfg, split):
    d = os.path.join(HERE, "eval", "same", split)
    paths, labels = [], []
    for lab in sorted(os.listdir(d)):
        for f in sorted(os.listdir(os.path.join(d, lab))):
            paths.append(os.path.join(d, lab, f))
            labels.append(lab)
    out = subprocess.run([EXE, "features", "--config", "-"] + paths, input=cfg, capture_output=True, text=True, check=True).stdout
    rows = list(csv.reader(io.StringIO(out)))[1:]
    return np.array([[float(v) for v in r[1:]] for r in rows]), labels, [os.path.relpath(p, HERE) for p in paths]


def rank_tol(X, y):
    """sklearn svd-solver singular values of the standardised within data, and numpy's rank."""
    classes = sorted(set(y))
    y = np.array(y)
    Xc = np.vstack([X[y == k] - X[y == k].mean(0) for k in classes])
    std = Xc.std(axis=0)
    std[std == 0] = 1.0
    n, m = len(X), len(classes)
    Z = np.sqrt(1.0 / (n - m)) * (Xc / std)
    S = np.linalg.svd(Z, compute_uv=False)
    # SPEC 4.2: eigenvalues of C (here S^2) above D * 2^-52 * max.
    keep = S ** 2 > X.shape[1] * np.finfo(float).eps * S[0] ** 2
    r = int(keep.sum())
    tol = np.sqrt(S[r - 1] * S[r]) if r < len(S) else S[-1] * 0.5
    spread = (S[0] / S[r - 1]) ** 2
    return float(tol), r, float(spread), Z


golden = {"sklearn": sklearn.__version__, "cases": []}
for name, cfg in CONFIGS.items():
    Xtr, ytr, ptr = features(cfg, "train")
    Xte, yte, pte = features(cfg, "test")
    for per in [16, 3]:
        idx = [i for i, lab in enumerate(ytr) if ytr[: i + 1].count(lab) <= per]
        X, y = Xtr[idx], [ytr[i] for i in idx]
        tol, r, spread, Z = rank_tol(X, y)
        lda = LinearDiscriminantAnalysis(solver="svd", tol=tol).fit(X, y)
        classes = list(lda.classes_)
        proto = lda.transform(lda.means_)
        Zt = lda.transform(Xte)
        dist = np.sqrt(((Zt[:, None, :] - proto[None]) ** 2).sum(-1))
        oas = OAS().fit(Z).shrinkage_
        yy = np.array(y)
        W = sum(np.cov(X[yy == k].T, bias=True) * (yy == k).sum() for k in classes) / (len(X) - len(classes))
        ev = np.linalg.eigvalsh(W)
        raw_spread = float(ev[-1] / ev[ev > ev[-1] * 1e-30][0])
        golden["cases"].append({
            "name": f"{name}_{per}_per_class", "config": cfg, "train": [ptr[i] for i in idx],
            "train_labels": y, "test": pte, "test_labels": yte, "classes": classes,
            "rank": r, "eigen_spread": spread, "raw_eigen_spread": raw_spread, "axes": int(Zt.shape[1]),
            "distances": dist.tolist(), "predict": lda.predict(Xte).tolist(),
            "accuracy": float((lda.predict(Xte) == np.array(yte)).mean()), "oas": float(oas),
        })
        print(name, per, "rank", r, "spread %.2e raw %.2e" % (spread, raw_spread), "acc %.4f" % golden["cases"][-1]["accuracy"], "oas %.4f" % oas)
with open(os.path.join(HERE, "lda_ill_golden.json"), "w") as f:
    json.dump(golden, f)
