#!/usr/bin/env bash
# Runs every cargo-fuzz target for SECONDS each (default 60) from the committed corpus
# (fuzz/corpus/<target>, read-only: new inputs go to a scratch folder; run with KEEP=1 to merge
# them into the corpus). A crash, a panic or a leak fails the run with the input in
# fuzz/artifacts/<target>/. Needs a nightly toolchain; installs cargo-fuzz when missing.
#
#   bash scripts/fuzz.sh [SECONDS] [TARGET...]
set -euo pipefail
cd "$(dirname "$0")/.."
secs="${1:-60}"
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(request image model config frame)

if ! rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
  echo "fuzz: no nightly toolchain (rustup toolchain install nightly): skipping the fuzz targets" >&2
  exit 0
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
  cargo install cargo-fuzz --locked
fi
# One build of every target (sanitizers on), then a bounded run of each.
cargo +nightly fuzz build -O
for t in "${targets[@]}"; do
  work="$(mktemp -d)"
  # The targets' own scratch files (the request target's model) go to a folder of their own,
  # removed with the run: libFuzzer exits without running destructors.
  scratch="$(mktemp -d)"
  echo "fuzz: $t for ${secs}s" >&2
  TMPDIR="$scratch" cargo +nightly fuzz run -O "$t" "$work" "fuzz/corpus/$t" -- \
    -max_total_time="$secs" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 2>&1 |
    grep -E '^(stat::number_of_executed_units|stat::new_units_added|==|SUMMARY|.*panicked|Done)' || true
  status=${PIPESTATUS[0]}
  if [ "${KEEP:-0}" = 1 ]; then
    cargo +nightly fuzz cmin -O "$t" "$work" >/dev/null 2>&1 || true
    cp -n "$work"/* "fuzz/corpus/$t/" 2>/dev/null || true
  fi
  rm -rf "$work" "$scratch"
  if [ "$status" -ne 0 ]; then
    echo "fuzz: $t found a failure (exit $status); the input is in fuzz/artifacts/$t/" >&2
    exit 1
  fi
done
echo "fuzz: ${#targets[@]} targets ran ${secs}s each and found nothing" >&2
