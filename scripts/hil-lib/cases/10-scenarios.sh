# shellcheck shell=sh disable=SC3028
# (a) Each scenario log is replayed with canplayer into vcan0 while
# `epb-estimator run --interface vcan0` runs and candump captures the whole
# bus (input and estimates) into capture-SCENARIO.log.  The host side
# (10-scenarios.host) splits the capture, runs `replay` on the captured
# input and compares.
need_daemon
n=0
for in in "$HIL_INPUT"/scenario-*.log; do
  s=${in##*/scenario-}
  s=${s%.log}
  cap=$HIL_OUT/capture-$s.log
  capture_start "$cap" || fail "candump did not start"
  c=$CAP_PID
  daemon_start
  wait_foreign "$cap" 10 "$in" || fail "$s: the daemon sent nothing within 10 s"
  play "$in" || fail "$s: canplayer failed"
  sleep 0.5
  daemon_alive || fail "$s: the daemon died during the replay"
  daemon_stop TERM
  capture_stop "$c"
  [ "$STOP_RC" = 0 ] || fail "$s: exit status $STOP_RC after SIGTERM"
  n_in=$(frames "$in")
  n_got=$(own "$cap" "$in" | wc -l)
  n_out=$(foreign "$cap" "$in" | wc -l)
  [ "$n_got" = "$n_in" ] || fail "$s: candump caught $n_got of the $n_in input frames"
  say "$s: $n_in input frames, $n_out daemon frames, SIGTERM took $STOP_MS ms"
  n=$((n + 1))
done
[ "$n" -gt 0 ] || fail "no scenario-*.log inputs"
pass "$n scenarios run and captured"
