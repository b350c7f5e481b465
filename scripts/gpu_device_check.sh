#!/usr/bin/env bash
# One prepared run for a machine with a real GPU (issue 3): build, the GPU-vs-CPU tests on that
# GPU, then `vctx bench --backend gpu` at 320x240, 640x480 and 1280x960 with batches of 1 and 64
# (3x3 and 5x5), and the CPU alongside. Results go to $OUT (or ./gpu-check) as bench.jsonl and
# a log. Run from the repository root: bash scripts/gpu_device_check.sh
set -uo pipefail
OUT="${OUT:-gpu-check}"
mkdir -p "$OUT"
log="$OUT/log.txt"
exec > >(tee -a "$log") 2>&1
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>/dev/null || true
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
time cargo build --release --all-targets || exit 1
VCTX_REQUIRE_GPU=1 cargo test --release --test gpu -- --test-threads 1 || echo "GPU TESTS FAILED"
printf '[features]\ngrid = "5x5"\n' > "$OUT/g5.toml"
: > "$OUT/bench.jsonl"
for size in "320 240" "640 480" "1280 960"; do
  set -- $size
  for cfg in default g5; do
    c=(); [ "$cfg" = g5 ] && c=(--config "$OUT/g5.toml")
    for batch in 1 64; do
      frames=$((batch == 1 ? 400 : 6400))
      ./target/release/vctx bench --backend gpu --width "$1" --height "$2" --batch "$batch" \
        --frames "$frames" "${c[@]}" --json | tail -1 | sed "s/}$/,\"config\":\"$cfg\"}/" >> "$OUT/bench.jsonl"
    done
    ./target/release/vctx bench --backend cpu --width "$1" --height "$2" --frames 100 "${c[@]}" --json \
      | tail -1 | sed "s/}$/,\"config\":\"$cfg\"}/" >> "$OUT/bench.jsonl"
  done
done
cat "$OUT/bench.jsonl"
