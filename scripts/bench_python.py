#!/usr/bin/env python3
"""Python `Extractor.extract` on a 640x480 uint8 frame against `vctx bench --pixels u8`, in
one run (pairs alternate, so both see the same machine load), and batch throughput.

    python3 scripts/bench_python.py target/release/vctx [--frames 1000] [--pairs 3]
"""
import json, subprocess, sys, time

import numpy as np
import vctx

exe = sys.argv[1]
frames = int(sys.argv[sys.argv.index("--frames") + 1]) if "--frames" in sys.argv else 1000
pairs = int(sys.argv[sys.argv.index("--pairs") + 1]) if "--pairs" in sys.argv else 3
H, W = 480, 640
yy, xx = np.mgrid[0:H, 0:W]
rng = np.random.default_rng(1)
img = 0.5 + 0.15 * np.sin(xx * 0.9 + yy * 0.3) + 0.1 * np.cos(xx * 0.11 - yy * 0.23) + 0.1 * (rng.random((H, W)) - 0.5)
frame = (np.clip(img, 0, 1) * 255).round().astype(np.uint8)
ex = vctx.Extractor()
for _ in range(20):
    ex.extract(frame)
out = {"python_ms_median": [], "bench_ms_median": [], "python_ms_min": [], "bench_ms_min": [], "python_fps": [], "bench_fps": []}
for _ in range(pairs):
    t = []
    for _ in range(frames):
        t0 = time.perf_counter()
        ex.extract(frame)
        t.append(time.perf_counter() - t0)
    t.sort()
    out["python_ms_median"].append(round(t[len(t) // 2] * 1e3, 3))
    out["python_fps"].append(round(len(t) / sum(t), 1))
    out["python_ms_min"].append(round(t[0] * 1e3, 3))
    b = json.loads(subprocess.run([exe, "bench", "--pixels", "u8", "--frames", str(frames), "--json"], capture_output=True, text=True).stdout.splitlines()[-1])
    out["bench_ms_median"].append(round(b["ms_median"], 3))
    out["bench_fps"].append(round(b["fps"], 1))
    out["bench_ms_min"].append(round(b["ms_min"], 3))
batch = np.stack([frame] * 16)
t0 = time.perf_counter()
for _ in range(frames // 16):
    ex.extract_batch(batch)
out["python_batch16_fps"] = round((frames // 16) * 16 / (time.perf_counter() - t0), 1)
out["median_ratio_python_over_bench"] = [round(p / b, 3) for p, b in zip(out["python_ms_median"], out["bench_ms_median"])]
out["min_ratio_python_over_bench"] = round(min(out["python_ms_min"]) / min(out["bench_ms_min"]), 3)
print(json.dumps(out))
