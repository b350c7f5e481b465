#!/usr/bin/env python3
"""`vctx serve` with image paths (the request form both old and new services take), on stdin
and on a Unix socket, for two binaries in alternation: is the new service slower than an
earlier one? Issue 18's "stdin and Unix socket no slower than today".

    python3 scripts/bench_serve_paths.py OLD_VCTX NEW_VCTX [--requests 300] [--rounds 3]

Writes a 640x480 PNG and trains a two-class model with OLD (new binaries read old models),
then per round and binary: requests/s on stdin (one process, all requests piped) and on a Unix
socket (one client, a request at a time). Prints one JSON line with every round's figures and
the per-round ratios new/old.
"""
import json, os, socket, subprocess, sys, tempfile, time, zlib, struct

import numpy as np

old, new = sys.argv[1], sys.argv[2]
arg = lambda k, d: int(sys.argv[sys.argv.index(k) + 1]) if k in sys.argv else d
n, rounds = arg("--requests", 300), arg("--rounds", 3)
tmp = tempfile.mkdtemp()
W, H = 640, 480
rng = np.random.default_rng(1)
yy, xx = np.mgrid[0:H, 0:W]
img = 0.5 + 0.15 * np.sin(xx * 0.9 + yy * 0.3) + 0.1 * (rng.random((H, W)) - 0.5)
px = (np.clip(img, 0, 1) * 255).round().astype(np.uint8)


def png(path, a):
    raw = b"".join(b"\0" + a[y].tobytes() for y in range(a.shape[0]))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    ihdr = struct.pack(">IIBBBBB", a.shape[1], a.shape[0], 8, 0, 0, 0, 0)
    open(path, "wb").write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


# Two classes (classify needs two): the pattern and its transpose-like flips.
for c, variants in (("a", (px, px[::-1])), ("b", (px[:, ::-1], px[::-1, ::-1]))):
    os.makedirs(os.path.join(tmp, "set", c))
    for i, v in enumerate(variants):
        png(os.path.join(tmp, "set", c, f"{i}.png"), np.ascontiguousarray(v))
frame = os.path.join(tmp, "set", "a", "0.png")
model = os.path.join(tmp, "m.vctx")
subprocess.run([old, "train", "--labels", os.path.join(tmp, "set"), "--model", model], check=True, capture_output=True)
req = (json.dumps({"mode": "classify", "image": frame}) + "\n").encode()


def flags(exe):
    # The new service reads only files under --root (or any path when allowed).
    h = subprocess.run([exe, "serve", "--help"], capture_output=True, text=True).stdout
    return ["--allow-any-path"] if "--allow-any-path" in h else []


def stdin_rate(exe):
    t = time.perf_counter()
    p = subprocess.run([exe, "serve", "--model", model] + flags(exe), input=req * n, capture_output=True)
    assert p.stdout.count(b'"ok":true') == n, p.stdout[:300] + p.stderr[:300]
    return n / (time.perf_counter() - t)


def unix_rate(exe):
    sock = os.path.join(tmp, "s.sock")
    if os.path.exists(sock):
        os.unlink(sock)
    p = subprocess.Popen([exe, "serve", "--model", model, "--socket", sock] + flags(exe), stderr=subprocess.DEVNULL)
    while not os.path.exists(sock):
        time.sleep(0.01)
    s = socket.socket(socket.AF_UNIX)
    for _ in range(200):
        try:
            s.connect(sock)
            break
        except OSError:
            time.sleep(0.01)
    f = s.makefile("rb")
    for _ in range(5):
        s.sendall(req); f.readline()
    t = time.perf_counter()
    for _ in range(n):
        s.sendall(req)
        assert b'"ok":true' in f.readline()
    r = n / (time.perf_counter() - t)
    s.close(); p.terminate(); p.wait()
    return r


out = {"stdin": {"old": [], "new": []}, "unix": {"old": [], "new": []}}
for _ in range(rounds):
    for name, exe in (("old", old), ("new", new)):
        out["stdin"][name].append(round(stdin_rate(exe), 1))
        out["unix"][name].append(round(unix_rate(exe), 1))
for k in ("stdin", "unix"):
    out[k]["new_over_old"] = [round(b / a, 3) for a, b in zip(out[k]["old"], out[k]["new"])]
print(json.dumps(out))
