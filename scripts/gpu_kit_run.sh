#!/usr/bin/env bash
# The GPU kit, step 2 of 2, on the GPU machine (made by scripts/gpu_kit_prepare.sh; needs only
# bash, coreutils and dpkg). In about 5 minutes at most:
#
#   1. unpacks the carried Vulkan/EGL loaders where the system has none;
#   2. stops at once unless the adapter is a real GPU (not llvmpipe/lavapipe/SwiftShader);
#   3. GPU-vs-CPU agreement (SPEC §3 tolerance) at 640x480, 1280x960 and 1920x1080 on the
#      bundled photos and synthetic frames, 3x3 and 5x5, u8 and f64 pixels: verify.jsonl;
#   4. `vctx bench --backend gpu` by size (320x240 ... 1920x1080) x batch (1, 8, 64, 256) with
#      u8 camera frames, then streaming, the CPU adapter's kernel shapes, f64 frames, 5x5 (with
#      both shapes), and the CPU alongside: bench.jsonl
#      (each line has dispatches, per-pass GPU ms and host ms per frame);
#
# every step under `timeout`, everything in OUT_DIR (default: $OUT, else KIT_DIR/out) with a
# log. Exit status: 0 all agree, 1 a check disagreed or a step failed, 3 no real GPU.
# VCTX_KIT_ALLOW_SOFTWARE=1 runs it on a software adapter anyway (small sizes only: for
# trying the kit itself).
set -uo pipefail
kit="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
out="${1:-${OUT:-$kit/out}}"
mkdir -p "$out"
exec > >(tee -a "$out/log.txt") 2>&1
vctx="$kit/bin/vctx"
budget=280 # seconds for the whole run; later steps are skipped past it
failed=0
echo "kit $(cat "$kit/COMMIT" 2>/dev/null) on $(uname -n), $(date -u +%FT%TZ)"

