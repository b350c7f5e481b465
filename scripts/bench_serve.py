#!/usr/bin/env python3
"""Throughput of `vctx serve` with 640x480 mono8 frames in the requests (issue 18's benchmark).

    python3 scripts/bench_serve.py target/release/vctx MODEL [--frames 400] [--workers N]

Starts the service on TCP and on a Unix socket, and measures, for one client, requests/s with
raw frames ("bytes": N after the line) and with base64 frames ("data"), then 8 concurrent raw
clients, then stdin with raw frames. Prints one JSON line. Frames are the same synthetic
pattern `vctx bench --pixels u8` uses (close enough: a fixed pseudo-random texture).
"""
import base64, json, os, socket, subprocess, sys, tempfile, threading, time

import numpy as np

exe, model = sys.argv[1], sys.argv[2]
frames = int(sys.argv[sys.argv.index("--frames") + 1]) if "--frames" in sys.argv else 400
# The service's extractor pool (`--workers`; 0: one per two cores).
workers = sys.argv[sys.argv.index("--workers") + 1] if "--workers" in sys.argv else "0"
W, H = 640, 480
rng = np.random.default_rng(1)
yy, xx = np.mgrid[0:H, 0:W]
img = 0.5 + 0.15 * np.sin(xx * 0.9 + yy * 0.3) + 0.1 * np.cos(xx * 0.11 - yy * 0.23) + 0.1 * (rng.random((H, W)) - 0.5)
px = (np.clip(img, 0, 1) * 255).round().astype(np.uint8).tobytes()
raw_req = (json.dumps({"mode": "classify", "frame": {"width": W, "height": H, "encoding": "mono8", "bytes": len(px)}}) + "\n").encode() + px
b64_req = (json.dumps({"mode": "classify", "frame": {"width": W, "height": H, "encoding": "mono8", "data": base64.b64encode(px).decode()}}) + "\n").encode()


LAT = {}


def client(connect, req, n, out, key=None):
    s = connect()
    f = s.makefile("rb")
    t0 = time.perf_counter()
    lat = []
    for _ in range(n):
        t = time.perf_counter()
        s.sendall(req)
        line = f.readline()
        lat.append(time.perf_counter() - t)
        assert b'"ok":true' in line, line[:200]
    out.append(n / (time.perf_counter() - t0))
    if key:
        LAT[key] = sorted(lat)
    s.close()


def rate(connect, req, n, clients=1, key=None):
    out = []
    client(connect, req, 5, [])  # warm-up
    ts = [threading.Thread(target=client, args=(connect, req, n, out, key)) for _ in range(clients)]
    t0 = time.perf_counter()
    [t.start() for t in ts]
    [t.join() for t in ts]
    return clients * n / (time.perf_counter() - t0)


def start(args):
    p = subprocess.Popen([exe, "serve", "--model", model, "--workers", workers] + args, stderr=subprocess.PIPE)
    while True:
        line = p.stderr.readline().decode()
        if "listening on" in line:
            return p, line.strip().rsplit(" ", 1)[1]
        if not line:
            raise SystemExit("serve ended")


res = {}
p, addr = start(["--listen", "127.0.0.1:0"])
host, port = addr.rsplit(":", 1)
tcp = lambda: socket.create_connection((host, int(port)))
def bench():
    out = subprocess.run([exe, "bench", "--pixels", "u8", "--frames", str(frames), "--json"], capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


b0 = bench()
res["tcp_raw"] = rate(tcp, raw_req, frames, key="tcp_raw")
res["tcp_base64"] = rate(tcp, b64_req, frames // 2, key="tcp_base64")
b1 = bench()
res["tcp_raw_8_clients"] = rate(tcp, raw_req, frames // 4, clients=8)
p.terminate(); p.wait()
sock = os.path.join(tempfile.mkdtemp(), "vctx.sock")
p, _ = start(["--socket", sock])
def unix():
    s = socket.socket(socket.AF_UNIX); s.connect(sock); return s
res["unix_raw"] = rate(unix, raw_req, frames)
p.terminate(); p.wait()
t0 = time.perf_counter()
sp = subprocess.run([exe, "serve", "--model", model, "--workers", workers], input=raw_req * frames, capture_output=True)
res["stdin_raw"] = frames / (time.perf_counter() - t0)
assert sp.stdout.count(b'"ok":true') == frames
med = lambda v: v[len(v) // 2] * 1e3
out = {k: round(v, 1) for k, v in res.items()}
out["workers"] = workers
out["bench_u8_fps"] = [round(b0["fps"], 1), round(b1["fps"], 1)]
out["bench_u8_ms_median"] = [round(b0["ms_median"], 3), round(b1["ms_median"], 3)]
for k, v in LAT.items():
    out[k + "_ms_median"] = round(med(v), 3)
    out[k + "_ms_min"] = round(v[0] * 1e3, 3)
bm = min(b0["ms_median"], b1["ms_median"])
out["tcp_raw_vs_bench_median"] = round(bm / med(LAT["tcp_raw"]), 3)
out["tcp_base64_vs_bench_median"] = round(bm / med(LAT["tcp_base64"]), 3)
print(json.dumps(out))
