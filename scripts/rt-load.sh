#!/usr/bin/env bash
# Real time under load (not part of CI): two CPU-bound processes beside a
# real-time run of DURATION seconds (default 30), once at normal priority and
# once with `--rt-priority 50 --lock-memory`; prints the plant's missed
# deadlines and correction latency (realtime.json) of both. Then, if
# cyclictest (Debian's rt-tests) is installed, what the machine itself gives a
# SCHED_FIFO 50 thread beside the same load for as long (its wake-up latency per
# CPU), and the time the hypervisor took from the CPUs meanwhile (steal, from
# /proc/stat): a stall there is one no priority inside the machine can avoid.
#
#   scripts/rt-load.sh [DURATION_S] [OUT_DIR]
set -euo pipefail
source "$(dirname "$0")/realtime.sh" 30 results/rt-load "$@"

hogs=()
stop_hogs() { for pid in "${hogs[@]}"; do kill "$pid" 2>/dev/null || true; done; }
trap stop_hogs EXIT
for _ in 1 2; do (while :; do :; done) & hogs+=($!); done

run() { # NAME EXTRA-ARGS...
  local name="$1"; shift
  launch_realtime --out "$out/$name" "$@" > "$out/$name.stdout" 2> "$out/$name.log" || true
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

echo "two CPU-bound processes beside a ${duration}-s real-time run:"
run normal
run rt-priority --rt-priority 50 --lock-memory

steal() { awk '/^cpu /{print $9}' /proc/stat; } # ticks of USER_HZ, all CPUs
if command -v cyclictest >/dev/null; then
  before=$(steal)
  cyclictest --mlockall --smp --priority 50 --interval 1000 --duration "$duration" --quiet \
    > "$out/cyclictest.txt" 2>&1 || true
  stolen=$(( $(steal) - before ))
  python3 - "$out/cyclictest.txt" "$stolen" "$(getconf CLK_TCK)" <<'PY'
import sys
text, stolen, hz = open(sys.argv[1]).read(), int(sys.argv[2]), int(sys.argv[3])
rows = [l.split() for l in text.splitlines() if l.startswith("T:")]
if not rows:
    sys.exit(f"cyclictest printed no thread lines:\n{text}")
for f in rows:
    value = lambda name: f[f.index(name) + 1]
    print(f"  cyclictest thread {f[1]}: {value('C:')} wake-ups, latency "
          f"avg {value('Avg:')} us, max {value('Max:')} us")
print(f"  stolen by the hypervisor meanwhile: {stolen * 1000 // hz} ms of CPU time")
PY
else
  echo "  (install rt-tests for cyclictest: the machine's own latency beside the same load)"
fi
