#!/usr/bin/env bash
# excaview-bench on the command line: bad options are clear errors (exit 2), and a short run
# against a daemon it starts itself on a small simulated recording prints its table and writes
# the JSON that deployment scripts read, with figures that come from real frames.
set -uo pipefail
bench="$1"
server="$2"
sim="$3"
assets="$4"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
rig="$assets/sim_rig/rig_512.yaml"

expect_rc 2 "--viewers must be a whole number in 1..256" "$bench" --viewers 0
expect_rc 2 "--motion: orbit or still" "$bench" --motion spin
expect_rc 2 "--daemon-pid needs --server" "$bench" --daemon-pid 1
expect_rc 2 "are for the daemon this program starts" "$bench" --server 127.0.0.1:9 --sim-rig "$rig"
expect_rc 2 "unknown option '--colour'" "$bench" --colour red
expect_rc 2 "daemon binary not found" "$bench" --daemon-binary "$tmp/none" --duration 1
expect_rc 1 "no frame from 127.0.0.1:9" "$bench" --server 127.0.0.1:9 --wait 1 --duration 1

"$sim" record --rig "$rig" --duration 0.4 -o "$tmp/short.exvrec" >/dev/null 2>&1 || { echo "FAIL: excaview-sim record"; exit 1; }
if ! "$bench" --daemon-binary "$server" --sim-rig "$rig" --sim-recording "$tmp/short.exvrec" --viewers 2 \
     --size 320x180 --duration 2 --warmup 0.5 --json "$tmp/bench.json" >"$tmp/out.txt" 2>&1; then
  echo "FAIL: excaview-bench run"; cat "$tmp/out.txt"; exit 1
fi
grep -q "fps min / mean" "$tmp/out.txt" || { echo "FAIL: no table"; cat "$tmp/out.txt"; failures=$((failures + 1)); }
python3 - "$tmp/bench.json" <<'PY' || failures=$((failures + 1))
import json, sys
j = json.load(open(sys.argv[1]))
for k in ("fps_min", "fps_mean", "latency_p50_ms", "latency_p99_ms", "peak_rss_mb", "viewers", "width", "height"):
    assert k in j and j[k] is not None, f"FAIL: key {k} missing or null in {j}"
assert j["viewers"] == 2 and len(j["fps"]) == 2, j
assert (j["width"], j["height"]) == (320, 180), j
assert 0 < j["fps_min"] <= j["fps_mean"], j
assert 0 < j["latency_p50_ms"] <= j["latency_p99_ms"] < 60000, j
assert 0 < j["capture_latency_p50_ms"] <= j["capture_latency_p99_ms"] < 60000, j
assert 20 < j["peak_rss_mb"] < 4096, j
assert j["frames"] >= 2 and j["wrong_size_frames"] == 0 and j["stream_errors"] == 0, j
assert j["stages"]["render"]["count"] >= 2, j
# Each frame's wait for its turn (renders_at_once) is timed too.
assert j["stages"]["render_wait"]["count"] >= 2 and j["stages"]["render_wait"]["p50_ms"] >= 0, j
PY

if [ "$failures" -eq 0 ]; then echo "bench CLI: all checks passed"; else exit 1; fi
