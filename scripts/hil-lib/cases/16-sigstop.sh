# shellcheck shell=sh disable=SC3028
# (g) Freshness after a stall: the daemon is paused with SIGSTOP
# for 0.6 s (shorter than lost_after_ms) while input flows, then resumed.
# The capture goes to the host side, which checks that no backlog of stale
# estimates goes out: at most one frame per output message in the first
# 10 ms, the first EPBE_Pressure says Overrun, Valid again within 100 ms,
# the next EPBE_Health has EPBE_MaxLatency saturated and EPBE_DeadlineMisses
# up by at least 500.
need_daemon
in=$HIL_INPUT/sigterm.log
cap=$HIL_OUT/capture.log
capture_start "$cap" 80000000:80000000 || fail "candump did not start"
c=$CAP_PID
daemon_start
canplayer -I "$in" "$HIL_IF=$(log_iface "$in")" &
p=$!
track "$p"
wait_foreign "$cap" 10 "$in" || fail "the daemon sent nothing within 10 s"
# Past at least two health frames before the pause.
sleep 2.2
daemon_alive || fail "the daemon died before the pause"
t_stop=$EPOCHREALTIME
kill -STOP "$DAEMON_PID"
sleep 0.6
kill -CONT "$DAEMON_PID"
t_cont=$EPOCHREALTIME
sleep 1.6
daemon_alive || fail "the daemon died after SIGCONT"
daemon_stop TERM
kill "$p" 2>/dev/null
wait "$p" 2>/dev/null
capture_stop "$c"
meta t_stop_us "$(us_of "$t_stop")"
meta t_cont_us "$(us_of "$t_cont")"
[ "$STOP_RC" = 0 ] || fail "exit status $STOP_RC after SIGTERM"
pass "paused $(ms_between "$t_stop" "$t_cont") ms; $(frames "$cap") frames captured (checked on the host)"
