"""The Python module: frames from numpy (dtypes, strides, OpenCV's BGR), errors, models
shared with the command line, clustering, the scikit-learn estimators and sharded training on
Dask. The `vctx` binary is taken from $VCTX_BIN (default: target/release/vctx)."""
import csv
import io
import json
import os
import subprocess
import sys
import tomllib

import cv2
import numpy as np
import pytest

import vctx

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.environ.get("VCTX_BIN", os.path.join(ROOT, "target", "release", "vctx"))
TEXTURES = os.path.join(ROOT, "tests", "data", "textures")
DATA = os.path.join(ROOT, "data")


def cli(*args, stdin=None):
    r = subprocess.run([BIN, *args], capture_output=True, text=True, input=stdin)
    assert r.returncode == 0, r.stderr
    return r.stdout


def cli_features(path, config=None):
    args = ["features", path] + (["--config", config] if config else [])
    rows = list(csv.reader(io.StringIO(cli(*args))))
    return np.array([float(v) for v in rows[1][1:]])


#: The thesis preset: 35 features (6 bands added), the plain classifier; the synthetic-vector
#: tests are written for it.
THESIS = 'preset = "thesis"\n'


def frame(seed=0, h=60, w=80):
    rng = np.random.default_rng(seed)
    return (rng.random((h, w)) * 255).astype(np.uint8)


def test_a_numpy_frame_gives_the_features_of_the_same_pixels_as_a_png(tmp_path):
    f = frame(1)
    p = str(tmp_path / "f.png")
    cv2.imwrite(p, f)
    ex = vctx.Extractor()
    assert ex.descriptor_len == 210 and ex.backend == "cpu"  # the default: 6 x 35 concatenated
    np.testing.assert_array_equal(ex.extract(f), cli_features(p))
    # 16-bit and float frames: the same division by 65535 / the values as they are.
    f16 = (f.astype(np.uint16) * 257)
    np.testing.assert_array_equal(ex.extract(f16), ex.extract(f16.astype(np.float64) / 65535.0))
    f32 = (f / 255.0).astype(np.float32)
    np.testing.assert_array_equal(ex.extract(f32), ex.extract(f32.astype(np.float64)))


def test_f32_precision_agrees_with_f64_and_the_command_line(tmp_path):
    f = frame(3, 120, 160)
    p = str(tmp_path / "f.png")
    cv2.imwrite(p, f)
    cfg = tmp_path / "f32.toml"
    cfg.write_text('[features]\nprecision = "f32"\n')
    fast = vctx.Extractor(vctx.Config(cfg.read_text()))
    want = vctx.Extractor().extract(f)
    got = fast.extract(f)
    # The f32 engine's own features (not the f64 bits), the same as the command line's.
    assert not np.array_equal(got, want)
    # (SPEC §3's tolerance is absolute, on the scale of the products: cancelling features
    # near zero are held to the scale of the largest.)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-5 * np.abs(want).max())
    np.testing.assert_array_equal(got, cli_features(p, str(cfg)))


def test_opencv_bgr_and_rgb_frames_match_the_png_of_the_same_colour_pixels(tmp_path):
    bgr = cv2.imread(os.path.join(DATA, "coffee.png"), cv2.IMREAD_COLOR)[:120, :160]
    p = str(tmp_path / "c.png")
    cv2.imwrite(p, bgr)
    want = cli_features(p)
    ex = vctx.Extractor()
    np.testing.assert_array_equal(ex.extract(bgr, encoding="bgr8"), want)
    np.testing.assert_array_equal(ex.extract(bgr[:, :, ::-1], encoding="rgb8"), want)
    bgra = cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    np.testing.assert_array_equal(ex.extract(bgra, encoding="bgra8"), want)


