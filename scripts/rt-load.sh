#!/usr/bin/env bash
# Real time under load (not part of CI): two CPU-bound processes beside a
# real-time run of DURATION seconds (default 30), once at normal priority and
# once with `--rt-priority 50 --lock-memory`; prints the plant's missed
# deadlines and correction latency (realtime.json) of both.
#
#   scripts/rt-load.sh [DURATION_S] [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
duration="${1:-30}"
out="${2:-results/rt-load}"
bin="${CARGO_TARGET_DIR:-target}/release"
[ -x "$bin/hmc" ] || cargo build --release

hogs=()
stop_hogs() { for pid in "${hogs[@]}"; do kill "$pid" 2>/dev/null || true; done; }
trap stop_hogs EXIT
for _ in 1 2; do (while :; do :; done) & hogs+=($!); done

run() { # NAME EXTRA-ARGS...
  local name="$1"; shift
  RUST_LOG=warn "$bin/hmc" launch --clock realtime --duration "$duration" --learning on \
    --out "$out/$name" "$@" > "$out/$name.stdout" 2> "$out/$name.log" || true
  python3 - "$name" "$out/$name/realtime.json" <<'PY'
import json, sys
name, path = sys.argv[1], sys.argv[2]
try:
    rt = json.load(open(path))
except OSError as e:
    sys.exit(f"{name}: no realtime.json ({e})")
missed = rt.get("missed_deadlines")
print(f"{name:>12}: missed ticks {rt['missed_ticks']}, missed deadlines {missed}, "
      f"missing corrections {rt['missing_corrections']}, latency p50 {rt['latency_p50_us']} us, "
      f"p99 {rt['latency_p99_us']} us, max {rt['latency_max_us']} us")
PY
}

mkdir -p "$out"
echo "two CPU-bound processes beside a ${duration}-s real-time run:"
run normal
run rt-priority --rt-priority 50 --lock-memory
