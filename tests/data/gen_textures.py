#!/usr/bin/env python3
"""Small labelled image set for the end-to-end CLI tests: 48x48 windows of the CC0 textures
in data/ (brick, grass, gravel), 6 training and 3 test windows per class, written as
tests/data/textures/{train,test}/<label>/NN.png.   python3 tests/data/gen_textures.py"""
import os

import cv2

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
for label in ["brick", "grass", "gravel"]:
    img = cv2.imread(os.path.join(ROOT, "data", f"{label}.png"), cv2.IMREAD_GRAYSCALE)
    for split, rows, n in [("train", range(0, 256, 48), 6), ("test", range(300, 512 - 48, 48), 3)]:
        d = os.path.join(HERE, "textures", split, label)
        os.makedirs(d, exist_ok=True)
        for i in range(n):
            y = list(rows)[i % len(rows)]
            x = 40 + 97 * (i // len(rows)) + 53 * i % 300
            cv2.imwrite(os.path.join(d, f"{i:02d}.png"), img[y:y + 48, x:x + 48])
print("wrote tests/data/textures")
