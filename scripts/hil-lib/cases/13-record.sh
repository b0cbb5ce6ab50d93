# shellcheck shell=sh disable=SC3028
# (d) `run --record recorded.log` while a scenario plays; the host side
# runs `replay recorded.log` and wants the estimates the run sent.
need_daemon
in=$HIL_INPUT/record.log
cap=$HIL_OUT/capture.log
capture_start "$cap" || fail "candump did not start"
c=$CAP_PID
daemon_start --record "$HIL_OUT/recorded.log"
wait_foreign "$cap" 10 "$in" || fail "the daemon sent nothing within 10 s"
play "$in" || fail "canplayer failed"
sleep 0.3
daemon_stop TERM
capture_stop "$c"
[ "$STOP_RC" = 0 ] || fail "exit status $STOP_RC after SIGTERM"
[ -s "$HIL_OUT/recorded.log" ] || fail "the record file is missing or empty"
pass "recorded $(wc -l <"$HIL_OUT/recorded.log") lines, captured $(foreign "$cap" "$in" | wc -l) daemon frames"
