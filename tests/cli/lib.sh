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

# wait_or_kill PID SECONDS: waits for the background job PID and returns its exit code. A job
# still running after SECONDS hangs: it is killed and the return is 124 (as from timeout(1)).
# The limit only catches a hang; how fast a process stops is not something to test here.
wait_or_kill() {
  local pid="$1" limit="$2" state
  local deadline=$((SECONDS + limit))
  while [ "$SECONDS" -lt "$deadline" ]; do
    # Gone, or a zombie that only waits to be reaped: it has exited.
    state="$(sed -n 's/^State:[[:space:]]*//p' "/proc/$pid/status" 2>/dev/null)"
    if [ -z "$state" ] || [[ "$state" == Z* ]]; then
      wait "$pid"
      return
    fi
    sleep 0.1
  done
  kill -9 "$pid" 2>/dev/null
  wait "$pid" 2>/dev/null
  return 124
}
