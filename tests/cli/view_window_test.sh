#!/usr/bin/env bash
# excaview-view's window for real: under Xvfb, against a real daemon replaying a short
# simulated recording. Screenshots of the root window must show the rendered frame (the same
# pixels as a --snapshot of that view, below the overlay) and the overlay over it; key 2 must
# switch to the rear preset, a left-drag must orbit away from it and `r` come back; when the
# daemon goes away the window must say so and live on, and show frames again once the daemon
# is back; `q` quits. Without a display the window is a clear error (exit 2); --health answers
# 0 for the live daemon and 1 for a dead port.
# Exit 77 (ctest: skipped) when the X tools are missing or no X server can start.
set -uo pipefail
server="$1"
view="$2"
sim="$3"
assets="$4"
tmp="$(mktemp -d)"
pids=()
trap 'for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null; done; rm -rf "$tmp"' EXIT
source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
rig="$assets/sim_rig/rig_512.yaml"
W=640
H=360
# Below the overlay's text band (top left) and its STALE / DISCONNECTED tag (top right).
body="${W}x$((H - 80))+0+80"
tag="200x40+$((W - 200))+0"
band="200x40+0+0"
# Mean absolute difference, 0..1, of REGION of two images: "same" below 0.06 (the replay
# moves the arm a little between two frames; JPEG and the X server's colours add a little
# more), while two different presets differ by more than 0.1.
same=0.06

fail() { echo "FAIL: $*"; failures=$((failures + 1)); }
mae() {  # mae A B REGION
  compare -metric MAE "$1[$3]" "$2[$3]" null: 2>&1 | sed -n 's/.*(\(.*\)).*/\1/p'
}
below() { awk -v a="$1" -v b="$2" 'BEGIN { exit !(a + 0 < b + 0) }'; }

# ---- no window without a display; health ----
expect_rc 2 "give --snapshot FILE or --record DIR" env -u DISPLAY "$view" --server 127.0.0.1:9
free_display=$((600 + RANDOM % 300))
while [ -e "/tmp/.X11-unix/X$free_display" ]; do free_display=$((free_display + 1)); done
expect_rc 2 "cannot open display ':$free_display'" env DISPLAY=":$free_display" "$view" --server 127.0.0.1:9
expect_rc 1 "127.0.0.1:9 is not serving" "$view" --health --server 127.0.0.1:9 --wait 2
expect_rc 2 "give at most one of --snapshot, --record and --health" "$view" --health --snapshot "$tmp/x.jpg"

# ---- an X server ----
# A skip must not hide a failure of the checks above.
skip() { if [ "$failures" -eq 0 ]; then echo "SKIP: $*"; exit 77; else echo "FAIL (and $*)"; exit 1; fi; }
for tool in Xvfb xdotool import compare identify; do
  command -v "$tool" >/dev/null || skip "$tool is not installed (scripts/setup installs it)"
done
Xvfb -displayfd 3 -screen 0 1024x768x24 -nolisten tcp 3>"$tmp/display" 2>"$tmp/xvfb.log" &
pids+=("$!")
for _ in $(seq 50); do [ -s "$tmp/display" ] && break; sleep 0.2; done
[ -s "$tmp/display" ] || skip "Xvfb did not start: $(tail -3 "$tmp/xvfb.log")"
export DISPLAY=":$(head -1 "$tmp/display")"
export XDG_RUNTIME_DIR="$tmp/xdg"
mkdir -m 700 "$XDG_RUNTIME_DIR"

# ---- a real daemon on a short simulated recording at 512 px ----
"$sim" record --rig "$rig" --duration 0.4 -o "$tmp/short.exvrec" >/dev/null 2>&1 || { echo "FAIL: excaview-sim record"; exit 1; }
port=$((20000 + RANDOM % 20000))
daemon=""
start_daemon() {
  "$server" --sim --sim-rig "$rig" --sim-recording "$tmp/short.exvrec" --listen "127.0.0.1:$port" 2>>"$tmp/server.log" &
  daemon=$!
  pids+=("$daemon")
}
start_daemon
for v in birdseye rear; do
  if ! "$view" --server "127.0.0.1:$port" --wait 60 --snapshot "$tmp/$v.jpg" --view "$v" --size "${W}x$H" >/dev/null; then
    echo "FAIL: snapshot $v from the daemon"; cat "$tmp/server.log"; exit 1
  fi
done
expect_rc 0 "127.0.0.1:$port is SERVING" "$view" --health --server "127.0.0.1:$port"

"$view" --server "127.0.0.1:$port" --size "${W}x$H" >"$tmp/view.log" 2>&1 &
viewer=$!
pids+=("$viewer")
wid=""
for _ in $(seq 100); do
  wid="$(xdotool search --name '^excaview-view ' 2>/dev/null | head -1)"
  [ -n "$wid" ] && break
  sleep 0.2