def test_strided_views_are_read_as_they_are():
    big = frame(2, 90, 120)
    ex = vctx.Extractor()
    view = big[5:70, 10:100]  # rows 120 apart: read in place
    assert not view.flags["C_CONTIGUOUS"]
    np.testing.assert_array_equal(ex.extract(view), ex.extract(np.ascontiguousarray(view)))
    cols = big[:, ::2]  # columns not adjacent: copied
    np.testing.assert_array_equal(ex.extract(cols), ex.extract(np.ascontiguousarray(cols)))
    batch = np.stack([frame(s) for s in range(3)])
    b = ex.extract_batch(batch)
    assert b.shape == (3, 210)
    for i in range(3):
        np.testing.assert_array_equal(b[i], ex.extract(batch[i]))
    np.testing.assert_array_equal(ex.extract_batch([batch[0], batch[1]]), b[:2])


def test_bad_frames_raise_vctx_errors_with_its_messages():
    ex = vctx.Extractor()
    with pytest.raises(vctx.VctxError, match="uint8, uint16, float32 or float64"):
        ex.extract(frame().astype(np.int32))
    with pytest.raises(vctx.VctxError, match="frame shape"):
        ex.extract(np.zeros(100, np.uint8))
    with pytest.raises(vctx.VctxError, match="frame shape"):
        ex.extract(np.zeros((40, 40, 2), np.uint8), encoding="rgb8")
    bad = frame().astype(np.float64)
    bad[3, 4] = np.nan
    with pytest.raises(vctx.VctxError, match="finite"):
        ex.extract(bad)
    with pytest.raises(vctx.VctxError, match="needs at least"):
        ex.extract(np.zeros((8, 8), np.uint8))
    with pytest.raises(vctx.VctxError, match="encoding"):
        ex.extract(frame(), encoding="yuv")
    with pytest.raises(vctx.VctxError, match="scales"):
        vctx.Config("[features]\nscales = 40\n")
    with pytest.raises(vctx.VctxError, match="backend"):
        vctx.Extractor(backend="tpu")


def labelled(split):
    items = []
    for label in sorted(os.listdir(os.path.join(TEXTURES, split))):
        d = os.path.join(TEXTURES, split, label)
        for f in sorted(os.listdir(d)):
            items.append((os.path.join(d, f), label))
    return items


def features_of(items, ex):
    return np.vstack([ex.extract(cv2.imread(p, cv2.IMREAD_GRAYSCALE)) for p, _ in items])


def test_models_round_trip_between_python_and_the_command_line(tmp_path):
    ex = vctx.Extractor()
    train, test = labelled("train"), labelled("test")
    m = vctx.Model()
    # Band-shift training as the command line does it: each frame's views, its label.
    for p, l in train:
        v = ex.extract_shifts(cv2.imread(p, cv2.IMREAD_GRAYSCALE))
        assert v.shape == (3, 210)
        # Row 0 is the frame's own vector (computed with the wider pyramid: to rounding).
        np.testing.assert_allclose(v[0], ex.extract(cv2.imread(p, cv2.IMREAD_GRAYSCALE)), rtol=1e-12, atol=1e-18)
        m.train(v, [l] * len(v))
    assert m.classes == ["brick", "grass", "gravel"] and m.counts == [18, 18, 18]
    path = str(tmp_path / "py.vctx")
    m.save(path)
    X = features_of(test, ex)
    r = m.classify(X)
    out = list(csv.reader(io.StringIO(cli("classify", "--model", path, *[p for p, _ in test]))))
    assert [row[1] for row in out[1:]] == r["classes"]
    np.testing.assert_allclose(np.array([[float(v) for v in row[4:]] for row in out[1:]]), r["distances"], rtol=0, atol=0)
    # The other way: a model the CLI trained, loaded in Python.
    cpath = str(tmp_path / "cli.vctx")
    cli("train", "--labels", os.path.join(TEXTURES, "train"), "--model", cpath)
    c = vctx.Model.load(cpath)
    np.testing.assert_array_equal(c.classify(X)["distances"], r["distances"])
    assert vctx.Model.from_bytes(c.to_bytes()).classes == c.classes
    z = m.transform(X)
    assert z.shape == (len(test), 2)
    with pytest.raises(vctx.VctxError, match="checksum|truncated|magic"):
        vctx.Model.from_bytes(c.to_bytes()[:-3])


