#!/usr/bin/env python3
"""Golden values for vctx's tests, computed once with OpenCV and numpy and committed.

    pip install numpy opencv-python-headless
    python3 tests/data/gen_golden.py      # writes tests/data/pyramid_golden.json, features_golden.json

pyramid_golden.json: cv2.pyrDown / cv2.pyrUp on seeded random f64 images of odd and even sizes.
features_golden.json: feature vectors of SPEC §2-§3 from an independent numpy implementation
(itertools for the masks, cv2 for the octave pyramid, numpy slicing for the sums) on a seeded
image, for several configurations. The Rust tests never run Python.
"""
import itertools
import json
import os

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def pyramid_cases():
    rng = np.random.default_rng(20261214)
    sizes = [(1, 1), (1, 2), (2, 1), (2, 2), (3, 3), (4, 5), (5, 4), (7, 9), (8, 8), (13, 6),
             (16, 17), (31, 30)]
    cases = []
    for h, w in sizes:
        img = rng.random((h, w))
        down = cv2.pyrDown(img)
        ups = []
        for uh, uw in {(2 * h, 2 * w), (2 * h - 1, 2 * w - 1), (2 * h, 2 * w - 1), (2 * h - 1, 2 * w)}:
            up = cv2.pyrUp(img, dstsize=(uw, uh))
            ups.append({"h": uh, "w": uw, "data": up.ravel().tolist()})
        ups.sort(key=lambda u: (u["h"], u["w"]))
        cases.append({"h": h, "w": w, "input": img.ravel().tolist(),
                      "down_h": down.shape[0], "down_w": down.shape[1],
                      "down": down.ravel().tolist(), "up": ups})
    return cases


# ---- an independent implementation of SPEC §2-§3 ----

def masks(r, orders):
    pts = [(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1)]
    out = []
    for k in orders:
        seen = set()
        for combo in itertools.combinations_with_replacement(pts, k):
            allp = sorted([(0, 0)] + list(combo))
            key = tuple((p[0] - allp[0][0], p[1] - allp[0][1]) for p in allp)
            if key not in seen:
                seen.add(key)
                out.append(list(combo))
    return out


K = np.array([1, 4, 6, 4, 1], dtype=np.float64) / 16.0


def blur(img):
    # separable binomial, reflect-101 (OpenCV's BORDER_REFLECT_101 == BORDER_DEFAULT)
    return cv2.sepFilter2D(img, cv2.CV_64F, K, K, borderType=cv2.BORDER_REFLECT_101)


def bands(img, scales, dist, filt):
    out = []
    if dist == "octave":
        g = [img]
        for _ in range(scales):
            g.append(cv2.pyrDown(g[-1]))
        for k in range(scales):
            if filt == "laplace":
                h, w = g[k].shape
                out.append(g[k] - cv2.pyrUp(g[k + 1], dstsize=(w, h)))
            else:
                out.append(g[k])
    else:
        g = blur(img)
        for k in range(scales):
            n1 = blur(g)
            if k % 2 == 0:
                low, nxt = n1, n1
            else:
                low = blur(n1)
                nxt = low[::2, ::2]
            out.append(g - low if filt == "laplace" else g)
            g = nxt
    return out


def band_features(b, r, ms, kind, border, normalize, intensity, base_pixels):
    b = b.copy()
    if kind == "acv":
        b = b - b.mean()
    h, w = b.shape
    if border == "zero":
        b = np.pad(b, r)
        y0, y1, x0, x1 = r, r + h, r, r + w
    else:
        y0, y1, x0, x1 = r, h - r, r, w - r
    n = (y1 - y0) * (x1 - x0)
    ref = b[y0:y1, x0:x1]
    rms = np.sqrt((ref * ref).sum() / n)
    f = []
    for m in ms:
        p = ref.copy()
        for dy, dx in m:
            p = p * b[y0 + dy:y1 + dy, x0 + dx:x1 + dx]
        s = p.sum()
        v = s / n if normalize == "mean" else s / base_pixels
        if intensity == "rms":
            v = v / rms ** (len(m) + 1)
        f.append(v)
    return np.array(f)


def features(img, cfg):
    r = 1 if cfg["grid"] == "3x3" else 2
    ms = masks(r, cfg["orders"])
    l, rr, t, bb = cfg["crop"]
    img = img[t:img.shape[0] - bb, l:img.shape[1] - rr]
    for _ in range(cfg["subsample"]):
        img = cv2.pyrDown(img)
    base = img.shape[0] * img.shape[1]
    vs = [band_features(b, r, ms, cfg["features"], cfg["border"], cfg["normalize"],
                        cfg["intensity"], base)
          for b in bands(img, cfg["scales"], cfg["scale_dist"], cfg["filter"])]
    return (np.sum(vs, axis=0) if cfg["combine"] == "add" else np.concatenate(vs)).tolist()


DEFAULT = dict(features="acf", grid="3x3", scales=6, scale_dist="half_octave", filter="laplace",
               orders=[0, 1, 2], border="valid", normalize="mean", intensity="none",
               combine="add", crop=[0, 0, 0, 0], subsample=0)

VARIANTS = [
    {},
    {"grid": "5x5"},
    {"scale_dist": "octave", "scales": 3},
    {"scale_dist": "octave", "scales": 4, "filter": "gauss", "grid": "5x5"},
    {"filter": "gauss", "scales": 3},
    {"features": "acv", "border": "zero"},
    {"normalize": "sum", "combine": "concat", "scales": 3},
    {"intensity": "rms", "features": "acv", "scales": 4},
    {"crop": [3, 2, 1, 4], "subsample": 1, "scales": 3},
    {"orders": [1, 2], "grid": "5x5", "scales": 1, "border": "zero"},
    {"scales": 1},
]


def feature_cases():
    rng = np.random.default_rng(7)
    h, w = 45, 61
    # a smooth pattern plus noise, so that every band has structure
    yy, xx = np.mgrid[0:h, 0:w]
    img = 0.5 + 0.25 * np.sin(xx / 3.0) * np.cos(yy / 5.0) + 0.2 * rng.random((h, w))
    cases = []
    for v in VARIANTS:
        cfg = dict(DEFAULT, **v)
        cases.append({"config": cfg, "features": features(img, cfg)})
    return {"h": h, "w": w, "image": img.ravel().tolist(), "cases": cases,
            "mask_counts": {"3x3": len(masks(1, [0, 1, 2])), "5x5": len(masks(2, [0, 1, 2]))},
            "masks_3x3": masks(1, [0, 1, 2])}


if __name__ == "__main__":
    with open(os.path.join(HERE, "pyramid_golden.json"), "w") as f:
        json.dump({"opencv": cv2.__version__, "cases": pyramid_cases()}, f)
    with open(os.path.join(HERE, "features_golden.json"), "w") as f:
        json.dump(dict(opencv=cv2.__version__, numpy=np.__version__, **feature_cases()), f)
    print("wrote pyramid_golden.json and features_golden.json")
