# shellcheck shell=sh disable=SC3028
# (b) The apply-release scenario again, while cangen floods vcan0 with
# random 11-bit frames as fast as it can (-g 0).  candump keeps only the
# 29-bit frames (input and estimates), so the capture stays small; the
# host side compares the estimates with `replay` of the captured input.
need_daemon
in=$HIL_INPUT/scenario-apply-release.log
cap=$HIL_OUT/capture.log
capture_start "$cap" 80000000:80000000 || fail "candump did not start"
c=$CAP_PID
daemon_start
wait_foreign "$cap" 10 "$in" || fail "the daemon sent nothing within 10 s"
tx0=$(tx_packets)
t0=$EPOCHREALTIME
cangen "$HIL_IF" -g 0 -i -I r -L 8 -D r &
g=$!
track "$g"
sleep 0.5
kill -0 "$g" 2>/dev/null || fail "cangen did not run"
play "$in" || fail "canplayer failed"
sleep 0.3
kill "$g"
wait "$g" 2>/dev/null
t1=$EPOCHREALTIME
tx1=$(tx_packets)
daemon_alive || fail "the daemon died under the flood"
sleep 0.3
daemon_stop TERM
capture_stop "$c"
[ "$STOP_RC" = 0 ] || fail "exit status $STOP_RC after SIGTERM"
n_in=$(frames "$in")
n_got=$(own "$cap" "$in" | wc -l)
n_out=$(foreign "$cap" "$in" | wc -l)
flood=$((tx1 - tx0 - n_in))
rate=$(awk -v n="$flood" -v a="$t0" -v b="$t1" 'BEGIN{printf "%d", n / (b - a)}')
meta flood_frames "$flood"
meta flood_rate "$rate"
[ "$n_got" = "$n_in" ] || fail "candump caught $n_got of the $n_in input frames"
[ "$n_out" -gt 0 ] || fail "no estimates during the flood"
pass "flood of $flood frames ($rate/s); $n_in input frames, $n_out daemon frames"
