#!/usr/bin/env bash
# excaview-calib's command line: dlt and ground-pose on exact pairs give the true camera as JSON; bad input is
# a clear error with exit code 2, never a crash or a silent answer.
set -uo pipefail
calib="$1"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT

source "$(dirname "${BASH_SOURCE[0]}")/lib.sh"
expect_error() { local needle="$1"; shift; expect_rc 2 "$needle" "$calib" "$@"; }

# A camera at the world origin looking along +Z, P = K [I | t] with fx = fy = 800,
# (cx, cy) = (640, 360), t = (0.3, -0.2, 1): 36 points on three depth layers.
good="$tmp/good.csv"
{
  echo "# exact projections"
  echo "X,Y,Z,u,v"
  for x in -2 -0.5 1 2; do for y in -1 0 1; do for z in 4 6 8; do
    awk -v x="$x" -v y="$y" -v z="$z" 'BEGIN {
      printf "%s,%s,%s,%.10f,%.10f\n", x, y, z,
             800 * (x + 0.3) / (z + 1) + 640, 800 * (y - 0.2) / (z + 1) + 360 }'
  done; done; done
} > "$good"

out="$("$calib" dlt --pairs "$good" 2>&1)"; rc=$?
if [ "$rc" -ne 0 ] || ! grep -qF '"rms_px"' <<<"$out"; then
  echo "FAIL: dlt on good pairs -> rc=$rc, output: $out"; failures=$((failures + 1))
elif ! python3 - "$out" <<'EOF'
import json, sys
d = json.loads(sys.argv[1])
assert set(d) == {"P", "rms_px", "points"}, d.keys()
assert d["points"] == 36 and d["rms_px"] < 1e-6, d
want = [[800, 0, 640, 880], [0, 800, 360, 200], [0, 0, 1, 1]]
assert all(abs(p - w) < 1e-3 for row, wrow in zip(d["P"], want) for p, w in zip(row, wrow)), d["P"]
EOF
then
  echo "FAIL: dlt on good pairs is not the true camera: $out"; failures=$((failures + 1))
fi

# Subcommands and options.
if ! "$calib" --help | grep -q "^  dlt "; then
  echo "FAIL: --help does not list dlt"; failures=$((failures + 1))
fi
expect_error "missing subcommand"
expect_error "unknown subcommand 'dtl'" dtl --pairs "$good"
expect_error "--pairs FILE.csv is required" dlt
expect_error "unknown option '--pair'" dlt --pair "$good"

# Bad files.
expect_error "cannot open '$tmp/missing.csv'" dlt --pairs "$tmp/missing.csv"
printf 'x,y,z,u,v\n1,2,3,4,5\n' > "$tmp/header.csv"
expect_error "$tmp/header.csv:1: expected the header 'X,Y,Z,u,v', found 'x,y,z,u,v'" \
  dlt --pairs "$tmp/header.csv"
head -n 7 "$good" > "$tmp/five.csv"
expect_error "$tmp/five.csv: DLT needs at least 6 point pairs, got 5" dlt --pairs "$tmp/five.csv"
{ head -n 5 "$good"; echo "1,2,oops,4,5"; } > "$tmp/row.csv"
expect_error "$tmp/row.csv:6: column Z: 'oops' is not a number" dlt --pairs "$tmp/row.csv"
awk -F, 'NR <= 2 || $3 == 6' "$good" > "$tmp/plane.csv"
expect_error "coplanar" dlt --pairs "$tmp/plane.csv"

