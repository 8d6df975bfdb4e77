#!/usr/bin/env bash
# excaview-render's command line: bad input is a clear error with exit code 2, never a crash,
# and a small real render from image files works end to end.
set -uo pipefail
render="$1"
sim="$2"
assets="$3"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
expect_error() { local needle="$1"; shift; expect_rc 2 "$needle" "$render" "$@"; }

rig="$assets/sim_rig/rig_512.yaml"
expect_error "unknown view preset 'sideways'" --sim --rig "$rig" --view sideways
expect_error "expected WxH" --sim --rig "$rig" --size 12
expect_error "view size 5000x10" --sim --rig "$rig" --size 5000x10
expect_error "--dome-sampling: cameras or texture, got 'mesh'" --sim --rig "$rig" --dome-sampling mesh
expect_error "--time needs --sim" --rig "$rig" --time 3
expect_error "unknown option '--colour'" --sim --colour red
expect_error "--mode: proposed or conventional" --sim --rig "$rig" --mode magic
expect_error "--rig FILE is required" --view rear
expect_error "the rig has 4 cameras" --rig "$rig" --images a.jpg,b.jpg
expect_error "--view and --pose exclude each other" --sim --view rear --pose 0,0,5,0,0,0
expect_error "--depth-layers: any of surface, wireframe, points, or none" --sim --rig "$rig" --depth-layers lines
expect_error "--height-range: metres in (0, 100]" --sim --rig "$rig" --height-range 0
expect_error "unknown mesh format '.stl'" --sim --rig "$rig" --export-mesh "$tmp/mesh.stl"
expect_error "--depth are for real data" --sim --rig "$rig" --depth "$tmp/depth.png"
expect_error "--depth-colour needs --depth" --rig "$rig" --depth-colour "$tmp/c.png"

# The simulated arm sensor's mesh, exported and drawn with every layer and the legend.
if ! "$render" --sim --rig "$rig" --view front-high --size 320x180 --depth-layers surface,wireframe,points --legend \
     --export-mesh "$tmp/mesh.ply" -o "$tmp/layers.png" 2>/dev/null || [ ! -s "$tmp/layers.png" ] \
   || [ "$(head -c 3 "$tmp/mesh.ply" 2>/dev/null)" != "ply" ] || ! grep -aq "element face" "$tmp/mesh.ply"; then
  echo "FAIL: render with depth layers and --export-mesh"; failures=$((failures + 1))
fi

# Real images: simulate the 512 px rig once, render from the files, then break the input.
"$sim" cameras --rig "$rig" --time 7.5 -o "$tmp/cams" >/dev/null 2>&1 || { echo "FAIL: excaview-sim cameras"; exit 1; }
images="$tmp/cams/front.jpg,$tmp/cams/rear.jpg,$tmp/cams/left.jpg,$tmp/cams/right.jpg"
joints="$(cat "$tmp/cams/joints.txt")"
if ! "$render" --rig "$rig" --images "$images" --joints "$joints" --view rear --size 320x180 -o "$tmp/rear.jpg" 2>/dev/null \
   || [ ! -s "$tmp/rear.jpg" ]; then
  echo "FAIL: render from image files"; failures=$((failures + 1))
fi
expect_error "boom_joint" --rig "$rig" --images "$images" --joints "${joints/boom_joint=/boom_joint=nan,x=}" --view rear
expect_error "outside its limits" --rig "$rig" --images "$images" --joints "boom_joint=3.0" --view rear
cp "$tmp/cams/front.jpg" "$tmp/small.jpg"
"$render" --sim --rig "$rig" --view rear --size 64x64 -o "$tmp/small.jpg" 2>/dev/null
expect_error "calibration expects 512x512" --rig "$rig" --images "$tmp/small.jpg,$tmp/cams/rear.jpg,$tmp/cams/left.jpg,$tmp/cams/right.jpg" --view rear
printf 'not a jpeg' > "$tmp/bad.jpg"
expect_error "bad.jpg" --rig "$rig" --images "$tmp/bad.jpg,$tmp/cams/rear.jpg,$tmp/cams/left.jpg,$tmp/cams/right.jpg" --view rear

# The daemon's dome texture from the command line: the same view, a resampling apart.
if ! "$render" --rig "$rig" --images "$images" --joints "$joints" --view rear --size 320x180 --dome-sampling texture \
     -o "$tmp/rear_texture.png" 2>/dev/null || [ ! -s "$tmp/rear_texture.png" ]; then
  echo "FAIL: rendering through the dome texture"; failures=$((failures + 1))
fi

if "$render" --describe-site | python3 -c 'import json,sys; d=json.load(sys.stdin); assert d["cloth"]["rows"] == 6' 2>/dev/null; then :; else
  echo "FAIL: --describe-site is not the expected JSON"; failures=$((failures + 1))
fi

if [ "$failures" -eq 0 ]; then echo "render CLI: all checks passed"; else exit 1; fi
