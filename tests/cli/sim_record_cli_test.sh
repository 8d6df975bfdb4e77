#!/usr/bin/env bash
# excaview-sim record: bad input is a clear error with exit code 2 that leaves no file behind,
# and a short real recording on the 512 px rig is written under its final name only.
set -uo pipefail
sim="$1"
assets="$2"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
rig="$assets/sim_rig/rig_512.yaml"

source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
expect_error() { local needle="$1"; shift; expect_rc 2 "$needle" "$sim" record "$@"; }

out="$tmp/x.exvrec"
expect_error "-o FILE is required" --rig "$rig"
expect_error "--duration must be in (0, 3600]" --rig "$rig" -o "$out" --duration 0
expect_error "--duration must be in (0, 3600]" --rig "$rig" -o "$out" --duration -2
expect_error "--duration: 'soon' is not a number" --rig "$rig" -o "$out" --duration soon
expect_error "--fps must be in (0, 120]" --rig "$rig" -o "$out" --fps 0
expect_error "--fps must be in (0, 120]" --rig "$rig" -o "$out" --fps 121
expect_error "--quality must be an integer in 1..100" --rig "$rig" -o "$out" --quality 0
expect_error "--quality must be an integer in 1..100" --rig "$rig" -o "$out" --quality 101
expect_error "--quality must be an integer in 1..100" --rig "$rig" -o "$out" --quality 7.5
expect_error "--start must be a finite time" --rig "$rig" -o "$out" --start inf
expect_error "folder $tmp/missing does not exist" --rig "$rig" -o "$tmp/missing/x.exvrec"
expect_error "is a folder, not a file" --rig "$rig" -o "$tmp"
expect_error "rig file not found: $tmp/none.yaml" --rig "$tmp/none.yaml" -o "$out"
printf 'machine: [1, 2\n' > "$tmp/broken.yaml"
expect_error "broken.yaml:2" --rig "$tmp/broken.yaml" -o "$out"
expect_error "unknown option '--colour'" --rig "$rig" -o "$out" --colour red
if [ "$(id -u)" -ne 0 ]; then  # root may write anywhere
  mkdir "$tmp/readonly" && chmod 555 "$tmp/readonly"
  expect_error "cannot write into $tmp/readonly" --rig "$rig" -o "$tmp/readonly/x.exvrec"
fi
if ls "$tmp"/*.exvrec* >/dev/null 2>&1; then
  echo "FAIL: bad input left a file: $(ls "$tmp")"; failures=$((failures + 1))
fi

# Two frames (0.1 s at 15 fps): the summary names them, the file is in place, no .partial.
log="$("$sim" record --rig "$rig" --duration 0.1 --quality 80 -o "$out" 2>&1)"; rc=$?
if [ "$rc" -ne 0 ] || ! grep -q "x.exvrec: 2 frames, [0-9]* bytes" <<<"$log" || [ ! -s "$out" ] \
   || [ -e "$out.partial" ]; then
  echo "FAIL: record of 2 frames -> rc=$rc, output: $log, files: $(ls "$tmp")"; failures=$((failures + 1))
elif [ "$(tail -c 8 "$out")" != "EXVINDEX" ]; then
  echo "FAIL: $out does not end in the index footer"; failures=$((failures + 1))
fi

if [ "$failures" -eq 0 ]; then echo "sim record CLI: all checks passed"; else exit 1; fi