# 1. Loaders: the system's if it has them, else the carried .debs.
# (grep reads the whole list: `grep -q` would stop early and fail the pipe under pipefail.)
if ! ldconfig -p 2>/dev/null | grep 'libvulkan\.so\.1' > /dev/null; then
    debs=("$kit"/debs/*.deb)
    [ -e "${debs[0]}" ] || { echo "STOP: no Vulkan loader here and none in $kit/debs"; exit 3; }
    echo "no Vulkan loader: unpacking the carried ones"
    for f in "${debs[@]}"; do dpkg -x "$f" / || { echo "cannot unpack $f"; exit 1; }; done
    ldconfig
fi
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
nv=/usr/local/nvidia/share
if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$nv/vulkan/icd.d/nvidia_icd.json" ] &&
    ! ls /usr/share/vulkan/icd.d/nvidia* /etc/vulkan/icd.d/nvidia* >/dev/null 2>&1; then
    export VK_DRIVER_FILES="$nv/vulkan/icd.d/nvidia_icd.json"
    export __EGL_VENDOR_LIBRARY_FILENAMES="$nv/glvnd/egl_vendor.d/10_nvidia.json"
fi
command -v nvidia-smi >/dev/null &&
    timeout 20 nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv \
        | tee "$out/gpu.txt"

# 2. A real GPU, or stop.
printf '[features]\ngrid = "5x5"\n' > "$out/g5.toml"
probe=$(timeout 60 "$vctx" verify-gpu --size 64x48 --json 2>&1)
echo "$probe"
adapter=$(printf '%s\n' "$probe" | grep -o '"adapter":"[^"]*"' | head -1 | cut -d'"' -f4)
if [ -z "$adapter" ]; then
    echo "STOP: no GPU adapter opened (see above)"
    exit 3
fi
software=0
case "$adapter" in *llvmpipe* | *lavapipe* | *SwiftShader* | *softpipe* | *"Microsoft Basic"*) software=1 ;; esac
if [ "$software" = 1 ] && [ "${VCTX_KIT_ALLOW_SOFTWARE:-0}" != 1 ]; then
    echo "STOP: the adapter is software ($adapter), not the GPU; check the driver's Vulkan ICD"
    exit 3
fi
echo "adapter: $adapter"

# Runs a step under a timeout unless the budget is spent; a failure is counted, not fatal.
step() {
    local limit=$1
    shift
    if [ "$SECONDS" -gt "$budget" ]; then
        echo "SKIPPED (budget): $*"
        return
    fi
    timeout "$limit" "$@"
    local rc=$?
    [ "$rc" = 0 ] || { echo "FAILED ($rc): $*"; failed=1; }
}

# 3. Agreement.
if [ "$software" = 1 ]; then
    sizes=(--size 160x120 --size 97x65)
else
    sizes=(--size 640x480 --size 1280x960 --size 1920x1080)
fi
: > "$out/verify.jsonl"
for cfg in 3x3 5x5; do
    c=()
    [ "$cfg" = 5x5 ] && c=(--config "$out/g5.toml")
    step 90 "$vctx" verify-gpu "${c[@]}" "${sizes[@]}" --json "$kit"/images/*.png >> "$out/verify.jsonl"
done
echo "agreement: $(grep -c '"agree":true' "$out/verify.jsonl") agree, $(grep -c '"agree":false' "$out/verify.jsonl") disagree"
grep -q '"agree":false' "$out/verify.jsonl" && failed=1

# 4. Throughput. `bench` tags: the run's name is added to each JSON line.
: > "$out/bench.jsonl"
bench() {
    local name=$1
    shift
    local line
    line=$(step 60 "$vctx" bench --json "$@" | tail -1)
    case "$line" in
        '{'*) printf '%s\n' "${line%\}},\"run\":\"$name\"}" >> "$out/bench.jsonl"
              echo "$name: $(printf '%s' "$line" | grep -o '"fps":[0-9.]*')" ;;
        *) echo "$name: no result"
           failed=1 ;;
    esac
}
if [ "$software" = 1 ]; then
    grid_sizes=("160 120")
    batches=(1 8)
else
    grid_sizes=("320 240" "640 480" "1280 960" "1920 1080")
    batches=(1 8 64 256)
fi
for s in "${grid_sizes[@]}"; do
    read -r w h <<< "$s"
    for b in "${batches[@]}"; do
        # About a second of frames at the target rates, at least 200 calls for one frame.
        frames=$((b == 1 ? 500 : b * 16))
        bench "u8 ${w}x${h} b$b" --backend gpu --pixels u8 --width "$w" --height "$h" --batch "$b" --frames "$frames"
    done
done
for s in "${grid_sizes[@]:1:1}" "${grid_sizes[@]: -1}"; do
    read -r w h <<< "$s"
    b=${batches[-2]}
    bench "stream u8 ${w}x${h} b$b x3" --backend gpu --pixels u8 --width "$w" --height "$h" --batch "$b" --stream 3 --frames $((b * 24))
    # The CPU adapter's kernel shapes on this GPU (src/gpu/tuning.rs), for comparison.
    export VCTX_GPU_TUNING=cpu
    bench "cpu-shaped u8 ${w}x${h} b$b" --backend gpu --pixels u8 --width "$w" --height "$h" --batch "$b" --frames $((b * 16))
    unset VCTX_GPU_TUNING
    bench "f64 ${w}x${h} b$b" --backend gpu --pixels f64 --width "$w" --height "$h" --batch "$b" --frames $((b * 8))
    bench "5x5 u8 ${w}x${h} b1" --backend gpu --pixels u8 --config "$out/g5.toml" --width "$w" --height "$h" --batch 1 --frames 100
    bench "5x5 u8 ${w}x${h} b$b" --backend gpu --pixels u8 --config "$out/g5.toml" --width "$w" --height "$h" --batch "$b" --frames $((b * 8))
    # 5x5 sums per chunk (the CPU adapter's shapes) against the GPU's one shared tile.
    export VCTX_GPU_TUNING=cpu
    bench "cpu-shaped 5x5 u8 ${w}x${h} b$b" --backend gpu --pixels u8 --config "$out/g5.toml" --width "$w" --height "$h" --batch "$b" --frames $((b * 8))
    unset VCTX_GPU_TUNING
    bench "cpu u8 ${w}x${h} b16" --backend cpu --pixels u8 --width "$w" --height "$h" --batch 16 --frames 320
    bench "cpu 5x5 u8 ${w}x${h} b16" --backend cpu --pixels u8 --config "$out/g5.toml" --width "$w" --height "$h" --batch 16 --frames 160
done

echo "done in ${SECONDS}s; results in $out: verify.jsonl bench.jsonl log.txt"
exit "$failed"
