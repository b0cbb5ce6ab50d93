# shellcheck shell=sh disable=SC3028
# (c) vcan0 is deleted and re-created mid-run.  The daemon must live on,
# its frames must come back within 1 s of `ip link set up`, and (host
# side, with the DBC) EPBE_Status must be Valid again once input flows.
need_daemon
a=$HIL_INPUT/relink-a.log
b=$HIL_INPUT/relink-b.log
capture_start "$HIL_OUT/capture-1.log" || fail "candump did not start"
c=$CAP_PID
daemon_start
wait_foreign "$HIL_OUT/capture-1.log" 10 "$a" || fail "the daemon sent nothing within 10 s"
play "$a" || fail "canplayer (before) failed"
vcan_del || fail "ip link del failed"
capture_stop "$c" # candump ends with its interface anyway
# the witness listens on `any` before the link is back (capture_of)
HIL_IF=any capture_start "$HIL_OUT/capture-2-any.log" || fail "candump (after) did not start"
c=$CAP_PID
sleep 1
daemon_alive || fail "the daemon died when $HIL_IF went away"
vcan_add || fail "ip link add failed"
t_up=$VCAN_T_UP
sleep 1.5 # no input yet: frames must resume anyway
t_play=$EPOCHREALTIME
play "$b" || fail "canplayer (after) failed"
sleep 0.3
daemon_alive || fail "the daemon died after $HIL_IF came back"
daemon_stop TERM
capture_stop "$c"
capture_of "$HIL_OUT/capture-2-any.log" "$HIL_IF" "$HIL_OUT/capture-2.log"
rm -f "$HIL_OUT/capture-2-any.log"
[ "$STOP_RC" = 0 ] || fail "exit status $STOP_RC after SIGTERM"
meta t_up "$t_up"
meta t_play "$t_play"
n1=$(foreign "$HIL_OUT/capture-1.log" "$a" | wc -l)
first=$(foreign "$HIL_OUT/capture-2.log" "$b" | awk '{print substr($1, 2, length($1) - 2); exit}')
[ -n "$first" ] || fail "no daemon frames after $HIL_IF was re-created"
resume_gap "$first"
gap=$GAP_MS
meta resume_ms "$gap"
meta resume_hi_ms "$GAP_HI_MS"
n2=$(foreign "$HIL_OUT/capture-2.log" "$b" | wc -l)
ok=$(awk -v g="$gap" 'BEGIN{print (g <= 1000) ? 1 : 0}')
[ "$ok" = 1 ] || fail "frames resumed $GAP_TEXT (limit 1000 ms)"
pass "frames resumed $GAP_TEXT; $n1 daemon frames before, $n2 after"
