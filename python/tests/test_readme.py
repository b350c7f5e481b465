"""The README's Python blocks run as written: each ```python block of README.md is executed
in a scratch folder that sees the repository's data, docs and tests (as tests/readme.rs runs
the console blocks), after the README tour's `vctx train` has made textures.vctx. The socket
example talks to a `vctx serve --listen` started here (its port put in place of 7878); the
camera example reads synthetic frames from a stand-in for OpenCV's VideoCapture."""
import contextlib
import io
import os
import re
import subprocess
import sys
import types

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.environ.get("VCTX_BIN", os.path.join(ROOT, "target", "release", "vctx"))


def blocks():
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


@pytest.fixture
def scratch(tmp_path, monkeypatch):
    for name in ["data", "docs", "tests"]:
        os.symlink(os.path.join(ROOT, name), tmp_path / name)
    monkeypatch.chdir(tmp_path)
    r = subprocess.run(
        [BIN, "train", "--config", "docs/novelty.toml", "--labels", "docs/tour_taught.csv", "--model", "textures.vctx"],
        capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return tmp_path


def run(code, extra_modules=None):
    """Executes `code` with `extra_modules` importable, returning what it printed."""
    out = io.StringIO()
    saved = {k: sys.modules.get(k) for k in (extra_modules or {})}
    sys.modules.update(extra_modules or {})
    try:
        with contextlib.redirect_stdout(out):
            exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    return out.getvalue()


def test_the_readme_has_its_python_blocks():
    kinds = ["socket" if "socket" in b else "camera" if "VideoCapture" in b else "other" for b in blocks()]
    assert sorted(kinds) == ["camera", "socket"], kinds


def test_the_socket_example_gets_an_answer_from_a_running_service(scratch):
    (code,) = [b for b in blocks() if "socket" in b]
    p = subprocess.Popen([BIN, "serve", "--model", "textures.vctx", "--listen", "127.0.0.1:0"],
                         stderr=subprocess.PIPE, text=True)
    try:
        port = None
        for line in p.stderr:
            m = re.search(r"listening on 127\.0\.0\.1:(\d+)", line)
            if m:
                port = m.group(1)
                break
        assert port, "the service did not say where it listens"
        assert "7878" in code
        printed = run(code.replace("7878", port))
    finally:
        p.terminate()
        p.wait(timeout=10)
    answer = eval(printed.strip(), {"true": True, "false": False, "null": None})
    assert answer["ok"] is True and answer["id"] == 1, answer
    assert answer["class"] in {"brick", "grass", "gravel"}, answer
    assert "degenerate" not in answer, answer


def test_the_camera_example_classifies_each_frame(scratch):
    (code,) = [b for b in blocks() if "VideoCapture" in b]
    rng = np.random.default_rng(7)
    frames = [(rng.random((120, 160, 3)) * 255).astype(np.uint8) for _ in range(3)]

    class Capture:
        def __init__(self, index):
            assert index == 0
            self.left = list(frames)

        def read(self):
            return (True, self.left.pop(0)) if self.left else (False, None)

    fake_cv2 = types.ModuleType("cv2")
    fake_cv2.VideoCapture = Capture
    printed = run(code, {"cv2": fake_cv2}).splitlines()
    assert len(printed) == 3, printed
    for line in printed:
        cls = line.split()[0]
        assert cls in {"brick", "grass", "gravel", "unknown"}, line