# ground-pose: a fisheye (front.yaml of the real svs_real_4cam calibrations) 1 m above the
# ground looking straight down, image right = -Y, image down = -X: exact pixels of a ground grid.
yaml="$(dirname "${BASH_SOURCE[0]}")/../data/svs_real_4cam/yaml/front.yaml"
ground="$tmp/ground.csv"
{
  echo "X,Y,Z,u,v"
  for x in -1.5 -1 -0.5 0 0.5 1 1.5; do for y in -1.5 -1 -0.5 0.25 0.5 1 1.5; do
    awk -v X="$x" -v Y="$y" 'BEGIN {
      fx = 302.45305983229298; fy = 320.74618594392325; cx = 496.64001463163459; cy = 331.19980984361649
      k1 = -0.043735601598704078; k2 = 0.021692522970939803; k3 = -0.026388839028513571; k4 = 0.0084123126605702321
      px = -Y; py = -X; pz = 1; r = sqrt(px * px + py * py); t = atan2(r, pz); t2 = t * t
      td = t * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
      printf "%s,%s,0,%.10f,%.10f\n", X, Y, fx * px / r * td + cx + 0.5, fy * py / r * td + cy + 0.5 }'
  done; done
} > "$ground"
out="$("$calib" ground-pose --pairs "$ground" --camera "$yaml" 2>&1)"; rc=$?
if [ "$rc" -ne 0 ] || ! python3 - "$out" <<'EOF2'
import json, math, sys
d = json.loads(sys.argv[1])
assert set(d) == {"world_from_cam", "rms_px", "max_px", "rms_deg", "max_deg", "worst_pair", "points"}, d.keys()
assert d["points"] == 49 and d["rms_px"] < 1e-6 and d["max_deg"] < 1e-6, d
assert all(abs(a - b) < 1e-6 for a, b in zip(d["world_from_cam"]["xyz"], [0, 0, 1])), d
r, p, y = (math.radians(a) for a in d["world_from_cam"]["rpy_deg"])
# The camera's z axis (third column of Rz Ry Rx) must point down, its x axis along -Y.
z_axis = [math.cos(y) * math.sin(p) * math.cos(r) + math.sin(y) * math.sin(r),
          math.sin(y) * math.sin(p) * math.cos(r) - math.cos(y) * math.sin(r), math.cos(p) * math.cos(r)]
x_axis = [math.cos(y) * math.cos(p), math.sin(y) * math.cos(p), -math.sin(p)]
assert all(abs(a - b) < 1e-6 for a, b in zip(z_axis, [0, 0, -1])), z_axis
assert all(abs(a - b) < 1e-6 for a, b in zip(x_axis, [0, -1, 0])), x_axis
EOF2
then
  echo "FAIL: ground-pose on exact pairs: rc=$rc, output: $out"; failures=$((failures + 1))
fi
if ! "$calib" --help | grep -q "^  ground-pose "; then
  echo "FAIL: --help does not list ground-pose"; failures=$((failures + 1))
fi
expect_error "ground-pose: --camera FILE is required" ground-pose --pairs "$ground"
expect_error "ground-pose: --pairs FILE.csv is required" ground-pose --camera "$yaml"
expect_error "cannot tell the calibration kind of '$tmp/cam.bin'" ground-pose --pairs "$ground" --camera "$tmp/cam.bin"
expect_error "cannot open '$tmp/missing.yaml'" ground-pose --pairs "$ground" --camera "$tmp/missing.yaml"
head -n 4 "$ground" > "$tmp/three.csv"
expect_error "$tmp/three.csv: a camera pose needs at least 4 point pairs, got 3" \
  ground-pose --pairs "$tmp/three.csv" --camera "$yaml"
awk -F, 'NR == 1 || $1 == "0"' "$ground" > "$tmp/line.csv"
expect_error "$tmp/line.csv: degenerate configuration: the 7 world points lie on one line" \
  ground-pose --pairs "$tmp/line.csv" --camera "$yaml"
{ head -n 3 "$ground"; echo "0.1,0.2,0,2000,10"; tail -n 5 "$ground"; } > "$tmp/off.csv"
expect_error "$tmp/off.csv:4: pair 3: pixel (2000, 10) is outside the 960x640 image" \
  ground-pose --pairs "$tmp/off.csv" --camera "$yaml"

# extrinsics: the simulated 512 px rig and a marker layout; bad input is an error naming the
# camera, file or line (the ground-truth run is tests/sim/marker_extrinsics_test.cc).
rig="$(dirname "${BASH_SOURCE[0]}")/../../assets/sim_rig/rig_512.yaml"
if ! "$calib" --help | grep -q "^  extrinsics "; then
  echo "FAIL: --help does not list extrinsics"; failures=$((failures + 1))