done
[ -n "$wid" ] || { echo "FAIL: no excaview-view window appeared"; cat "$tmp/view.log"; exit 1; }
# The window is exactly the picture: no toolbar, no status bar (it takes the frame's size
# once the first canvas is shown).
for _ in $(seq 50); do
  eval "$(xdotool getwindowgeometry --shell "$wid")"
  [ "$WIDTH" -eq "$W" ] && [ "$HEIGHT" -eq "$H" ] && break
  sleep 0.2
done
[ "$WIDTH" -eq "$W" ] && [ "$HEIGHT" -eq "$H" ] || fail "window is ${WIDTH}x$HEIGHT, the frame ${W}x$H"

shot() { import -window root -crop "${W}x$H+$X+$Y" +repage "$tmp/shot.png" 2>/dev/null; }
# wait_until SECONDS CONDITION...: screenshots until the condition (on $tmp/shot.png) holds.
wait_until() {
  local deadline=$((SECONDS + $1)); shift
  while [ $SECONDS -lt $deadline ]; do
    shot && "$@" && return 0
    sleep 0.3
  done
  return 1
}
looks_like() { below "$(mae "$tmp/shot.png" "$tmp/$1.jpg" "$body")" "$same"; }
differs_from() { ! below "$(mae "$tmp/shot.png" "$tmp/$1.jpg" "$body")" 0.1; }
tagged() { ! below "$(mae "$tmp/shot.png" "$tmp/birdseye.jpg" "$tag")" 0.15; }
untagged() { below "$(mae "$tmp/shot.png" "$tmp/birdseye.jpg" "$tag")" 0.05; }

# The first frame: the bird's-eye view the daemon renders, the overlay over its corner.
wait_until 30 looks_like birdseye || fail "the window never showed the bird's-eye frame (difference $(mae "$tmp/shot.png" "$tmp/birdseye.jpg" "$body"))"
shot
cp "$tmp/shot.png" "$tmp/first.png"
d_bird="$(mae "$tmp/first.png" "$tmp/birdseye.jpg" "$body")"
d_rear="$(mae "$tmp/first.png" "$tmp/rear.jpg" "$body")"
below "$d_bird" "$same" || fail "window differs from the bird's-eye snapshot by $d_bird"
below 0.1 "$d_rear" || fail "window and the rear snapshot differ by only $d_rear: the comparison cannot tell views apart"
spread="$(identify -format '%[fx:standard_deviation]' "$tmp/first.png[$body]")"
below 0.05 "$spread" || fail "the window's picture is flat (standard deviation $spread)"
d_band="$(mae "$tmp/first.png" "$tmp/birdseye.jpg" "$band")"
below 0.1 "$d_band" || fail "no overlay over the frame's top-left corner (difference $d_band)"
untagged || fail "a STALE or DISCONNECTED tag on a live frame"
echo "window vs snapshots below the overlay: bird's-eye $d_bird, rear $d_rear; overlay corner $d_band"

# Keys go to the window under the pointer (no window manager: focus follows the pointer).
xdotool mousemove --window "$wid" $((W / 2)) $((H / 2))
xdotool key 2
wait_until 15 looks_like rear || fail "key 2 did not switch to the rear preset"
xdotool mousedown 1 mousemove_relative --sync 120 0 mousemove_relative --sync 0 30 mouseup 1
wait_until 15 differs_from rear || fail "a left-drag did not orbit away from the rear view"
xdotool key r
wait_until 15 looks_like birdseye || fail "r did not return to the view of the command line"
xdotool key h
sleep 0.5
grep -q "left-drag" "$tmp/view.log" || fail "h did not print the controls"

# The daemon goes away: the window says so and lives on; it comes back with the daemon.
kill -TERM "$daemon"
wait "$daemon" 2>/dev/null
wait_until 15 tagged || fail "no DISCONNECTED tag after the daemon stopped"
sleep 1.5
kill -0 "$viewer" 2>/dev/null || fail "the window died with the daemon: $(cat "$tmp/view.log")"
start_daemon
wait_until 60 untagged || fail "the window did not come back with the daemon"
looks_like birdseye || fail "after reconnecting the window does not show the bird's-eye frame"

xdotool key q
# The 60 s only catch a hang; how fast the window closes is not tested.
wait_or_kill "$viewer" 60; rc=$?
if [ "$rc" -eq 124 ]; then
  fail "q did not close the window (killed after 60 s)"
else
  [ "$rc" -eq 0 ] || fail "excaview-view exited with $rc after q: $(cat "$tmp/view.log")"
fi

if [ "$failures" -eq 0 ]; then echo "view window CLI: all checks passed"; else exit 1; fi
