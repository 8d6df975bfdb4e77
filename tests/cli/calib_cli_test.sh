#!/usr/bin/env bash
# excaview-calib's command line: dlt on exact pairs gives the true camera as JSON; bad input is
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
expect_error "'hand-eye' is not available yet" hand-eye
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

if [ "$failures" -eq 0 ]; then echo "calib CLI: all checks passed"; else exit 1; fi