fi
cat > "$tmp/layout.yaml" <<'EOF3'
dictionary: DICT_4X4_50
size_m: 1.0
markers:
  - {id: 0, center: [4.0, 1.9], yaw_deg: 0}
  - {id: 1, center: [4.0, -2.0], yaw_deg: 15}
EOF3
# A blank grey 512 x 512 image (binary PPM).
{ printf 'P6\n512 512\n255\n'; head -c $((512 * 512 * 3)) /dev/zero | tr '\0' '\200'; } > "$tmp/blank.ppm"
blank4="$tmp/blank.ppm,$tmp/blank.ppm,$tmp/blank.ppm,$tmp/blank.ppm"
expect_error "extrinsics: --rig RIG.yaml is required" extrinsics --layout "$tmp/layout.yaml" --images "$blank4" -o "$tmp/o.yaml"
expect_error "extrinsics: --layout LAYOUT.yaml is required" extrinsics --rig "$rig" --images "$blank4" -o "$tmp/o.yaml"
expect_error "extrinsics: -o OUT.yaml is required" extrinsics --rig "$rig" --layout "$tmp/layout.yaml" --images "$blank4"
expect_error "cannot open '$tmp/nolayout.yaml'" \
  extrinsics --rig "$rig" --layout "$tmp/nolayout.yaml" --images "$blank4" -o "$tmp/o.yaml"
sed 's/id: 1,/id: 77,/' "$tmp/layout.yaml" > "$tmp/bad_id.yaml"
expect_error "$tmp/bad_id.yaml:5: marker id 77 is not in DICT_4X4_50 (ids 0 to 49)" \
  extrinsics --rig "$rig" --layout "$tmp/bad_id.yaml" --images "$blank4" -o "$tmp/o.yaml"
expect_error "extrinsics: --images names 2 images, the rig has 4 cameras (front, rear, left, right)" \
  extrinsics --rig "$rig" --layout "$tmp/layout.yaml" --images "$tmp/blank.ppm,$tmp/blank.ppm" -o "$tmp/o.yaml"
expect_error "extrinsics: camera 'front' ($tmp/none.jpg): cannot read the image" \
  extrinsics --rig "$rig" --layout "$tmp/layout.yaml" --images "$tmp/none.jpg,$tmp/blank.ppm,$tmp/blank.ppm,$tmp/blank.ppm" -o "$tmp/o.yaml"
echo "not an image" > "$tmp/text.png"
expect_error "extrinsics: camera 'rear' ($tmp/text.png): not a readable image" \
  extrinsics --rig "$rig" --layout "$tmp/layout.yaml" --images "$tmp/blank.ppm,$tmp/text.png,$tmp/blank.ppm,$tmp/blank.ppm" -o "$tmp/o.yaml"
expect_error "extrinsics: camera 'front' ($tmp/blank.ppm): no DICT_4X4_50 marker found in the image" \
  extrinsics --rig "$rig" --layout "$tmp/layout.yaml" --images "$blank4" -o "$tmp/o.yaml"
expect_error "extrinsics: --min-corners must be at least 4" \
  extrinsics --rig "$rig" --layout "$tmp/layout.yaml" --images "$blank4" -o "$tmp/o.yaml" --min-corners 3
if [ -e "$tmp/o.yaml" ]; then echo "FAIL: a failed extrinsics run wrote its output"; failures=$((failures + 1)); fi

# hand-eye: bad input is an error naming the option, file, line or image (the ground-truth run,
# with the program end to end, is tests/sim/hand_eye_test.cc).
if ! "$calib" --help | grep -q "^  hand-eye "; then
  echo "FAIL: --help does not list hand-eye"; failures=$((failures + 1))
