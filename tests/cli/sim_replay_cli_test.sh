#!/usr/bin/env bash
# excaview-sim replay, the simulated machine on the network: bad arguments are clear errors
# with exit code 2; a real daemon started with --rig (not --sim) takes the frames of a short
# recording replayed into it, serves the client a snapshot, and the replay stops cleanly on
# SIGINT with its counts; a stop while the default recording renders leaves nothing behind.
set -uo pipefail
sim="$1"
server="$2"
view="$3"
assets="$4"
tmp="$(mktemp -d)"
pids=()
trap 'for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null; done; rm -rf "$tmp"' EXIT
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
rig="$assets/sim_rig/rig_512.yaml"

expect_rc 2 "--server HOST:PORT is required" "$sim" replay --rig "$rig"
expect_rc 2 "--server must be HOST:PORT, got 'localhost'" "$sim" replay --server localhost
expect_rc 2 "--server must be HOST:PORT, got 'localhost:'" "$sim" replay --server localhost:
expect_rc 2 "--rig and --cache-dir choose the default recording" "$sim" replay --server 127.0.0.1:9 --recording "$tmp/r.exvrec" --rig "$rig"
expect_rc 2 "--rig and --cache-dir choose the default recording" "$sim" replay --server 127.0.0.1:9 --recording "$tmp/r.exvrec" --cache-dir "$tmp"
expect_rc 2 "cannot open recording $tmp/none.exvrec" "$sim" replay --server 127.0.0.1:9 --recording "$tmp/none.exvrec"
expect_rc 2 "rig file not found: $tmp/none.yaml" "$sim" replay --server 127.0.0.1:9 --rig "$tmp/none.yaml"
expect_rc 2 "replay: --fps does not apply" "$sim" replay --server 127.0.0.1:9 --rig "$rig" --fps 10
expect_rc 2 "unexpected argument 'now'" "$sim" replay --server 127.0.0.1:9 --rig "$rig" now
expect_rc 2 "unknown option '--loop'" "$sim" replay --server 127.0.0.1:9 --rig "$rig" --loop
expect_rc 2 "unknown command 'play'" "$sim" play

# A stop while the default recording renders (the setup alone takes about half a second, the
# 90 frames far longer): exit 0, neither the recording nor its .partial left (the
# empty .lock stays: removing a lock file that another process may hold is a race).
"$sim" replay --server 127.0.0.1:9 --rig "$rig" --cache-dir "$tmp/cache" 2>"$tmp/render.log" &
render_pid=$!
pids+=("$render_pid")
sleep 2
kill -TERM "$render_pid"
wait_or_kill "$render_pid" 60; rc=$?
if [ "$rc" -eq 124 ]; then
  echo "FAIL: replay still rendering 60 s after SIGTERM"; failures=$((failures + 1))
elif [ "$rc" -ne 0 ]; then
  echo "FAIL: replay stopped while rendering exited $rc: $(cat "$tmp/render.log")"; failures=$((failures + 1))
fi
grep -q "stopped before the recording was complete" "$tmp/render.log" \
  || { echo "FAIL: no stop message while rendering: $(cat "$tmp/render.log")"; failures=$((failures + 1)); }
if ls "$tmp/cache"/*.exvrec "$tmp/cache"/*.partial >/dev/null 2>&1; then
  echo "FAIL: a stopped render left $(ls "$tmp/cache")"; failures=$((failures + 1))
fi

# The network path: excaview-server --rig waits for a machine; excaview-sim replay is one.
"$sim" record --rig "$rig" --duration 0.4 -o "$tmp/short.exvrec" >/dev/null 2>&1 || { echo "FAIL: excaview-sim record"; exit 1; }
port=$((20000 + RANDOM % 20000))
"$server" --rig "$rig" --listen "127.0.0.1:$port" 2>"$tmp/server.log" &
server_pid=$!
pids+=("$server_pid")
# Started right after the daemon: the replay retries until the daemon listens.
"$sim" replay --server "127.0.0.1:$port" --recording "$tmp/short.exvrec" 2>"$tmp/replay.log" &
replay_pid=$!
pids+=("$replay_pid")
if ! "$view" --server "127.0.0.1:$port" --wait 60 --snapshot "$tmp/snap.jpg" --view rear --size 320x180 >/dev/null; then
  echo "FAIL: snapshot from the daemon fed by the replay"; cat "$tmp/server.log" "$tmp/replay.log"; failures=$((failures + 1))
fi
[ "$(head -c 2 "$tmp/snap.jpg" 2>/dev/null | od -An -tx1 | tr -d ' ')" = "ffd8" ] \
  || { echo "FAIL: snapshot is not a JPEG"; failures=$((failures + 1)); }
# Fresh frames, not a stale picture: the machine's data reaches the viewer.
"$view" --server "127.0.0.1:$port" --record "$tmp/rec" --frames 3 --size 320x180 >/dev/null \
  || { echo "FAIL: record from the daemon fed by the replay"; failures=$((failures + 1)); }
grep -q '"stale":false' "$tmp/rec/frames.jsonl" 2>/dev/null \
  || { echo "FAIL: no fresh frame: $(cat "$tmp/rec/frames.jsonl" 2>/dev/null)"; failures=$((failures + 1)); }
grep -q '"event":"machine connected"' "$tmp/server.log" || { echo "FAIL: the daemon saw no machine"; failures=$((failures + 1)); }

kill -INT "$replay_pid"
wait_or_kill "$replay_pid" 60; rc=$?
if [ "$rc" -eq 124 ]; then
  echo "FAIL: replay still running 60 s after SIGINT"; failures=$((failures + 1))
elif [ "$rc" -ne 0 ]; then
  echo "FAIL: replay exit code $rc after SIGINT"; failures=$((failures + 1))
fi
summary="$(grep "stopped by SIGINT" "$tmp/replay.log")"
if ! [[ "$summary" =~ ([0-9]+)\ frames\ sent,\ ([0-9]+)\ accepted,\ 0\ rejected ]] || [ "${BASH_REMATCH[2]}" -eq 0 ]; then
  echo "FAIL: replay summary wants accepted frames and none rejected: $(cat "$tmp/replay.log")"; failures=$((failures + 1))
fi
kill -TERM "$server_pid"
wait_or_kill "$server_pid" 60 || { echo "FAIL: daemon exit code $? after SIGTERM (124: still running after 60 s)"; failures=$((failures + 1)); }

if [ "$failures" -eq 0 ]; then echo "sim replay CLI: all checks passed"; else exit 1; fi
