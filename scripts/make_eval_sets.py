#!/usr/bin/env python3
"""The evaluation sets of `vctx eval` (tests/data/eval/), cut from the CC0 photos in data/:

    pip install numpy opencv-python-headless
    python3 scripts/make_eval_sets.py

Eight contexts (brick, grass, gravel, camera, coffee, chelsea, astronaut, rocket), each a
photo seen through 96x96 windows. Training windows come from the left half of a photo, test
windows from the right half, so no test pixel was seen in training.

- distance/: training windows at 1x; test windows at 1x, sqrt2x and 2x the distance, i.e. cut
  from 96, 136 and 192 pixel squares and reduced to 96x96 with OpenCV's area filter
  (INTER_AREA: each output pixel the mean of the input area it covers, no aliasing).
- same/: more training and test windows, all at 1x (same-distance recognition).

Positions come from a seeded generator, so the sets are reproducible. Colour photos are
converted to gray with OpenCV's luma before cutting.
"""
import os

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OUT = os.path.join(ROOT, "tests", "data", "eval")
CONTEXTS = ["brick", "grass", "gravel", "camera", "coffee", "chelsea", "astronaut", "rocket"]
WIN = 96
ZOOMS = [("1x", 1.0), ("sqrt2x", 2 ** 0.5), ("2x", 2.0)]


def gray(name):
    img = cv2.imread(os.path.join(ROOT, "data", f"{name}.png"), cv2.IMREAD_UNCHANGED)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def windows(img, half, side, n, rng):
    """n squares of `side` pixels inside the left (half=0) or right (half=1) half."""
    h, w = img.shape
    x0, x1 = (0, w // 2) if half == 0 else (w // 2, w)
    out = []
    for _ in range(n):
        x = int(rng.integers(x0, x1 - side + 1))
        y = int(rng.integers(0, h - side + 1))
        crop = img[y:y + side, x:x + side]
        if side != WIN:
            crop = cv2.resize(crop, (WIN, WIN), interpolation=cv2.INTER_AREA)
        out.append(crop)
    return out


def write(path, imgs):
    os.makedirs(path, exist_ok=True)
    for i, im in enumerate(imgs):
        cv2.imwrite(os.path.join(path, f"{i:02d}.png"), im, [cv2.IMWRITE_PNG_COMPRESSION, 9])


rng = np.random.default_rng(20261216)
for name in CONTEXTS:
    img = gray(name)
    write(os.path.join(OUT, "distance", "train", name), windows(img, 0, WIN, 10, rng))
    for zname, z in ZOOMS:
        side = int(round(WIN * z))
        write(os.path.join(OUT, "distance", f"test_{zname}", name), windows(img, 1, side, 6, rng))
    write(os.path.join(OUT, "same", "train", name), windows(img, 0, WIN, 16, rng))
    write(os.path.join(OUT, "same", "test", name), windows(img, 1, WIN, 8, rng))
print("wrote", OUT)
