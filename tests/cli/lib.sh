# Shared by the CLI test scripts: run a command, expect an exit code and a message.
failures=0

# expect_rc RC NEEDLE COMMAND [ARGS...]: the command exits with RC and prints NEEDLE.
expect_rc() {
  local want="$1" needle="$2"; shift 2
  local out rc
  out="$("$@" 2>&1)"; rc=$?
  if [ "$rc" -ne "$want" ] || ! grep -qF -- "$needle" <<<"$out"; then
    echo "FAIL: $(basename "$1") ${*:2} -> rc=$rc, output: $out (wanted rc $want and '$needle')"
    failures=$((failures + 1))
  fi
}
