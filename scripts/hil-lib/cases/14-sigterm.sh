# shellcheck shell=sh disable=SC3028
# (e) SIGTERM (and once SIGINT) ends the daemon with status 0 within
# 200 ms, idle and while input flows.  The time runs from just before
# `kill` to the end of `wait`, both read from $EPOCHREALTIME (microseconds,
# no fork in between).
need_daemon
in=$HIL_INPUT/sigterm.log
limit=${HIL_T_STOP_LIMIT_MS:-200}
times=""
bad=""
for run in idle:TERM flowing:TERM flowing:TERM flowing:INT; do
  mode=${run%:*}
  sig=${run#*:}
  cap=$HIL_OUT/capture-$mode-$sig.log
  capture_start "$cap" || fail "candump did not start"
  c=$CAP_PID
  daemon_start
  wait_foreign "$cap" 10 "$in" || fail "the daemon sent nothing within 10 s"
  p=""
  if [ "$mode" = flowing ]; then
    canplayer -I "$in" "$HIL_IF=$(log_iface "$in")" &
    p=$!
    track "$p"
  fi
  sleep 1.5
  daemon_alive || fail "the daemon died before the signal"
  daemon_stop "$sig"
  [ -n "$p" ] && { kill "$p" 2>/dev/null; wait "$p" 2>/dev/null; }
  capture_stop "$c"
  rm -f "$cap"
  say "$mode SIG$sig: status $STOP_RC after $STOP_MS ms"
  meta "stop_ms_${mode}_$sig" "$STOP_MS"
  times="$times $STOP_MS"
  [ "$STOP_RC" = 0 ] || bad="$bad $mode/SIG$sig:status=$STOP_RC"
  awk -v t="$STOP_MS" -v l="$limit" 'BEGIN{exit !(t < l)}' || bad="$bad $mode/SIG$sig:${STOP_MS}ms"
done
[ -z "$bad" ] || fail "stop times (ms):$times; not clean:$bad"
pass "stop times (ms):$times, all status 0 and < $limit ms"