fi
printf 'dictionary: DICT_4X4_50\ngrid: {markers_x: 4, markers_y: 3, marker_size_m: 0.4, separation_m: 0.1}\n' > "$tmp/board.yaml"
{ printf 'P6\n640 480\n255\n'; head -c $((640 * 480 * 3)) /dev/zero | tr '\0' '\200'; } > "$tmp/blank640.ppm"
printf 'image,swing_joint,boom_joint,arm_joint,bucket_joint\n' > "$tmp/poses.csv"
for i in 1 2 3; do echo "blank640.ppm,0.$i,-0.5,2.4,0.3" >> "$tmp/poses.csv"; done
he() { expect_error "$1" hand-eye "${@:2}"; }
he "hand-eye: --rig RIG.yaml is required" --poses "$tmp/poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
he "hand-eye: --poses POSES.csv is required" --rig "$rig" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
he "hand-eye: --board BOARD.yaml is required" --rig "$rig" --poses "$tmp/poses.csv" -o "$tmp/he.yaml"
he "hand-eye: -o OUT.yaml is required" --rig "$rig" --poses "$tmp/poses.csv" --board "$tmp/board.yaml"
he "hand-eye: --min-corners must be at least 4" --rig "$rig" --poses "$tmp/poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml" --min-corners 3
he "cannot open '$tmp/noposes.csv'" --rig "$rig" --poses "$tmp/noposes.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
he "cannot open '$tmp/noboard.yaml'" --rig "$rig" --poses "$tmp/poses.csv" --board "$tmp/noboard.yaml" -o "$tmp/he.yaml"
svs_rig="$(dirname "${BASH_SOURCE[0]}")/../../docs/examples/svs_real_4cam/rig.yaml"
he "hand-eye: the rig '$svs_rig' has no rgbd section" --rig "$svs_rig" --poses "$tmp/poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
sed 's/markers_x: 4/markers_x: 40/' "$tmp/board.yaml" > "$tmp/bigboard.yaml"
he "$tmp/bigboard.yaml:2: the grid's ids 0 to 119 are not all in DICT_4X4_50 (ids 0 to 49)" \
  --rig "$rig" --poses "$tmp/poses.csv" --board "$tmp/bigboard.yaml" -o "$tmp/he.yaml"
sed '1s/image,/file,/' "$tmp/poses.csv" > "$tmp/header_poses.csv"
he "$tmp/header_poses.csv:1: expected the header 'image,JOINT,...'" \
  --rig "$rig" --poses "$tmp/header_poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
sed '1s/arm_joint/stick_joint/' "$tmp/poses.csv" > "$tmp/joint_poses.csv"
he "hand-eye: $tmp/joint_poses.csv:2: unknown joint 'stick_joint'" \
  --rig "$rig" --poses "$tmp/joint_poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
sed '3s/,-0.5,/,-3,/' "$tmp/poses.csv" > "$tmp/limit_poses.csv"
he "hand-eye: $tmp/limit_poses.csv:3: joint 'boom_joint': angle -3 is outside its limits" --rig "$rig" --poses "$tmp/limit_poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
sed '4s/blank640/missing/' "$tmp/poses.csv" > "$tmp/missing_poses.csv"
he "hand-eye: $tmp/missing_poses.csv:4: cannot read the image '$tmp/missing.ppm'" \
  --rig "$rig" --poses "$tmp/missing_poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
sed '2s/blank640/blank/' "$tmp/poses.csv" > "$tmp/size_poses.csv"
he "hand-eye: $tmp/size_poses.csv:2: the image '$tmp/blank.ppm' is 512x512, the sensor's intrinsics 640x480" \
  --rig "$rig" --poses "$tmp/size_poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
he "hand-eye: no DICT_4X4_50 marker of the board found in any of the 3 images" \
  --rig "$rig" --poses "$tmp/poses.csv" --board "$tmp/board.yaml" -o "$tmp/he.yaml"
if [ -e "$tmp/he.yaml" ]; then echo "FAIL: a failed hand-eye run wrote its output"; failures=$((failures + 1)); fi

# intrinsics: bad input is an error naming the option, folder or image (the ground-truth run, with
# the program end to end on rendered checkerboards, is tests/sim/intrinsics_test.cc).
if ! "$calib" --help | grep -q "^  intrinsics "; then
  echo "FAIL: --help does not list intrinsics"; failures=$((failures + 1))
