# shellcheck shell=sh disable=SC3028
# The daemon started while vcan0 does not exist yet waits for it: it must
# stay up and send within 1 s of the link coming up.
need_daemon
vcan_del || fail "ip link del failed"
daemon_start
sleep 1.5
daemon_alive || fail "the daemon exited while $HIL_IF was missing: $(tail -n1 "$HIL_OUT/daemon.log")"
# the witness listens on `any` before the link exists (capture_of)
HIL_IF=any capture_start "$HIL_OUT/capture-any.log" || fail "candump did not start"
c=$CAP_PID
vcan_add || fail "ip link add failed"
wait_frames "$HIL_OUT/capture-any.log" 1 3
sleep 0.5
daemon_stop TERM
capture_stop "$c"
capture_of "$HIL_OUT/capture-any.log" "$HIL_IF" "$HIL_OUT/capture.log"
[ "$STOP_RC" = 0 ] || fail "exit status $STOP_RC after SIGTERM"
first=$(awk '/^\(/ {print substr($1, 2, length($1) - 2); exit}' "$HIL_OUT/capture.log")
[ -n "$first" ] || fail "no frames after $HIL_IF appeared"
resume_gap "$first"
gap=$GAP_MS
meta resume_ms "$gap"
meta resume_hi_ms "$GAP_HI_MS"
awk -v g="$gap" 'BEGIN{exit !(g <= 1000)}' || fail "first frame $GAP_TEXT (limit 1000 ms)"
pass "first frame $GAP_TEXT"