def test_reject_cluster_merge_and_statistics():
    ex = vctx.Extractor()
    rng = np.random.default_rng(3)
    m = vctx.Model(THESIS)
    base = {k: rng.normal(size=35) * 5 for k in "abc"}
    for k, mu in base.items():
        m.train(mu + rng.normal(size=(40, 35)), [k] * 40)
    far = np.full((1, 35), 200.0)
    r = m.classify(np.vstack([base["a"][None], far]), reject=True)
    assert r["classes"] == ["a", "unknown"] and r["novel"] == [False, True]
    assert r["novelty"][1] > r["threshold"] > r["novelty"][0]
    run = np.vstack([base["b"] + rng.normal(size=(3, 35)), far + rng.normal(size=(5, 35))])
    decided = m.cluster(run, border="novelty", extra=1)
    assert [d["status"] for d in decided] == ["known"] * 3 + ["founded"] * 3 + ["extra", "known"]
    assert decided[3]["new"] and decided[3]["class"] == "3"
    other = vctx.Model(THESIS)
    other.train(base["a"] + rng.normal(size=(10, 35)), ["a"] * 10)
    n = sum(m.counts)
    m.merge(other)
    assert sum(m.counts) == n + 10
    stats = {s["name"]: s for s in m.statistics()}
    assert stats["a"]["count"] == 50 and stats["a"]["scatter"].shape == (35, 35)
    with pytest.raises(vctx.VctxError, match="one label per row"):
        m.train(far, ["x", "y"])
    _ = ex


def test_sklearn_estimators_drop_into_pipelines():
    from sklearn.model_selection import cross_val_score
    from sklearn.pipeline import make_pipeline

    from vctx.sklearn import VctxClassifier, VctxFeatures

    items = labelled("train") + labelled("test")
    frames = [cv2.imread(p, cv2.IMREAD_GRAYSCALE) for p, _ in items]
    y = np.array([l for _, l in items])
    pipe = make_pipeline(VctxFeatures(), VctxClassifier())
    pipe.fit(frames, y)
    assert pipe.predict(frames[:3]).tolist() == y[:3].tolist()
    p = pipe.predict_proba(frames[:4])
    assert p.shape == (4, 3) and np.allclose(p.sum(1), 1)
    assert list(pipe.classes_) == ["brick", "grass", "gravel"]
    scores = cross_val_score(make_pipeline(VctxFeatures(), VctxClassifier()), frames, y, cv=3)
    assert scores.mean() > 0.6, scores
    clf = VctxClassifier().fit(VctxFeatures().fit(frames).transform(frames), y)
    assert clf.transform(VctxFeatures().fit(frames).transform(frames[:2])).shape == (2, 2)


def test_sharded_training_on_dask_equals_one_process():
    sys.path.insert(0, os.path.join(ROOT, "python", "examples"))
    import dask_train
    from distributed import Client, LocalCluster

    items = dask_train.labelled(os.path.join(TEXTURES, "train")) + dask_train.labelled(os.path.join(TEXTURES, "test"))
    single = vctx.Model.from_bytes(dask_train.train_shard(items, ""))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc, Client(lc) as client:
        merged = dask_train.sharded(client, items, "", shards=4)
    assert merged.counts == single.counts
    for a, b in zip(merged.statistics(), single.statistics()):
        assert a["name"] == b["name"]
        np.testing.assert_allclose(a["mean"], b["mean"], rtol=1e-12, atol=1e-12 * np.abs(b["mean"]).max())
        np.testing.assert_allclose(a["scatter"], b["scatter"], rtol=1e-12, atol=1e-12 * np.abs(b["scatter"]).max())
    ex = vctx.Extractor()
    X = features_of(items, ex)
    assert merged.classify(X)["classes"] == single.classify(X)["classes"]


