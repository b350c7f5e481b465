#!/usr/bin/env python3
"""Golden values for the LDA test, computed once with scikit-learn and committed.

    pip install numpy scikit-learn
    python3 tests/data/gen_lda_golden.py      # writes tests/data/lda_golden.json

Seeded Gaussian classes in D = 6 (M = 4 classes, unequal counts and covariances);
LinearDiscriminantAnalysis(solver="eigen").fit(X, y).transform(X) with all M - 1 axes.
"""
import json
import os

import numpy as np
import sklearn
from sklearn.discriminant_analysis import LinearDiscriminantAnalysis

HERE = os.path.dirname(os.path.abspath(__file__))
rng = np.random.default_rng(1998)
D, counts = 6, [30, 22, 41, 17]
X, y = [], []
for k, n in enumerate(counts):
    mean = rng.normal(0, 3, D) + 100.0  # an offset, so the shift matters
    a = rng.normal(0, 1, (D, D))
    X.append(rng.normal(0, 1, (n, D)) @ a * 0.5 + mean)
    y += [k] * n
X = np.vstack(X)
y = np.array(y)
lda = LinearDiscriminantAnalysis(solver="eigen").fit(X, y)
Z = lda.transform(X)
with open(os.path.join(HERE, "lda_golden.json"), "w") as f:
    json.dump({"sklearn": sklearn.__version__, "X": X.tolist(), "y": y.tolist(),
               "transform": Z.tolist(), "predict": lda.predict(X).tolist()}, f)
print("wrote lda_golden.json", Z.shape)