fi
mkdir -p "$tmp/boards" "$tmp/empty"
for i in 1 2 3 4 5 6; do cp "$tmp/blank.ppm" "$tmp/boards/b$i.ppm"; done
intr() { expect_error "$1" intrinsics "${@:2}"; }
intr "intrinsics: --images A,B,...|FOLDER is required" --board 9x6 --square 0.06 -o "$tmp/lens.yaml"
intr "intrinsics: --board COLSxROWS is required" --images "$tmp/boards" --square 0.06 -o "$tmp/lens.yaml"
intr "intrinsics: --square M is required" --images "$tmp/boards" --board 9x6 -o "$tmp/lens.yaml"
intr "intrinsics: -o OUT.yaml is required" --images "$tmp/boards" --board 9x6 --square 0.06
intr "intrinsics: --board: expected the inner corners as COLSxROWS such as 9x6, got '9by6'" \
  --images "$tmp/boards" --board 9by6 --square 0.06 -o "$tmp/lens.yaml"
intr "intrinsics: --board 7x7 --square 0.06: a square checkerboard (7x7 inner corners) can be found turned by 90 degrees" \
  --images "$tmp/boards" --board 7x7 --square 0.06 -o "$tmp/lens.yaml"
intr "intrinsics: --board 9x6 --square -1: the square side must be a positive number of metres" \
  --images "$tmp/boards" --board 9x6 --square -1 -o "$tmp/lens.yaml"
intr "intrinsics: cannot write '$tmp/nofolder/lens.yaml': the folder '$tmp/nofolder' does not exist" \
  --images "$tmp/boards" --board 9x6 --square 0.06 -o "$tmp/nofolder/lens.yaml"
intr "intrinsics: cannot write '$tmp/empty': it is a folder" --images "$tmp/boards" --board 9x6 --square 0.06 -o "$tmp/empty"
intr "intrinsics: the folder '$tmp/empty' holds no images" --images "$tmp/empty" --board 9x6 --square 0.06 -o "$tmp/lens.yaml"
intr "intrinsics: cannot read the image '$tmp/none.png'" \
  --images "$tmp/blank.ppm,$tmp/none.png" --board 9x6 --square 0.06 -o "$tmp/lens.yaml"
intr "intrinsics: none of the 1 images is readable ($tmp/text.png)" --images "$tmp/text.png" --board 9x6 --square 0.06 -o "$tmp/lens.yaml"
intr "intrinsics: $tmp/blank640.ppm: the image is 640x480, the first image ($tmp/blank.ppm) 512x512" \
  --images "$tmp/blank.ppm,$tmp/blank640.ppm" --board 9x6 --square 0.06 -o "$tmp/lens.yaml"
intr "intrinsics: $tmp/blank.ppm: the image is 512x512, --size says 1024x1024" \
  --images "$tmp/blank.ppm" --board 9x6 --square 0.06 --size 1024x1024 -o "$tmp/lens.yaml"
intr "intrinsics: only 0 of the 6 views are usable, at least 5 are needed ($tmp/boards/b1.ppm: no 9x6 checkerboard found;" \
  --images "$tmp/boards" --board 9x6 --square 0.06 -o "$tmp/lens.yaml"
out="$("$calib" intrinsics --images "$tmp/boards" --board 9x6 --square 0.06 -o "$tmp/lens.yaml" 2>&1)"
if ! grep -qF "excaview-calib intrinsics: warning: $tmp/boards/b6.ppm: no 9x6 checkerboard found, skipped" <<<"$out"; then
  echo "FAIL: intrinsics does not warn about an image without the board: $out"; failures=$((failures + 1))
fi
if [ -e "$tmp/lens.yaml" ]; then echo "FAIL: a failed intrinsics run wrote its output"; failures=$((failures + 1)); fi

if [ "$failures" -eq 0 ]; then echo "calib CLI: all checks passed"; else exit 1; fi
