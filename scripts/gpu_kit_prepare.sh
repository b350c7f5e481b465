#!/usr/bin/env bash
# The GPU kit, step 1 of 2, on a development machine (Debian/Ubuntu, amd64): everything a bare
# GPU machine (no Rust, no network, no Vulkan loader) needs to check and time the GPU engine,
# in one git-ignored folder under 64 MiB:
#
#   gpu-kit/bin/vctx      the release binary, stripped
#   gpu-kit/debs/*.deb    Debian's Vulkan and EGL/GL loaders (libvulkan1, libglvnd...), amd64
#   gpu-kit/images/       the bundled CC0 photos (real images for the agreement checks)
#   gpu-kit/run.sh        step 2 (scripts/gpu_kit_run.sh)
#
# Usage, from the repository root: bash scripts/gpu_kit_prepare.sh [KIT_DIR]   (default gpu-kit)
# Then copy KIT_DIR to the GPU machine and run: bash KIT_DIR/run.sh [OUT_DIR]
set -euo pipefail
kit="${1:-gpu-kit}"
limit=$((64 * 1024 * 1024))

[ "$(uname -m)" = x86_64 ] || { echo "the kit is built for x86-64; this machine is $(uname -m)" >&2; exit 1; }
rm -rf "$kit"
mkdir -p "$kit/bin" "$kit/debs" "$kit/images"

cargo build --release --locked --bin vctx
cp target/release/vctx "$kit/bin/vctx"
strip "$kit/bin/vctx"

# Debian's loaders, downloaded (not installed) with a private package list, whatever this
# machine's own architecture settings.
lists="$(mktemp -d)"
trap 'rm -rf "$lists"' EXIT
mkdir -p "$lists/partial"
apt_opts=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 "-oDir::State::Lists=$lists")
apt-get "${apt_opts[@]}" -qq update
(cd "$kit/debs" && apt-get "${apt_opts[@]}" -qq download \
    libvulkan1 libegl1 libglvnd0 libopengl0 libgl1 libglx0 libgles2)

cp data/*.png "$kit/images/"
cp data/README.md "$kit/images/PROVENANCE.md"
cp scripts/gpu_kit_run.sh "$kit/run.sh"
chmod +x "$kit/run.sh" "$kit/bin/vctx"
git rev-parse HEAD > "$kit/COMMIT" 2>/dev/null || echo unknown > "$kit/COMMIT"

size=$(du -sb "$kit" | cut -f1)
echo "kit: $kit, $((size / 1024)) KiB"
ls -l "$kit" "$kit/bin" "$kit/debs"
if [ "$size" -gt "$limit" ]; then
    echo "the kit is $size bytes, above 64 MiB" >&2
    exit 1
fi