def test_cluster_merges_a_class_founded_in_an_unseen_part_of_a_context():
    # A camera enters context "a" far from where it was taught, stays, then drifts back: the
    # class its first frames founded is merged into "a" (docs/NOVELTY.md, merge: off by
    # default, on here with the stream rules it was made for).
    rng = np.random.default_rng(4)
    m = vctx.Model(THESIS + "[novelty]\nmerge = true\ntrain_within = 2.0\nhold_frames = 1000000\n")
    mu = {k: rng.normal(size=35) * 20 for k in "ab"}
    for k, c in mu.items():
        m.train(c + rng.normal(size=(80, 35)), [k] * 80)
    tau = m.classify(mu["a"][None], reject=True)["threshold"]
    axis = np.zeros(35)
    axis[0] = 1.0
    start = np.sqrt(3.0 * tau)
    rows = [mu["a"] + (start + 0.01 * i) * axis for i in range(3)]
    rows += [mu["a"] + d * axis for d in np.arange(start, -0.01, -0.25)]
    decided = m.cluster(np.array(rows), border="novelty")
    statuses = [d["status"] for d in decided]
    assert statuses[:3] == ["merged"] * 3, statuses
    assert all(d["class"] == "a" for d in decided), decided
    assert "held" in statuses or "known" in statuses
    assert m.classes == ["a", "b"]


def test_classify_returns_a_classification_read_by_attribute_or_key():
    rng = np.random.default_rng(5)
    m = vctx.Model(THESIS)
    X = np.vstack([rng.normal(size=(12, 35)), rng.normal(size=(12, 35)) + 4.0])
    m.train(X, ["a"] * 12 + ["b"] * 12)
    r = m.classify(X[:3])
    assert isinstance(r, vctx.Classification) and len(r) == 3
    assert r.classes == r["classes"] == ["a", "a", "a"] and r.names == ["a", "b"]
    assert r.distances.shape == r.posteriors.shape == (3, 2)
    assert r.novelty is None and r.threshold is None and "novel" not in r
    assert sorted(r.keys()) == ["classes", "distances", "names", "posteriors"]
    with pytest.raises(KeyError, match="reject"):
        r["threshold"]
    with pytest.raises(KeyError):
        r["nonsense"]
    r = m.classify(np.vstack([X[:1], X[:1] + 1e3]), reject=True)
    assert r.novel == r["novel"] == [False, True] and r.classes == ["a", "unknown"]
    assert r.novelty[1] > r.threshold > r.novelty[0]


def test_a_constant_frame_is_degenerate_not_an_error():
    ex = vctx.Extractor("[features]\nintensity = \"rms\"\n")
    v = ex.extract(np.zeros((48, 64), np.uint8))
    assert ex.degenerate and np.all(v == 0)
    ex.extract(frame())
    assert not ex.degenerate


def test_tune_scores_every_candidate_on_contiguous_blocks_as_the_command_line_does(tmp_path):
    train = os.path.join(TEXTURES, "train")
    r = vctx.tune(train, folds=3)
    assert r["frames"] == 18 and r["classes"] == 3 and r["folds"] == 3
    assert len(r["rows"]) == 72 and r["best"] == r["rows"][0]["name"]
    acc = [row["accuracy"] for row in r["rows"] if row["accuracy"] is not None]
    assert acc == sorted(acc, reverse=True)
    for row in r["rows"]:
        if row["accuracy"] is not None:
            assert len(row["folds"]) == 3 and abs(np.mean(row["folds"]) - row["accuracy"]) < 1e-12
    assert sum("(default)" in row["name"] for row in r["rows"]) == 1
    # The same scores as `vctx tune --json` (the same engine, the same blocks).
    out = cli("tune", "--train", train, "--folds", "3", "--json", "-o", str(tmp_path / "best.toml"))
    cl = json.loads(out.splitlines()[-1])
    assert [row["candidate"]["name"] for row in cl["rows"]] == [row["name"] for row in r["rows"]]
    assert [row["folds"] for row in cl["rows"]] == [row["folds"] for row in r["rows"]]
    # The best configuration is a configuration file, and a list of pairs is a source too.
    best = tomllib.loads(r["best_toml"])
    assert best["features"] == r["rows"][0]["features"] and best["classifier"] == r["rows"][0]["classifier"]
    assert vctx.Config(r["best_toml"]).to_toml() == vctx.Config((tmp_path / "best.toml").read_text()).to_toml()
    assert vctx.tune(vctx.labelled(train), folds=3)["best"] == r["best"]
    with pytest.raises(vctx.VctxError, match="objective"):
        vctx.tune(train, objective="far")
    with pytest.raises(vctx.VctxError, match="folds"):
        vctx.tune(train, folds=1)
