#!/usr/bin/env bash
# Soak test (not part of CI): the distributed system in real-time mode for
# DURATION seconds (default 1800 = 30 min). Reports missed ticks, late and missing
# corrections, correction latency percentiles, and the resident memory of every
# hmc process shortly after the start and just before the end.
#
#   scripts/soak.sh [DURATION_S] [OUT_DIR]
set -euo pipefail
source "$(dirname "$0")/realtime.sh" 1800 results/soak "$@"

rss() { # the resident memory of every hmc process, in KiB
  ps -C hmc,hmc-plant,hmc-agent -o pid=,rss=,args= | awk '{printf "  pid %s rss %s KiB: %s %s %s\n", $1, $2, $3, $4, $5}'
}

launch_realtime --out "$out" --json > "$out/summary.stdout" 2> "$out/launch.log" &
launch=$!
sleep 15
echo "resident memory after 15 s:"; rss | tee "$out/rss-start.txt"
sleep $((duration - 25))
echo "resident memory 10 s before the end:"; rss | tee "$out/rss-end.txt"
wait "$launch"
echo "real-time figures of the plant ($out/realtime.json):"
cat "$out/realtime.json"; echo
echo "summary: $out/summary.json; log: $out/launch.log"
