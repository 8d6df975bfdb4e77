#!/usr/bin/env bash
# Regenerates this example: the ground point files and rig.yaml (from the data set's
# homographies, by tests/scene/svs_real_4cam_test.cc), the poses through the command line,
# and the two rendered views. Needs the photographs (see README.md).
#   docs/examples/svs_real_4cam/regenerate.sh [BUILD_DIR] [IMAGES_DIR]
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../../.." && pwd)"
build="${1:-$root/build}"
images="${2:-$root/../shared/data/svs_real_4cam/images}"

EXCAVIEW_WRITE_EXAMPLES=1 "$build/tests/scene_tests" --gtest_filter='SvsReal4Cam.*'
for cam in front back left right; do
  printf '%-5s ' "$cam"
  "$build/tools/excaview-calib" ground-pose --pairs "$here/points/$cam.csv" \
    --camera "$root/tests/data/svs_real_4cam/yaml/$cam.yaml"
done
list="$images/front.png,$images/back.png,$images/left.png,$images/right.png"
"$build/tools/excaview-render" --rig "$here/rig.yaml" --images "$list" \
  --view birdseye --scale 0.02 --size 600x800 -o "$here/birdseye.jpg" --quality 85
"$build/tools/excaview-render" --rig "$here/rig.yaml" --images "$list" \
  --pose -6.5,0,4.5,0,0.6,0 --fov 90 --size 960x600 -o "$here/dome_view.jpg" --quality 85
