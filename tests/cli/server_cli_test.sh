#!/usr/bin/env bash
# excaview-server and excaview-view on the command line: bad input is a clear error with exit
# code 2 (1 when the daemon cannot be reached or cannot listen), and a real daemon on the
# simulated rig serves the client a snapshot and a short stream, then stops on SIGTERM.
set -uo pipefail
server="$1"
view="$2"
sim="$3"
assets="$4"
level="${5:-default}"  # the x86-64 level of the build (EXCAVIEW_ARCH)
tmp="$(mktemp -d)"
pid=""
trap '[ -n "$pid" ] && kill -9 "$pid" 2>/dev/null; rm -rf "$tmp"' EXIT
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
rig="$assets/sim_rig/rig_512.yaml"

expect_rc 2 "give --sim, --rig FILE or --config FILE" "$server"
# A build for an x86-64 level on a CPU without it stops before anything runs, saying why
# (calib/cpu_check.cc; the variable makes it refuse this CPU); other builds have no check.
if [ "$level" != default ]; then
  EXCAVIEW_TEST_REFUSE_CPU=1 expect_rc 70 "built for $level, which this CPU does not have" "$server" --help
  EXCAVIEW_TEST_REFUSE_CPU=1 expect_rc 70 "rebuild with -DEXCAVIEW_ARCH=default" "$view" --help
else
  EXCAVIEW_TEST_REFUSE_CPU=1 expect_rc 0 "excaview-server" "$server" --help
fi
expect_rc 2 "config file not found" "$server" --config "$tmp/none.yaml"
printf 'listen: 127.0.0.1:0\nlimits:\n  max_viewers: 4\n  max_colour: 3\n' > "$tmp/bad.yaml"
expect_rc 2 "bad.yaml:4: unknown key 'max_colour' in limits" "$server" --config "$tmp/bad.yaml"
printf 'limits:\n  max_viewers: 0\n' > "$tmp/zero.yaml"
expect_rc 2 "max_viewers must be >= 1" "$server" --config "$tmp/zero.yaml"
expect_rc 2 "need --sim" "$server" --rig "$rig" --sim-rig "$rig"
expect_rc 2 "--decode-scale must be 1, 2 or 4" "$server" --rig "$rig" --decode-scale 3
printf 'decode_scale: 8\n' > "$tmp/scale.yaml"
expect_rc 2 "scale.yaml:1: decode_scale must be 1, 2 or 4" "$server" --config "$tmp/scale.yaml"
printf 'dome_sampling: mesh\n' > "$tmp/sampling.yaml"
expect_rc 2 "sampling.yaml:1: dome_sampling must be texture or cameras, got 'mesh'" "$server" --config "$tmp/sampling.yaml"
printf 'frame_pacing: sometimes\n' > "$tmp/pacing.yaml"
expect_rc 2 "pacing.yaml:1: 'frame_pacing' has the wrong type" "$server" --config "$tmp/pacing.yaml"
expect_rc 2 "--dome-sampling: texture or cameras, got 'pixels'" "$server" --rig "$rig" --dome-sampling pixels
expect_rc 2 "unknown option '--colour'" "$server" --sim --colour red
expect_rc 1 "cannot listen on 192.0.2.1:50999" "$server" --rig "$rig" --listen 192.0.2.1:50999
expect_rc 2 "give --snapshot FILE or --record DIR" env -u DISPLAY "$view"
expect_rc 2 "unknown view preset 'sideways'" "$view" --snapshot "$tmp/x.jpg" --view sideways
expect_rc 2 "--arm: solid, ghost or hidden" "$view" --snapshot "$tmp/x.jpg" --arm glass
expect_rc 1 "no daemon answers at 127.0.0.1:9" "$view" --server 127.0.0.1:9 --wait 0.5 --snapshot "$tmp/x.jpg"

# A real daemon on a short simulated recording at 512 px.
"$sim" record --rig "$rig" --duration 0.4 -o "$tmp/short.exvrec" >/dev/null 2>&1 || { echo "FAIL: excaview-sim record"; exit 1; }
port=$((20000 + RANDOM % 20000))
"$server" --sim --sim-rig "$rig" --sim-recording "$tmp/short.exvrec" --listen "127.0.0.1:$port" 2>"$tmp/server.log" &
pid=$!
if ! "$view" --server "127.0.0.1:$port" --wait 60 --snapshot "$tmp/snap.jpg" --view rear --size 320x180 >/dev/null; then
  echo "FAIL: snapshot from the daemon"; cat "$tmp/server.log"; failures=$((failures + 1))
fi
[ "$(head -c 2 "$tmp/snap.jpg" | od -An -tx1 | tr -d ' ')" = "ffd8" ] || { echo "FAIL: snapshot is not a JPEG"; failures=$((failures + 1)); }
expect_rc 2 "horizontal_fov_deg must be in (1, 170)" "$view" --server "127.0.0.1:$port" --snapshot "$tmp/x.jpg" --view rear --fov 200
expect_rc 1 "larger than this daemon allows" "$view" --server "127.0.0.1:$port" --snapshot "$tmp/x.jpg" --size 4096x4097
"$view" --server "127.0.0.1:$port" --record "$tmp/rec" --frames 5 --size 320x180 >/dev/null || { echo "FAIL: record"; failures=$((failures + 1)); }
[ "$(ls "$tmp/rec"/frame_*.jpg 2>/dev/null | wc -l)" -eq 5 ] || { echo "FAIL: 5 frames expected in rec/"; failures=$((failures + 1)); }
grep -q '"latency_ms"' "$tmp/rec/frames.jsonl" || { echo "FAIL: frames.jsonl lacks latency"; failures=$((failures + 1)); }
kill -TERM "$pid"
wait_or_kill "$pid" 60; rc=$?
pid=""
if [ "$rc" -eq 124 ]; then
  echo "FAIL: daemon still running 60 s after SIGTERM"; failures=$((failures + 1))
elif [ "$rc" -ne 0 ]; then
  echo "FAIL: daemon exit code $rc after SIGTERM"; failures=$((failures + 1))
fi
grep -q '"event":"shutting down"' "$tmp/server.log" || { echo "FAIL: no shutdown log line"; failures=$((failures + 1)); }

if [ "$failures" -eq 0 ]; then echo "server CLI: all checks passed"; else exit 1; fi
