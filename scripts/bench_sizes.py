#!/usr/bin/env python3
"""The CPU engine's cost by frame size (issue 22's table): `vctx bench` for every size, grid and
thread count, for one binary or two in alternation (paired runs, same phase of the machine).

    python3 scripts/bench_sizes.py VCTX [OTHER_VCTX] [--rounds 3] [--grids 3x3,5x5]
        [--threads 1,2] [--sizes 160x120,320x240,640x480,1280x720,1280x960,1920x1080]
        [--config extra.toml] [--pixels f64|u8] [--distinct N]

Per binary, grid, threads and size it prints frames/s from the fastest frame (1 / ms_min, the
figure least disturbed by neighbours on a shared machine) and from the median frame, and the
per-pixel cost relative to 640x480 in the same round (1.00 = linear in pixels; issue 22 asks
≤ 1/0.85 = 1.18 at 1280x960 and 1920x1080). Rounds report the median of the per-round figures.
Ends with one JSON line of every figure.
"""
import json, os, statistics, subprocess, sys, tempfile


def opt(name, default):
    return sys.argv[sys.argv.index(name) + 1] if name in sys.argv else default


exes = [a for a in sys.argv[1:3] if not a.startswith("--")]
rounds = int(opt("--rounds", "3"))
grids = opt("--grids", "3x3,5x5").split(",")
threads = [int(t) for t in opt("--threads", "1,2").split(",")]
sizes = [tuple(map(int, s.split("x"))) for s in opt("--sizes", "160x120,320x240,640x480,1280x720,1280x960,1920x1080").split(",")]
extra = open(opt("--config", os.devnull)).read()
pixels = opt("--pixels", "f64")
# Sets of distinct frames each bench cycles through (`vctx bench --distinct`; 1 = the same frame
# every call, cache-hot when small; binaries without the option get none).
distinct = opt("--distinct", "1")
tmp = tempfile.mkdtemp()


def config(grid):
    path = os.path.join(tmp, f"{grid}.toml")
    # `extra` may hold its own [features] table: the grid goes first, under the same table.
    body = f'[features]\ngrid = "{grid}"\n'
    body += extra.replace("[features]\n", "", 1) if "[features]" in extra else "\n" + extra
    open(path, "w").write(body)
    return path


def bench(exe, grid, t, w, h):
    # About 0.3 s of frames at the expected rate (~1e-9 s per pixel per thread for 3x3).
    per = w * h * (3e-9 if grid == "3x3" else 1e-8) / t
    frames = max(20, min(3000, int(0.3 / per)))
    out = subprocess.run([exe, "bench", "--config", config(grid), "--width", str(w), "--height", str(h),
                          "--threads", str(t), "--frames", str(frames), "--pixels", pixels, "--json"] + (["--distinct", distinct] if distinct != "1" else []),
                         check=True, capture_output=True, text=True).stdout
    j = json.loads(out.strip().splitlines()[-1])
    return 1e3 / j["ms_min"], 1e3 / j["ms_median"]


runs = {}
for r in range(rounds):
    for grid in grids:
        for t in threads:
            for (w, h) in sizes:
                for e, exe in enumerate(exes):
                    runs.setdefault((e, grid, t, w, h), []).append(bench(exe, grid, t, w, h))
                    sys.stderr.write(".")
                    sys.stderr.flush()
sys.stderr.write("\n")

table = []
for e, exe in enumerate(exes):
    for grid in grids:
        for t in threads:
            print(f"\n{exe}  grid {grid}, {t} thread(s)")
            print(f"{'size':>10} {'fps(min)':>9} {'fps(med)':>9} {'cost/px vs 640x480':>19}")
            for (w, h) in sizes:
                rs = runs[(e, grid, t, w, h)]
                base = runs.get((e, grid, t, 640, 480))
                # Per-round ratio of per-pixel cost, then the median over rounds.
                ratio = statistics.median(b[0] * 640 * 480 / (x[0] * w * h) for x, b in zip(rs, base)) if base else None
                fmin, fmed = statistics.median(x[0] for x in rs), statistics.median(x[1] for x in rs)
                print(f"{w:>5}x{h:<4} {fmin:9.1f} {fmed:9.1f} {'-' if ratio is None else round(ratio, 3):>19}")
                table.append({"exe": exe, "grid": grid, "threads": t, "width": w, "height": h,
                              "fps_min_frame": round(fmin, 1), "fps_median_frame": round(fmed, 1),
                              "cost_per_pixel_vs_640x480": ratio and round(ratio, 3)})
if len(exes) == 2:
    print("\nsecond / first, fps from the fastest frame (per round, median)")
    for grid in grids:
        for t in threads:
            line = [f"{w}x{h} {statistics.median(b[0] / a[0] for a, b in zip(runs[(0, grid, t, w, h)], runs[(1, grid, t, w, h)])):.2f}"
                    for (w, h) in sizes]
            print(f"  {grid} {t}t: " + ", ".join(line))
print(json.dumps(table))
